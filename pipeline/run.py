"""The whole pipeline on one parts folder, stage by stage, into one run folder.

``run(parts_dir, out, cfg)`` writes::

    out/parts.parquet                        one row per part
    out/boundary/part=<name>/data.parquet    boundary band triangles
    out/figures/boundary/<name>.png          the band of each part, drawn (Fig. 6)
    out/report.html                          the self-contained report (Figs. 6-8, design table)
    out/quality/histogram.parquet            VBQM histogram (exact on the window region)
    out/quality/window.parquet               V_max, Q_max, Q_min, per-part figures
    out/candidates/part=<name>/data.parquet  grasps in the window with feature vectors
    out/features/part=<name>/data.parquet    every admissible view of every candidate
    out/matches.parquet                      per candidate and other part: its best match
    out/cover.parquet                        per candidate: the parts it serves, worst q
    out/design.json, out/design.parquet      the verified end-effector design
    out/run.json                             per-stage seconds, counts, peak RSS
    out/manifest.json                        completed stages and their input keys

A stage already recorded in the manifest with the same input key is read back, not
recomputed, so a killed run picks up where it stopped.
"""
import fcntl
import hashlib
import json
import os
import resource
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa

from . import boundary, candidates, config, cover, design, figures, matches, parts, quality, report, sql, store
from .errors import InputError, MemoryLimitError


def _key(*items):
    return hashlib.sha256(json.dumps(items, sort_keys=True, default=str).encode()).hexdigest()[:16]


def peak_rss_gib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def run(parts_dir, out, cfg, log=print):
    """Run every stage; return the run summary (also written to ``out/run.json``).

    The run folder is locked for the whole run: a second run on it refuses to start.

    Raises
    ------
    InputError
        Bad input, a run folder that cannot be written, or one another run holds.
    """
    out = Path(out)
    files = parts.discover(parts_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock = open(out / ".lock", "a+")
    except OSError as e:
        raise InputError(f"{out}: cannot write the run folder: {e.strerror or e}") from None
    with lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.seek(0)
            holder = lock.read().strip() or "another process"
            raise InputError(f"{out}: another run is using this run folder (pid {holder}); "
                             "wait for it to finish or give another --out") from None
        lock.seek(0)
        lock.truncate()
        lock.write(str(os.getpid()))
        lock.flush()
        try:
            return _run(parts_dir, files, out, cfg, log)
        except duckdb.OutOfMemoryException as e:
            shutil.rmtree(out / ".spill", ignore_errors=True)
            raise MemoryLimitError(
                f"matches: DuckDB needs more than its memory limit, matches.memory_gib = "
                f"{cfg['matches']['memory_gib']} GiB ({str(e).splitlines()[0]}); raise it with "
                "--set matches.memory_gib=N or lower quality.beta; the stages already complete are kept "
                "and a rerun continues from them") from None


def _run(parts_dir, files, out, cfg, log):
    t_all = time.perf_counter()
    seconds = {}
    manifest = store.Manifest(out)
    # the whole family: every part's name and content, and the config
    shas = [parts.file_sha256(f) for f in files]
    for i, sha in enumerate(shas):
        if sha in shas[:i]:
            raise InputError(f"{files[i]}: the same part as {files[shas.index(sha)]} (identical "
                             "content under two names); remove one")
    k_family = _key([(f.stem, sha) for f, sha in zip(files, shas)], config.digest(cfg))
    if manifest.done("complete", k_family) and (out / "run.json").exists() and (out / "design.json").exists():
        result = json.loads((out / "run.json").read_text())
        result["unchanged"] = True
        log(f"run: nothing changed in {parts_dir} since the last complete run; read back")
        return result

    t = time.perf_counter()
    loaded = [parts.load(f, cfg, cache=out / "meshes") for f in files]
    names = [p.name for p in loaded]
    store.write_table(parts.table(loaded), out / "parts.parquet")
    seconds["parts"] = time.perf_counter() - t
    log(f"parts: {len(loaded)} parts from {parts_dir}")
    warnings = []

    def warn(message):
        warnings.append(message)
        log("WARNING " + message)

    for p in loaded:
        if p.kind != "open surface":
            log(f"parts: part {p.name}: {p.kind}, thickness {p.thickness_mm:.2f} mm (2V/A), "
                f"{p.source_triangles} -> {len(p.faces)} triangles")
    for p in loaded:
        bad = {k: p.topology.get(k, 0) for k in ("degenerate_triangles", "duplicate_triangles",
                                                  "sliver_triangles")}
        if bad["degenerate_triangles"] or bad["duplicate_triangles"]:
            warn(f"part {p.name}: dropped {bad['degenerate_triangles']} zero-area and "
                 f"{bad['duplicate_triangles']} duplicate triangles of {p.path}")
        if bad["sliver_triangles"]:
            warn(f"part {p.name}: {bad['sliver_triangles']} zero-area sliver triangles in {p.path} are kept "
                 "for the adjacency (no fake boundary) and never hold a clamp")
    for name, size, ratio in parts.scale_outliers(loaded):
        warn(f"part {name}: its size ({size:.4g} mm across) is {ratio:.3g} x the family median; "
             "check its units (mesh.units for mesh files, the file's own units for CAD)")

    t = time.perf_counter()
    zones = cfg["boundary"]["forbidden"]
    for z in zones:
        if z["part"] != "*" and z["part"] not in names:
            warn(f"forbidden zone for part {z['part']!r}: no such part in {parts_dir}")
    bands = {}
    for p in loaded:
        mine = [z for z in zones if z["part"] in ("*", p.name)]
        bands[p.name] = boundary.band(p, cfg["boundary"]["layers"], mine, log=log)
    k_boundary = _key([p.sha256 for p in loaded], names, cfg["mesh"], cfg["boundary"])
    if not manifest.done("boundary", k_boundary) or not all(
            figures.boundary_path(out, p.name).exists() for p in loaded):
        store.write_partitioned({n: pa.table(b) for n, b in bands.items()}, out / "boundary")
        for p in loaded:
            figures.boundary_band(p, bands[p.name], figures.boundary_path(out, p.name))
        manifest.record("boundary", k_boundary)
    seconds["boundary"] = time.perf_counter() - t
    for n, b in bands.items():
        log(f"boundary: part {n}: {len(b['face'])} band triangles")

    # the binned feature columns depend on the tolerance and the bins per range
    k_cand = _key(k_boundary, cfg["quality"], cfg["candidates"], cfg["matches"]["distance_tolerance"],
                  cfg["matches"]["bins_per_range"])
    if manifest.done("candidates", k_cand):
        log("quality, candidates: complete in the run folder, read back")
        seconds["quality"] = seconds["candidates"] = 0.0
        summary = manifest.data["stages"]["candidates"]["summary"]
    else:
        t = time.perf_counter()
        windows, summary = quality.window(bands, cfg, np.random.default_rng(cfg["quality"]["seed"]), log=log)
        store.write_table(quality.histogram_table(windows, cfg, summary["v_max"]), out / "quality" / "histogram.parquet")
        store.write_table(quality.window_table(windows, summary), out / "quality" / "window.parquet")
        seconds["quality"] = time.perf_counter() - t
        log(f"quality: window Q_min = {summary['q_min']:.4f}, Q_max = {summary['q_max']:.4f}")
        t = time.perf_counter()
        cand_tables, view_tables = {}, {}
        for w in windows:
            cand_tables[w.name], view_tables[w.name] = candidates.build(w, bands[w.name], summary, cfg)
            w.triples = w.values = w.hist = None
            log(f"candidates: part {w.name}: {cand_tables[w.name].num_rows:,} in the window")
        del windows
        # the two tables are written side by side (pyarrow releases the GIL)
        with ThreadPoolExecutor(2) as pool:
            jobs = [pool.submit(store.write_partitioned, cand_tables, out / "candidates", "lz4"),
                    pool.submit(store.write_partitioned, view_tables, out / "features", "lz4")]
            for job in jobs:
                job.result()
        del cand_tables, view_tables
        manifest.forget_from(["matches"])
        manifest.record("candidates", k_cand, summary=summary)
        seconds["candidates"] = time.perf_counter() - t
    for name, n in summary.get("beta_exceeded", {}).items():
        warn(f"part {name}: its top {n:,} grasps tie (one value, to 1e-10 of the window top), more than "
             f"quality.beta = {cfg['quality']['beta']:,}; all of them are kept")

    con = sql.connect(memory_gib=cfg["matches"]["memory_gib"], spill_dir=out / ".spill")
    sql.view_parquet(con, "candidates", store.glob(out / "candidates"))
    counts = dict(con.execute("select part, count(*) from candidates group by part").fetchall())
    k_match = _key(k_cand, cfg["matches"])
    t = time.perf_counter()
    if manifest.done("matches", k_match):
        log("matches: complete in the run folder, read back")
        sql.view_parquet(con, "matches", str(out / "matches.parquet"))
        join_stats = manifest.data["stages"]["matches"]["join"]
    else:
        join_stats = matches.join(con, store.glob(out / "features"), cfg, log=log)
        store.write_table(con.table("matches").arrow(), out / "matches.parquet")
        matches.drop_work_tables(con)
        manifest.record("matches", k_match, join=join_stats)
    seconds["matches"] = time.perf_counter() - t
    cover.searched_view(con, join_stats["searched"])

    t = time.perf_counter()
    store.write_table(cover.served(con).arrow(), out / "cover.parquet")
    chosen = cover.choose(con, names)
    seconds["cover"] = time.perf_counter() - t

    t = time.perf_counter()
    cand_rows, match_rows = design.lookups(con, chosen)
    doc = design.build(chosen, cand_rows, match_rows, {p.name: p for p in loaded}, cfg,
                       own_windows=summary.get("own", {}))
    checked = design.verify(doc, {p.name: p.path for p in loaded}, cfg)
    store.write_text(json.dumps(doc, indent=1), out / "design.json")
    store.write_table(design.table(doc), out / "design.parquet")
    seconds["design"] = time.perf_counter() - t
    seconds["total"] = time.perf_counter() - t_all
    con.close()
    shutil.rmtree(out / ".spill", ignore_errors=True)

    result = {
        "parts": names,
        "common": chosen["common"],
        "grasps": len(doc["grasps"]),
        "grasps_common_to_all": chosen["n_common"],
        "uncovered": chosen["uncovered"],
        "verified_placements": checked,
        "matches_mode": join_stats["mode"],
        "matches_searched": join_stats["searched"],
        "window": {"q_min": summary["q_min"], "q_max": summary["q_max"], "v_max": summary["v_max"],
                   "own": summary.get("own", {})},
        "candidates": counts,
        "boundary_triangles": {n: len(b["face"]) for n, b in bands.items()},
        "seconds": seconds,
        "peak_rss_gib": peak_rss_gib(),
        "config_digest": config.digest(cfg),
        "warnings": warnings,
    }
    store.write_text(json.dumps(result, indent=2), out / "run.json")
    t = time.perf_counter()
    report.write(out, loaded, result, doc)
    log(f"report: {out / 'report.html'} ({time.perf_counter() - t:.1f} s)")
    manifest.record("complete", k_family)
    result["unchanged"] = False
    return result

"""The whole pipeline on one parts folder, stage by stage, into one run folder.

``run(parts_dir, out, cfg)`` writes::

    out/parts.parquet                        one row per part
    out/boundary/part=<name>/data.parquet    boundary band triangles
    out/report.html                          the self-contained report (Figs. 6-8, design table)
    out/figures/                             its PNGs (report.figures), the band of each part
                                             in figures/boundary/<name>.png (Fig. 6)
    out/quality/histogram.parquet            VBQM histogram (exact on the window region)
    out/quality/windows.parquet              the window of each part: V_max, Q_max, Q_min
    out/candidates/part=<name>/data.parquet  grasps in the window with feature vectors
    out/features/part=<name>/data.parquet    every admissible view of every candidate
    out/matches.parquet                      per candidate and other part: its best match
    out/descent.parquet                      the levels searched below the window (when no
                                             grasp of the window serves every part), whose
                                             candidates and features are in out/descent/
    out/cover.parquet                        per candidate: the parts it serves, worst q
    out/ranking.parquet                      the grasps cover.rank compared by their physics
    out/design.json, out/design.parquet      the verified end-effector design, with the
                                             physics of every placement (pipeline.design.physics)
    out/deflection.parquet                   the sag of every placement at the sag model's nodes
    out/fe/grasp-<g>/<part>.inp              the CalculiX deck of each placement's shell sag
    out/design.glb, out/design.step          the design for other tools (pipeline.design.export)
    out/run.json                             per-stage seconds, counts, peak RSS
    out/manifest.json                        completed stages and their input keys
    out/clamps-<n>/                          with candidates.clamps = auto: each n's run
                                             (pipeline.clamps_search); out shows the chosen one

The pipeline is the table :data:`STAGES`: each stage declares its name, the stages it
needs and its outputs; the config keys it reads are the schema's
(:func:`pipeline.core.config.stage_keys`), and its key (recorded in the manifest) is
derived from those alone (:func:`stage_key`). One loop runs each stage, or reads it
back when the manifest records it complete with the same key and its outputs exist, and
times it; so a killed run picks up where it stopped and a changed key recomputes exactly
the stages that read it and those after them.
"""
import fcntl
import hashlib
import json
import math
import os
import resource
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from . import clamps_search
from .core import config, generations, sql, store
from .core.errors import InputError, MemoryLimitError
from .core.spread import Serial
from .design import cover, export, gripper, physics, rank
from .join import descent, matches
from .mesh import boundary, parts
from .output import figures, report
from .search import candidates, quality


def _key(*items):
    return hashlib.sha256(json.dumps(items, sort_keys=True, default=str).encode()).hexdigest()[:16]


def peak_rss_gib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


@dataclass
class Context:
    """What the stages of one run share: inputs, the config, and what each produced."""

    parts_dir: Path
    files: list
    out: Path                     # the generation the stages write (pipeline.core.generations)
    cfg: dict
    log: Callable
    folder: Path = None           # the run folder (out is one of its generations)
    shas: list = None
    loaded: list = None
    bands: dict = None
    qualities: list = None        # quality's in-memory product, per part (None when read back)
    window: quality.Window = None  # the window (V_max, Q_max, Q_min, own windows)
    join: dict = None             # the join's statistics (mode, searched)
    descent: dict = None          # how far below the window the search went (pipeline.join.descent)
    chosen: dict = None           # the cover
    doc: dict = None              # the design document
    checked: int = 0              # placements verified
    physics_seconds: float = None  # the design's physics (pipeline.design.physics)
    seconds: dict = field(default_factory=dict)
    peak_rss: dict = field(default_factory=dict)   # GiB, the process's peak after each stage
    warnings: list = field(default_factory=list)
    t_all: float = field(default_factory=time.perf_counter)
    before_writing: Callable = None   # set per stage: forget its record (and later ones)
    cluster: object = None        # pipeline.cluster.Cluster (--ray), bound to this run, or None
    _con: object = None

    @property
    def spread(self):
        """Where per-part work runs (:mod:`pipeline.core.spread`): the cluster, or here."""
        return self.cluster or Serial(self.log)

    @property
    def names(self):
        return [p.name for p in self.loaded]

    def warn(self, message):
        self.warnings.append(message)
        self.log("WARNING " + message)

    def con(self):
        """The run's DuckDB connection with views ``candidates`` and (once written) ``matches``."""
        if self._con is None:
            self._con = sql.connect(memory_gib=self.cfg["matches"]["memory_gib"], spill_dir=self.out / ".spill")
            sql.view_parquet(self._con, "candidates", store.stage_files(self.out, "candidates"))
            if (self.out / "matches.parquet").exists() and self.join is not None:
                sql.view_parquet(self._con, "matches", str(self.out / "matches.parquet"))
        return self._con

    def close(self):
        if self._con is not None:
            self._con.close()
            self._con = None
        shutil.rmtree(self.out / ".spill", ignore_errors=True)


@dataclass(frozen=True)
class Stage:
    """One row of the stage table.

    ``outputs`` are paths in the run folder (a ``{part}`` in one is each part's name);
    ``run`` computes and writes them (calling ``ctx.before_writing()`` first) and returns
    what the manifest keeps; ``load`` reads a complete stage back from the run folder and
    the manifest's record. ``keys``, the config keys it reads, are the schema's
    (:func:`pipeline.core.config.stage_keys`).
    """

    name: str
    needs: tuple
    outputs: tuple
    run: Callable
    load: Callable

    @property
    def keys(self):
        return config.stage_keys(self.name)


def _config_values(cfg, keys):
    return {k: cfg[config.KEYS[k].section][config.KEYS[k].key] for k in keys}


def stage_key(stage, ctx, keys_so_far):
    """The key of a stage: its name, the keys of the stages it needs, the config values
    it reads, and (for the parts) every file's name and content. Nothing else."""
    inputs = [[f.stem, sha] for f, sha in zip(ctx.files, ctx.shas)] if stage.name == "parts" else []
    return _key(stage.name, [keys_so_far[n] for n in stage.needs], _config_values(ctx.cfg, stage.keys), inputs)


def _outputs_exist(stage, ctx):
    for o in stage.outputs:
        paths = ([ctx.out / o.format(part=store.part_name(n)) for n in ctx.names] if "{part}" in o
                 else [ctx.out / o])
        if not all(p.exists() for p in paths):
            return False
    return True


# --- the stages ------------------------------------------------------------------------

def _load_parts(ctx):
    ctx.loaded = ctx.spread.map(parts.load, [(f, ctx.cfg, ctx.out / "meshes") for f in ctx.files], "parts: loaded")
    ctx.log(f"parts: {len(ctx.loaded)} parts from {ctx.parts_dir}")
    for p in ctx.loaded:
        if p.sheet != "open surface":
            ctx.log(f"parts: part {p.name}: {p.sheet}, thickness {p.thickness_mm:.2f} mm (2V/A), "
                    f"{p.source_triangles} -> {len(p.faces)} triangles")
    for p in ctx.loaded:
        bad = {k: p.topology.get(k, 0) for k in ("degenerate_triangles", "duplicate_triangles", "sliver_triangles")}
        if bad["degenerate_triangles"] or bad["duplicate_triangles"]:
            ctx.warn(f"part {p.name}: dropped {bad['degenerate_triangles']} zero-area and "
                     f"{bad['duplicate_triangles']} duplicate triangles of {p.path}")
        if bad["sliver_triangles"]:
            ctx.warn(f"part {p.name}: {bad['sliver_triangles']} zero-area sliver triangles in {p.path} are kept "
                     "for the adjacency (no fake boundary) and never hold a clamp")
    for p in ctx.loaded:
        coarse = parts.float32_step_mm(p)
        if coarse is not None:
            step, largest, size = coarse
            ctx.warn(f"part {p.name}: {p.path} holds its coordinates in single precision (float32) and they "
                     f"reach {largest:.3g} mm, where the step between two values is {step:.3g} mm "
                     f"({step / size:.2%} of the part's size): the mesh is distorted; move the part near the "
                     "origin, or export it as OFF or PLY in double precision")
    for name, size, ratio in parts.scale_outliers(ctx.loaded):
        ctx.warn(f"part {name}: its size ({size:.4g} mm across) is {ratio:.3g} x the family median; "
                 "check its units (mesh.units for mesh files, the file's own units for CAD)")


def _parts(ctx):
    _load_parts(ctx)
    ctx.before_writing()
    store.write_table(parts.table(ctx.loaded), ctx.out / "parts.parquet")
    return {}


def _parts_back(ctx, record):
    _load_parts(ctx)          # the meshes are needed in memory (CAD tessellations are cached)


def _zone_warnings(ctx):
    for z in ctx.cfg["boundary"]["forbidden"]:
        if z["part"] != "*" and z["part"] not in ctx.names:
            ctx.warn(f"forbidden zone for part {z['part']!r}: no such part in {ctx.parts_dir}")


def _log_bands(ctx):
    for n, b in ctx.bands.items():
        ctx.log(f"boundary: part {n}: {len(b['face'])} band triangles")


def _boundary(ctx):
    _zone_warnings(ctx)
    zones, spread = ctx.cfg["boundary"]["forbidden"], ctx.spread
    bands = spread.map(boundary.band, [(p, ctx.cfg["boundary"]["layers"],
                                        [z for z in zones if z["part"] in ("*", p.name)], spread.log)
                                       for p in ctx.loaded], "boundary: bands")
    ctx.bands = {p.name: b for p, b in zip(ctx.loaded, bands)}
    _log_bands(ctx)
    ctx.before_writing()
    figures.clear(ctx.out, ["boundary"])        # drawn from the old bands
    store.write_partitioned({n: pa.table(b) for n, b in ctx.bands.items()}, ctx.out / "boundary")
    return {}


def _boundary_back(ctx, record):
    _zone_warnings(ctx)
    ctx.bands = {}
    for p in ctx.loaded:
        t = pq.read_table(ctx.out / "boundary" / store.part_dir(p.name) / "data.parquet")
        ctx.bands[p.name] = {c: (t[c].to_pylist() if c == "part" else t[c].to_numpy()) for c in t.column_names}
    _log_bands(ctx)


def _quality(ctx):
    cfg = ctx.cfg
    ctx.qualities, ctx.window = quality.find_window(ctx.bands, cfg, np.random.default_rng(cfg["quality"]["seed"]),
                                                    log=ctx.log, spread=ctx.spread,
                                                    sources={p.name: p.path for p in ctx.loaded})
    ctx.before_writing()
    store.write_table(quality.histogram_table(ctx.qualities, cfg, ctx.window.v_max),
                      ctx.out / "quality" / "histogram.parquet")
    store.write_table(quality.windows_table(ctx.qualities, ctx.window), ctx.out / "quality" / "windows.parquet")
    ctx.log(f"quality: window Q_min = {ctx.window.q_min:.4f}, Q_max = {ctx.window.q_max:.4f}")
    _tie_warnings(ctx)
    return {"window": ctx.window.to_dict()}


def _tie_warnings(ctx):
    for name, n in ctx.window.beta_exceeded.items():
        ctx.warn(f"part {name}: its top {n:,} grasps tie (one value, to 1e-10 of the window top), more than "
                 f"quality.beta = {ctx.cfg['quality']['beta']:,}; all of them are kept")


def _quality_back(ctx, record):
    ctx.window = quality.Window.from_dict(record["window"])
    _tie_warnings(ctx)


def _candidates(ctx):
    if ctx.qualities is None:   # quality was read back: its grasps are enumerated again
        ctx.log("candidates: the window is complete in the run folder; enumerating its grasps again")
        ctx.qualities, _ = quality.find_window(ctx.bands, ctx.cfg, np.random.default_rng(ctx.cfg["quality"]["seed"]),
                                               log=lambda m: None, spread=ctx.cluster)
    ctx.before_writing()
    # each part's two tables are put as it is built, then freed before the next part is
    # built (one part's feature views in memory at a time, per process)
    spread = ctx.spread
    with store.partitioned(ctx.out / "candidates", "lz4") as put_cand, \
            store.partitioned(ctx.out / "features", "lz4") as put_view:
        spread.map(candidates.write_part, [(w, ctx.bands[w.name], ctx.window, ctx.cfg, put_cand, put_view, spread.log)
                                           for w in ctx.qualities], "candidates: parts")
    ctx.qualities = None
    return {}


def _nothing_back(ctx, record):
    pass


def _matches(ctx):
    ctx.before_writing()
    descent.clear(ctx.out)          # a killed descent's levels are not the window's candidates
    con = ctx.con()
    n = quality.clamps(ctx.cfg)
    # the descent's cells and compatible pass are those of a triangle's sorted sides
    descends = ctx.cfg["descent"]["enabled"] and n == 3
    window_files = store.stage_files(ctx.out, "features")
    ctx.join = matches.join(con, window_files, ctx.cfg, log=ctx.log, cluster=ctx.cluster,
                            no_common=matches.no_common_search(ctx.cfg, descends))
    matches.drop_work_tables(con)
    ctx.descent = {"enabled": ctx.cfg["descent"]["enabled"], "ran": False}
    if n != 3:
        ctx.descent["skipped"] = f"the descent searches 3-clamp grasps only (candidates.clamps = {n})"
    elif descends and not matches.serves_all(con, "matches", len(ctx.names)):
        ctx.descent = descent.run(con, ctx.out, ctx.bands, ctx.window, ctx.cfg, ctx.names, log=ctx.log)
        message = descent.warning(ctx.descent, ctx.cfg)
        if message:
            ctx.warn(message)
        sql.view_parquet(con, "candidates", store.stage_files(ctx.out, "candidates"))
        if ctx.join.pop("rest", None) and ctx.descent["stopped"] != "common":
            # none common below the window either: the cover search over the window's
            # grasps, knowing every grasp searched so far (ranked by physics: every grasp)
            con.execute("alter table matches rename to kept_matches").fetchall()
            record = matches.search_the_rest(con, window_files, ctx.cfg, ctx.log, ctx.cluster)
            ctx.join["searches"] += record.pop("searches")
            ctx.join.update(record)
            matches.drop_work_tables(con)
            con.execute("alter table kept_matches rename to matches").fetchall()
        if ctx.join["searched"] != "cover" and any(v["searched"] == "contenders" for v in ctx.descent["levels"]):
            ctx.join["searched"] = "contenders"
    store.write_table(descent.table(ctx.descent), ctx.out / "descent.parquet")
    store.write_table(con.table("matches").arrow(), ctx.out / "matches.parquet")
    con.execute("drop table matches").fetchall()
    sql.view_parquet(con, "matches", str(ctx.out / "matches.parquet"))
    return {"join": ctx.join, "descent": ctx.descent}


def _matches_back(ctx, record):
    ctx.join = record["join"]
    ctx.descent = record["descent"]


def _cover(ctx):
    ctx.before_writing()
    con = ctx.con()
    store.write_table(cover.served(con, ctx.join["searched"], ctx.descent.get("leader"),
                                   ctx.join.get("singletons", ())).arrow(),
                      ctx.out / "cover.parquet")
    ctx.chosen = cover.choose(con, ctx.names)
    ranking = rank.empty()
    if ctx.cfg["cover"]["rank"] != "q" and ctx.chosen["grasps"]:
        t = time.perf_counter()
        ctx.chosen, ranking = rank.choose(con, ctx.chosen, {p.name: p for p in ctx.loaded}, ctx.cfg,
                                          quality.clamps(ctx.cfg), ctx.window.own, log=ctx.log)
        ctx.chosen["rank"]["seconds"] = time.perf_counter() - t
        ctx.log(f"cover: ranked {ctx.chosen['rank']['evaluated']} grasps by {ctx.cfg['cover']['rank']} "
                f"({ctx.chosen['rank']['seconds']:.1f} s)")
    store.write_table(ranking, ctx.out / "ranking.parquet")
    return {"chosen": ctx.chosen}


def _cover_back(ctx, record):
    ctx.chosen = record["chosen"]


def _design(ctx):
    cand_rows, match_rows = gripper.lookups(ctx.con(), ctx.chosen, quality.clamps(ctx.cfg))
    ev = physics.Evaluator(ctx.cfg, workdir=ctx.out / "fe", keep_decks=True)
    ctx.doc = gripper.build(ctx.chosen, cand_rows, match_rows, {p.name: p for p in ctx.loaded}, ctx.cfg,
                            own_windows=ctx.window.own, evaluator=ev)
    ctx.checked = gripper.verify(ctx.doc, {p.name: p.path for p in ctx.loaded}, ctx.cfg)
    ctx.physics_seconds, ctx.physics_notes = ev.seconds, ev.notes
    ctx.log(f"design: physics of {ev.placements} placements, sag by the {ev.sag_model} ({ev.seconds:.1f} s)")
    _physics_warnings(ctx)
    ctx.before_writing()
    store.write_text(json.dumps(ctx.doc, indent=1), ctx.out / "design.json")
    store.write_table(gripper.table(ctx.doc), ctx.out / "design.parquet")
    store.write_table(gripper.deflection_table(ctx.doc, ev), ctx.out / "deflection.parquet")
    gripper.write_decks(ctx.doc, ev, ctx.out / "fe")
    export.write_glb(ctx.doc, {p.name: p for p in ctx.loaded}, ctx.out / "design.glb")
    export.write_step(ctx.doc, ctx.out / "design.step")
    return {"checked": ctx.checked, "physics_seconds": ev.seconds, "physics_notes": ev.notes}


def _physics_warnings(ctx):
    ph = ctx.cfg["physics"]
    force = ph["clamp_force_n"]
    for note in ctx.physics_notes:
        ctx.warn(note)
    sizes = {p.name: float(np.ptp(p.vertices, axis=0).max()) for p in ctx.loaded}
    for gi, g in enumerate(ctx.doc["grasps"]):
        for name, pl in g["placements"].items():
            if pl.get("fit") == "turned":
                ctx.warn(f"grasp {gi}, part {name}: placed turned from the best rigid fit toward the grasp frame "
                         "to keep every clamp axis in the friction cone; a contact is "
                         f"{max(pl['position_error_mm']):.3g} mm off the gripper's (design.json's fit)")
            if pl["epsilon_reason"]:
                ctx.warn(f"grasp {gi}, part {name}: epsilon is 0: {pl['epsilon_reason']}")
            if pl["sag_mm"] is None:
                ctx.warn(f"grasp {gi}, part {name}: no sag: {pl['sag_reason']}")
            elif pl["sag_mm"] > sizes.get(name, math.inf):
                ctx.warn(f"grasp {gi}, part {name}: the sag {pl['sag_mm']:.3g} mm is larger than the part "
                         f"({sizes[name]:.0f} mm): its pads leave it nearly free to turn, so the value is no shape; "
                         "the part needs more or wider-spread clamps")
            elif pl["sag_model"].startswith("CalculiX") and not ph["nonlinear"] and pl["sag_mm"] > pl["thickness_mm"]:
                ctx.warn(f"grasp {gi}, part {name}: the linear sag {pl['sag_mm']:.3g} mm passes the sheet's thickness "
                         f"({pl['thickness_mm']:.3g} mm), where linear theory errs high (membrane action stiffens "
                         "the sheet); physics.nonlinear = true solves it with NLGEOM")
            if pl["safety_factor"] < 1:
                need = f"{max(pl['clamp_load_n']):.0f} N" if pl["clamp_load_n"] else "more than any force"
                ctx.warn(f"grasp {gi}, part {name}: a clamp must press with {need} to hold the part at "
                         f"{ctx.cfg['physics']['acceleration_g']} g, more than physics.clamp_force_n = {force} N "
                         f"(safety factor {pl['safety_factor']:.2f})")


def _design_back(ctx, record):
    ctx.doc = json.loads((ctx.out / "design.json").read_text())
    ctx.checked = record["checked"]
    ctx.physics_seconds, ctx.physics_notes = record.get("physics_seconds"), record.get("physics_notes", [])
    _physics_warnings(ctx)


def _result(ctx):
    counts = dict(ctx.con().execute("select part, count(*) from candidates group by part").fetchall())
    return {
        "parts": ctx.names,
        "clamps": quality.clamps(ctx.cfg),
        "common": ctx.chosen["common"],
        "grasps": len(ctx.doc["grasps"]),
        "grasps_common_to_all": ctx.chosen["n_common"],
        "uncovered": ctx.chosen["uncovered"],
        "verified_placements": ctx.checked,
        "physics": {"rank": ctx.chosen.get("rank", {"by": "q", "evaluated": 0}),
                    "design_seconds": ctx.physics_seconds,
                    "note": "physics (epsilon, clamp loads, sag, position error) is computed for every "
                            "placement of the design's grasps; cover.rank other than q also computes it for "
                            "the top cover.physics_top grasps by worst-part q (cover.rank = targets screens them and "
                            "solves the shells of at most cover.targets_top per grasp of the cover), not for every "
                            "candidate"},
        "matches_mode": ctx.join["mode"],
        "matches_searched": ctx.join["searched"],
        "matches_lists": matches.list_sizes(ctx.join),
        "descent": ctx.descent,
        "window": {"q_min": ctx.window.q_min, "q_max": ctx.window.q_max, "v_max": ctx.window.v_max,
                   "own": ctx.window.to_dict()["own"]},
        "candidates": counts,
        "boundary_triangles": {n: len(b["face"]) for n, b in ctx.bands.items()},
        "seconds": {**ctx.seconds, "total": time.perf_counter() - ctx.t_all},
        "peak_rss_gib": peak_rss_gib(),
        "peak_rss_gib_after": ctx.peak_rss,
        "config_digest": config.digest(ctx.cfg),
        "warnings": ctx.warnings,
    }


def _report(ctx):
    ctx.before_writing()
    result = _result(ctx)
    store.write_text(json.dumps(result, indent=2), ctx.out / "run.json")
    draw = ctx.cfg["report"]["figures"]
    # a part's band figure is drawn once per band (the boundary stage removes it with the
    # band it drew); every other figure is the design's, drawn again
    figures.clear(ctx.out, figures.DESIGN_FOLDERS if draw else figures.FOLDERS)
    drawer = figures.Drawer(log=ctx.log)
    if draw:
        todo = [(p, ctx.bands[p.name], figures.boundary_path(ctx.out, p.name)) for p in ctx.loaded
                if not figures.boundary_path(ctx.out, p.name).exists()]
        if ctx.cluster is not None:
            ctx.spread.map(figures.boundary_band, todo, "report: band figures")
        else:           # drawn with the report's figures, on every core
            for args in todo:
                drawer.add(figures.boundary_band, *args)
    report.write(ctx.out, ctx.loaded, result, ctx.doc, draw=draw, drawer=drawer)
    ctx.log(f"report: {(ctx.folder or ctx.out) / 'report.html'}")
    return {}


STAGES = (
    Stage("parts", (), ("parts.parquet",), _parts, _parts_back),
    Stage("boundary", ("parts",), ("boundary/part={part}/data.parquet",), _boundary, _boundary_back),
    # the quality stage reads the candidate-validity keys (they decide which n-subsets count)
    Stage("quality", ("boundary",), ("quality/histogram.parquet", "quality/windows.parquet"), _quality, _quality_back),
    # the binned feature columns depend on the tolerance and the bins per range
    Stage("candidates", ("quality",), ("candidates", "features"), _candidates, _nothing_back),
    # the join, and the descent below the window when the window holds no common grasp
    # (in bounded mode the join searches until it holds the grasps the rank will compare)
    Stage("matches", ("candidates",), ("matches.parquet", "descent.parquet"), _matches, _matches_back),
    Stage("cover", ("matches",), ("cover.parquet", "ranking.parquet"), _cover, _cover_back),
    Stage("design", ("cover",), ("design.json", "design.parquet", "deflection.parquet", "fe", "design.glb",
                                 "design.step"),
          _design, _design_back),
    Stage("report", ("design",), ("run.json", "report.html"), _report, _nothing_back),
)


def run(parts_dir, out, cfg, log=print, cluster=None):
    """Run every stage; return the run summary (also written to ``out/run.json``).

    The run folder is locked for the whole run: a second run on it refuses to start.
    With ``candidates.clamps = "auto"`` it is the clamps search (:mod:`pipeline.clamps_search`):
    a run per n into ``out/clamps-<n>``, and ``out`` shows the chosen one.
    With ``cluster`` (:class:`pipeline.cluster.Cluster`) the per-part work and the join
    run on a Ray cluster (the same outputs); ``out`` must be on a path its nodes see.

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
            if cfg["candidates"]["clamps"] == config.AUTO:
                return clamps_search.search(parts_dir, out, cfg, log, run, cluster)
            return _run(parts_dir, files, out, cfg, log, cluster)
        except duckdb.OutOfMemoryException as e:
            shutil.rmtree(out / ".spill", ignore_errors=True)
            raise MemoryLimitError(
                f"matches: DuckDB needs more than its memory limit, matches.memory_gib = "
                f"{cfg['matches']['memory_gib']} GiB ({str(e).splitlines()[0]}); raise it with "
                "--set matches.memory_gib=N or lower quality.beta; the stages already complete are kept "
                "and a rerun continues from them") from None


def _run(parts_dir, files, out, cfg, log, cluster=None):
    """Run or read back every stage of :data:`STAGES` in order, into a new generation of
    run folder ``out`` (:mod:`pipeline.core.generations`) that becomes the current one when
    complete; return the run summary."""
    ctx = Context(Path(parts_dir), files, out, cfg, log, folder=out)
    ctx.shas = [parts.file_sha256(f) for f in files]
    for i, sha in enumerate(ctx.shas):
        if sha in ctx.shas[:i]:
            raise InputError(f"{files[i]}: the same part as {files[ctx.shas.index(sha)]} (identical "
                             "content under two names); remove one")
    # every key follows from the config and the files alone, so all are known up front;
    # the last stage's key covers the whole family (every file, every key a stage reads)
    keys = {}
    for stage in STAGES:
        keys[stage.name] = stage_key(stage, ctx, keys)
    k_family = keys[STAGES[-1].name]
    now = generations.current(out) or (out if (out / "manifest.json").is_file() else None)
    if now is not None and store.Manifest(now).done("complete", k_family) and (now / "run.json").exists() \
            and (now / "design.json").exists():
        result = json.loads((now / "run.json").read_text())
        result["unchanged"] = True
        generations.tidy(out)
        log(f"run: nothing changed in {parts_dir} since the last complete run; read back")
        return result
    resumed = generations.building(out) is not None
    gen = generations.begin(out)
    written = []
    try:
        result = _stages(ctx, gen, keys, written, cluster)
    except BaseException:
        if not written and not resumed:   # refused before any write: a copy of the current one, or empty
            generations.discard(out, gen)
        raise
    generations.commit(out, gen)
    return result


def _stages(ctx, gen, keys, written, cluster):
    """The stage loop of :func:`_run` in generation folder ``gen``; ``written`` gets each
    stage that began to write."""
    ctx.out, log = gen, ctx.log
    ctx.cluster = cluster.for_run(log, gen / ".spill") if cluster is not None else None
    manifest = store.Manifest(gen)
    k_family = keys[STAGES[-1].name]
    rerun = False           # once a stage runs, every later stage runs too
    try:
        for stage in STAGES:
            t = time.perf_counter()
            store.kill_point(f"{stage.name}:before")
            done = not rerun and manifest.done(stage.name, keys[stage.name])
            if done and _outputs_exist(stage, ctx):
                stage.load(ctx, manifest.data["stages"][stage.name])
                if stage.name not in ("parts", "boundary"):
                    log(f"{stage.name}: complete in the run folder, read back")
            else:
                rerun = True
                # a stage forgets its record, and the later ones', just before it writes
                # (bad input is refused before that, leaving the run folder untouched)
                later = [s.name for s in STAGES[STAGES.index(stage):]] + ["complete"]

                def before_writing(later=later, name=stage.name):
                    written.append(name)
                    manifest.forget_from(later)
                ctx.before_writing = before_writing
                record = stage.run(ctx)
                manifest.record(stage.name, keys[stage.name], **record)
            ctx.seconds[stage.name] = time.perf_counter() - t
            ctx.peak_rss[stage.name] = peak_rss_gib()
            store.kill_point(f"{stage.name}:after")
    finally:
        ctx.close()
    ctx.seconds["total"] = time.perf_counter() - ctx.t_all
    result = json.loads((gen / "run.json").read_text()) if not rerun else _result_after(ctx)
    manifest.record("complete", k_family)
    result["unchanged"] = False
    return result


def _result_after(ctx):
    """The run summary with the final seconds (the report stage wrote it before its own)."""
    result = json.loads((ctx.out / "run.json").read_text())
    result["seconds"] = ctx.seconds
    result["peak_rss_gib"] = peak_rss_gib()
    result["peak_rss_gib_after"] = ctx.peak_rss
    store.write_text(json.dumps(result, indent=2), ctx.out / "run.json")
    return result



"""n clamps: what 4, 5 and 6 clamps cost on the shared families (medians).

    .venv/bin/python bench/bench_clamps.py doors4 --repeat 3     # paper config, 4 clamps
    .venv/bin/python bench/bench_clamps.py families               # step3, brackets3: n = 5, 6
    .venv/bin/python bench/bench_clamps.py curve --repeat 3       # quality seconds vs band size
    .venv/bin/python bench/bench_clamps.py window --tree /tmp/old # the window alone, this tree and another
    .venv/bin/python bench/bench_clamps.py window --clamps 3 --repeat 3 --tree /tmp/old   # n = 3, medians
    .venv/bin/python bench/bench_clamps.py frames --family blanks4  # each part's passes, own frame vs turned
    .venv/bin/python bench/bench_clamps.py planted --repeat 3     # the planted 5-clamp family, whole run

``doors4`` and ``families`` run the whole pipeline, each repeat in a fresh process, and
print per-stage seconds, candidates per part and peak RSS; ``curve`` times the quality
stage (the exact window: maximum, counts, fill) on the doors4 bands subsampled to 500,
1,000 and 2,000 triangles for n = 3 and n = 4 at fixed beta and fits the exponent of
seconds against band size; ``window`` times the quality stage alone (find_window, a fresh
process per run, ``--limit`` seconds at most) on every shared family for n = 4 to 6 and
reports how many grasps each part's counted range held, for this tree and, with
``--tree``, another checkout (e.g. a ``git worktree`` of an earlier commit) in the same
session (``--repeat``: the trees alternate which runs first; medians, and whether every
run kept the same grasps and values; ``--config``: e.g. the paper config); ``frames`` times, per part and in one process, the maximum and the top pass at
the family's ``v_hi`` in the part's own frame (``max_pass``, ``top_pass``) and in its
principal frame (``frame_max``, ``frame_top``, whether or not the part is flat), with the
part's thickness, and checks the two give the same values; ``planted`` runs the planted
5-clamp family (three flat house-shaped plates sharing five corner squares) with 5 clamps
and prints which corner square each contact of the design sits in. Results go to
``bench/out/clamps.json``.
"""
import argparse
import glob
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
sys.path.insert(0, str(ROOT))


def _pipeline(parts, config, sets, out, limit=None):
    """One run in a fresh process; with ``limit`` (s) a run past it is stopped and
    reported as ``{"timed_out": stage}``, the first stage it had not finished."""
    cmd = [str(ROOT / ".venv/bin/python"), "-m", "pipeline", "run", str(parts), "--config", str(config),
           "--out", str(out), "--quiet"] + [a for s in sets for a in ("--set", s)]
    t = time.perf_counter()
    try:
        rc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            timeout=limit).returncode
    except subprocess.TimeoutExpired:
        # a first run stopped early has no current generation yet: its manifest is the one
        # it was building (pipeline.core.generations), if it got that far
        manifest = next((m for m in (out / "building" / "manifest.json", out / "manifest.json") if m.exists()), None)
        done = json.loads(manifest.read_text()).get("stages", {}) if manifest else {}
        from pipeline.run import STAGES
        return {"timed_out": next(s.name for s in STAGES if s.name not in done), "limit": limit}
    wall = time.perf_counter() - t
    r = json.loads((out / "run.json").read_text())
    join = json.loads((out / "manifest.json").read_text())["stages"]["matches"]["join"]
    return {"rc": rc, "wall": wall, "seconds": r["seconds"], "candidates": r["candidates"],
            "searched": r["matches_searched"], "grasps_searched": sum(s["grasps"] for s in join["searches"]),
            "boundary_triangles": r["boundary_triangles"], "peak_rss_gib": r["peak_rss_gib"],
            "grasps": r["grasps"], "common": r["common"], "verified": r["verified_placements"],
            "window": r["window"]}


def _median_runs(runs):
    stages = runs[0]["seconds"].keys()
    return {"wall": statistics.median(r["wall"] for r in runs),
            "seconds": {s: statistics.median(r["seconds"][s] for r in runs) for s in stages},
            "peak_rss_gib": statistics.median(r["peak_rss_gib"] for r in runs),
            "candidates": runs[0]["candidates"], "boundary_triangles": runs[0]["boundary_triangles"],
            "grasps": runs[0]["grasps"], "common": runs[0]["common"], "verified": runs[0]["verified"],
            "window": runs[0]["window"], "rc": [r["rc"] for r in runs], "repeats": len(runs),
            "searched": runs[0]["searched"], "grasps_searched": runs[0]["grasps_searched"]}


def _print_run(label, m):
    s = ", ".join(f"{k} {v:.1f}" for k, v in m["seconds"].items())
    print(f"{label}: wall {m['wall']:.1f} s (median of {m['repeats']}); {s}; peak RSS {m['peak_rss_gib']:.2f} GiB; "
          f"{m['grasps']} grasps, common {m['common']}, {m['verified']} placements verified; window "
          f"Q {m['window']['q_min']:.5g}-{m['window']['q_max']:.5g}", flush=True)
    total = sum(m["candidates"].values())
    print(f"    the join searched {m['grasps_searched']:,} of the window's {total:,} candidates "
          f"({100 * m['grasps_searched'] / max(total, 1):.1f} %; matches_searched = {m['searched']})")
    for part, n in m["candidates"].items():
        print(f"    {part}: {m['boundary_triangles'][part]:,} band triangles, {n:,} candidates")


def doors4(repeat):
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        runs = [_pipeline(SHARED / "parts/doors4", ROOT / "configs/paper.toml", ["candidates.clamps=4"],
                          Path(tmp) / f"r{i}") for i in range(repeat)]
    out["doors4 paper n=4"] = m = _median_runs(runs)
    _print_run("doors4, configs/paper.toml, candidates.clamps=4", m)
    return out


def families(repeat, limit, names=("step3", "brackets3"), clamps=(3, 4, 5, 6)):
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for fam in names:
            for n in clamps:
                label = f"{fam}, configs/default.toml, candidates.clamps={n}"
                runs = [_pipeline(SHARED / "parts" / fam, ROOT / "configs/default.toml", [f"candidates.clamps={n}"],
                                  Path(tmp) / f"{fam}-{n}-{i}", limit) for i in range(repeat)]
                if any("timed_out" in r for r in runs):
                    out[f"{fam} default n={n}"] = runs[0]
                    print(f"{label}: stopped after {limit} s in stage {runs[0]['timed_out']}", flush=True)
                    continue
                out[f"{fam} default n={n}"] = m = _median_runs(runs)
                _print_run(label, m)
                base = out.get(f"{fam} default n=3")
                if n != 3 and base and "wall" in base:
                    print(f"    {fam}: n = {n} against n = 3 (this session): {m['wall'] / base['wall']:.1f}x the wall time",
                          flush=True)
    return out


def planted(repeat, limit, pitch, turned=False):
    """The planted 5-clamp family (:func:`pipeline.mesh.examples.write_house_family`,
    three flat plates sharing five corner squares), default config, 5 clamps: the whole
    run, and which corner squares the design's contacts sit in on each part; ``turned``:
    each plate moved by its own rigid motion (seeded)."""
    import trimesh

    from pipeline.mesh import examples

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        paths = examples.write_house_family(Path(tmp) / "parts", pitch=pitch)
        motions = {}
        rng = np.random.default_rng(5)
        for path in paths if turned else ():
            mesh = trimesh.load(path)
            motions[path.stem] = m = trimesh.transformations.rotation_matrix(rng.uniform(0.3, 1.2), [0.3, 0.2, 1.0])
            m[:3, 3] = rng.uniform(-500, 500, 3)
            mesh.apply_transform(m)
            mesh.export(path)
        runs = [_pipeline(Path(tmp) / "parts", ROOT / "configs/default.toml", ["candidates.clamps=5"],
                          Path(tmp) / f"r{i}", limit) for i in range(repeat)]
        label = (f"house family (pitch {pitch:g} mm{', turned' if turned else ''}), configs/default.toml, "
                 "candidates.clamps=5")
        if any("timed_out" in r for r in runs):
            print(f"{label}: stopped after {limit} s in stage {runs[0]['timed_out']}", flush=True)
            return {"house default n=5": runs[0]}
        out["house default n=5"] = m = _median_runs(runs)
        _print_run(label, m)
        doc = json.loads((Path(tmp) / "r0" / "design.json").read_text())
        for g in doc["grasps"]:
            for part, pl in sorted(g["placements"].items()):
                pts = np.array(pl["points"])
                if part in motions:                      # back to the plate's own frame
                    back = np.linalg.inv(motions[part])
                    pts = pts @ back[:3, :3].T + back[:3, 3]
                corners = [next((c for c, (cx, cy) in enumerate(examples.HOUSE_CORNERS)
                                 if abs(p[0] - cx) < examples.CORNER and abs(p[1] - cy) < examples.CORNER), None)
                           for p in pts]
                print(f"    {part}: contacts in corner squares {corners} (None: outside every one)")
                m.setdefault("corners", {})[part] = corners
    return out


def curve(repeat, beta):
    import pyarrow.parquet as pq

    from pipeline.core import config
    from pipeline.search import quality

    with tempfile.TemporaryDirectory() as tmp:
        _pipeline(SHARED / "parts/doors4", ROOT / "configs/paper.toml", ["quality.beta=1000"], Path(tmp) / "b")
        full = {}
        for d in sorted(glob.glob(f"{tmp}/b/boundary/part=*")):
            full[d.split("=", 1)[1]] = pq.read_table(glob.glob(d + "/*.parquet")[0]).to_pydict()
    out = {}
    for n in (3, 4):
        cfg = config.load(ROOT / "configs/paper.toml", [f"candidates.clamps={n}", f"quality.beta={beta}"])
        sizes, secs = [], []
        for size in (500, 1000, 2000):
            rng = np.random.default_rng(0)
            bands = {}
            for name, t in full.items():
                keep = np.sort(rng.choice(len(t["x"]), size, replace=False))
                bands[name] = {k: [v[i] for i in keep] for k, v in t.items()}
            quality.find_window(bands, cfg, np.random.default_rng(0), log=lambda m: None)   # compiled, warm
            ts = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                quality.find_window(bands, cfg, np.random.default_rng(0), log=lambda m: None)
                ts.append(time.perf_counter() - t0)
            sizes.append(size)
            secs.append(statistics.median(ts))
            print(f"curve: n = {n}, {size:,} triangles per part (4 parts), beta {beta:,}: quality "
                  f"{secs[-1]:.2f} s (median of {repeat})", flush=True)
        slope = float(np.polyfit(np.log(sizes), np.log(secs), 1)[0])
        print(f"curve: n = {n}: seconds ~ k^{slope:.2f} (plain enumeration: k^{n})", flush=True)
        out[f"n={n}"] = {"sizes": sizes, "seconds": secs, "exponent": slope, "beta": beta}
    return out


WINDOW_FAMILIES = {"step3": "parts/step3", "brackets3": "parts/brackets3", "blanks4": "parts/blanks4",
                   "doors4": "parts/doors4", "openamr": "real/openamr"}


def window_one(folder, n, config_path=None):
    """In this process: the bands of ``folder`` (``config_path``, default the default config;
    ``n`` clamps), then the window; prints one JSON line (seconds, counted grasps,
    candidates and a digest of the kept grasps and values per part)."""
    import hashlib

    from pipeline.core import config
    from pipeline.mesh import boundary, parts
    from pipeline.search import quality

    cfg = config.load(config_path, [f"candidates.clamps={n}"])
    with tempfile.TemporaryDirectory() as tmp:
        loaded = [parts.load(f, cfg, Path(tmp)) for f in parts.discover(Path(folder))]
    bands = {p.name: boundary.band(p, cfg["boundary"]["layers"]) for p in loaded}
    t = time.perf_counter()
    qualities, window = quality.find_window(bands, cfg, np.random.default_rng(cfg["quality"]["seed"]),
                                            log=lambda m: None)
    seconds = time.perf_counter() - t
    print(json.dumps({"seconds": seconds,
                      "counted": {w.name: int(w.hist.sum(dtype=np.int64)) for w in qualities},
                      "candidates": {w.name: int(quality.in_window(w.values, window, w.name).sum())
                                     for w in qualities},
                      "digest": {w.name: hashlib.sha256(np.ascontiguousarray(w.subsets).tobytes()
                                                        + np.ascontiguousarray(w.values).tobytes()).hexdigest()[:16]
                                 for w in qualities},
                      "q_min": window.q_min, "q_max": window.q_max}))


def window_one_warm(folder, n):
    """Compile this tree's kernels for ``n`` clamps: a tiny beta on 40 band triangles of
    every part of ``folder``, spread over each band, so that the paths the timed run takes
    (a flat part's principal frame, a bent part's own) are compiled before it."""
    from pipeline.core import config
    from pipeline.mesh import boundary, parts
    from pipeline.search import quality

    cfg = config.load(None, [f"candidates.clamps={n}", "quality.beta=10"])
    with tempfile.TemporaryDirectory() as tmp:
        loaded = [parts.load(f, cfg, Path(tmp)) for f in parts.discover(Path(folder))]
    for p in loaded:
        b = boundary.band(p, cfg["boundary"]["layers"])
        # 40 triangles spread over the whole band: the part's own shape (the first 40 of a
        # bent part can be one flat face, which would walk the principal frame instead)
        keep = np.unique(np.linspace(0, len(b["x"]) - 1, min(40, len(b["x"]))).astype(np.int64))
        quality.find_window({p.name: {k: np.asarray(v)[keep] for k, v in b.items()}}, cfg,
                            np.random.default_rng(0), log=lambda m: None)


def window(limit, trees, names, clamps, repeat=1, config_path=None):
    """:func:`window_one` per family, n and tree, each in a fresh process (numba's cache
    warm: every tree compiles once first, on 40 band triangles of each part timed), ``repeat``
    times, the trees
    alternating which goes first; the median seconds per tree, and whether every tree
    kept the same grasps and values (digests)."""
    out = {}
    envs = {tree: {"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin", "HOME": str(Path.home())} for tree in trees}
    cmd = [str(ROOT / ".venv/bin/python"), str(ROOT / "bench/bench_clamps.py"), "_window_one"]
    conf = ["--config", str(Path(config_path).resolve())] if config_path else []
    for tree in trees:
        for n in clamps:   # warm numba's cache of this tree, on every family timed
            for fam in names:
                subprocess.run(cmd + [str(SHARED / WINDOW_FAMILIES[fam]), str(n), "--beta-warm"], cwd=tree,
                               env=envs[tree], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for fam in names:
        for n in clamps:
            runs = {tree: [] for tree in trees}
            for rep in range(repeat):
                for tree in (trees if rep % 2 == 0 else trees[::-1]):
                    label = f"{fam} n={n} tree={tree}"
                    try:
                        r = subprocess.run(cmd + [str(SHARED / WINDOW_FAMILIES[fam]), str(n)] + conf, cwd=tree,
                                           env=envs[tree], capture_output=True, text=True, timeout=limit)
                        res = json.loads(r.stdout.strip().splitlines()[-1])
                        print(f"window: {label}: {res['seconds']:.1f} s; counted "
                              + ", ".join(f"{k} {v:,}" for k, v in res["counted"].items()), flush=True)
                    except subprocess.TimeoutExpired:
                        res = {"timed_out": limit}
                        print(f"window: {label}: stopped after {limit:.0f} s", flush=True)
                    runs[tree].append(res)
            digests = {json.dumps(r.get("digest"), sort_keys=True) for rs in runs.values() for r in rs}
            for tree, rs in runs.items():
                secs = [r["seconds"] for r in rs if "seconds" in r]
                res = dict(rs[-1], runs=[r.get("seconds") for r in rs],
                           median=statistics.median(secs) if len(secs) == len(rs) else None)
                out[f"window {fam} n={n} {Path(tree).name or tree}"] = res
                if res["median"] is not None:
                    print(f"window: {fam} n={n} tree={tree}: median {res['median']:.2f} s of {len(secs)}", flush=True)
            if len(trees) > 1:
                print(f"window: {fam} n={n}: " + ("the same grasps and values in every run" if len(digests) == 1
                                                  else "DIFFERENT grasps or values between runs"), flush=True)
    return out


def frames(names, clamps, repeat, limit):
    """Per part: seconds of the maximum and the top pass in its own frame and turned
    (medians of ``repeat``); a pass in the own frame that took more than ``limit``
    seconds once is not repeated."""
    from pipeline.core import config
    from pipeline.mesh import boundary, parts
    from pipeline.search import quality, subsets

    out = {}
    for fam in names:
        for n in clamps:
            cfg = config.load(None, [f"candidates.clamps={n}"])
            spacing, height, measure = quality._params(cfg)
            beta = cfg["quality"]["beta"]
            with tempfile.TemporaryDirectory() as tmp:
                loaded = [parts.load(f, cfg, Path(tmp)) for f in parts.discover(SHARED / WINDOW_FAMILIES[fam])]
            bands = {p.name: boundary.band(p, cfg["boundary"]["layers"]) for p in loaded}
            qs = quality.prepare(bands)
            rng = np.random.default_rng(cfg["quality"]["seed"])
            size = int(cfg["quality"]["sample_size"])
            for w in qs:
                w.sample, _ = quality.sample_values(w.points, cfg, quality.sample_subsets(w.points, cfg, size, rng))
            turned = {w.name: subsets.principal_frame(w.points) for w in qs}
            seeds = {w.name: float(w.sample.max()) for w in qs}
            maxima = {w.name: subsets.frame_max(w.points, *turned[w.name][:2], n, spacing, height, measure,
                                                seeds[w.name]) for w in qs}     # (compiles, warm)
            v_hi = min(maxima.values()) * (1 + quality.TIE)
            for w in qs:
                frame, order, thickness = turned[w.name]
                cut = quality._sampled_cut(w, cfg, v_hi, 4 * (beta + 1))
                runs = {"max own": lambda: subsets.max_pass(w.points, n, spacing, height, measure, seeds[w.name]),
                        "max turned": lambda: subsets.frame_max(w.points, frame, order, n, spacing, height, measure,
                                                                seeds[w.name]),
                        "top own": lambda: subsets.top_pass(w.points, n, spacing, height, measure, beta + 1, v_hi,
                                                            cut=cut)[0],
                        "top turned": lambda: subsets.frame_top(w.points, frame, order, n, spacing, height, measure,
                                                                beta + 1, v_hi, cut=cut)[0]}
                row, got = {"thickness": thickness, "flat": thickness <= quality.FLAT}, {}
                for label, run in runs.items():
                    times = []
                    for _ in range(repeat):
                        t = time.perf_counter()
                        got[label] = run()
                        times.append(time.perf_counter() - t)
                        if times[-1] > limit:
                            break
                    row[label] = statistics.median(times)
                row["same"] = bool(got["max own"] == got["max turned"]
                                   and np.array_equal(np.sort(got["top own"]), np.sort(got["top turned"])))
                print(f"frames: {fam} n={n} {w.name}: thickness {thickness:.3f}, "
                      + ", ".join(f"{k} {row[k]:.2f} s" for k in runs) + f", same values {row['same']}", flush=True)
                out[f"frames {fam} n={n} {w.name}"] = row
    return out


def main(argv=None):
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "_window_one":
        sys.path.insert(0, os.getcwd())     # the tree being timed (cwd), not this file's
        folder, n = sys.argv[2], int(sys.argv[3])
        if "--beta-warm" in sys.argv:
            return window_one_warm(folder, n)
        return window_one(folder, n, sys.argv[sys.argv.index("--config") + 1] if "--config" in sys.argv else None)
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("doors4", "families", "curve", "window", "frames", "planted"))
    ap.add_argument("--tree", action="append", default=[], help="window: also time this checkout")
    ap.add_argument("--other-trees-only", action="store_true", help="window: time only the --tree checkouts")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--config", help="window: this config file (default: the default config)")
    ap.add_argument("--pitch", type=float, default=10.0, help="planted: the plates' grid pitch (mm)")
    ap.add_argument("--turned", action="store_true", help="planted: each plate moved rigidly")
    ap.add_argument("--beta", type=int, default=200000, help="curve: beta per part")
    ap.add_argument("--limit", type=float, default=900, help="families: seconds a run may take")
    ap.add_argument("--family", action="append", help="families: only these (default step3, brackets3)")
    ap.add_argument("--clamps", type=int, action="append", help="families: only these n (default 3-6)")
    a = ap.parse_args(argv)
    if not (SHARED / "parts").is_dir():
        sys.exit(f"{SHARED}/parts is absent")
    res = {"doors4": lambda: doors4(a.repeat), "families": lambda: families(a.repeat, a.limit, a.family or ("step3", "brackets3"),
                                                                a.clamps or (3, 4, 5, 6)),
           "curve": lambda: curve(a.repeat, a.beta),
           "window": lambda: window(a.limit, ([] if a.other_trees_only else [ROOT]) + [Path(t).resolve() for t in a.tree],
                                    a.family or tuple(WINDOW_FAMILIES), a.clamps or (4, 5, 6), a.repeat, a.config),
           "planted": lambda: planted(a.repeat, a.limit, a.pitch, a.turned),
           "frames": lambda: frames(a.family or ("blanks4", "doors4", "step3", "brackets3"), a.clamps or (4,),
                                    a.repeat, a.limit)}[a.what]()
    path = ROOT / "bench/out/clamps.json"
    path.parent.mkdir(exist_ok=True)
    old = json.loads(path.read_text()) if path.exists() else {}
    old.update(res)
    path.write_text(json.dumps(old, indent=2))


if __name__ == "__main__":
    main()

"""n clamps: what 4, 5 and 6 clamps cost on the shared families (medians).

    .venv/bin/python bench/bench_clamps.py doors4 --repeat 3     # paper config, 4 clamps
    .venv/bin/python bench/bench_clamps.py families               # step3, brackets3: n = 5, 6
    .venv/bin/python bench/bench_clamps.py curve --repeat 3       # quality seconds vs band size

``doors4`` and ``families`` run the whole pipeline, each repeat in a fresh process, and
print per-stage seconds, candidates per part and peak RSS; ``curve`` times the quality
stage (the exact window: maximum, counts, fill) on the doors4 bands subsampled to 500,
1,000 and 2,000 triangles for n = 3 and n = 4 at fixed beta and fits the exponent of
seconds against band size. Results go to ``bench/out/clamps.json``.
"""
import argparse
import glob
import json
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
        done = json.loads((out / "manifest.json").read_text()).get("stages", {})
        from pipeline.run import STAGES
        return {"timed_out": next(s.name for s in STAGES if s.name not in done), "limit": limit}
    wall = time.perf_counter() - t
    r = json.loads((out / "run.json").read_text())
    return {"rc": rc, "wall": wall, "seconds": r["seconds"], "candidates": r["candidates"],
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
            "window": runs[0]["window"], "rc": [r["rc"] for r in runs], "repeats": len(runs)}


def _print_run(label, m):
    s = ", ".join(f"{k} {v:.1f}" for k, v in m["seconds"].items())
    print(f"{label}: wall {m['wall']:.1f} s (median of {m['repeats']}); {s}; peak RSS {m['peak_rss_gib']:.2f} GiB; "
          f"{m['grasps']} grasps, common {m['common']}, {m['verified']} placements verified; window "
          f"Q {m['window']['q_min']:.5g}-{m['window']['q_max']:.5g}", flush=True)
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


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("doors4", "families", "curve"))
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--beta", type=int, default=200000, help="curve: beta per part")
    ap.add_argument("--limit", type=float, default=900, help="families: seconds a run may take")
    ap.add_argument("--family", action="append", help="families: only these (default step3, brackets3)")
    ap.add_argument("--clamps", type=int, action="append", help="families: only these n (default 3-6)")
    a = ap.parse_args(argv)
    if not (SHARED / "parts").is_dir():
        sys.exit(f"{SHARED}/parts is absent")
    res = {"doors4": lambda: doors4(a.repeat), "families": lambda: families(a.repeat, a.limit, a.family or ("step3", "brackets3"),
                                                                a.clamps or (3, 4, 5, 6)),
           "curve": lambda: curve(a.repeat, a.beta)}[a.what]()
    path = ROOT / "bench/out/clamps.json"
    path.parent.mkdir(exist_ok=True)
    old = json.loads(path.read_text()) if path.exists() else {}
    old.update(res)
    path.write_text(json.dumps(old, indent=2))


if __name__ == "__main__":
    main()

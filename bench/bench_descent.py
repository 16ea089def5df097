"""Benchmark of the descent below the window (issue 15): seconds and candidates per level.

For each family and repeat a fresh child process runs the whole pipeline into a
temporary run folder. It prints, per family, the median run seconds (every stage but
the HTML report), the matches stage (which holds the descent), and per descent level the
leader's Q range, the candidates it added per part, and its seconds (enumeration and
join). ``doors4`` runs with the descent on and off in the same benchmark: its window
already holds a common grasp, so the two should cost the same.

    .venv/bin/python bench/bench_descent.py [--repeat 3] [--families flange,doors4,openamr,shells]
        [--out bench/out/descent.json]
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
sys.path.insert(0, str(ROOT))

# name -> (parts folder or None for the generated flange family, config, overrides)
FAMILIES = {
    "flange": (None, "default.toml", ["quality.beta=20000"]),
    "doors4": (SHARED / "parts" / "doors4", "default.toml", []),
    "doors4-off": (SHARED / "parts" / "doors4", "default.toml", ["descent.enabled=false"]),
    "doors4-paper": (SHARED / "parts" / "doors4", "paper.toml", []),
    "openamr": (SHARED / "real" / "openamr", "default.toml", []),
    "openamr-paper-window": (SHARED / "real" / "openamr", "default.toml", ["descent.enabled=false"]),
    "shells": (SHARED / "real" / "shells", "default.toml", []),
}


def child(name):
    """One run in this process; print its figures as JSON."""
    from pipeline import run
    from pipeline.core import config
    from pipeline.mesh import examples

    folder, config_file, overrides = FAMILIES[name]
    with tempfile.TemporaryDirectory() as tmp:
        if folder is None:
            folder = Path(tmp) / "flange"
            examples.write_flange_family(folder)
        cfg = config.load(ROOT / "configs" / config_file, overrides)
        out = Path(tmp) / "run"
        t = time.perf_counter()
        res = run.run(folder, out, cfg, log=lambda m: None)
        wall = time.perf_counter() - t
    s = res["seconds"]
    d = res["descent"]
    print(json.dumps({
        "run_s": wall - s.get("report", 0.0), "matches_s": s["matches"], "common": res["common"],
        "grasps": res["grasps"], "peak_rss_gib": res["peak_rss_gib"],
        "candidates": res["candidates"],
        "descent": {k: d.get(k) for k in ("ran", "leader", "stopped", "lowest_q", "floor_q", "exact")},
        "levels": [{k: v[k] for k in ("level", "q_hi", "q_lo", "candidates", "compatible", "cells", "seconds",
                                      "join_seconds", "common")} for v in d.get("levels", [])],
    }))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "descent.json"))
    ap.add_argument("--child", default=None)
    args = ap.parse_args()
    if args.child:
        child(args.child)
        return
    results = {}
    for name in args.families.split(","):
        runs = []
        for _ in range(args.repeat):
            proc = subprocess.run([sys.executable, __file__, "--child", name], capture_output=True, text=True)
            if proc.returncode:
                raise SystemExit(f"{name}: {proc.stderr[-2000:]}")
            runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        last = runs[-1]
        results[name] = {"run_s_median": statistics.median(r["run_s"] for r in runs),
                         "matches_s_median": statistics.median(r["matches_s"] for r in runs),
                         "runs": runs}
        d = last["descent"]
        print(f"{name}: run {results[name]['run_s_median']:.1f} s (median of {len(runs)}), matches "
              f"{results[name]['matches_s_median']:.1f} s; common {last['common']}, {last['grasps']} grasps; "
              f"peak RSS {last['peak_rss_gib']:.2f} GiB; descent "
              + (f"led by {d['leader']}, stopped: {d['stopped']}, down to Q {d['lowest_q']:.5g} "
                 f"(floor {d['floor_q']:.5g}), exact {d['exact']}" if d["ran"] else "not run"), flush=True)
        for lvl in last["levels"]:
            print(f"  level {lvl['level']}: leader Q {lvl['q_hi']:.5g} .. {lvl['q_lo']:.5g}, {lvl['cells']:,} cells, "
                  f"{lvl['seconds']:.1f} s + join {lvl['join_seconds']:.1f} s; kept/compatible: "
                  + ", ".join(f"{p} {n:,}/{lvl['compatible'][p]:,}" for p, n in lvl["candidates"].items()),
                  flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

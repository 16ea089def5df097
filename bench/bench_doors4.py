"""Benchmark: ../shared/parts/doors4 with configs/paper.toml.

Prints per-stage seconds, peak RSS, candidates per part, and the ratio of the whole run
to the enumeration floor measured in the same process: one parallel numba pass that
evaluates eq. (2) on every 3-subset of every part's boundary band.

    .venv/bin/python bench/bench_doors4.py [--repeat 3]
"""
import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pipeline import run  # noqa: E402
from pipeline.core import config  # noqa: E402
from pipeline.mesh import boundary, parts  # noqa: E402
from floor import floor_pass  # noqa: E402


def floor_seconds(bands):
    pts = [np.column_stack([b["x"], b["y"], b["z"]]) for b in bands]
    floor_pass(pts[0][:50])          # compile outside the timing
    t = time.perf_counter()
    for p in pts:
        floor_pass(p)
    return time.perf_counter() - t, sum(len(p) * (len(p) - 1) * (len(p) - 2) // 6 for p in pts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default=str(ROOT.parent / "shared" / "parts" / "doors4"))
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    cfg = config.load(args.config)
    loaded = [parts.load(f, cfg) for f in parts.discover(args.parts)]
    bands = [boundary.band(p, cfg["boundary"]["layers"]) for p in loaded]
    floors, totals, results = [], [], []
    for r in range(args.repeat):
        f, triples = floor_seconds(bands)
        floors.append(f)
        with tempfile.TemporaryDirectory() as out:
            res = run.run(args.parts, out, cfg, log=lambda m: None)
        totals.append(res["seconds"]["total"] - res["seconds"].get("report", 0.0))   # without the report
        results.append(res)
        print(f"repeat {r}: floor {f:.1f} s ({triples:.3g} triples), run {totals[-1]:.1f} s", flush=True)
    res = results[-1]
    print(json.dumps({
        "floor_s_median": statistics.median(floors),
        "run_s_median": statistics.median(totals),
        "ratio_run_to_floor": statistics.median(t / f for t, f in zip(totals, floors)),
        "stage_seconds_last": {k: round(v, 2) for k, v in res["seconds"].items()},
        "peak_rss_gib": round(res["peak_rss_gib"], 2),
        "candidates_per_part": res["candidates"],
        "boundary_triangles": res["boundary_triangles"],
        "window": res["window"],
        "common": res["common"],
        "grasps_common_to_all": res["grasps_common_to_all"],
    }, indent=2))


if __name__ == "__main__":
    main()

"""Benchmark of the exact minimum cover (issue 10e): 40 parts, 5,000 candidate part sets
with no common grasp, solved by the two integer programs of pipeline.design.cover.

    .venv/bin/python bench/bench_cover.py [--parts 40] [--sets 5000] [--repeat 5]
"""
import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.design import cover  # noqa: E402


def family(rng, n_parts, n_sets):
    """Part sets like a mixed family's: a grasp serves 1 to 8 parts of similar size (parts
    ordered by size, a grasp's parts drawn near one size, so the sets overlap)."""
    parts = [f"p{i:02d}" for i in range(n_parts)]
    sets = []
    for _ in range(n_sets):
        centre = int(rng.integers(n_parts))
        near = [(centre + d) % n_parts for d in range(-6, 7)]
        members = rng.choice(near, size=int(rng.integers(1, 9)), replace=False)
        sets.append({"parts": tuple(sorted(parts[i] for i in members)), "worst_q": float(rng.random())})
    return sets, parts


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", type=int, default=40)
    ap.add_argument("--sets", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    times = []
    for r in range(args.repeat):
        sets, parts = family(np.random.default_rng(r), args.parts, args.sets)
        t = time.perf_counter()
        chosen = cover.minimum_cover(sets, parts)
        times.append(time.perf_counter() - t)
        print(f"repeat {r}: {len(chosen)} grasps, worst q {min(s['worst_q'] for s in chosen):.4f}, "
              f"{times[-1]:.2f} s", flush=True)
    print(f"{args.parts} parts, {args.sets:,} part sets: median {statistics.median(times):.2f} s")


if __name__ == "__main__":
    main()

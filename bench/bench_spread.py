"""Benchmark of the n >= 4 grasp's spread (issue 24, part 3): which ``cover.rank`` gives
the better worst-part epsilon and sag when the top VBQM grasps cluster.

For each family and rank, one run with ``candidates.clamps = N`` (default config, the
shell sag), in this process, into a fresh run folder. It prints the grippers, the
worst-part q, the least epsilon, the largest sag, the least safety factor, the spread
of each grasp's contacts (its least contact distance over its largest), the cover's
seconds and the run's. ``corners`` is the planted 4-corner family
(``pipeline.mesh.examples.write_corner_family``).

    .venv/bin/python bench/bench_spread.py [--families corners,blanks4,doors4] [--ranks q,epsilon,targets]
        [--clamps 4] [--out bench/out/spread.json]
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
sys.path.insert(0, str(ROOT))

FAMILIES = {"blanks4": SHARED / "parts" / "blanks4", "doors4": SHARED / "parts" / "doors4"}


def spread(contacts):
    """Least contact distance over the largest."""
    p = np.asarray(contacts, float)
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(len(p), 1)]
    return float(d.min() / d.max())


def one(folder, rank, clamps):
    from pipeline import run
    from pipeline.core import config

    cfg = config.load(ROOT / "configs" / "default.toml", [f"candidates.clamps={clamps}", f"cover.rank={rank}"])
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        res = run.run(folder, Path(tmp) / "run", cfg, log=lambda m: None)
        wall = time.perf_counter() - t
        doc = json.loads((Path(tmp) / "run" / "design.json").read_text())
    pls = [pl for g in doc["grasps"] for pl in g["placements"].values()]
    return {"grippers": len(doc["grasps"]), "worst_q": min(g["worst_q"] for g in doc["grasps"]),
            "least_epsilon": min(pl["epsilon"] for pl in pls),
            "largest_sag_mm": max(pl["sag_mm"] if pl["sag_mm"] is not None else float("inf") for pl in pls),
            "least_safety_factor": min(pl["safety_factor"] for pl in pls),
            "spread": [round(spread(g["contacts"]), 3) for g in doc["grasps"]],
            "cover_s": res["seconds"]["cover"], "run_s": wall}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--families", default="corners,blanks4,doors4")
    ap.add_argument("--ranks", default="q,epsilon,targets")
    ap.add_argument("--clamps", type=int, default=4)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "spread.json"))
    args = ap.parse_args(argv)
    from pipeline.mesh import examples

    results = []
    print("| family | rank | grippers | worst q | least epsilon | largest sag (mm) | least safety factor | spread "
          "| cover (s) | run (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        folders = dict(FAMILIES)
        folders["corners"] = Path(tmp) / "corners"
        examples.write_corner_family(folders["corners"])
        for name in args.families.split(","):
            for rank in args.ranks.split(","):
                r = dict(one(folders[name], rank, args.clamps), family=name, rank=rank)
                results.append(r)
                print(f"| {name} | {rank} | {r['grippers']} | {r['worst_q']:.4f} | {r['least_epsilon']:.3f} | "
                      f"{r['largest_sag_mm']:.2f} | {r['least_safety_factor']:.1f} | "
                      f"{', '.join(f'{s:.3f}' for s in r['spread'])} | {r['cover_s']:.1f} | {r['run_s']:.1f} |",
                      flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

"""Benchmark of the position tolerance (issue 24, part 3): what ``configs/default.toml``'s
``matches.position_tolerance_mm = 15`` changes in the design, and what it costs.

For each shared family and tolerance (0, the paper's distance-only rule, and the
default's 15 mm) a fresh child process runs the whole pipeline, default config, into a
temporary run folder. It prints per run: the grippers, the worst-part q, the largest
position error as placed (mm), the largest sag (mm), the least epsilon, how the
placements were fitted (``best`` or ``turned``), the descent's levels, and the run and
matches seconds (medians over ``--repeat``), with the ratio of the two tolerances' runs
measured in this process.

    .venv/bin/python bench/bench_position.py [--repeat 1] [--families blanks4,doors4,step3,brackets3,openamr]
        [--tolerances 0,15] [--out bench/out/position.json]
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
sys.path.insert(0, str(ROOT))

from families import FAMILIES  # noqa: E402

DEFAULT = "blanks4,doors4,step3,brackets3,openamr"


def child(name, tolerance):
    """One run in this process; print its figures as JSON."""
    from pipeline import run
    from pipeline.core import config

    cfg = config.load(ROOT / "configs" / "default.toml", [f"matches.position_tolerance_mm={tolerance}"])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        t = time.perf_counter()
        res = run.run(FAMILIES[name], out, cfg, log=lambda m: None)
        wall = time.perf_counter() - t
        doc = json.loads((out / "design.json").read_text())
    places = [pl for g in doc["grasps"] for pl in g["placements"].values()]
    print(json.dumps({
        "run_s": wall, "matches_s": res["seconds"]["matches"], "grippers": len(doc["grasps"]),
        "common": res["common"],
        "worst_q": min(g["worst_q"] for g in doc["grasps"]) if doc["grasps"] else None,
        "position_error_mm": max((max(pl["position_error_mm"]) for pl in places), default=None),
        "sag_mm": max((pl["sag_mm"] for pl in places if pl["sag_mm"] is not None), default=None),
        "epsilon": min((pl["epsilon"] for pl in places), default=None),
        "fits": sorted({pl["fit"] for pl in places}),
        "descent_levels": len(res["descent"].get("levels", [])),
    }))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--families", default=DEFAULT)
    ap.add_argument("--tolerances", default="0,15")
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "position.json"))
    ap.add_argument("--child", nargs=2, default=None)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], float(args.child[1]))
        return
    tolerances = [float(t) for t in args.tolerances.split(",")]
    results = {}
    for name in args.families.split(","):
        if not FAMILIES[name].is_dir():
            print(f"{name}: {FAMILIES[name]} is missing, skipped")
            continue
        for tol in tolerances:
            runs = []
            for _ in range(args.repeat):
                proc = subprocess.run([sys.executable, __file__, "--child", name, str(tol)],
                                      capture_output=True, text=True)
                if proc.returncode != 0:
                    raise SystemExit(f"{name} at {tol} mm failed:\n{proc.stderr[-2000:]}")
                runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
            r = dict(runs[0], run_s=statistics.median(x["run_s"] for x in runs),
                     matches_s=statistics.median(x["matches_s"] for x in runs))
            results[f"{name}@{tol:g}"] = r
            print(f"{name:10s} {tol:4g} mm: {r['grippers']} gripper(s), worst q {r['worst_q']:.4f}, "
                  f"position error {r['position_error_mm']:.2f} mm, sag {r['sag_mm']:.2f} mm, "
                  f"epsilon {r['epsilon']:.3f}, fits {','.join(r['fits'])}, descent levels {r['descent_levels']}; "
                  f"run {r['run_s']:.1f} s, matches {r['matches_s']:.1f} s", flush=True)
        if len(tolerances) == 2:
            a, b = (results[f"{name}@{t:g}"] for t in tolerances)
            print(f"{name:10s} run {b['run_s'] / a['run_s']:.2f}x, matches {b['matches_s'] / max(a['matches_s'], 1e-9):.2f}x "
                  f"({tolerances[1]:g} mm against {tolerances[0]:g} mm)", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

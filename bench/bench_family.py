"""Benchmark of the family size (issue 25): how each stage's cost grows with the parts.

Families of 4, 8, 16 and 40 flat plates sharing three corner squares, each with its own
outline and moved rigidly (``examples.write_many_family``: 4.4k-4.6k triangles each),
default config. For each size and repeat a fresh child process runs the whole pipeline
into a temporary run folder. It prints per size the median wall and stage seconds, the
peak RSS, the result and the report's size, then the growth exponent of each stage
between successive sizes (``log(t2 / t1) / log(n2 / n1)``: 1 is linear) and over all
sizes (a least-squares fit of log t on log n).

``--no-common``: the same plates, each with one of the four corners cut off in turn, so no
grasp serves every part and the design is a minimum cover (issue 25: "a 40-part family
with no common grasp gets its minimum cover in seconds"); its figures go to
``bench/out/family_no_common.json``.

    .venv/bin/python bench/bench_family.py [--sizes 4,8,16,40] [--repeat 1] [--no-common]
        [--set KEY=VALUE ...] [--out FILE]
"""
import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

STAGES = ("parts", "boundary", "quality", "candidates", "matches", "cover", "design", "report")


def child(size, common=True, sets=()):
    """One run of the ``size``-part family in this process (``common = False``: the family
    with no common grasp, each plate missing one corner); print its figures as JSON."""
    from pipeline import run
    from pipeline.core import config
    from pipeline.mesh import examples

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "family"
        examples.write_many_family(folder, size, common=common)
        cfg = config.load(ROOT / "configs" / "default.toml", list(sets))
        out = Path(tmp) / "run"
        t = time.perf_counter()
        res = run.run(folder, out, cfg, log=lambda m: None)
        wall = time.perf_counter() - t
        report_mb = (out / "report.html").stat().st_size / 2**20
    print(json.dumps({"wall_s": wall, "seconds": res["seconds"], "peak_rss_gib": res["peak_rss_gib"],
                      "common": res["common"], "grasps": res["grasps"], "matches_searched": res["matches_searched"],
                      "candidates": sum(res["candidates"].values()), "report_mib": report_mb,
                      "uncovered": res["uncovered"], "descent": res["descent"].get("stopped"),
                      "descent_levels": len(res["descent"].get("levels", []))}))


def _fit(xs, ys):
    lx, ly = [math.log(x) for x in xs], [math.log(max(y, 1e-3)) for y in ys]
    mx, my = statistics.fmean(lx), statistics.fmean(ly)
    den = sum((a - mx) ** 2 for a in lx)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / den if den else float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="4,8,16,40")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--out", default=None)
    ap.add_argument("--no-common", action="store_true",
                    help="the family with no common grasp (each plate misses one of four corners)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for every run (e.g. descent.enabled=false)")
    ap.add_argument("--child", type=int, default=None)
    args = ap.parse_args()
    if args.child:
        child(args.child, common=not args.no_common, sets=args.set)
        return
    out = args.out or str(ROOT / "bench" / "out" / ("family_no_common.json" if args.no_common else "family.json"))
    sizes = [int(s) for s in args.sizes.split(",")]
    results = {}
    for size in sizes:
        runs = []
        for _ in range(args.repeat):
            proc = subprocess.run([sys.executable, __file__, "--child", str(size)]
                                  + (["--no-common"] if args.no_common else [])
                                  + [a for kv in args.set for a in ("--set", kv)], capture_output=True, text=True)
            if proc.returncode != 0:
                sys.exit(f"{size} parts: the run failed:\n{proc.stderr[-2000:]}")
            runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        med = {"wall_s": statistics.median(r["wall_s"] for r in runs),
               "peak_rss_gib": max(r["peak_rss_gib"] for r in runs),
               **{s: statistics.median(r["seconds"].get(s, 0.0) for r in runs) for s in STAGES}}
        results[size] = {"median": med, "runs": runs}
        r = runs[0]
        print(f"{size:3d} parts: wall {med['wall_s']:6.1f} s, " + ", ".join(f"{s} {med[s]:.1f}" for s in STAGES)
              + f"; peak RSS {med['peak_rss_gib']:.2f} GiB; {'common grasp' if r['common'] else 'no common grasp'}"
              f", {r['grasps']} grasps (descent: {r['descent']}, {r['descent_levels']} levels), {r['candidates']:,} candidates, searched {r['matches_searched']}, "
              f"report {r['report_mib']:.1f} MiB", flush=True)
    growth = {}
    for what in ("wall_s",) + STAGES:
        ys = [results[s]["median"][what] for s in sizes]
        steps = [math.log(max(b, 1e-3) / max(a, 1e-3)) / math.log(n2 / n1)
                 for a, b, n1, n2 in zip(ys, ys[1:], sizes, sizes[1:])]
        growth[what] = {"steps": steps, "fit": _fit(sizes, ys)}
        print(f"growth of {what:10s}: " + ", ".join(f"{n1}->{n2}: {e:.2f}" for e, n1, n2 in
                                                   zip(steps, sizes, sizes[1:]))
              + f"; fit over all: parts^{growth[what]['fit']:.2f}")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps({"sizes": sizes, "results": results, "growth": growth}, indent=1))


if __name__ == "__main__":
    main()

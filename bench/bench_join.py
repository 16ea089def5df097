"""Benchmark of the similarity join (issue 9): every shared family, both join modes.

For each family and repeat, a fresh child process runs the whole pipeline into a
temporary run folder and measures, in the same process:

* the run's stage seconds and peak RSS (the run: every stage but the HTML report, which
  is timed on its own, as in bench_doors4.py);
* the enumeration floor: one parallel numba pass of V over every 3-subset of each band;
* the sort floor: one DuckDB pass that reads the run's features table and sorts it by
  part and bins (the floor of any join that reads and orders its input once).

It prints a table of medians and the ratios (run / enumeration floor, matches / sort
floor), and on blanks4 the growth of the join with beta with its fitted exponent.

    .venv/bin/python bench/bench_join.py [--repeat 3] [--families blanks4,doors4,...]
        [--modes bounded,full] [--growth] [--out bench/out/join.json]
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
SHARED = ROOT.parent / "shared"
sys.path.insert(0, str(ROOT))

FAMILIES = {
    "plates": (ROOT / "examples" / "plates", "default.toml"),
    "blanks4": (SHARED / "parts" / "blanks4", "paper.toml"),
    "doors4": (SHARED / "parts" / "doors4", "paper.toml"),
    "step3": (SHARED / "parts" / "step3", "paper.toml"),
    "openamr": (SHARED / "real" / "openamr", "default.toml"),
}


def child(parts, config_file, overrides):
    """One run in this process; print its figures as JSON."""
    import numpy as np

    from pipeline import run
    from pipeline.core import config, sql, store
    from pipeline.mesh import boundary, parts as parts_mod
    from floor import floor_pass

    cfg = config.load(ROOT / "configs" / config_file, overrides)
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        res = run.run(parts, out, cfg, log=lambda m: None)
        wall = time.perf_counter() - t
        con = sql.connect(memory_gib=cfg["matches"]["memory_gib"], spill_dir=Path(out) / ".spill")
        t = time.perf_counter()
        con.execute("create temp table sorted as select * from read_parquet($1) order by part, bin_0, bin_1, bin_2",
                    [store.stage_files(out, "features")]).fetchall()
        sort_floor = time.perf_counter() - t
        n_features = con.execute("select count(*) from sorted").fetchall()[0][0]
        con.close()
        loaded = [parts_mod.load(f, cfg, cache=Path(out) / "meshes") for f in parts_mod.discover(parts)]
    pts = [np.column_stack([b["x"], b["y"], b["z"]]) for b in
           (boundary.band(p, cfg["boundary"]["layers"]) for p in loaded)]
    floor_pass(pts[0][:50])
    t = time.perf_counter()
    for p in pts:
        floor_pass(p)
    floor = time.perf_counter() - t
    print(json.dumps({"wall": wall, "seconds": res["seconds"], "peak_rss_gib": res["peak_rss_gib"],
                      "floor": floor, "sort_floor": sort_floor, "features": n_features,
                      "candidates": sum(res["candidates"].values()), "common": res["common"],
                      "grasps": res["grasps"], "searched": res["matches_searched"]}))


def _run_s(r):
    """The pipeline's seconds without the HTML report."""
    return r["seconds"]["total"] - r["seconds"].get("report", 0.0)


def measure(name, mode, repeat, extra=()):
    parts, config_file = FAMILIES[name]
    runs = []
    for _ in range(repeat):
        cmd = [sys.executable, __file__, "--child", str(parts), config_file,
               "--set", f"matches.mode={mode}", *[a for kv in extra for a in ("--set", kv)]]
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if p.returncode != 0:
            return {"family": name, "mode": mode, "error": p.stderr.strip().splitlines()[-1:]}
        runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
    med = statistics.median
    return {
        "family": name, "mode": mode, "extra": list(extra), "repeats": repeat,
        "candidates": runs[-1]["candidates"], "features": runs[-1]["features"],
        "run_s": med(_run_s(r) for r in runs),
        "report_s": med(r["seconds"].get("report", 0.0) for r in runs),
        "matches_s": med(r["seconds"]["matches"] for r in runs),
        "floor_s": med(r["floor"] for r in runs),
        "sort_floor_s": med(r["sort_floor"] for r in runs),
        "run_over_floor": med(_run_s(r) / r["floor"] for r in runs),
        "matches_over_sort_floor": med(r["seconds"]["matches"] / r["sort_floor"] for r in runs),
        "peak_rss_gib": max(r["peak_rss_gib"] for r in runs),
        "common": runs[-1]["common"], "grasps": runs[-1]["grasps"], "searched": runs[-1]["searched"],
        "stages_s": {k: round(med(r["seconds"][k] for r in runs), 2) for k in runs[-1]["seconds"]},
    }


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        overrides = [sys.argv[i + 1] for i, a in enumerate(sys.argv) if a == "--set"]
        return child(sys.argv[2], sys.argv[3], overrides)
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--modes", default="bounded,full")
    ap.add_argument("--growth", action="store_true", help="blanks4: join seconds against beta")
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "join.json"))
    args = ap.parse_args()
    if not (ROOT / "examples" / "plates").is_dir():
        subprocess.run([sys.executable, "-m", "pipeline", "example", str(ROOT / "examples" / "plates")],
                       cwd=ROOT, check=True, capture_output=True)
    rows = []
    print(f"{'family':8} {'mode':7} {'cand':>9} {'run s':>7} {'x floor':>7} {'match s':>7} "
          f"{'x sort':>6} {'RSS GiB':>7}  design", flush=True)
    for name in args.families.split(","):
        for mode in args.modes.split(","):
            r = measure(name, mode, args.repeat)
            rows.append(r)
            if "error" in r:
                print(f"{name:8} {mode:7} failed: {r['error']}", flush=True)
                continue
            print(f"{name:8} {mode:7} {r['candidates']:9,} {r['run_s']:7.1f} {r['run_over_floor']:7.2f} "
                  f"{r['matches_s']:7.1f} {r['matches_over_sort_floor']:6.1f} {r['peak_rss_gib']:7.2f}  "
                  f"{'common' if r['common'] else str(r['grasps']) + ' grasps'}", flush=True)
    growth = None
    if args.growth:
        growth = {}
        for mode in args.modes.split(","):
            pts = []
            for beta in (200000, 500000, 1000000, 2000000):
                r = measure("blanks4", mode, args.repeat, [f"quality.beta={beta}"])
                pts.append((beta, r["candidates"], r["matches_s"]))
                print(f"growth {mode}: beta {beta:,}: {r['candidates']:,} candidates, matches {r['matches_s']:.2f} s",
                      flush=True)
            xs = [math.log(b) for b, _, _ in pts]
            ys = [math.log(s) for _, _, s in pts]
            mx, my = statistics.mean(xs), statistics.mean(ys)
            slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
            growth[mode] = {"points": pts, "exponent": slope}
            print(f"growth {mode}: fitted exponent of join seconds against beta: {slope:.2f}", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"rows": rows, "growth": growth}, indent=1))
    print(f"written {args.out}")


if __name__ == "__main__":
    main()

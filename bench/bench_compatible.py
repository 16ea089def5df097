"""Benchmark of the descent's compatible pass (:func:`pipeline.search.cells.compatible_best`),
this tree against another checkout, on the calls a family's first descent level makes.

It runs the family once here (plate sag, no figures) and keeps the arguments of every
compatible pass of its descent. Then, ``--repeat`` times, a fresh child process per tree
(this one and ``--tree OLD``, alternating which goes first) times each kept call once, after
one warm-up call (numba's cache loaded). It prints per part the median seconds of each
tree, their ratio, and whether both trees gave the same arrays (values, triples, found).

    .venv/bin/python bench/bench_compatible.py --tree /tmp/old [--family openamr] [--repeat 3]
        [--out bench/out/compatible.json]

``OLD`` is a checkout with a ``.venv`` (``git worktree add /tmp/old <commit>``, then
``ln -s $PWD/.venv /tmp/old/.venv``).
"""
import argparse
import hashlib
import json
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
FAMILIES = {"openamr": SHARED / "real" / "openamr", "shells": SHARED / "real" / "shells"}

TIME_CALLS = """
import hashlib, json, pickle, sys, time
from pathlib import Path
from pipeline.search import cells
calls = [pickle.loads(Path(f).read_bytes()) for f in sys.argv[1:]]
cells.compatible_best(*min(calls, key=lambda c: len(c[1][0]))[1])   # numba's cache, loaded
out = []
for part, args in calls:
    t = time.perf_counter()
    r = cells.compatible_best(*args)
    s = time.perf_counter() - t
    digest = hashlib.sha256(b"".join(a.tobytes() for a in r)).hexdigest()
    out.append({"part": part, "seconds": s, "digest": digest, "found": int(r[2].sum())})
print(json.dumps(out))
"""


def capture(family, folder):
    """Run ``family`` here and pickle each compatible pass's (part, arguments) into ``folder``."""
    from pipeline import run
    from pipeline.core import config
    from pipeline.join import descent
    from pipeline.search import cells

    calls = []
    original, compatible = cells.compatible_best, descent.Descent._compatible

    def keep(self, name, keys):
        def kept(*args):
            calls.append(folder / f"call-{len(calls)}.pkl")
            calls[-1].write_bytes(pickle.dumps((name, args)))
            return original(*args)
        cells.compatible_best = kept
        try:
            return compatible(self, name, keys)
        finally:
            cells.compatible_best = original
    descent.Descent._compatible = keep
    try:
        cfg = config.load(ROOT / "configs" / "default.toml", ["report.figures=false", "physics.sag_model=plate"])
        run.run(FAMILIES[family], folder / "run", cfg, log=lambda m: None)
    finally:
        descent.Descent._compatible = compatible
    return calls


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tree", required=True, type=Path, help="the other checkout (with its .venv)")
    ap.add_argument("--family", default="openamr", choices=sorted(FAMILIES))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "compatible.json")
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    trees = {"this": ROOT, "other": a.tree.resolve()}
    with tempfile.TemporaryDirectory() as tmp:
        calls = capture(a.family, Path(tmp))
        if not calls:
            sys.exit(f"{a.family}: no descent level ran, so no compatible pass to time")
        runs = {name: [] for name in trees}
        for rep in range(a.repeat):
            for name in (list(trees) if rep % 2 == 0 else list(trees)[::-1]):
                tree = trees[name]
                proc = subprocess.run([str(tree / ".venv" / "bin" / "python"), "-c", TIME_CALLS, *map(str, calls)],
                                      cwd=tree, capture_output=True, text=True)
                if proc.returncode:
                    sys.exit(f"{tree}: the timing child failed:\n{proc.stderr[-2000:]}")
                runs[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    rows = []
    for c in range(len(calls)):
        this = [r[c] for r in runs["this"]]
        other = [r[c] for r in runs["other"]]
        t, o = statistics.median(x["seconds"] for x in this), statistics.median(x["seconds"] for x in other)
        same = len({x["digest"] for x in this + other}) == 1
        rows.append({"part": this[0]["part"], "found": this[0]["found"], "this_s": t, "other_s": o,
                     "ratio": t / o if o else None, "same": same})
        print(f"{rows[-1]['part']}: found {rows[-1]['found']:,}; this {t:.2f} s, other {o:.2f} s "
              f"(ratio {rows[-1]['ratio']:.2f}); same arrays: {same}")
    total_t, total_o = sum(r["this_s"] for r in rows), sum(r["other_s"] for r in rows)
    print(f"{a.family}: all passes this {total_t:.2f} s, other {total_o:.2f} s (ratio {total_t / total_o:.2f}), "
          f"medians of {a.repeat}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"family": a.family, "other": str(a.tree), "repeat": a.repeat, "calls": rows,
                                 "this_s": total_t, "other_s": total_o, "when": time.strftime("%Y-%m-%d %H:%M")},
                                indent=1))


if __name__ == "__main__":
    main()

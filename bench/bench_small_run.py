"""What one small in-process run costs (medians): the suite's unit of work.

    .venv/bin/python bench/bench_small_run.py --tree /tmp/old [--runs 8] [--rounds 2]

Most of the suite is small runs of the example family in the test process
(``tests/test_rerun_keys.py`` alone makes some 120). This times such a run: the example
family (``examples.write_family``) with the config of ``test_rerun_keys.BASE`` (beta 5,000,
the plate sag, no figures), ``--runs`` times in one fresh process after one throwaway
run (which compiles or loads the kernels and starts what a process keeps), each into a
new run folder. With ``--tree OLD`` (another checkout, e.g. ``git worktree add /tmp/old
<commit>``) the two trees take turns, a fresh process each, ``--rounds`` times, so both
see the same machine. Prints per tree and round the throwaway run and the median of the
rest, then each tree's median over its rounds and the ratio. Results go to
``bench/out/small_run.json``.
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASE = ["quality.beta=5000", "report.figures=false", "physics.sag_model=plate", "cover.physics_top=12"]

CHILD = """
import json, shutil, sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from pipeline import run
from pipeline.core import config
family, work, runs = Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
seconds = []
for i in range(runs + 1):
    out = work / f"run-{i}"
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    run.run(family, out, config.load(None, sys.argv[5:]), log=lambda m: None)
    seconds.append(time.perf_counter() - t)
    shutil.rmtree(out, ignore_errors=True)
print(json.dumps(seconds))
"""


def _time(tree, family, work, runs):
    proc = subprocess.run([sys.executable, "-c", CHILD, str(tree), str(family), str(work), str(runs), *BASE],
                          capture_output=True, text=True, cwd=tree)
    if proc.returncode != 0:
        sys.exit(f"{tree}: the run failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tree", default=None, help="another checkout to time by turns with this one")
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "small_run.json"))
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from pipeline.mesh import examples

    trees = [ROOT] + ([Path(args.tree).resolve()] if args.tree else [])
    medians = {str(t): [] for t in trees}
    with tempfile.TemporaryDirectory() as tmp:
        family = Path(tmp) / "plates"
        examples.write_family(family)
        for r in range(args.rounds):
            for t in (trees if r % 2 == 0 else trees[::-1]):
                s = _time(t, family, Path(tmp) / "work", args.runs)
                medians[str(t)].append(statistics.median(s[1:]))
                print(f"round {r + 1}, {t}: throwaway {s[0]:.2f} s, median of {args.runs} {medians[str(t)][-1]:.3f} s "
                      f"({', '.join(f'{x:.2f}' for x in s[1:])})", flush=True)
    result = {t: statistics.median(m) for t, m in medians.items()}
    for t, m in result.items():
        print(f"{t}: median over rounds {m:.3f} s")
    if args.tree:
        print(f"this tree / {args.tree}: {result[str(ROOT)] / result[str(trees[1])]:.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"runs": args.runs, "rounds": args.rounds, "config": BASE,
                                          "per_round": medians, "median": result}, indent=1))


if __name__ == "__main__":
    main()

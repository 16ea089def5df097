"""Benchmark of the clamps search (issue 24, part 2): ``candidates.clamps = auto`` on each
shared family, default config (the shell sag, the targets of ``configs/default.toml``).

One run per family, each in a fresh run folder (or ``--keep``'s), in this process (each n runs in its own
child process, as in every auto run). It prints per family the row of every n tried (its
status, grippers, worst-part q, least epsilon, largest sag and its part, least safety
factor, seconds and why it was rejected), the n chosen, and the search's wall seconds;
``--seconds`` is ``candidates.clamps_seconds`` (each n's time limit).

    .venv/bin/python bench/bench_clamps_search.py [--families doors4,blanks4,step3,brackets3,openamr]
        [--seconds 300] [--set KEY=VALUE ...] [--keep FOLDER] [--out bench/out/clamps_search.json]
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from families import FAMILIES as SHARED_FAMILIES  # noqa: E402

FAMILIES = {k: v for k, v in SHARED_FAMILIES.items() if k != "shells"}


def _log(message):
    if "clamps search" in message:
        print(f"  {message}", file=sys.stderr)


def one(name, seconds, sets, keep=None):
    from pipeline import run
    from pipeline.core import config

    cfg = config.load(ROOT / "configs" / "default.toml",
                      ["candidates.clamps=auto", f"candidates.clamps_seconds={seconds}", *sets])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(keep) / name if keep else Path(tmp) / "run"
        t = time.perf_counter()
        res = run.run(FAMILIES[name], out, cfg, log=_log)
        wall = time.perf_counter() - t
    s = res["clamps_search"]
    return {"family": name, "wall_s": wall, "chosen": s["chosen"], "met": s["met"], "tried": s["tried"],
            "targets": s["targets"]}


def _fmt(v, spec):
    return "" if v is None else format(v, spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "clamps_search.json"))
    ap.add_argument("--keep", default=None, help="keep each family's run folder under this folder (a rerun "
                    "reads back or resumes each n); default: a temporary folder, removed")
    args = ap.parse_args(argv)
    results = []
    print("| family | n | status | grippers | worst q | least epsilon | largest sag (mm) | least safety factor "
          "| seconds | why |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.families.split(","):
        r = one(name, args.seconds, args.sets, args.keep)
        results.append(r)
        for t in r["tried"]:
            mark = " (chosen)" if t["clamps"] == r["chosen"] else ""
            print(f"| {name} | {t['clamps']}{mark} | {t['status']} | {_fmt(t['grippers'], 'd')} | "
                  f"{_fmt(t['worst_q'], '.4f')} | {_fmt(t['least_epsilon'], '.3f')} | "
                  f"{_fmt(t['largest_sag_mm'], '.2f')} | {_fmt(t['least_safety_factor'], '.1f')} | "
                  f"{t['seconds']:.1f} | {t['reason'] or ''} |", flush=True)
        print(f"| {name} | search: {r['wall_s']:.1f} s, {'met' if r['met'] else 'not met'} | | | | | | | | |",
              flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

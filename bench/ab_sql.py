"""One run, two texts of its SQL steps: each named step runs in this tree's text and in
another commit's, interleaved on the same tables at every call, and must give the same
rows; the seconds of each are summed.

The machine is shared and a rerun of the same tree moves by up to 2x, so two runs of two
trees cannot compare a step; the same call on the same tables, the two texts alternating
which goes first, can.

    .venv/bin/python bench/ab_sql.py --commit HEAD --step match/13_hits -- \\
        run ../shared/parts/brackets3 --out /tmp/ab --set candidates.clamps=4

Everything after ``--`` is the ``smcog`` command line (a run folder that already holds the
stage before the step's reruns only from there: change a key of that stage to rerun it).
Prints one line per step: calls, seconds with this tree's text and with the commit's, their
ratio. Exit status 1 when any call's rows differ.
"""
import argparse
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pipeline import cli  # noqa: E402
from pipeline.core import sql  # noqa: E402


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    cut = argv.index("--") if "--" in argv else len(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--commit", required=True, help="the other text's commit")
    ap.add_argument("--step", action="append", required=True, help="a SQL step, e.g. match/13_hits (repeatable)")
    a = ap.parse_args(argv[:cut])
    old = {s: subprocess.run(["git", "show", f"{a.commit}:sql/{s}.sql"], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout for s in a.step}
    seconds, calls, differ = defaultdict(float), defaultdict(int), []
    materialise = sql.materialise

    def both(con, name, params=None):
        if name in old:
            calls[name] += 1
            texts = [("this", sql.text(name)), (a.commit, old[name])]
            rows = {}
            for tag, text in texts if calls[name] % 2 else texts[::-1]:
                t = time.perf_counter()
                con.execute("create or replace temp table ab_rows as " + text, params or {}).fetchall()
                rows[tag] = sorted(con.execute("select * from ab_rows").fetchall())
                seconds[name, tag] += time.perf_counter() - t
            con.execute("drop table ab_rows").fetchall()
            if rows["this"] != rows[a.commit]:
                differ.append(f"{name} call {calls[name]}")
        return materialise(con, name, params)

    sql.materialise = both
    try:
        cli.main(argv[cut + 1:])
    except SystemExit:
        pass
    finally:
        sql.materialise = materialise
    for s in a.step:
        mine, theirs = seconds[s, "this"], seconds[s, a.commit]
        print(f"{s}: {calls[s]} calls, this tree {mine:.2f} s, {a.commit} {theirs:.2f} s"
              + (f", ratio {mine / theirs:.2f}" if theirs else ""))
    for d in differ:
        print(f"DIFFERENT rows: {d}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())

"""n = 3 unchanged: run a family with this tree and with an earlier commit (a git
worktree), and compare what a user gets: the design (grasps, contacts, axes, every
placement's faces and points), the cover, the matches and the candidates, row for row.

    .venv/bin/python bench/check_n3_unchanged.py --ref d9db065 \
        doors4=../shared/parts/doors4:configs/paper.toml plates=examples/plates:configs/default.toml
"""
import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import duckdb

ROOT = Path(__file__).resolve().parent.parent


def _run(tree, parts, config, out):
    subprocess.run([str(ROOT / ".venv/bin/python"), "-m", "pipeline", "run", str(Path(parts).resolve()),
                    "--config", str((ROOT / config).resolve()), "--out", str(out), "--quiet"],
                   cwd=tree, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return json.loads((out / "run.json").read_text())


def _design(out):
    doc = json.loads((out / "design.json").read_text())
    return [(g["parts"], g["reference"], g["contacts"], g["axes"],
             {n: (pl["faces"], pl["points"], pl["transform"]) for n, pl in g["placements"].items()})
            for g in doc["grasps"]]


def _columns(out, what):
    con = duckdb.connect()
    path = str(out / what) if what.endswith(".parquet") else str(out / what / "*" / "*.parquet")
    desc = con.execute(f"select * from read_parquet('{path}', hive_partitioning=false) limit 0").description
    return [d[0] for d in desc if not d[0].startswith("further_")]


def _rows(out, what, order, cols):
    con = duckdb.connect()
    path = str(out / what) if what.endswith(".parquet") else str(out / what / "*" / "*.parquet")
    return con.execute(f"select {', '.join(cols)} from read_parquet('{path}', hive_partitioning=false) "
                       f"order by {order}").fetchall()


def _same_rows(new, old, what, order):
    """Row for row on the columns both trees write (a newer tree may add columns)."""
    cols = [c for c in _columns(new, what) if c in _columns(old, what)]
    return _rows(new, what, order, cols) == _rows(old, what, order, cols)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--ref", required=True, help="the earlier commit")
    ap.add_argument("families", nargs="+", help="name=parts_dir:config")
    a = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="n3-"))
    old = tmp / "old"
    subprocess.run(["git", "worktree", "add", "--detach", str(old), a.ref], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    (old / ".venv").symlink_to(ROOT / ".venv")
    same = True
    try:
        for item in a.families:
            name, rest = item.split("=", 1)
            parts, config = rest.rsplit(":", 1)
            r_new = _run(ROOT, parts, config, tmp / f"{name}-new")
            r_old = _run(old, parts, config, tmp / f"{name}-old")
            new, prev = tmp / f"{name}-new", tmp / f"{name}-old"
            checks = {
                "design": _design(new) == _design(prev),
                "cover": _same_rows(new, prev, "cover.parquet", "all"),
                "matches": _same_rows(new, prev, "matches.parquet", "all"),
                "candidates": _same_rows(new, prev, "candidates", "part, candidate"),
            }
            same &= all(checks.values())
            print(f"{name}: " + ", ".join(f"{k} {'identical' if v else 'DIFFERENT'}" for k, v in checks.items())
                  + f"; grasps {r_new['grasps']} (old {r_old['grasps']}), seconds {r_new['seconds']['total']:.1f} "
                  f"(old {r_old['seconds']['total']:.1f})", flush=True)
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT, check=False)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

"""Designs unchanged: run families with this tree and compare, table for table, with the
run folders of an earlier tree, made here from a commit (a git worktree) or given.

    .venv/bin/python bench/check_unchanged.py --ref-commit fcd784e --keep /tmp/ref \\
        doors4=../shared/parts/doors4:configs/paper.toml \\
        plates4=examples/plates:configs/default.toml:candidates.clamps=4
    .venv/bin/python bench/check_unchanged.py --ref /tmp/ref --out /tmp/new plates=...   # reuse them

A family is ``name=parts_dir:config[:key=value,...]`` (overrides of this tree's names; an
earlier tree is given them under the names it knew, see ``OLD_NAMES``). Compared, row for
row on the columns both trees write, with exact floats: design.json (every grasp, every
placement, the physics; not the config it embeds, whose key names changed), design.parquet,
deflection.parquet, cover.parquet, ranking.parquet, matches.parquet, descent.parquet,
candidates and features (the descent's levels included, wherever a tree keeps them),
parts.parquet, boundary, the quality histogram and the window table, and in run.json the
result (common, grasps, distinct common grasps, candidates per part, window, descent).
Timing columns are left out; the exit status of the runs must be the same, and each must
have written its report. Exit status 1 when anything differs.
"""
import argparse
import glob
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import duckdb

ROOT = Path(__file__).resolve().parent.parent
TIMING = {"seconds", "meshing_seconds", "join_seconds"}
PATHS = {"source"}          # the part file as the run was given it (relative or absolute)
# this tree's config names -> the earlier tree's, for the overrides given to it
OLD_NAMES = {"descent.enabled": "quality.descent", "descent.q_floor": "quality.q_floor",
             "descent.beta": "quality.descent_beta", "descent.per_cell": "quality.descent_per_cell",
             "descent.seconds": "quality.descent_seconds", "descent.candidates": "quality.descent_candidates"}
OLD_VALUES = {("matches.mode", "bounded"): "cover"}
# table -> the files it lies in, under either tree's layout
TABLES = {
    "parts": ["parts.parquet"], "boundary": ["boundary/*/*.parquet"],
    "histogram": ["quality/histogram.parquet"], "windows": ["quality/windows.parquet", "quality/window.parquet"],
    "candidates": ["candidates/*/*.parquet", "descent/candidates/*/*.parquet"],
    "features": ["features/*/*.parquet", "descent/features/*/*.parquet"],
    "matches": ["matches.parquet"], "descent": ["descent.parquet"], "cover": ["cover.parquet"],
    "ranking": ["ranking.parquet"], "design": ["design.parquet"], "deflection": ["deflection.parquet"],
}
RESULT = ("common", "grasps", "grasps_common_to_all", "uncovered", "candidates", "window", "clamps",
          "boundary_triangles", "verified_placements")


def _old_override(kv):
    key, value = kv.split("=", 1)
    return f"{OLD_NAMES.get(key, key)}={OLD_VALUES.get((key, value), value)}"


def run_family(tree, parts, config, overrides, out, old=False):
    """Run one family with ``tree``; its exit status is kept beside the run folder (``<out>.rc``)."""
    sets = [a for kv in overrides for a in ("--set", _old_override(kv) if old else kv)]
    proc = subprocess.run([str(ROOT / ".venv/bin/python"), "-m", "pipeline", "run", str(Path(parts).resolve()),
                    "--config", str((ROOT / config).resolve()) if not old else str((Path(tree) / config).resolve()),
                    "--out", str(out), "--quiet", *sets], cwd=tree, check=False,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    Path(f"{out}.rc").write_text(str(proc.returncode))
    return proc.returncode


def _files(out, table):
    files = []
    for pattern in TABLES[table]:
        files += sorted(glob.glob(str(out / pattern)))
    return files


def _columns(out, table):
    files = _files(out, table)
    if not files:
        return None
    con = duckdb.connect()
    desc = con.execute("select * from read_parquet($1, union_by_name = true) limit 0", [files]).description
    return [d[0] for d in desc if d[0] not in TIMING | PATHS]


def same_table(new, old, table):
    """None when both lack it, else whether its rows are equal on the columns both write."""
    a, b = _columns(new, table), _columns(old, table)
    if a is None and b is None:
        return None
    if a is None or b is None:
        return False
    cols = ", ".join(f'"{c}"' for c in a if c in b)
    con = duckdb.connect()
    con.execute("set preserve_insertion_order = false")
    con.execute("set memory_limit = '4GB'")          # (it spills beyond)
    con.execute("set enable_progress_bar = false")
    rows = f"select {cols} from read_parquet(?, union_by_name = true)"
    files = [_files(new, table), _files(old, table)]
    counts = con.execute(f"select (select count(*) from ({rows})), (select count(*) from ({rows}))", files).fetchone()
    if counts[0] != counts[1]:
        return False
    # equal counts: the multisets are equal when one holds every row of the other (EXCEPT
    # ALL: exact values, NaN equal to NaN and NULL to NULL), compared in DuckDB, which
    # spills, not in Python (a 5-clamp family's features are tens of millions of values)
    return con.execute(f"select count(*) from ({rows} except all {rows})", files).fetchone()[0] == 0


def _design(out):
    doc = json.loads((out / "design.json").read_text())
    return {k: v for k, v in doc.items() if k != "config"}


def _result(out):
    r = json.loads((out / "run.json").read_text())
    got = {k: r.get(k) for k in RESULT}
    d = dict(r.get("descent") or {})
    d.pop("seconds", None)
    d["levels"] = [{k: v for k, v in lvl.items() if k not in TIMING} for lvl in d.get("levels", [])]
    got["descent"] = d
    return got


def _rc(out):
    path = Path(f"{out}.rc")
    return int(path.read_text()) if path.exists() else None


def compare(new, old):
    checks = {"exit status": _rc(new) == _rc(old), "report.html": (new / "report.html").exists(),
              "design.json": _design(new) == _design(old), "run.json": _result(new) == _result(old)}
    for table in TABLES:
        same = same_table(new, old, table)
        if same is not None:
            checks[table] = same
    return checks


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref-commit", help="make the reference runs with this commit (a git worktree)")
    ap.add_argument("--ref", help="a folder of reference run folders, one per family name (made when missing)")
    ap.add_argument("--keep", help="where --ref-commit's runs go (default: a temp folder)")
    ap.add_argument("--out", help="where this tree's runs go (default: a temp folder)")
    ap.add_argument("families", nargs="+", help="name=parts_dir:config[:key=value,...]")
    a = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="unchanged-"))
    ref = Path(a.ref or a.keep or tmp / "ref")
    new_root = Path(a.out or tmp / "new")
    tree = None
    if a.ref_commit:
        tree = tmp / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), a.ref_commit], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        (tree / ".venv").symlink_to(ROOT / ".venv")
        subprocess.run([str(ROOT / ".venv/bin/python"), "-m", "pipeline", "example", "examples/plates"], cwd=tree,
                       check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    same = True
    ref.mkdir(parents=True, exist_ok=True)
    new_root.mkdir(parents=True, exist_ok=True)
    try:
        for item in a.families:
            name, rest = item.split("=", 1)
            fields = rest.split(":")
            parts, config = fields[0], fields[1]
            overrides = fields[2].split(",") if len(fields) > 2 and fields[2] else []
            if not (ref / name / "run.json").exists():
                if tree is None:
                    raise SystemExit(f"{ref / name}: no reference run; give --ref-commit")
                run_family(tree, parts, config, overrides, ref / name, old=True)
            run_family(ROOT, parts, config, overrides, new_root / name)
            checks = compare(new_root / name, ref / name)
            same &= all(checks.values())
            bad = [k for k, v in checks.items() if not v]
            print(f"{name}: {len(checks)} outputs compared, " + ("all identical" if not bad else
                                                                  f"DIFFERENT: {', '.join(bad)}"), flush=True)
    finally:
        if tree is not None:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=False)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

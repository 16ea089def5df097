"""Nightly batch: design a gripper for every family folder under ROOT.

    .venv/bin/python jobs/nightly.py ROOT [--out OUT] [--config FILE] [--set k=v ...]
    make nightly ROOT=dir [OUT=dir]

A family is a sub-folder of ROOT holding part files; its results go to OUT/<family>
(default OUT: runs/nightly). Each family's run reuses what is still valid in its run
folder: an unchanged family (same part contents and names, same config) is read back
in seconds; a new or changed part recomputes what depends on it (its mesh and band,
then the window, the candidates, the join and the cover, which depend on every part),
while CAD meshes of unchanged parts are read from the cache. A family that fails is
recorded with its error and the others still run. Writes OUT/nightly.parquet and
OUT/nightly.json (one row per family: parts, status, grasps, common, how far the search
went below the window, seconds, error)
and exits 1 if any family failed, else 0.
"""
import argparse
import json
import sys
import time
import traceback
from pathlib import Path

ROOT_DIR = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT_DIR))

from pipeline import config, parts, run, store  # noqa: E402
from pipeline.errors import InputError, VerificationError  # noqa: E402


def families(root):
    """Sub-folders of ``root`` that hold at least one part file, sorted by name."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: families folder not found")
    return sorted(d for d in root.iterdir() if d.is_dir() and not d.name.startswith(".")
                  and any(f.suffix.lower() in parts.PART_SUFFIXES for f in d.iterdir() if f.is_file()))


def search_depth(d):
    """How far the search went: ``window`` (the window held the answer), ``window only``
    (the descent is off), or ``descent: <why it stopped>, N levels, down to Q = x``."""
    if not d.get("enabled", True) or d.get("skipped"):
        return "window only"
    if not d.get("ran"):
        return "window"
    return f"descent: {d['stopped']}, {len(d['levels'])} levels, down to Q = {d['lowest_q']:.4g}"


def run_family(folder, out, cfg, log):
    t = time.perf_counter()
    row = {"family": folder.name, "parts": 0, "clamps": cfg["candidates"]["clamps"], "status": "failed", "grasps": 0,
           "common": False,
           "search": None, "seconds": 0.0, "error": None, "out": str(out)}
    try:
        row["parts"] = len(parts.discover(folder))
        result = run.run(folder, out, cfg, log=lambda m: log(f"{folder.name}: {m}"))
        row["grasps"] = result["grasps"]
        row["common"] = bool(result["common"])
        row["search"] = search_depth(result.get("descent") or {})
        if result.get("unchanged"):
            row["status"] = "unchanged"
        elif result["grasps"]:
            row["status"] = "designed"
        else:
            row["status"] = "no design"
            row["error"] = "no set of grasps serves every part: " + ", ".join(result["uncovered"])
    except (InputError, VerificationError) as e:
        row["error"] = str(e)
    except Exception as e:  # one family's bug must not stop the others
        row["error"] = f"{type(e).__name__}: {e}"
        log(traceback.format_exc())
    row["seconds"] = round(time.perf_counter() - t, 3)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root")
    ap.add_argument("--out", default=str(ROOT_DIR / "runs" / "nightly"))
    ap.add_argument("--config", default=str(ROOT_DIR / "configs" / "default.toml"))
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)

    def log(msg):
        if not args.quiet:
            print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)

    try:
        cfg = config.load(args.config, args.overrides)
        found = families(args.root)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for folder in found:
        rows.append(run_family(folder, out / store.part_dir(folder.name)[5:], cfg, log))
        r = rows[-1]
        print(f"{r['family']}: {r['status']}, {r['parts']} parts, {r['grasps']} grasps of {r['clamps']} clamps, "
              + (f"{r['search']}, " if r["search"] else "")
              + f"{r['seconds']:.1f} s" + (f" ({r['error']})" if r["error"] else ""), flush=True)
    table = {k: [r[k] for r in rows] for k in ("family", "parts", "clamps", "status", "grasps", "common", "search",
                                               "seconds", "error", "out")}
    import pyarrow as pa

    store.write_table(pa.table(table, schema=pa.schema([
        ("family", pa.string()), ("parts", pa.int64()), ("clamps", pa.int64()), ("status", pa.string()),
        ("grasps", pa.int64()),
        ("common", pa.bool_()), ("search", pa.string()), ("seconds", pa.float64()), ("error", pa.string()), ("out", pa.string())])),
        out / "nightly.parquet")
    store.write_text(json.dumps(rows, indent=2), out / "nightly.json")
    failed = [r["family"] for r in rows if r["status"] == "failed"]
    print(f"nightly: {len(rows)} families, {len(failed)} failed" + (f": {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

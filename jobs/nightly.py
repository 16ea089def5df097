"""Nightly batch: design a gripper for every family folder under ROOT.

    .venv/bin/python jobs/nightly.py ROOT [--out OUT] [--config FILE] [--set k=v ...] [--ray ADDRESS]
    make nightly ROOT=dir [OUT=dir] [ARGS="--ray ADDRESS"]

A family is a sub-folder of ROOT holding part files; its results go to OUT/<family>
(default OUT: runs/nightly). Each family's run reuses what is still valid in its run
folder: an unchanged family (same part contents and names, same config) is read back
in seconds; a new or changed part recomputes what depends on it (its mesh and band,
then the window, the candidates, the join and the cover, which depend on every part),
while CAD meshes of unchanged parts are read from the cache. A family that fails is
recorded with its error and the others still run. Writes OUT/nightly.parquet and
OUT/nightly.json (one row per family: parts, status, grasps, common, how far the search
went below the window, seconds, error)
and exits 1 if any family failed, else 0; 2 for bad arguments or a Ray cluster that
cannot be reached (nothing is written).

With --ray ADDRESS (HOST:PORT of a Ray head, or auto) every family is a Ray task that
takes a whole node, as many at once as the cluster has nodes; OUT must be on a path
every node sees (pipeline.batch).
"""
import argparse
import sys
import time
from pathlib import Path

ROOT_DIR = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT_DIR))

from pipeline import config  # noqa: E402
from pipeline.batch import families, run_families, search_depth, write_summary  # noqa: E402,F401
from pipeline.errors import InputError  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root")
    ap.add_argument("--out", default=str(ROOT_DIR / "runs" / "nightly"))
    ap.add_argument("--config", default=str(ROOT_DIR / "configs" / "default.toml"))
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--ray", metavar="ADDRESS", default=None,
                    help="run every family as a task on the Ray cluster at ADDRESS (HOST:PORT or auto)")
    args = ap.parse_args(argv)

    def log(msg):
        if not args.quiet:
            print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)

    cluster = None
    try:
        cfg = config.load(args.config, args.overrides)
        found = families(args.root)
        if args.ray:
            from pipeline import cluster as ray_cluster      # Ray is imported only with --ray
            cluster = ray_cluster.Cluster(args.ray, quiet=args.quiet)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    try:
        for r in run_families(found, out, cfg, log, cluster):
            rows.append(r)
            print(f"{r['family']}: {r['status']}, {r['parts']} parts, {r['grasps']} grasps of {r['clamps']} clamps, "
                  + (f"{r['search']}, " if r["search"] else "")
                  + f"{r['seconds']:.1f} s" + (f" ({r['error']})" if r["error"] else ""), flush=True)
    finally:
        if cluster is not None:
            ray_cluster.shutdown()
    rows = write_summary(rows, out)
    failed = [r["family"] for r in rows if r["status"] == "failed"]
    print(f"nightly: {len(rows)} families, {len(failed)} failed" + (f": {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""Command line: ``python -m pipeline run DIR [--config FILE] [--out DIR] [--set k=v ...]``,
``python -m pipeline sql RUN`` (read-only SQL over a run), ``python -m pipeline example DIR``.

Exit status: 0 a verified design with one grasp common to all parts; 2 bad input (one
line naming the file and the problem; also a run folder another run holds); 3 the run
completed but no one grasp serves every part (the design is then the minimum cover, or
nothing when some part has no grasp; with the descent on, none down to its floor or
budget); 4 a design failed its verification; 5 an output could not be written (disk
full, permissions); 6 DuckDB's memory limit; 7 (``--ray``) a Ray worker died on every
try of a task. A Ray cluster that cannot be reached is bad input (2), before anything
is written.
"""
import argparse
import sys
import time
from pathlib import Path

from .errors import InputError, MemoryLimitError, VerificationError, WorkerLostError


def _parser():
    p = argparse.ArgumentParser(prog="python -m pipeline", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="design a common gripper for a folder of part meshes")
    r.add_argument("parts", help="folder of parts (STL, OBJ, PLY, OFF, STEP, IGES)")
    r.add_argument("--config", default=None, help="TOML config (default: built-in defaults)")
    r.add_argument("--out", default=None, help="run folder (default: runs/<parts folder name>)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set quality.measure=trace (repeatable)")
    r.add_argument("--quiet", action="store_true", help="print only the result")
    r.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run each part's stages and the join on the Ray cluster at ADDRESS (its head's "
                        "HOST:PORT, or auto); the run folder must be on a path every node sees")
    e = sub.add_parser("example", help="write the built-in example family of parts")
    e.add_argument("folder")
    q = sub.add_parser("sql", help="read-only SQL over a run folder (stdin script or a prompt)")
    q.add_argument("run", help="a run folder (the --out of a run)")
    return p


def describe(result, out):
    lines = []
    if result["grasps"] == 0:
        lines.append("NO DESIGN: no set of grasps serves every part.")
        if result["uncovered"]:
            lines.append(f"  parts no grasp serves: {', '.join(result['uncovered'])}")
    elif result["common"]:
        n = result["grasps_common_to_all"]
        if result.get("matches_searched") == "contenders":
            how = (f"{n:,} distinct grasps serve all among those that could be the best (matches.mode = cover; "
                   "--set matches.mode=full counts every one)")
        else:
            how = f"{n:,} distinct grasps serve all"
        lines.append(f"common grasp for all {len(result['parts'])} parts ({how}; the best is the design)")
    else:
        lines.append(f"no common grasp; minimum cover: {result['grasps']} grasps")
    d = result.get("descent") or {}
    if d.get("ran"):
        from . import descent
        lines.append(f"  descent below the window: {len(d['levels'])} levels led by {d['leader']}, down to "
                     f"Q = {d['lowest_q']:.4g}; {descent.verdict(d)}")
    w = result["window"]
    lines.append(f"  window Q_min = {w['q_min']:.4f}, Q_max = {w['q_max']:.4f}; "
                 f"candidates {sum(result['candidates'].values()):,}; "
                 f"{result['verified_placements']} placements verified")
    s = result["seconds"]
    lines.append("  seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in s.items())
                 + f"; peak RSS {result['peak_rss_gib']:.2f} GiB")
    lines.append(f"  design: {out / 'design.json'}")
    return "\n".join(lines)


def main(argv=None):
    args = _parser().parse_args(argv)
    if args.command == "example":
        from . import examples
        for path in examples.write_family(args.folder):
            print(path)
        return 0
    if args.command == "sql":
        from . import session
        try:
            return session.main(args.run)
        except InputError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    from . import config, run
    from .progress import TerminalLog
    log = (lambda *a, **k: None) if args.quiet else TerminalLog() if sys.stderr.isatty() else (
        lambda msg: print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True))
    cluster = None
    try:
        cfg = config.load(args.config, args.overrides)
        out = Path(args.out) if args.out else Path("runs") / Path(args.parts).resolve().name
        if args.ray:
            from . import cluster as ray_cluster      # Ray is imported only with --ray
            cluster = ray_cluster.Cluster(args.ray, quiet=args.quiet)
        result = run.run(args.parts, out, cfg, log=log, cluster=cluster)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except WorkerLostError as e:
        print(f"error: {e}; the stages already complete are kept and a rerun continues from them", file=sys.stderr)
        return 7
    except VerificationError as e:
        print(f"verification failed: {e}", file=sys.stderr)
        return 4
    except MemoryLimitError as e:
        print(f"error: {e}", file=sys.stderr)
        return 6
    except OSError as e:   # disk full, a folder made read-only mid-run: finished stages stay
        where = e.filename or args.out or "the run folder"
        print(f"error: cannot write {where}: {e.strerror or e}; the stages already complete "
              "are kept and a rerun continues from them", file=sys.stderr)
        return 5
    finally:
        if cluster is not None:
            ray_cluster.shutdown()
    print(describe(result, out))
    return 0 if result["common"] else 3

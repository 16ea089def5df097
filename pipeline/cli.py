"""Command line: ``smcog run PARTS``, ``smcog sql RUN``, ``smcog nightly ROOT``,
``smcog example DIR`` (also ``python -m pipeline ...``); ``smcog --help`` lists them.
:data:`EXIT` is the exit status of a run, the one copy: the help prints it and the
README's table is :func:`exit_table`'s (a test checks it).
"""
import argparse
import sys
from pathlib import Path

from . import __version__
from .core.errors import InputError, MemoryLimitError, VerificationError, WorkerLostError, one_line

EXIT = (
    (0, "a verified design with one grasp common to all parts"),
    (2, "bad input: one line naming the file and the problem; also a run folder another run holds "
        "(a lock, `<run>/.lock`) and a Ray cluster that cannot be reached (nothing is written)"),
    (3, "the run completed but no one grasp serves every part: the design is then the verified minimum "
        "cover, several grippers, or nothing when a part has no grasp (with the descent on: none down to "
        "its floor or its budget, which the log and `run.json` say); with `candidates.clamps = auto`, also "
        "no number of clamps whose design meets the targets (one line naming the part that fails, the best "
        "n and its sag)"),
    (4, "a design failed its verification"),
    (5, "an output could not be written (disk full, permissions); finished stages are kept"),
    (6, "the join needed more than its memory limit `matches.memory_gib`, or its lists were estimated before "
        "it ran at more than 4 times that (one line naming the stage, the estimate, the limit and the key); "
        "finished stages are kept"),
    (7, "(with `--ray`) a Ray worker died on each of the 3 tries of a task; finished stages are kept"),
)
NIGHTLY_EXIT = (
    (0, "every family ran (designed, no design or unchanged)"),
    (1, "a family failed (its row says why; the others ran)"),
    (2, "bad arguments, a missing root or a Ray cluster that cannot be reached (nothing is written)"),
)


def exit_table(codes):
    """Exit codes as a Markdown table (the README's table must be this; tests/test_package.py)."""
    return "\n".join(["| exit | meaning |", "|---|---|"] + [f"| {c} | {m} |" for c, m in codes])


def _epilog(codes):
    return "exit status:\n" + "\n".join(f"  {c}  {m.replace('`', '')}" for c, m in codes)


def parser():
    p = argparse.ArgumentParser(prog="smcog", description="Design one gripper (n sheet-metal clamps) for a family "
                                "of sheet-metal parts (SM-COG).", epilog=_epilog(EXIT),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"smcog {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", help="design a common gripper for a folder of parts", epilog=_epilog(EXIT),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("parts", help="folder of parts (STL, OBJ, PLY, OFF, STEP, IGES)")
    r.add_argument("--config", default=None, help="TOML config (default: built-in defaults, configs/default.toml)")
    r.add_argument("--out", default=None, help="run folder (default: runs/<parts folder name>)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set quality.measure=trace (repeatable; docs/config.md)")
    r.add_argument("--quiet", action="store_true", help="print only the result")
    r.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run each part's stages and the join on the Ray cluster at ADDRESS (its head's "
                        "HOST:PORT, or auto); the run folder must be on a path every node sees")
    q = sub.add_parser("sql", help="read-only SQL over a run folder (a script on stdin, or a prompt)")
    q.add_argument("run", help="a run folder (the --out of a run)")
    n = sub.add_parser("nightly", help="design a gripper for every family folder under ROOT, incrementally",
                       epilog=_epilog(NIGHTLY_EXIT), formatter_class=argparse.RawDescriptionHelpFormatter)
    n.add_argument("root", help="folder of families (each a sub-folder of part files)")
    n.add_argument("--out", default=str(Path("runs") / "nightly"), help="where each family's run folder and "
                   "the summary nightly.parquet go (default: runs/nightly)")
    n.add_argument("--config", default=None, help="TOML config (default: built-in defaults, configs/default.toml)")
    n.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (repeatable)")
    n.add_argument("--quiet", action="store_true", help="print only the families' rows")
    n.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run every family as a task on the Ray cluster at ADDRESS (HOST:PORT or auto)")
    e = sub.add_parser("example", help="write the built-in example family of parts into a folder")
    e.add_argument("folder")
    return p


def describe(result, out):
    """The lines a run prints when it ends: the result, the search, the window, the seconds."""
    lines = []
    if result["grasps"] == 0:
        lines.append("NO DESIGN: no set of grasps serves every part.")
        if result["uncovered"]:
            lines.append(f"  parts no grasp serves: {', '.join(result['uncovered'])}")
    elif result["common"]:
        n = result["grasps_common_to_all"]
        if result.get("matches_searched") == "contenders":
            how = (f"{n:,} distinct grasps serve all among those that could be the best (matches.mode = bounded; "
                   "--set matches.mode=full counts every one)")
        else:
            how = f"{n:,} distinct grasps serve all"
        lines.append(f"common grasp for all {len(result['parts'])} parts ({how}; the best is the design)")
    else:
        lines.append(f"no common grasp; minimum cover: {result['grasps']} grasps")
    d = result.get("descent") or {}
    if d.get("ran"):
        from .join import descent
        lines.append(f"  descent below the window: {len(d['levels'])} levels led by {d['leader']}, down to "
                     f"Q = {d['lowest_q']:.4g}; {descent.verdict(d)}")
    search = result.get("clamps_search")
    if search:
        from .clamps_search import summary
        for r in search["tried"]:
            lines.append(f"  clamps search: {summary(r)}" + (" <- the design" if r["clamps"] == search["chosen"] else ""))
    w = result["window"]
    lines.append(f"  window Q_min = {w['q_min']:.4f}, Q_max = {w['q_max']:.4f}; "
                 f"candidates {sum(result['candidates'].values()):,}; "
                 f"{result['verified_placements']} placements verified")
    s = result["seconds"]
    lines.append("  seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in s.items())
                 + f"; peak RSS {result['peak_rss_gib']:.2f} GiB")
    lines.append(f"  design: {out / 'design.json'}")
    return "\n".join(lines)


def _error(message):
    """The one line on stderr that ends a failed run: characters a terminal would not show
    as themselves (a part file named with a newline) escaped (:func:`errors.one_line`)."""
    print(one_line(message), file=sys.stderr)


def _log(quiet):
    from .core.progress import StderrLog, TerminalLog

    return StderrLog(quiet=True) if quiet else TerminalLog() if sys.stderr.isatty() else StderrLog()


def _cluster(address, quiet):
    """A :class:`pipeline.cluster.Cluster` at ``address``, or None (Ray is imported only with --ray)."""
    if not address:
        return None
    from . import cluster

    return cluster.Cluster(address, quiet=quiet)


def _run(args):
    from . import run
    from .core import config

    cluster = None
    try:
        cfg = config.load(args.config, args.overrides)
        out = Path(args.out) if args.out else Path("runs") / Path(args.parts).resolve().name
        cluster = _cluster(args.ray, args.quiet)
        result = run.run(args.parts, out, cfg, log=_log(args.quiet), cluster=cluster)
    except InputError as e:
        _error(f"error: {e}")
        return 2
    except WorkerLostError as e:
        _error(f"error: {e}; the stages already complete are kept and a rerun continues from them")
        return 7
    except VerificationError as e:
        _error(f"verification failed: {e}")
        return 4
    except MemoryLimitError as e:
        _error(f"error: {e}")
        return 6
    except OSError as e:   # disk full, a folder made read-only mid-run: finished stages stay
        where = e.filename or args.out or "the run folder"
        _error(f"error: cannot write {where}: {e.strerror or e}; the stages already complete "
               "are kept and a rerun continues from them")
        return 5
    finally:
        if cluster is not None:
            cluster.close()
    print(describe(result, out))
    search = result.get("clamps_search")
    if search and not search["met"]:
        best = next(r for r in search["tried"] if r["clamps"] == search["chosen"])
        sag = "no sag" if best["largest_sag_mm"] is None else f"largest sag {best['largest_sag_mm']:.3g} mm"
        _error(f"clamps search: no n from 3 to {search['max_clamps']} meets the targets; the best is n = "
               f"{best['clamps']} ({sag}): {best['reason']}")
        return 3
    return 0 if result["common"] else 3


def _nightly(args):
    from . import batch
    from .core import config

    log = _log(args.quiet)
    cluster = None
    try:
        cfg = config.load(args.config, args.overrides)
        found = batch.families(args.root)
        cluster = _cluster(args.ray, args.quiet)
    except InputError as e:
        _error(f"error: {e}")
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    try:
        for r in batch.run_families(found, out, cfg, log, cluster):
            rows.append(r)
            print(batch.describe(r), flush=True)
    finally:
        if cluster is not None:
            cluster.close()
    rows = batch.write_summary(rows, out)
    failed = [r["family"] for r in rows if r["status"] == "failed"]
    print(f"nightly: {len(rows)} families, {len(failed)} failed" + (f": {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


def main(argv=None):
    """The ``smcog`` command; returns the exit status."""
    args = parser().parse_args(argv)
    if args.command == "example":
        from .mesh import examples
        for path in examples.write_family(args.folder):
            print(path)
        return 0
    if args.command == "sql":
        from .output import session
        try:
            return session.main(args.run)
        except InputError as e:
            _error(f"error: {e}")
            return 2
    if args.command == "nightly":
        return _nightly(args)
    return _run(args)

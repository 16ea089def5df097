"""The clamps search (``candidates.clamps = "auto"``): the least number of clamps whose
design holds every part within the targets.

:func:`search` runs the whole pipeline once per n = 3, 4, ... up to
``candidates.max_clamps``, each into a run folder of its own, with ``cover.rank =
"targets"``: within an n the grasp that meets ``physics.max_sag_mm`` and
``physics.min_safety_factor`` on every part is chosen first, q after
(:mod:`pipeline.design.rank`). It stops at the first n whose design (a common grasp, or
the minimum cover) meets both targets on every placement (:func:`verdict`). Each n runs
in a child process that has ``candidates.clamps_seconds`` to finish: past it the child is
killed where it is (its run folder resumes on the next run, as any killed run does) and
the search ends there, since a larger n costs more. A rerun reads back every n whose
stages are unchanged (a looser target reruns only each n's cover, design and report).

The run folder ``out`` then reads as the chosen n's run, for every reader (the report,
``smcog sql``, ``open_run``): a generation of its own (:mod:`pipeline.core.generations`)
of hard links to the chosen run's files, with its own ``run.json`` (the chosen run's
summary plus ``clamps_search``) and ``report.html`` (with the table of what was tried).
When no n meets the targets it is the n that came closest (the least shortfall,
:func:`pipeline.design.physics.targets`) and ``clamps_search["met"]`` is false::

    out/clamps-<n>/             each n's run folder (the layout of pipeline.run)
    out/run.json                the chosen n's summary with clamps_search
    out/report.html             its report, with the clamps search table
    out/<every other entry>     the chosen n's
"""
import copy
import json
import math
import multiprocessing
import os
import queue
import signal
import threading
import time
import traceback
from pathlib import Path

from .core import generations, store
from .core.errors import InputError, MemoryLimitError, VerificationError, WorkerLostError
from .design import physics

ERRORS = {e.__name__: e for e in (InputError, MemoryLimitError, VerificationError, WorkerLostError)}


def folder(out, n):
    """The run folder of the search's n-clamp run."""
    return Path(out) / f"clamps-{n}"


def run_config(cfg, n):
    """The config of the search's n-clamp run: ``cfg`` with ``candidates.clamps = n`` and
    ``cover.rank = "targets"``."""
    if cfg["cover"]["rank"] not in ("q", "targets"):
        raise InputError(f"config cover.rank = {cfg['cover']['rank']!r}: candidates.clamps = auto chooses each n's "
                         "grasp by the targets (cover.rank = \"targets\"); drop cover.rank or give candidates.clamps "
                         "a number")
    out = copy.deepcopy(cfg)
    out["candidates"]["clamps"], out["cover"]["rank"] = n, "targets"
    return out


def _row(n, **fields):
    """A row of the search for the n-clamp run: ``fields`` over the values of one with no design."""
    return {"clamps": n, "out": folder(".", n).name, "grippers": None, "common": None, "worst_q": None,
            "least_epsilon": None, "largest_sag_mm": None, "sag_part": None, "least_safety_factor": None,
            "safety_part": None, "shortfall": math.inf, "unchanged": False, **fields}


def verdict(n, result, doc, cfg):
    """The search's row for the n-clamp run: its design against the targets.

    ``status``: ``met``, ``rejected`` (a target missed: ``reason`` names the part, the
    value and the key), or ``no design`` (a part no grasp serves)."""
    row = _row(n, grippers=len(doc["grasps"]), common=bool(result["common"]),
               seconds=float(result["seconds"]["total"]), unchanged=bool(result.get("unchanged")))
    if not doc["grasps"]:
        return dict(row, status="no design", reason="no set of grasps serves every part (" +
                    ", ".join(result["uncovered"]) + ")")
    several = len(doc["grasps"]) > 1
    placements = {(f"{name} (grasp {gi})" if several else name): pl
                  for gi, g in enumerate(doc["grasps"]) for name, pl in g["placements"].items()}
    t = physics.targets(placements, cfg)
    row.update({k: t[k] for k in ("largest_sag_mm", "sag_part", "least_safety_factor", "safety_part", "shortfall")},
               worst_q=min(float(g["worst_q"]) for g in doc["grasps"]),
               least_epsilon=min(float(pl["epsilon"]) for pl in placements.values()))
    return dict(row, status="met" if t["met"] else "rejected", reason=t["reason"])


def stopped(n, budget):
    """The search's row for an n-clamp run killed at its time limit."""
    return _row(n, status="stopped", seconds=float(budget),
                reason=f"not finished in candidates.clamps_seconds = {budget:g} s (stopped where it was: a rerun "
                       "resumes it; raise the key to let it finish)")


def summary(row):
    """One row as a line: ``n = 4 rejected: <why>``, or with its largest sag and least safety factor."""
    return f"n = {row['clamps']} {row['status']}" + (
        f": {row['reason']}" if row["reason"] else
        f" (largest sag {row['largest_sag_mm']:.3g} mm, least safety factor {row['least_safety_factor']:.3g})")


def chosen_row(rows):
    """The row whose design the run folder shows: the first that meets the targets, else the
    least shortfall among those with a design (ties: fewer clamps), else the first that ran."""
    met = [r for r in rows if r["status"] == "met"]
    if met:
        return met[0]
    designed = [r for r in rows if r["status"] == "rejected"]
    if designed:
        return min(designed, key=lambda r: (r["shortfall"], r["clamps"]))
    done = [r for r in rows if r["status"] != "stopped"]
    return done[0] if done else None


def search(parts_dir, out, cfg, log, run_one, cluster=None):
    """Run the clamps search into run folder ``out`` (the caller holds its lock); return the
    chosen run's summary with ``clamps_search``. ``run_one`` is :func:`pipeline.run.run`,
    which each n's child process calls (passed in, so that this module needs no import of
    the stage table that imports it).

    Raises
    ------
    InputError
        Bad input (from the first run), or no n finished in its time.
    """
    out = Path(out)
    ph, c = cfg["physics"], cfg["candidates"]
    budget, top = float(c["clamps_seconds"]), int(c["max_clamps"])
    rows, results, t0 = [], {}, time.perf_counter()
    log(f"clamps search: n = 3 to {top}, targets: sag <= {ph['max_sag_mm']:g} mm (physics.max_sag_mm), safety "
        f"factor >= {ph['min_safety_factor']:g} (physics.min_safety_factor)")
    for n in range(3, top + 1):
        cfg_n = run_config(cfg, n)
        result = _run_child(run_one, parts_dir, folder(out, n), cfg_n, budget, log, cluster, n)
        if result is None:
            rows.append(stopped(n, budget))
            log(f"clamps search: {summary(rows[-1])}")
            break
        doc = json.loads((folder(out, n) / "design.json").read_text())
        rows.append(verdict(n, result, doc, cfg))
        results[n] = result
        log(f"clamps search: {summary(rows[-1])}")
        if rows[-1]["status"] == "met":
            break
    best = chosen_row(rows)
    if best is None:
        raise InputError(f"{parts_dir}: the clamps search finished no run: n = 3 took more than "
                         f"candidates.clamps_seconds = {budget:g} s; raise it (a rerun resumes the run)")
    record = {"targets": {"max_sag_mm": float(ph["max_sag_mm"]), "min_safety_factor": float(ph["min_safety_factor"])},
              "max_clamps": top, "clamps_seconds": budget, "met": best["status"] == "met", "chosen": best["clamps"],
              "tried": rows, "seconds": time.perf_counter() - t0}
    result = dict(results[best["clamps"]], clamps_search=record)
    unchanged = all(r["unchanged"] for r in rows) and _published(out) == _digest(record)
    if not unchanged:
        _publish(parts_dir, out, folder(out, best["clamps"]), result, cfg)
    result["unchanged"] = unchanged
    return result


def _digest(record):
    """What makes two searches' records the same for a reader (all but the seconds)."""
    return json.dumps({k: v for k, v in record.items() if k != "seconds"} | {
        "tried": [{k: v for k, v in r.items() if k not in ("seconds", "unchanged")} for r in record["tried"]]},
        sort_keys=True, default=str)


def _published(out):
    """The digest of the search the run folder shows now, or None."""
    now = generations.current(out)
    if now is None or not (now / "run.json").exists():
        return None
    record = json.loads((now / "run.json").read_text()).get("clamps_search")
    return _digest(record) if record else None


def _publish(parts_dir, out, sub, result, cfg):
    """Make run folder ``out`` show run folder ``sub``'s current generation, with ``result``
    as its ``run.json`` and its report redrawn with the clamps search table."""
    from .mesh import parts
    from .output import report

    src = generations.current(sub)
    doc = json.loads((src / "design.json").read_text())
    sub_cfg = doc["config"]

    def write(gen):
        store.write_text(json.dumps(result, indent=2), gen / "run.json")
        loaded = [parts.load(f, sub_cfg, gen / "meshes") for f in parts.discover(parts_dir)]
        report.write(gen, loaded, result, doc, draw=sub_cfg["report"]["figures"], reuse=True)

    generations.publish(out, src, write)


# --- one n in a child process ----------------------------------------------------------------

def _orphaned(parent):
    """End this child's process group once its parent is gone (killed: nobody waits for it)."""
    while os.getppid() == parent:
        time.sleep(1.0)
    os.killpg(0, signal.SIGKILL)


def _child(run_one, parts_dir, out, cfg, connect, messages, parent):
    """The child's side: ``run_one`` of one n (on the cluster ``connect()`` gives, when
    given), its log lines and its end sent on ``messages``; it ends when its parent (pid
    ``parent``) does."""
    os.setsid()               # its own process group: the parent kills ccx solves with it
    threading.Thread(target=_orphaned, args=(parent,), daemon=True).start()
    cluster = None
    try:
        cluster = connect() if connect is not None else None
        result = run_one(parts_dir, out, cfg, log=lambda m: messages.put(("log", m)), cluster=cluster)
        messages.put(("done", result))
    except tuple(ERRORS.values()) as e:
        messages.put(("error", (type(e).__name__, str(e))))
    except OSError as e:
        messages.put(("oserror", (e.errno, e.strerror or str(e), e.filename)))
    except BaseException as e:   # a bug: the parent raises it with the child's traceback
        messages.put(("bug", f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))
    finally:
        if cluster is not None:
            cluster.close()


def _kill(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()
    proc.join()


def _run_child(run_one, parts_dir, sub, cfg, budget, log, cluster, n):
    """Run ``cfg`` into run folder ``sub`` in a child process; its summary, or None when it
    did not finish in ``budget`` seconds (it is killed; the run folder resumes later). With
    ``cluster`` the child connects to the same cluster (``cluster.reconnect``)."""
    ctx = multiprocessing.get_context("spawn")
    messages = ctx.Queue()
    connect = cluster.reconnect if cluster is not None else None
    proc = ctx.Process(target=_child, args=(run_one, str(parts_dir), str(sub), cfg, connect, messages, os.getpid()),
                       name=f"clamps-{n}")
    proc.start()
    deadline = time.monotonic() + budget
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                _kill(proc)
                return None
            try:
                kind, payload = messages.get(timeout=min(left, 1.0))
            except queue.Empty:
                if not proc.is_alive() and messages.empty():
                    raise RuntimeError(f"clamps search: the {n}-clamp run's process ended without a result "
                                       f"(exit status {proc.exitcode}); {sub} keeps what it finished")
                continue
            if kind == "log":
                log(f"clamps {n}: {payload}")
                continue
            proc.join()
            if kind == "done":
                return payload
            if kind == "error":
                raise ERRORS[payload[0]](payload[1])
            if kind == "oserror":
                raise OSError(payload[0], payload[1], payload[2])
            raise RuntimeError(f"the {n}-clamp run failed: {payload}")
    except BaseException:
        if proc.is_alive():
            _kill(proc)
        raise

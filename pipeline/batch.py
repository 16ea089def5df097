"""The nightly batch (``smcog nightly ROOT``, ``make nightly``): a design for every family
folder of a root.

A family is a sub-folder holding part files; :func:`run_family` runs it into its own run
folder and returns its summary row, whatever happens (a failure is a row with its error,
and the other families still run). :func:`run_families` runs them one after another, or
with a :class:`pipeline.cluster.Cluster` as one Ray task each (each takes a whole node:
as many at once as the cluster has nodes), and yields the rows as they finish; :func:`write_summary` writes the
table ``nightly.parquet`` (and ``nightly.json``).
"""
import json
import time
import traceback
from pathlib import Path

from . import run
from .core import config, store
from .core.errors import InputError, VerificationError
from .core.progress import StderrLog
from .mesh import parts

COLUMNS = (("family", "string"), ("parts", "int64"), ("clamps", "int64"), ("status", "string"),
           ("grasps", "int64"), ("common", "bool_"), ("search", "string"), ("seconds", "float64"),
           ("error", "string"), ("out", "string"))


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


def out_folder(out, folder):
    """A family's run folder under the batch's ``out``."""
    return Path(out) / store.part_dir(folder.name)[5:]


def _row(folder, out, cfg):
    clamps = cfg["candidates"]["clamps"]
    return {"family": folder.name, "parts": 0, "clamps": None if clamps == config.AUTO else clamps, "status": "failed",
            "grasps": 0, "common": False, "search": None, "seconds": 0.0, "error": None, "out": str(out)}


def run_family(folder, out, cfg, log):
    """Run one family into ``out``; its summary row (a failure is a row with its error)."""
    t = time.perf_counter()
    row = _row(folder, out, cfg)
    try:
        row["parts"] = len(parts.discover(folder))
        result = run.run(folder, out, cfg, log=lambda m: log(f"{folder.name}: {m}"))
        row["clamps"] = result["clamps"]          # the chosen n with candidates.clamps = auto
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


def run_families(found, out, cfg, log, cluster=None):
    """Yield every family's row as it finishes: here in order, or on ``cluster`` as Ray
    tasks (a family whose worker died on each of its tries is a failed row)."""
    if cluster is None:
        for folder in found:
            yield run_family(folder, out_folder(out, folder), cfg, log)
        return
    t0 = time.perf_counter()
    cpus = cluster.node_cpus        # a family takes a whole node, its threads every core
    refs = [cluster.submit(run_family, (folder, out_folder(out, folder), cfg, StderrLog(cluster.quiet)),
                           f"smcog family {folder.name}", cpus) for folder in found]
    for i, row, error in cluster.each(refs, "nightly: families"):
        if error is not None:
            row = _row(found[i], out_folder(out, found[i]), cfg)
            row["error"] = f"{type(error).__name__}: {error}"
            row["seconds"] = round(time.perf_counter() - t0, 3)
        yield row


def describe(r):
    """The line the nightly prints for a family (its summary row ``r``) as it finishes."""
    return (f"{r['family']}: {r['status']}, {r['parts']} parts, {r['grasps']} grasps of {r['clamps']} clamps, "
            + (f"{r['search']}, " if r["search"] else "")
            + f"{r['seconds']:.1f} s" + (f" ({r['error']})" if r["error"] else ""))


def write_summary(rows, out):
    """``out/nightly.parquet`` and ``out/nightly.json``: one row per family, by name."""
    import pyarrow as pa

    rows = sorted(rows, key=lambda r: r["family"])
    schema = pa.schema([(name, getattr(pa, kind)()) for name, kind in COLUMNS])
    store.write_table(pa.table({name: [r[name] for r in rows] for name, _ in COLUMNS}, schema=schema),
                      Path(out) / "nightly.parquet")
    store.write_text(json.dumps(rows, indent=2), Path(out) / "nightly.json")
    return rows

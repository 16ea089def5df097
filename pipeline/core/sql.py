"""Run the SQL files in ``sql/`` with DuckDB: inputs are registered as views by the
Python layer, values are bound as parameters, never formatted into the SQL text.

Each file but a macro file is one ``select`` and creates the table it is named after:
``sql/match/09_todo.sql`` creates table ``todo`` (:func:`materialise`; the number gives the
order the steps run in), ``sql/cover/02_cover.sql`` table ``cover``.
"""
import os
import re
from pathlib import Path

import duckdb

SQL_DIR = Path(__file__).resolve().parents[2] / "sql"
if not SQL_DIR.is_dir():        # an installed package carries its SQL beside it (pyproject.toml)
    SQL_DIR = Path(__file__).resolve().parents[1] / "sql"


def text(name):
    """The text of ``sql/<name>.sql`` (``name`` may name a sub-folder: ``match/01_members``)."""
    return (SQL_DIR / f"{name}.sql").read_text()


def table_of(name):
    """The table ``sql/<name>.sql`` creates: its file name less the step number
    (``match/09_todo`` -> ``todo``)."""
    return re.sub(r"^\d+_", "", name.rsplit("/", 1)[-1])


def script(con, name):
    """Execute every statement of ``sql/<name>.sql`` (macro definitions)."""
    for statement in text(name).split(";"):
        body = "\n".join(line for line in statement.splitlines() if not line.strip().startswith("--"))
        if body.strip():
            con.execute(body).fetchall()


def resident_gib():
    """What this process holds in memory now (its resident set), GiB; 0.0 where
    ``/proc/self/statm`` cannot be read."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, ValueError, IndexError):
        return 0.0
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**30


UNTRACKED = 0.1    # of the budget, kept from DuckDB's limit: what it allocates past its limit and
                   # the Arrow results the stage takes from it (40 plates: 0.2-0.45 GiB over a
                   # 3.76 GiB limit, peak RSS 4.04-4.20 GiB of matches.memory_gib = 4)


def duckdb_limit_gib(memory_gib, held_gib):
    """DuckDB's memory limit for a process that holds ``held_gib`` and may use
    ``memory_gib`` in all: the rest less :data:`UNTRACKED` of the budget, and at least a
    quarter of ``memory_gib`` (so a join still runs, and spills, in a process that already
    holds nearly all of it)."""
    return max(float(memory_gib) * (1 - UNTRACKED) - float(held_gib), float(memory_gib) / 4)


def connect(threads=None, memory_gib=None, spill_dir=None):
    """An in-memory DuckDB connection.

    Parameters
    ----------
    threads : int, optional
    memory_gib : float, optional
        The process's memory budget (``matches.memory_gib``): DuckDB's limit is what the
        process does not hold yet (:func:`duckdb_limit_gib`); past it, joins and sorts
        spill to ``spill_dir``.
    spill_dir : path, optional
        Where DuckDB spills (default: its own choice, ``.tmp`` in the working folder).
    """
    con = duckdb.connect()
    if threads:
        con.execute(f"set threads = {int(threads)}")
    con.execute("set preserve_insertion_order = false")
    if memory_gib:
        limit = duckdb_limit_gib(memory_gib, resident_gib())
        con.execute(f"set memory_limit = '{max(1, int(limit * 1024))}MiB'")
    if spill_dir:
        Path(spill_dir).mkdir(parents=True, exist_ok=True)
        con.execute("set temp_directory = $1", [str(spill_dir)])
    return con


FURTHER = (("further_dist", "double[]"), ("further_chirality", "tinyint[]"),
           ("further_polar", "double[]"), ("further_azimuth", "double[]"), ("further_height", "double[]"))


def view_parquet(con, name, paths):
    """Register Parquet files (a path, a glob or a list of paths) as view ``name`` (the
    paths are bound, not formatted)."""
    rel = con.read_parquet(paths, hive_partitioning=False)
    rel.create_view(name, replace=True)
    return rel


def view_features(con, paths):
    """The features table (Parquet files: a glob or a list) as view ``features``; a 3-clamp
    run's files have no further contacts, so the view gives them null list columns (see
    :mod:`pipeline.search.features`)."""
    rel = con.read_parquet(paths, hive_partitioning=False)
    missing = [f"cast(null as {kind}) as {col}" for col, kind in FURTHER if col not in rel.columns]
    if missing:
        rel = rel.project(", ".join(["*"] + missing))
    rel.create_view("features", replace=True)
    return rel


def materialise(con, name, params=None):
    """``create or replace temp table <table>`` from ``sql/<name>.sql``, the table the file
    is named after (:func:`table_of`); returns its row count."""
    table = table_of(name)
    con.execute(f'create or replace temp table "{table}" as ' + text(name), params or {}).fetchall()
    return con.execute(f'select count(*) from "{table}"').fetchall()[0][0]

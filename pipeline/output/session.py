"""Ad-hoc SQL over a run folder: a read-only DuckDB session with a view per table.

``smcog sql RUN`` (or ``make sql RUN=...``). Views: the tables of the Python API
(:data:`pipeline.output.api.TABLES`): ``parts``, ``boundary``, ``quality`` (the VBQM
histogram), ``windows`` (the window of each part), ``candidates``, ``features``,
``matches``, ``descent`` (the levels below the window), ``cover``, ``ranking`` (the grasps
``cover.rank`` compared), ``design``, ``deflection`` (the sag fields), each only when the
run wrote it. When standard input is a terminal it is an interactive prompt; otherwise it
runs the SQL it reads there and prints each result, so it can be scripted.

The session reads one generation of the run folder, the one current when it opened,
whatever a rerun writes meanwhile.

Read-only in two ways: only ``select``/``explain`` statements run (``create``,
``copy``, ``attach``, ``set``... are refused with a message), and DuckDB itself may read
only files inside the run folder and its configuration is locked.
"""
import sys
import weakref

import duckdb

from ..core import generations, store
from .api import TABLES

VIEWS = tuple(TABLES)     # the views of a complete run: the API's tables, by the same names
ALLOWED = {duckdb.StatementType.SELECT, duckdb.StatementType.EXPLAIN}


def connect(run_dir):
    """The session's connection and its views over the run folder's current generation,
    resolved once and held while the connection lives (a rerun that completes meanwhile
    does not change what it reads: :mod:`pipeline.core.generations`); raises
    :class:`InputError` when ``run_dir`` is no run."""
    snap = generations.snapshot(run_dir)
    try:
        run_dir = store.check_run(snap.path).resolve()
    except BaseException:
        snap.close()
        raise
    con = duckdb.connect()
    weakref.finalize(con, snap.close)
    found = []
    for name, (rel, _) in TABLES.items():
        files = store.table_files(run_dir, rel)
        if not files:
            continue
        # the view name is one of ours and the paths are bound, not formatted into SQL
        con.read_parquet(files, hive_partitioning=False).create_view(name)
        found.append(name)
    con.execute("set allowed_directories = $1", [[str(run_dir) + "/"]])
    con.execute("set enable_external_access = false")
    con.execute("set lock_configuration = true")
    return con, found


def execute(con, text, out=sys.stdout, max_rows=200):
    """Run the statements of ``text``; print each result. Returns the number refused."""
    try:
        statements = con.extract_statements(text)
    except duckdb.Error as e:
        print(f"error: {e}", file=out)
        return 1
    refused = 0
    for st in statements:
        if st.type not in ALLOWED:
            print(f"refused: the session is read-only ({st.type.name.lower()} statement): "
                  f"{st.query.strip()[:80]}", file=out)
            refused += 1
            continue
        try:
            res = con.execute(st.query)
            if res.description is None:
                continue
            columns = [d[0] for d in res.description]
            rows = res.fetchmany(max_rows + 1)
        except duckdb.Error as e:
            print(f"error: {e}", file=out)
            refused += 1
            continue
        print(_table(columns, rows[:max_rows]), file=out)
        if len(rows) > max_rows:
            print(f"({max_rows} rows shown; add a limit)", file=out)
    return refused


def _cell(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _table(columns, rows):
    cells = [[_cell(v) for v in r] for r in rows]
    width = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    line = "  ".join(c.ljust(w) for c, w in zip(columns, width))
    sep = "  ".join("-" * w for w in width)
    body = ["  ".join(v.ljust(w) for v, w in zip(r, width)) for r in cells]
    return "\n".join([line, sep] + body + [f"({len(rows)} rows)", ""])


def main(run_dir, stdin=sys.stdin, out=sys.stdout):
    """Entry point of ``smcog sql``; returns the exit status."""
    con, views = connect(run_dir)
    if not stdin.isatty():
        return 1 if execute(con, stdin.read(), out) else 0
    print(f"smcog SQL over {run_dir} (read-only). Views: {', '.join(views)}. "
          "End a statement with ';', quit with Ctrl-D.", file=out)
    buf = []
    while True:
        try:
            line = input("smcog> " if not buf else "   ...> ")
        except EOFError:
            print(file=out)
            return 0
        buf.append(line)
        if line.rstrip().endswith(";"):
            execute(con, "\n".join(buf), out)
            buf = []

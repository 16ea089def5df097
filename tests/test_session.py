"""The read-only SQL session over a real run: the example queries of docs/inspect.md,
scripting, refusals."""
import io
import subprocess

import pytest

from pipeline import run
from pipeline.output import session
from pipeline.core.errors import InputError

ROOT = run.Path(__file__).resolve().parent.parent


def inspect_queries():
    text = (ROOT / "docs" / "inspect.md").read_text()
    block = text.split("## Ad-hoc SQL", 1)[1].split("```sql", 1)[1].split("```", 1)[0]
    queries = []
    for q in block.split(";"):
        q = "\n".join(ln for ln in q.splitlines() if not ln.strip().startswith("--")).strip()
        if q:
            queries.append(q)
    return queries


def test_inspect_has_five_queries():
    assert len(inspect_queries()) >= 5


@pytest.mark.parametrize("k", range(5))
def test_inspect_query_runs(plates_run, k):
    con, views = session.connect(plates_run)
    assert set(views) == set(session.VIEWS)
    query = inspect_queries()[k]
    rows = con.execute(query).fetchall()
    assert rows, f"docs/inspect.md query {k + 1} returned nothing on the example run"
    if k == 4:   # the cover query: every row really covers the subset
        assert all({"plate_diagonal", "plate_frame"} <= set(r[-1]) for r in rows)


def test_scripted_session_prints_and_refuses(plates_run):
    out = io.StringIO()
    n = session.execute(*session.connect(plates_run)[:1], "select count(*) as n from candidates; "
                        "create table t as select 1; copy (select 1) to 'x.csv'; "
                        "select * from read_csv('/etc/passwd');", out)
    text = out.getvalue()
    assert n == 3
    assert "refused: the session is read-only (create" in text
    assert "refused: the session is read-only (copy" in text
    assert "Permission" in text
    assert not (plates_run / "x.csv").exists()


def test_make_sql_from_stdin(plates_run):
    proc = subprocess.run(["make", "--no-print-directory", "sql", f"RUN={plates_run}"], cwd=ROOT,
                          input="select part, candidates from windows order by part;",
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "plate_hole" in proc.stdout and "(3 rows)" in proc.stdout


def test_not_a_run_folder(tmp_path):
    with pytest.raises(InputError, match="not a run folder"):
        session.connect(tmp_path)

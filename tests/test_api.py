"""The polars API over a real run: the examples of docs/inspect.md, the same data as the
SQL views, clear errors for a folder that is no run or an incomplete one."""
import json
import shutil

import polars as pl
import pytest

from conftest import ROOT
from pipeline import open_run
from pipeline.core.errors import InputError


def _inspect_block():
    text = (ROOT / "docs" / "inspect.md").read_text()
    return text.split("## Python API (polars)", 1)[1].split("```python", 1)[1].split("```", 1)[0]


def test_the_inspect_examples_run_on_a_real_run(plates_run, capsys):
    scope = {"RUN": str(plates_run)}
    exec(_inspect_block(), scope)
    assert scope["best"].height == 10 and scope["best"]["q"].is_sorted(descending=True)
    assert scope["pairs"].height == 6                      # 3 parts, ordered pairs
    assert scope["physics"].height == 3 and (scope["physics"]["sag_mm"] > 0).all()
    assert "grasp(s)" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["candidates", "features", "matches", "cover", "design", "boundary"])
def test_frames_hold_the_same_rows_as_the_sql_views(plates_run, name):
    from pipeline.output import session

    con, _ = session.connect(plates_run)
    want = con.execute(f"select count(*) from {name}").fetchone()[0]
    got = getattr(open_run(plates_run), name).select(pl.len()).collect().item()
    assert got == want > 0
    parts = set(getattr(open_run(plates_run), name).select("part").unique().collect()["part"])
    assert parts == {r[0] for r in con.execute(f"select distinct part from {name}").fetchall()}


def test_summary_is_run_json(plates_run):
    assert open_run(plates_run).summary == json.loads((plates_run / "run.json").read_text())


def test_a_folder_that_is_no_run_is_refused(tmp_path):
    with pytest.raises(InputError, match="not a run folder"):
        open_run(tmp_path)


def test_an_incomplete_run_names_the_missing_stage(plates_run, tmp_path):
    part = tmp_path / "part"
    shutil.copytree(plates_run, part)
    (part / "matches.parquet").unlink()
    (part / "run.json").unlink()
    r = open_run(part)
    assert r.candidates.select(pl.len()).collect().item() > 0
    with pytest.raises(InputError, match="stage matches has not written matches.parquet"):
        r.matches
    with pytest.raises(InputError, match="stage report"):
        r.summary


def test_the_frames_are_read_only(plates_run):
    before = sorted(p.name for p in plates_run.rglob("*"))
    open_run(plates_run).design.collect()
    assert sorted(p.name for p in plates_run.rglob("*")) == before

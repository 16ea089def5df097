"""Generations of a run folder (pipeline.core.generations): a reader sees one whole run,
never a mix, whatever a rerun does meanwhile, and a killed rerun leaves the previous run
readable and resumes."""
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from pipeline import open_run, run
from pipeline.core import config, generations
from pipeline.core.errors import InputError
from pipeline.output import session

ROOT = Path(__file__).resolve().parent.parent
# the run folder is the subject, not the sag: the plate keeps the many reruns fast (the shell's
# runs are test_shell's, test_remesh's, test_real's and test_hostile's)
FAST = ["quality.beta=20000", "report.figures=false", "physics.sag_model=plate"]


def _cfg(*extra):
    return config.load(None, FAST + list(extra))


def _cli(family, out, *extra, env=None):
    args = [sys.executable, "-m", "pipeline", "run", str(family), "--out", str(out), "--quiet"]
    for kv in FAST + list(extra):
        args += ["--set", kv]
    return subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env or os.environ)


def _generations(out):
    return sorted(p.name for p in (out / generations.GENERATIONS).iterdir())


@pytest.fixture(scope="module")
def renamed_family(example_family, tmp_path_factory):
    """The example family under other part names: every table of its run differs in
    ``part`` from the example's, so a read that mixes the two runs shows."""
    folder = tmp_path_factory.mktemp("renamed") / "family"
    folder.mkdir()
    for f in sorted(example_family.iterdir()):
        shutil.copy(f, folder / f"other_{f.name}")
    return folder


@pytest.fixture(scope="module")
def one_run(example_family, tmp_path_factory):
    out = tmp_path_factory.mktemp("one_run") / "r"
    run.run(example_family, out, _cfg(), log=lambda m: None)
    return out


@pytest.fixture()
def done(one_run, tmp_path):
    """A run folder with one complete run of the example family: a copy of one run (its
    links are relative and its stage keys hold no paths), so each test changes its own."""
    out = tmp_path / "r"
    shutil.copytree(one_run, out, symlinks=True)
    return out


def test_a_run_is_one_generation_that_current_points_at(done):
    gen = generations.current(done)
    assert gen is not None and _generations(done) == [gen.name]
    assert os.readlink(done / generations.CURRENT) == f"{generations.GENERATIONS}/{gen.name}"
    assert not (done / generations.BUILDING).exists()
    # the usual paths still open, through current
    assert (done / "design.json").read_bytes() == (gen / "design.json").read_bytes()
    assert os.readlink(done / "design.json") == f"{generations.CURRENT}/design.json"


def test_a_rerun_keeps_the_unchanged_stages_as_links_and_one_generation(done, example_family):
    cand = done / "candidates"
    before = {p.name: p.stat().st_ino for p in cand.glob("*/data.parquet")}
    first = generations.current(done)
    run.run(example_family, done, _cfg("cover.rank=epsilon"), log=lambda m: None)
    assert generations.current(done) != first
    assert _generations(done) == [generations.current(done).name]     # the old one removed
    assert {p.name: p.stat().st_ino for p in cand.glob("*/data.parquet")} == before   # not recomputed


def test_a_reader_keeps_its_generation_through_a_rerun(done, example_family):
    with open_run(done) as r:
        seen = r.matches.collect()
        held = r.path
        run.run(example_family, done, _cfg("matches.mode=full"), log=lambda m: None)
        assert generations.current(done) != held and held.is_dir()       # kept while it is read
        assert r.matches.collect().equals(seen)
        assert len(_generations(done)) == 2
    assert generations.clean(done) == [] and _generations(done) == [generations.current(done).name]
    with pytest.raises(InputError, match="closed"):
        r.matches


def test_the_sql_session_reads_the_generation_it_opened(done, example_family):
    con, _ = session.connect(done)
    before = con.execute("select count(*) from matches").fetchone()[0]
    run.run(example_family, done, _cfg("matches.mode=full"), log=lambda m: None)
    assert con.execute("select count(*) from matches").fetchone()[0] == before
    fresh, _ = session.connect(done)
    assert fresh.execute("select count(*) from matches").fetchone()[0] > before   # full mode: every grasp
    del con
    assert generations.clean(done) == []


def test_a_failed_run_that_wrote_nothing_leaves_no_generation(example_family, tmp_path):
    family = tmp_path / "family"
    shutil.copytree(example_family, family)
    (family / "broken.stl").write_bytes(b"solid x\nfacet normal")
    out = tmp_path / "r"
    with pytest.raises(Exception, match="broken.stl"):
        run.run(family, out, _cfg(), log=lambda m: None)
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_a_run_folder_from_before_generations_is_read_and_then_moved_over(done, example_family):
    legacy = done.parent / "legacy"
    shutil.copytree(done, legacy)            # follows the links: every file at the top, as before
    shutil.rmtree(legacy / generations.CURRENT)
    shutil.rmtree(legacy / generations.GENERATIONS)
    with open_run(legacy) as r:
        assert r.path == legacy and r.summary["parts"]
    run.run(example_family, legacy, _cfg("cover.rank=epsilon"), log=lambda m: None)
    gen = generations.current(legacy)
    assert gen is not None and (legacy / "design.json").is_symlink() and _generations(legacy) == [gen.name]
    assert not [p for p in legacy.iterdir() if not p.is_symlink() and p.name not in (".lock", "generations")]


@pytest.mark.parametrize("point", ["generations:made", "generations:flipped", "generations:cleaning"])
def test_a_rerun_killed_while_it_flips_leaves_a_whole_run_and_resumes(done, example_family, point):
    first = json.loads((done / "run.json").read_text())
    proc = _cli(example_family, done, "matches.mode=full", env={**os.environ, "SMCOG_DIE_AT": point})
    proc.communicate(timeout=300)
    assert proc.returncode == -signal.SIGKILL, f"the run never reached {point!r}"
    with open_run(done) as r:       # the old run, or the new one whole
        assert r.summary["matches_mode"] in ("bounded", "full")
        assert r.matches.collect().height > 0 and r.summary["parts"] == first["parts"]
    again = _cli(example_family, done, "matches.mode=full")
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert json.loads((done / "run.json").read_text())["matches_mode"] == "full"
    assert _generations(done) == [generations.current(done).name]


READER = textwrap.dedent("""
    import json, sys, time
    from pipeline import open_run
    from pipeline.core.errors import InputError
    from pipeline.output import session
    out, until = sys.argv[1], float(sys.argv[2])
    reads, mixed, families, waits = 0, [], set(), 0
    CHECK = (
        "select"
        " (select list(distinct part order by part) from parts),"
        " (select list(distinct part order by part) from candidates),"
        " (select list(distinct part order by part) from design),"
        " (select count(*) from matches m anti join candidates c using (part, candidate)),"
        " (select count(*) from matches m anti join candidates c"
        "      on c.part = m.match_part and c.candidate = m.match_candidate),"
        " (select count(*) from cover v anti join candidates c using (part, candidate)),"
        " (select count(*) from design d anti join parts p using (part))")

    def by_sql():
        # the SQL session (smcog sql): one generation for the whole session
        con, _ = session.connect(out)
        row = con.execute(CHECK).fetchone()
        con.close()
        return row[0], row

    def by_polars():
        # open_run: every frame and run.json of one generation
        with open_run(out) as r:
            names = sorted(r.summary["parts"])
            cand = r.candidates.select("part", "candidate")
            row = (sorted(r.parts.collect()["part"].unique().to_list()),
                   sorted(cand.collect()["part"].unique().to_list()),
                   sorted(r.design.collect()["part"].unique().to_list()),
                   r.matches.join(cand, on=["part", "candidate"], how="anti").collect().height,
                   r.matches.join(cand, left_on=["match_part", "match_candidate"], right_on=["part", "candidate"],
                                  how="anti").collect().height,
                   r.cover.join(cand, on=["part", "candidate"], how="anti").collect().height,
                   r.design.join(r.parts, on="part", how="anti").collect().height)
        return names, row

    while time.time() < until:
        try:
            names, row = (by_sql, by_polars)[reads % 2]()
        except InputError:
            waits += 1          # no run has completed yet
            time.sleep(0.05)
            continue
        if not (row[0] == row[1] == names and set(row[2]) <= set(names) and tuple(row[3:]) == (0, 0, 0, 0)):
            mixed.append(repr(row))
        families.add(names[0])
        reads += 1
    print(json.dumps({"reads": reads, "mixed": mixed, "families": sorted(families), "waits": waits}))
""")


def test_readers_never_see_a_mixed_run_while_a_writer_reruns_and_is_killed(example_family, renamed_family,
                                                                         tmp_path):
    """Real processes: a reader queries matches, cover, design, candidates and parts of
    the current run in a loop, by turns one SQL session (joins within the session's
    tables) and one open_run (the same joins in polars, and the tables' parts against the
    generation's own run.json), while a writer reruns the folder alternately on two
    families whose parts differ, killed by SIGKILL at random moments, half its runs."""
    out = tmp_path / "r"
    rng = random.Random(7)
    until = time.time() + 55
    reader = subprocess.Popen([sys.executable, "-c", READER, str(out), str(until)], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    runs = kills = 0
    while time.time() < until - 12:
        family = (example_family, renamed_family)[runs % 2]
        w = _cli(family, out)
        if rng.random() < 0.5:
            time.sleep(rng.uniform(0.5, 6.0))
            if w.poll() is None:
                w.kill()
                kills += 1
        w.communicate(timeout=300)
        runs += 1
    w = _cli(example_family, out)                 # the last one completes
    _, err = w.communicate(timeout=300)
    assert w.returncode == 0, err
    got, err = reader.communicate(timeout=120)
    assert reader.returncode == 0, err
    result = json.loads(got)
    print(f"{runs} runs, {kills} killed; reader: {result['reads']} reads, {len(result['mixed'])} mixed, "
          f"{result['waits']} before the first run completed")
    assert result["mixed"] == [], result["mixed"][:3]
    assert result["reads"] >= 200 and len(result["families"]) == 2, result
    assert kills >= 2, f"{runs} runs, {kills} killed"
    # the current one and a killed run's, to resume (the last run may have found its
    # family unchanged); one more only while the reader held it
    assert generations.clean(out) == []
    assert _generations(out) == sorted({generations.current(out).name} |
                                       ({generations.building(out).name} if generations.building(out) else set()))

"""Faults: a killed run resumes to the same design, a held run folder is refused, and a
full disk or an unwritable folder gives a clear error without corrupting anything."""
import fcntl
import json
import os
import resource
import signal
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline import run
from pipeline.core import config, generations, sql

ROOT = run.Path(__file__).resolve().parent.parent
# what a fault leaves is the subject, not the sag: the plate keeps the reruns fast (a worker
# child that dies mid-job is test_child's)
SETS = ["quality.beta=20000", "report.figures=false", "physics.sag_model=plate"]
FAST = [a for kv in SETS for a in ("--set", kv)]     # SETS on the command line


def _cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "pipeline", "run", *map(str, args)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _design(out):
    doc = json.loads((out / "design.json").read_text())
    return [(sorted(g["parts"]), g["quality"], {n: p["faces"] for n, p in g["placements"].items()},
             g["contacts"]) for g in doc["grasps"]]


@pytest.fixture(scope="module")
def reference(example_family, tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    cfg = config.load(None, SETS)
    run.run(example_family, out, cfg, log=lambda m: None)
    return _design(out)


@pytest.mark.parametrize("point", ["boundary:after", "quality:after", "candidates:before", "candidates:after",
                                   "matches:level 1 round 1", "matches:after", "design:after", "report:after"])
def test_killed_run_resumes_to_the_same_design(example_family, reference, tmp_path, point):
    """SIGKILL at a stable kill point (``SMCOG_DIE_AT``, see ``store.kill_point``): every
    Parquet file left reads, and the rerun gives the design an uninterrupted run gives."""
    out = tmp_path / "r"
    proc = _cli(example_family, "--out", out, "--quiet", *FAST, env={**os.environ, "SMCOG_DIE_AT": point})
    proc.communicate(timeout=300)
    assert proc.returncode == -signal.SIGKILL, f"the run never reached {point!r}"
    # whatever the kill left is either complete or invisible: every Parquet file reads
    for f in out.rglob("*.parquet"):
        pq.read_metadata(f)
    again = _cli(example_family, "--out", out, *FAST)
    _, err = again.communicate(timeout=600)
    assert again.returncode == 0, err
    assert _design(out) == reference


def test_second_run_on_a_held_folder_refuses(example_family, tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    with open(out / ".lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        lock.write("4242")
        lock.flush()
        proc = _cli(example_family, "--out", out, "--quiet", *FAST)
        _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert "another run is using this run folder" in err and "4242" in err
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_unwritable_run_folder(example_family, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = _cli(example_family, "--out", blocker / "r", "--quiet", *FAST)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "cannot write the run folder" in err and "file/r" in err


def _small_disk():
    # every file the child writes may grow to 64 KiB, like a nearly full disk
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))


def test_disk_full_keeps_what_is_complete(example_family, reference, tmp_path):
    out = tmp_path / "r"
    proc = _cli(example_family, "--out", out, "--quiet", *FAST, preexec_fn=_small_disk)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 5, err
    assert "cannot write" in err and "rerun continues" in err
    assert not list(out.rglob("*.tmp")), "no temporary file is left behind"
    for f in out.rglob("*.parquet"):
        pq.read_metadata(f)
    # readers see no run; what is complete is kept in the generation being built
    assert generations.current(out) is None
    stages = json.loads((generations.building(out) / "manifest.json").read_text())["stages"]
    assert "matches" not in stages and "complete" not in stages
    again = _cli(example_family, "--out", out, "--quiet", *FAST)
    _, err = again.communicate(timeout=600)
    assert again.returncode == 0, err
    assert _design(out) == reference
    assert os.path.exists(out / "design.json")


def test_join_past_its_memory_limit_is_a_clear_error(example_family, reference, tmp_path):
    out = tmp_path / "r"
    proc = _cli(example_family, "--out", out, "--quiet", *FAST, "--set", "matches.memory_gib=0.002")
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 6, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "matches" in err and "matches.memory_gib = 0.002" in err and "rerun continues" in err
    assert generations.current(out) is None
    stages = json.loads((generations.building(out) / "manifest.json").read_text())["stages"]
    assert "candidates" in stages and "matches" not in stages
    assert not (out / ".spill").exists()
    again = _cli(example_family, "--out", out, "--quiet", *FAST)
    _, err = again.communicate(timeout=600)
    assert again.returncode == 0, err
    assert _design(out) == reference


def _duckdb_limit_gib(con):
    value, unit = con.execute("select current_setting('memory_limit')").fetchone()[0].split()
    return float(value) * {"KiB": 2**-20, "MiB": 2**-10, "GiB": 1.0, "TiB": 2**10}[unit]


def test_the_join_memory_budget_leaves_out_what_the_process_holds():
    ballast = np.ones(2**28 // 8)              # 256 MiB held before the join connects
    held = sql.resident_gib()
    assert held > 0.25
    con = sql.connect(memory_gib=held + 2.0)
    want = (held + 2.0) * (1 - sql.UNTRACKED) - held   # the rest, less what DuckDB allocates past its limit
    assert want - 0.1 <= _duckdb_limit_gib(con) <= want + 0.05      # DuckDB shows one decimal
    assert sql.duckdb_limit_gib(4.0, 3.9) == 1.0      # never below a quarter of the budget
    del ballast

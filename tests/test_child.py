"""Workers (pipeline.core.child): one child process runs job after job with run_module's
answers; a job that fails, crashes or hangs its child costs that job alone; what the
library prints cannot break an answer. And the remesh through a worker is the remesh of
a fresh child."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pipeline.core import child, config
from pipeline.design import remesh

from test_physics import square

JOBS = "tests.child_jobs"


def _run(workers, what, path, timeout=30.0):
    return workers.run([what, path], timeout, path)


def test_one_child_runs_job_after_job(tmp_path):
    with child.Workers(JOBS) as w:
        for k in range(3):
            assert _run(w, "write", tmp_path / f"{k}.txt") is None
        assert w.started == 1
    pids = {(tmp_path / f"{k}.txt").read_text().split()[-1] for k in range(3)}
    assert len(pids) == 1


def test_a_failed_job_gives_its_error_and_the_child_goes_on(tmp_path):
    with child.Workers(JOBS) as w:
        assert _run(w, "fail", tmp_path / "a.txt") == "ValueError: no job for a.txt"
        assert _run(w, "write", tmp_path / "b.txt") is None
        assert w.started == 1


def test_a_job_that_crashes_its_child_costs_that_job_alone(tmp_path):
    with child.Workers(JOBS) as w:
        assert _run(w, "crash", tmp_path / "a.txt") == "exit status 3"
        assert _run(w, "write", tmp_path / "b.txt") is None
        assert w.started == 2


def test_a_job_past_its_time_limit_is_killed_and_the_next_gets_a_new_child(tmp_path):
    with child.Workers(JOBS) as w:
        assert _run(w, "write", tmp_path / "a.txt") is None
        with pytest.raises(subprocess.TimeoutExpired):
            _run(w, "hang", tmp_path / "b.txt", timeout=0.5)
        assert _run(w, "write", tmp_path / "c.txt") is None
        assert w.started == 2


def test_a_child_killed_while_idle_is_replaced(tmp_path):
    with child.Workers(JOBS) as w:
        assert _run(w, "write", tmp_path / "a.txt") is None
        os.kill(int((tmp_path / "a.txt").read_text().split()[-1]), signal.SIGKILL)
        assert _run(w, "write", tmp_path / "b.txt") is None
        assert w.started == 2


def test_what_a_job_prints_does_not_break_its_answer(tmp_path):
    with child.Workers(JOBS) as w:
        assert _run(w, "print", tmp_path / "a.txt") is None
        assert _run(w, "fail", tmp_path / "b.txt") == "ValueError: no job for b.txt"
        assert w.started == 1


def test_a_child_that_prints_before_it_serves_fails_the_job_and_does_not_hang(tmp_path, monkeypatch):
    monkeypatch.setenv("CHILD_JOBS_CHATTER", "1")
    with child.Workers(JOBS) as w:
        why = _run(w, "write", tmp_path / "a.txt", timeout=30.0)
    assert why == "the child answered 'chatter at import', not 'ready'"
    assert not (tmp_path / "a.txt").exists()


def test_a_job_that_writes_nothing_says_so(tmp_path):
    with child.Workers(JOBS) as w:
        assert w.run(["write", tmp_path / "a.txt"], 30.0, tmp_path / "other.txt") == "it wrote no other.txt"


def test_the_remesh_of_a_worker_is_the_remesh_of_a_fresh_child():
    cfg = config.load()
    part = square(30, a=600.0)
    pads = [np.array([[60.0, 60, 0], [540, 60, 0], [300, 540, 0]]),
            np.array([[60.0, 540, 0], [540, 540, 0], [300, 60, 0]]),
            np.array([[100.0, 100, 0], [500, 300, 0], [100, 500, 0]])]
    with child.Workers(remesh.MODULE) as w:
        kept = [remesh.graded(part.vertices, part.faces, p, cfg, workers=w) for p in pads]
        assert w.started == 1
    for p, (v, f, info) in zip(pads, kept):
        v1, f1, info1 = remesh.graded(part.vertices, part.faces, p, cfg)
        assert np.array_equal(v, v1) and np.array_equal(f, f1) and info == info1


def test_shared_workers_are_one_per_module_kept_from_run_to_run(tmp_path):
    w = child.shared(JOBS)
    assert child.shared(JOBS) is w and child.shared(remesh.MODULE) is not w
    for k in range(2):      # two callers in turn, as two runs in one process
        assert _run(child.shared(JOBS), "write", tmp_path / f"{k}.txt") is None
    pids = {(tmp_path / f"{k}.txt").read_text().split()[-1] for k in range(2)}
    assert len(pids) == 1


def test_a_forked_process_gets_its_own_shared_workers(tmp_path):
    parent = child.shared(JOBS)
    assert _run(parent, "write", tmp_path / "parent.txt") is None
    pid = os.fork()
    if pid == 0:            # the fork: its own workers, its own child
        code = 1
        try:
            mine = child.shared(JOBS)
            code = 0 if mine is not parent and _run(mine, "write", tmp_path / "fork.txt") is None else 1
        finally:
            os._exit(code)
    assert os.waitpid(pid, 0)[1] == 0
    assert (tmp_path / "fork.txt").read_text().split()[-1] != (tmp_path / "parent.txt").read_text().split()[-1]


def test_the_shared_child_ends_with_its_process(tmp_path):
    script = ("import sys; from pipeline.core import child; "
              f"print(child.shared({JOBS!r}).run(['write', sys.argv[1]], 30, sys.argv[1]))")
    out = tmp_path / "a.txt"
    proc = subprocess.run([sys.executable, "-c", script, str(out)], capture_output=True, text=True, timeout=60,
                          cwd=child.ROOT)
    assert proc.returncode == 0 and proc.stdout.strip() == "None", proc.stderr
    pid = int(out.read_text().split()[-1])
    with pytest.raises(ProcessLookupError):     # gone (and reaped) by the time its parent exited
        for _ in range(50):
            os.kill(pid, 0)
            time.sleep(0.1)

"""A pipeline module run in a fresh interpreter (``python -m pipeline...``), so that a
library that crashes or hangs on strange input (gmsh, OpenCASCADE) costs that input an
error message, not the run: the CAD mesher (:mod:`pipeline.mesh.cad`), the STEP writer
(:mod:`pipeline.design.export`) and the shell's remesh (:mod:`pipeline.design.remesh`).

:func:`run_module` starts one interpreter per job; :class:`Workers` keep one running per
thread and give it one job after another (:func:`serve` is the child's side), so many
small jobs (a remesh per placement) pay the start once, with the same answers;
:func:`shared` keeps a module's Workers for the whole process, so that every run in one
process (the nightly's families, a test session's runs) pays it once too.
"""
import atexit
import json
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SERVE = "--serve"     # python -m module --serve: the module's serve loop (a Worker's child)


def _why(stderr_text, code, writes):
    """Why a job did not write ``writes``: the child's last line on stderr, else its exit
    status, else that it wrote no ``writes``."""
    lines = [ln for ln in (stderr_text or "").splitlines() if ln.strip()]
    if lines:
        return lines[-1].strip()
    return f"exit status {code}" if code else f"it wrote no {Path(writes).name}"


def run_module(module, args, timeout, writes):
    """Run ``python -m module *args`` with the repository on ``PYTHONPATH``; it must exit 0
    and write the file ``writes``.

    Returns
    -------
    str or None
        None when it did, else why not: its last line on stderr, or its exit status, or
        that it wrote no ``writes``.

    Raises
    ------
    subprocess.TimeoutExpired
        It ran past ``timeout`` seconds (it is killed).
    """
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env)
    if proc.returncode == 0 and Path(writes).exists():
        return None
    return _why(proc.stderr, proc.returncode, writes)


def serve(main):
    """The child's side of a :class:`Worker`: say ``ready``; then for each line on stdin
    (a JSON list of arguments) say ``started``, run ``main(*args)`` and answer one line,
    ``ok`` or ``error <JSON message>`` (the exception's type and message); return at the
    end of stdin.

    The lines go to the process's own stdout; whatever the library prints there (gmsh's
    C++ side included) goes to stderr instead, so it cannot break a line.
    """
    lines = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    lines.write("ready\n")
    lines.flush()
    for job in sys.stdin:
        lines.write("started\n")
        lines.flush()
        try:
            main(*json.loads(job))
        except Exception as e:  # the job failed, the child goes on
            answer = "error " + json.dumps(f"{type(e).__name__}: {e}")
        else:
            answer = "ok"
        lines.write(answer + "\n")
        lines.flush()


class Worker:
    """A pipeline module kept running in a fresh interpreter (``python -m module --serve``,
    :func:`serve`) that runs one job after another, so the interpreter, numpy and the
    library start once, not per job (gmsh: about 0.2 s of a 0.45 s remesh).

    :meth:`run` takes :func:`run_module`'s arguments and gives its answer. A job that
    fails, crashes the child or passes its time limit costs that job alone: the child is
    then gone (killed past the limit) and the next job starts a new one. One thread at a
    time (:class:`Workers`).
    """

    def __init__(self, module):
        self.module = module
        self.started = 0            # children started
        self._proc = None
        self._stderr = None

    def _start(self):
        self._stderr = tempfile.TemporaryFile()
        self._proc = subprocess.Popen([sys.executable, "-m", self.module, SERVE], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, stderr=self._stderr, bufsize=0,
                                      env=dict(os.environ, PYTHONPATH=str(ROOT)))
        self._read = b""            # what the child wrote past its last whole line
        self.started += 1

    def _gone(self, start=0):
        """What the child wrote on stderr from byte ``start`` on and its exit status, once
        it has ended; forget it."""
        code = self._proc.wait()
        self._stderr.seek(start)
        text = self._stderr.read().decode(errors="replace")
        self._stderr.close()
        self._proc = self._stderr = None
        return text, code

    def run(self, args, timeout, writes):
        """Run one job: :func:`run_module`'s ``args``, ``timeout`` (s) and ``writes``.

        A child that has ended while idle (killed, say) is replaced, and so is one that
        ends before it says it has started the job: the job goes to a new one. A new child
        gets a job only once it says it is ready; one that prints anything else first (a
        library at import) is killed and the job fails with that line.

        Returns
        -------
        str or None
            None when the job wrote ``writes``, else why not.

        Raises
        ------
        subprocess.TimeoutExpired
            It ran past ``timeout`` seconds (the child is killed).
        """
        deadline = time.monotonic() + timeout
        job = (json.dumps([str(a) for a in args]) + "\n").encode()
        for attempt in range(2):
            if self._proc is not None and self._proc.poll() is not None:
                self._gone()            # it ended while idle
            if self._proc is None:
                self._start()
                said = self._line(deadline, timeout)
                if said and said != "ready\n":     # not the protocol: no job goes there
                    self._proc.kill()
                    self._gone()
                    return f"the child answered {said.strip()[:80]!r}, not 'ready'"
            start = os.fstat(self._stderr.fileno()).st_size      # this job's stderr begins here
            try:
                self._proc.stdin.write(job)
            except OSError:             # (a broken pipe) it ended before the job reached it
                pass
            said = self._line(deadline, timeout)
            if said == "started\n" or attempt == 1:
                break
            self._gone()                # it ended before it took the job: a new child takes it
        answer = self._line(deadline, timeout) if said == "started\n" else said
        if not answer:                  # the child ended in the job
            text, code = self._gone(start)
            return _why(text, code, writes)
        if answer.startswith("error "):
            return json.loads(answer[len("error "):])
        return None if Path(writes).exists() else _why("", 0, writes)

    def _line(self, deadline, timeout):
        """The child's next line ('' once it has ended); past ``deadline`` it is killed and
        :class:`subprocess.TimeoutExpired` raised. (Read from the pipe itself, unbuffered:
        a line already read into a buffer would not wake ``select``.)"""
        fd = self._proc.stdout.fileno()
        while b"\n" not in self._read:
            if not select.select([fd], [], [], max(0.0, deadline - time.monotonic()))[0]:
                self._proc.kill()
                self._gone()
                raise subprocess.TimeoutExpired([sys.executable, "-m", self.module, SERVE], timeout)
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                return ""
            self._read += chunk
        line, self._read = self._read.split(b"\n", 1)
        return line.decode() + "\n"

    def close(self):
        """End the child (the end of its stdin), killed if it does not end at once."""
        if self._proc is None:
            return
        try:
            self._proc.stdin.close()
            self._proc.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            self._proc.kill()
        self._gone()


class Workers:
    """:class:`Worker` s of one module shared by threads: :meth:`run` takes an idle one (a
    new one when none is idle) for one job; :meth:`close`, or the end of a ``with``
    block, ends every child."""

    def __init__(self, module):
        self.module = module
        self._idle, self._all = [], []
        self._lock = threading.Lock()

    @property
    def started(self):
        """Children started so far, over every worker."""
        return sum(w.started for w in self._all)

    def run(self, args, timeout, writes):
        """:meth:`Worker.run` on an idle worker."""
        with self._lock:
            worker = self._idle.pop() if self._idle else None
            if worker is None:
                worker = Worker(self.module)
                self._all.append(worker)
        try:
            return worker.run(args, timeout, writes)
        finally:
            with self._lock:
                self._idle.append(worker)

    def close(self):
        """End every worker's child."""
        for w in self._all:
            w.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


_SHARED = {}                    # module -> (pid that made it, Workers)
_SHARED_LOCK = threading.Lock()


def shared(module):
    """This process's :class:`Workers` of ``module``, made on first use and ended when the
    process exits (a child also ends by itself at the end of its stdin, when the process
    is killed). A process forked from this one makes its own: the children and their pipes
    are the parent's."""
    with _SHARED_LOCK:
        pid, workers = _SHARED.get(module, (None, None))
        if pid != os.getpid():
            workers = Workers(module)
            _SHARED[module] = (os.getpid(), workers)
        return workers


@atexit.register
def _end_shared():
    for pid, workers in list(_SHARED.values()):
        if pid == os.getpid():
            workers.close()

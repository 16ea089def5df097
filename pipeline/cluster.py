"""Ray: a run's per-part stages, its join and the nightly's families on a cluster (``--ray``).

What runs where:

* the per-part work of stages parts (CAD meshing), boundary, quality and candidates: a
  Ray task per part (:meth:`Cluster.map`, the same functions :class:`pipeline.core.spread.Serial`
  calls one after another), each writing only its own part's files, atomically;
* the join (:mod:`pipeline.join.matches`): one Ray actor per range of the references'
  first side bin, each a DuckDB over the run's Parquet files; the driver keeps the
  bounded mode's threshold loop, hands each range its share of every batch of grasps to
  search, and unions the ranges' matches into ``matches.parquet``
  (:mod:`pipeline.join.split`); the descent, the cover and the design run on the driver;
* the nightly (:mod:`pipeline.batch`): a Ray task per family, which takes a whole node
  (the CPUs of the smallest node: a family's numba and DuckDB threads use every core, as
  they do locally), so N nodes run N families at a time.

Per-part tasks ask for one CPU and join ranges one CPU (one DuckDB thread) each; both
are spread over the nodes.

The run folder must be on a path every node sees. The outputs are those of a run without
``--ray``: the same functions on the same inputs, and the join's ranges are whole groups
of references (each grasp's best matches do not depend on the split).

Faults: a task whose worker dies is retried, a join range's actor restarted (it prepares
its tables again) and its call retried, at most :data:`RETRIES` times; then the run fails
with :class:`pipeline.core.errors.WorkerLostError` (a nightly family is reported failed). A
Python error in a task is raised in the driver as it is (bad input stays exit 2).

Ray is imported here only, and this module only with ``--ray``. A test cluster of real
nodes on 127.0.0.1 is ``tests/local_cluster.py``.
"""
import copy
import functools
import os
import socket
from pathlib import Path

from .core import progress
from .core.errors import ClusterError, WorkerLostError
from .core.progress import StderrLog

ROOT = Path(__file__).resolve().parent.parent
RETRIES = 2            # a task or a join range runs at most 3 times
CONNECT_TIMEOUT_S = 5.0
_connected = None      # the address this process is a driver of


def _call(fn, args):
    """The body of every per-part or per-family task: ``fn(*args)`` on a worker."""
    return fn(*args)


def _reachable(address):
    """Refuse an address that is not HOST:PORT or where nothing listens (Ray itself would
    wait minutes for it)."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ClusterError(f"--ray {address!r}: not HOST:PORT (the Ray head's GCS address, e.g. 10.0.0.5:6379) "
                           "or auto (the cluster this machine is a node of)")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise ClusterError(
            f"--ray {address}: cannot reach a Ray cluster there ({e.strerror or type(e).__name__}, "
            f"{CONNECT_TIMEOUT_S:.0f} s); start one with `ray start --head --port {port}` on {host}, or give the "
            "address `ray start --head` printed; nothing was written") from None


def connect(address, quiet=False):
    """``ray``, initialised as a driver of the cluster at ``address`` (HOST:PORT or auto).

    Raises
    ------
    ClusterError
        No cluster there (named), before anything is written.
    """
    import ray

    global _connected
    if ray.is_initialized():
        if _connected == address:
            return ray
        ray.shutdown()
    if address != "auto":
        _reachable(address)
    env = {"PYTHONPATH": os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                                                        if p])}
    if "NUMBA_CACHE_DIR" in os.environ:
        env["NUMBA_CACHE_DIR"] = os.environ["NUMBA_CACHE_DIR"]
    try:
        ray.init(address=address, runtime_env={"env_vars": env}, log_to_driver=not quiet,
                 logging_level="ERROR", configure_logging=True)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise ClusterError(f"--ray {address}: cannot connect to a Ray cluster: {str(e).splitlines()[0]}; start one "
                           "with `ray start --head` or give --ray HOST:PORT of its head; nothing was written") from None
    _connected = address
    return ray


def shutdown():
    """Disconnect this process from its cluster (the cluster keeps running; :meth:`Cluster.close`)."""
    import ray

    global _connected
    if ray.is_initialized():
        ray.shutdown()
    _connected = None


class Cluster:
    """A connection to a Ray cluster, with the interface of :class:`pipeline.core.spread.Serial`
    (``map``, ``log``) plus the split join (:meth:`range_searches`).

    ``report_to`` (a run's log, :meth:`for_run`) hears the progress of ``map``; the work
    itself logs through ``log``, a :class:`~pipeline.core.progress.StderrLog` (Ray forwards a
    worker's stderr to the driver's). ``work`` is a folder of the run every node sees (the
    join's range files and spill folders)."""

    retries = RETRIES

    def __init__(self, address, quiet=False):
        self.address, self.quiet = address, quiet
        self.ray = connect(address, quiet)
        self.report_to = lambda m: None
        self.log = StderrLog(quiet)
        self.work = None
        self._task = self.ray.remote(num_cpus=1, max_retries=RETRIES)(_call)

    @property
    def reconnect(self):
        """A picklable call that connects another process to the same cluster (a
        :class:`Cluster` at the same address): the clamps search's child runs."""
        return functools.partial(Cluster, self.address, quiet=self.quiet)

    def close(self):
        """Disconnect this process from the cluster (the cluster keeps running)."""
        shutdown()

    def for_run(self, log, work):
        """This connection with a run's log and work folder."""
        bound = copy.copy(self)
        bound.report_to, bound.work = log, Path(work)
        return bound

    @property
    def cpus(self):
        """The cluster's CPUs (what the join is split into)."""
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    @property
    def node_cpus(self):
        """The CPUs of the smallest node: what a task that takes a whole node asks for."""
        sizes = [n["Resources"].get("CPU", 0) for n in self.ray.nodes() if n.get("Alive")]
        return max(1, int(min([s for s in sizes if s] or [1])))

    def submit(self, fn, args, name, cpus=1):
        """A Ray task ``fn(*args)`` of ``cpus`` CPUs, placed to spread over the nodes and
        retried when its worker dies; its ObjectRef."""
        return self._task.options(name=name, num_cpus=cpus, scheduling_strategy="SPREAD").remote(fn, args)

    def each(self, refs, what):
        """Yield ``(i, value, error)`` for task ``refs[i]`` as each finishes: ``error`` is the
        task's own exception, or a :class:`WorkerLostError` when its worker died on every try."""
        index = {r: i for i, r in enumerate(refs)}
        pending = list(refs)
        while pending:
            ready, pending = self.ray.wait(pending, num_returns=1)
            for r in ready:
                try:
                    yield index[r], self.ray.get(r), None
                except Exception as e:   # noqa: BLE001 - handed to the caller, which decides
                    yield index[r], None, self.error(e, what)

    def error(self, e, what):
        """The exception a driver should see for a failed task: a Python error in the task
        as it was raised there, a lost worker as :class:`WorkerLostError`."""
        exc = self.ray.exceptions
        if isinstance(e, exc.RayTaskError) and isinstance(getattr(e, "cause", None), Exception):
            return e.cause
        if isinstance(e, exc.RayError):
            return WorkerLostError(f"{what}: the Ray worker running it died on each of its {RETRIES + 1} tries "
                                   f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})")
        return e

    def get(self, refs, what):
        """``ray.get(refs)``, with :meth:`error`'s exceptions."""
        try:
            return self.ray.get(refs)
        except Exception as e:   # noqa: BLE001
            raise self.error(e, what) from None

    def map(self, fn, items, what):
        """``[fn(*args) for args in items]``, one Ray task each; the first error is raised."""
        refs = [self.submit(fn, args, f"smcog {what} {i}") for i, args in enumerate(items)]
        if not refs:
            return []
        out = [None] * len(refs)
        done = 0
        progress.report(self.report_to, what, 0, len(refs), "parts")     # the clock starts here
        for i, value, error in self.each(refs, what):
            if error is not None:
                for r in refs:
                    self.ray.cancel(r)
                raise error
            out[i] = value
            done += 1
            progress.report(self.report_to, what, done, len(refs), "parts")
        return out

    def range_searches(self, con, feature_files, cfg, p, log):
        """The join split into ranges (:class:`pipeline.join.split.RangeSearches`), its
        tables in ``con``."""
        from .join.split import RangeSearches

        return RangeSearches(self, con, feature_files, cfg, p, log)

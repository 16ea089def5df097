"""Ray: a run's per-part stages, its join and the nightly's families on a cluster (``--ray``).

What runs where:

* the per-part work of stages parts (CAD meshing), boundary, quality and candidates: a
  Ray task per part (:meth:`Cluster.map`, the same functions :class:`pipeline.spread.Serial`
  calls one after another), each writing only its own part's files, atomically;
* the join (:mod:`pipeline.matches`): one Ray actor per range of the references' first
  side bin (:class:`JoinRange`), each a DuckDB over the run's Parquet files; the driver
  keeps the cover mode's threshold loop, hands each range its share of every batch of
  grasps to search, and unions the ranges' matches into ``matches.parquet``
  (:class:`RangeSearches`); the descent, the cover and the design run on the driver;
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
with :class:`pipeline.errors.WorkerLostError` (a nightly family is reported failed). A
Python error in a task is raised in the driver as it is (bad input stays exit 2).

Ray is imported here only, and this module only with ``--ray``.
"""
import copy
import os
import socket
import sys
import time
from pathlib import Path


from . import matches, progress, sql, store
from .errors import ClusterError, WorkerLostError

ROOT = Path(__file__).resolve().parent.parent
RETRIES = 2            # a task or a join range runs at most 3 times
CONNECT_TIMEOUT_S = 5.0
_connected = None      # the address this process is a driver of


def _call(fn, args):
    """The body of every per-part or per-family task: ``fn(*args)`` on a worker."""
    return fn(*args)


class WorkerLog:
    """The log handed to work on a worker: timestamped lines on its stderr, which Ray
    forwards to the driver's (prefixed with the task and its process)."""

    def __init__(self, quiet=False, prefix=""):
        self.quiet, self.prefix = quiet, prefix

    def __call__(self, message):
        if not self.quiet:
            print(f"[{time.strftime('%H:%M:%S')}] {self.prefix}{message}", file=sys.stderr, flush=True)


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
    """Disconnect this process from its cluster (the cluster keeps running)."""
    import ray

    global _connected
    if ray.is_initialized():
        ray.shutdown()
    _connected = None


class Cluster:
    """A connection to a Ray cluster, with the interface of :class:`pipeline.spread.Serial`
    (``map``, ``log``) plus the split join (:meth:`range_searches`).

    ``report_to`` (a run's log, :meth:`for_run`) hears the progress of ``map``; the work
    itself logs through ``log``, a :class:`WorkerLog`. ``work`` is a folder of the run
    every node sees (the join's range files and spill folders)."""

    def __init__(self, address, quiet=False):
        self.address, self.quiet = address, quiet
        self.ray = connect(address, quiet)
        self.report_to = lambda m: None
        self.log = WorkerLog(quiet)
        self.work = None
        self._task = self.ray.remote(num_cpus=1, max_retries=RETRIES)(_call)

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

    def range_searches(self, con, features_glob, cfg, p, log):
        """The join split into ranges (:class:`RangeSearches`), its tables in ``con``."""
        return RangeSearches(self, con, features_glob, cfg, p, log)


class JoinRange:
    """A Ray actor: one range of the split join, its steps 1-6 in its own DuckDB
    (:func:`pipeline.matches.prepare_range`). Every call is a function of those tables and
    its arguments, so an actor restarted after its process died (the tables prepared
    again) answers a retried call exactly as before."""

    def __init__(self, features_glob, cfg, ref_bins, spill_dir, quiet):
        self.log = WorkerLog(quiet, f"range {ref_bins[0]}..{ref_bins[1]}: ")
        self.con = sql.connect(threads=1, memory_gib=cfg["matches"]["memory_gib"], spill_dir=spill_dir)
        self.p = matches.prepare_range(self.con, features_glob, cfg, ref_bins, self.log)

    def bounds(self, parts):
        """Steps 7-8 of this range's references: their rows of table ``worst``."""
        matches.Searches(self.con, self.p, self.log, parts).bounds()
        return self.con.table("worst").to_arrow_table()

    def search(self, todo, parts, what):
        """Search the grasps ``todo`` (part, candidate) of this range: their best matches
        (part, candidate, match_part, member_order, match_q) and the search's statistics."""
        matches.reset_found(self.con)
        self.con.register("todo_rows", todo)
        self.con.execute("create or replace temp table todo as select part, candidate from todo_rows").fetchall()
        self.con.unregister("todo_rows")
        stats = matches.Searches(self.con, self.p, self.log, parts).search(what)
        found = self.con.sql(
            "select f.part, f.candidate, f.match_part, f.member_order, m.q as match_q from found as f "
            "join members as m on m.part = f.match_part and m.member_order = f.member_order").to_arrow_table()
        return found, stats

    def write(self, found, path):
        """Step 17 for this range's ``found`` rows, written to ``path`` (atomically)."""
        self.con.register("found_rows", found)
        self.con.execute("create or replace temp table found as "
                         "select part, candidate, match_part, member_order from found_rows").fetchall()
        self.con.unregister("found_rows")
        sql.materialise(self.con, "matches", "match/17_matches")
        store.write_table(self.con.table("matches").arrow(), path)
        return path


class RangeSearches:
    """The driver's side of the split join, with the methods of
    :class:`pipeline.matches.Searches`: tables ``range_refs`` (every reference, its q and
    its range's bin), ``refs`` (a view of it), ``worst``, ``todo``, ``found``, ``members``
    (the q of every member found) and ``searched`` are in the driver's ``con``, so the
    cover mode's loop (:func:`pipeline.matches._cover_mode`) runs there unchanged."""

    def __init__(self, cluster, con, features_glob, cfg, p, log):
        t = time.perf_counter()
        self.cluster, self.con, self.log = cluster, con, log
        sql.script(con, "match/00_macros")
        n_refs = sql.materialise(con, "range_refs", "match/range_refs", {"tol": p["tol"], "u": p["u"]})
        con.execute("create or replace temp view refs as select * from range_refs").fetchall()
        self.parts = con.execute("select count(distinct part) from range_refs").fetchall()[0][0]
        rows = con.execute(sql.text("match/ranges"), {"ranges": cluster.cpus}).fetchall()
        self.ranges = [(lo, hi) for _, lo, hi, _ in rows]
        actor = cluster.ray.remote(num_cpus=1, max_restarts=RETRIES, max_task_retries=RETRIES,
                                   scheduling_strategy="SPREAD")(JoinRange)
        self.actors = [actor.remote(features_glob, cfg, (lo, hi),
                                      str(cluster.work / f"range-{k}"), cluster.quiet)
                       for k, (lo, hi) in enumerate(self.ranges)]
        matches.reset_found(con)
        con.execute("create or replace temp table searched (part varchar, candidate bigint)").fetchall()
        con.execute("create or replace temp table members "
                    "(part varchar, member_order bigint, q double)").fetchall()
        log(f"matches: {n_refs:,} grasps in {len(self.ranges)} ranges of their first side bin "
            f"(sizes {', '.join(str(r[3]) for r in rows)}) on {len(self.actors)} Ray actors "
            f"({time.perf_counter() - t:.1f} s)")

    def bounds(self):
        tables = self.cluster.get([a.bounds.remote(self.parts) for a in self.actors], "matches: bounds")
        self._table("worst", tables)
        return self.con.execute("select count(*) from worst").fetchall()[0][0]

    def _table(self, name, tables):
        import pyarrow as pa

        self.con.register("range_rows", pa.concat_tables(tables))
        self.con.execute(f'create or replace temp table "{name}" as select * from range_rows').fetchall()
        self.con.unregister("range_rows")

    def _share(self, table, k):
        lo, hi = self.ranges[k]
        return self.con.sql(
            f'select t.* exclude (from_0) from (select x.*, r.from_0 from "{table}" as x join range_refs as r '
            "on r.part = x.part and r.candidate = x.candidate) as t where t.from_0 between $lo and $hi",
            params={"lo": lo, "hi": hi}).to_arrow_table()

    def search(self, what):
        t = time.perf_counter()
        con = self.con
        calls = []
        for k, a in enumerate(self.actors):
            todo = self._share("todo", k)
            if todo.num_rows:
                calls.append(a.search.remote(todo, self.parts, what))
        results = self.cluster.get(calls, f"matches: {what}")
        for found, _ in results:
            con.register("found_rows", found)
            con.execute("insert into found select part, candidate, match_part, member_order from found_rows").fetchall()
            con.execute("insert into members select distinct f.match_part, f.member_order, f.match_q "
                        "from found_rows as f anti join members as m "
                        "on m.part = f.match_part and m.member_order = f.member_order").fetchall()
            con.unregister("found_rows")
        n = con.execute("select count(*) from todo").fetchall()[0][0]
        con.execute("insert into searched select part, candidate from todo").fetchall()
        self.log(f"matches: {what}: {n:,} grasps over {len(calls)} ranges ({time.perf_counter() - t:.1f} s)")
        return {"grasps": n, "ranges": [s for _, s in results], "seconds": time.perf_counter() - t}

    def matches(self):
        paths = [str(self.cluster.work / f"matches-{k}.parquet") for k in range(len(self.actors))]
        calls = [a.write.remote(self._share("found", k), paths[k]) for k, a in enumerate(self.actors)]
        self.cluster.get(calls, "matches: writing the ranges")
        sql.view_parquet(self.con, "range_matches", paths)
        self.con.execute("create or replace temp table matches as select * from range_matches "
                         "order by part, candidate, match_part").fetchall()
        self.con.execute("drop view range_matches").fetchall()
        for a in self.actors:
            self.cluster.ray.kill(a)
        self.actors = []
        for p in paths:           # in matches.parquet now; free the disk before the run goes on
            Path(p).unlink(missing_ok=True)


def free_port():
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalCluster:
    """A Ray cluster of ``nodes`` nodes on 127.0.0.1 (a head and ``nodes - 1`` workers
    joined with ``ray start --address``), ``cpus`` CPUs each (None: this machine's), in a
    temp folder of its own; leaving the ``with`` stops only its processes (those that name
    the folder, and their children), not any other cluster of the machine. For the tests
    and the benches: a real cluster, the one a user starts by hand.

    Raises
    ------
    RuntimeError
        ``ray start`` failed (its output quoted).
    """

    def __init__(self, nodes=1, cpus=None, object_store_bytes=None):
        self.nodes, self.cpus, self.object_store_bytes = nodes, cpus, object_store_bytes
        self.address = self.temp_dir = None

    def __enter__(self):
        import subprocess
        import tempfile

        ray = str(Path(sys.executable).parent / "ray")
        self.temp_dir = tempfile.mkdtemp(prefix="smcog-ray-", dir="/tmp")    # short: Ray's socket paths
        port = free_port()
        self.address = f"127.0.0.1:{port}"
        common = ["--disable-usage-stats"] + (["--num-cpus", str(self.cpus)] if self.cpus else []) + (
            ["--object-store-memory", str(int(self.object_store_bytes))] if self.object_store_bytes else [])
        head = [ray, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
                "--temp-dir", self.temp_dir, "--include-dashboard", "false", *common]
        try:
            for cmd in [head] + [[ray, "start", "--address", self.address, *common]] * (self.nodes - 1):
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
                if proc.returncode:
                    raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
        except (RuntimeError, subprocess.TimeoutExpired, OSError) as e:
            self.__exit__()
            raise RuntimeError(f"cannot start a local Ray cluster: {e}") from None
        return self

    def processes(self):
        """The pids of this cluster's processes."""
        procs = {}
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                try:
                    cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                    state, ppid = (d / "stat").read_text().rsplit(")", 1)[1].split()[:2]
                except (OSError, ValueError, IndexError):
                    continue
                if state != "Z":          # a zombie has ended (whoever reaps it)
                    procs[int(d.name)] = (int(ppid), cmd)
        mine = {pid for pid, (_, cmd) in procs.items() if self.temp_dir in cmd and pid != os.getpid()}
        while True:
            kids = {pid for pid, (ppid, _) in procs.items() if ppid in mine} - mine
            if not kids:
                return mine
            mine |= kids

    def __exit__(self, *exc):
        import shutil
        import signal

        for sig, grace in ((signal.SIGTERM, 2.0), (signal.SIGKILL, 10.0)):   # the raylets linger on SIGTERM
            for pid in self.processes():
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.time() + grace
            while self.processes() and time.time() < deadline:
                time.sleep(0.1)
        shutil.rmtree(self.temp_dir, ignore_errors=True)

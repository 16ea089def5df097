"""A Ray cluster of real nodes on 127.0.0.1 for the tests and the benches: a head and
further nodes started with ``ray start``, as a user starts them by hand, and stopped
without touching any other cluster of the machine."""
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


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

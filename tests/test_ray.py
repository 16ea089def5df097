"""Ray (``--ray``): a real cluster on 127.0.0.1, a head and a second worker node started
with ``ray start``, one CPU each. The nightly and one family on it equal the local runs;
a SIGKILLed worker is retried to the same output, one killed on every try fails its
family only; a wrong address is a clear error (exit 2) with nothing written. The test
stops only the cluster it started."""
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline.core import generations
from pipeline.mesh import examples
from local_cluster import LocalCluster, free_port

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ["--config", str(ROOT / "configs" / "default.toml")]
# every run here and its local twin: a small window, no figures (test_report draws them)
FAST = ["--set", "quality.beta=5000", "--set", "report.figures=false"]
pytestmark = pytest.mark.ray
# a guard against a hang, not a speed test: on two cores a run on the test cluster took 43 s
# alone and over 300 s beside the suite's other worker (Ray's nodes share its cores)
RUN_TIMEOUT_S = 900


@pytest.fixture(scope="module")
def cluster():
    """A fresh two-node cluster (head + worker, one CPU each) on 127.0.0.1."""
    try:
        with LocalCluster(nodes=2, cpus=1, object_store_bytes=150 * 2**20) as c:
            yield {"address": c.address, "temp_dir": c.temp_dir}
    except RuntimeError as e:
        if os.environ.get("SMCOG_REQUIRE_RAY"):
            pytest.fail(str(e))
        pytest.skip(str(e))


def _run(*args, ray=None):
    cmd = [sys.executable, "-m", "pipeline", "run", *map(str, args), *CONFIG] + (["--ray", ray] if ray else [])
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _nightly(*args, ray=None):
    cmd = [sys.executable, str(ROOT / "jobs" / "nightly.py"), *map(str, args), *CONFIG] + (["--ray", ray] if ray else [])
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows(path):
    """A Parquet table's rows, sorted, NaN made comparable, timings left out."""
    t = pq.read_table(path)
    keep = [c for c in t.column_names if not c.endswith("seconds")]
    rows = [tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in r.values())
            for r in t.select(keep).to_pylist()]
    return sorted(rows, key=repr)


def _design(out):
    doc = json.loads((out / "design.json").read_text())
    return [(sorted(g["parts"]), g["quality"], {n: p["faces"] for n, p in g["placements"].items()}, g["contacts"])
            for g in doc["grasps"]]


def _same_run(a, b):
    """Two run folders hold the same results: every Parquet table row for row (timings
    aside), each part's candidates and feature views, and the design."""
    for rel in ("parts.parquet", "quality/windows.parquet", "quality/histogram.parquet", "matches.parquet",
                "descent.parquet", "cover.parquet", "design.parquet", "deflection.parquet"):
        assert _rows(a / rel) == _rows(b / rel), rel
    for stage in ("boundary", "candidates", "features"):
        files = sorted(p.relative_to(a) for p in (a / stage).glob("*/*.parquet"))
        assert files and files == sorted(p.relative_to(b) for p in (b / stage).glob("*/*.parquet"))
        for f in files:
            assert pq.read_table(a / f).equals(pq.read_table(b / f)), f
    assert _design(a) == _design(b)


def _kill_when(title, ready=lambda: True, times=1, timeout=120):
    """SIGKILL the worker whose process title starts with ``title`` once ``ready()``,
    ``times`` times (a new process each time); the pids killed."""
    killed, deadline = [], time.time() + timeout
    while len(killed) < times and time.time() < deadline:
        if ready():
            for d in Path("/proc").iterdir():
                try:
                    cmd = (d / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
                except OSError:
                    continue
                if d.name.isdigit() and cmd.startswith(title) and int(d.name) not in killed:
                    os.kill(int(d.name), signal.SIGKILL)
                    killed.append(int(d.name))
                    break
        time.sleep(0.05)
    return killed


def test_family_on_ray_equals_local(cluster, example_family, tmp_path):
    local = _run(example_family, "--out", tmp_path / "local", *FAST)
    _, err = local.communicate(timeout=RUN_TIMEOUT_S)
    assert local.returncode == 0, err
    proc = _run(example_family, "--out", tmp_path / "ray", *FAST, ray=cluster["address"])
    stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, stderr
    assert "2 ranges of their first side bin" in stderr     # the join was split over both nodes' CPUs
    _same_run(tmp_path / "local", tmp_path / "ray")


def test_the_clamps_search_runs_each_n_on_the_cluster(cluster, example_family, tmp_path):
    """candidates.clamps = auto with --ray: each n's child process connects to the same
    cluster (its join split over both nodes' CPUs), and the run folder shows the chosen n."""
    out = tmp_path / "auto"
    sets = ["candidates.clamps=auto", "candidates.max_clamps=3", "physics.sag_model=plate", "physics.max_sag_mm=1000"]
    proc = _run(example_family, "--out", out, *FAST, *[x for kv in sets for x in ("--set", kv)],
                ray=cluster["address"])
    stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, stderr
    assert "clamps 3: matches:" in stderr and "2 ranges of their first side bin" in stderr
    search = json.loads((out / "run.json").read_text())["clamps_search"]
    assert search["met"] and search["chosen"] == 3
    assert json.loads((out / "design.json").read_text()) == json.loads((out / "clamps-3" / "design.json").read_text())


def test_sigkilled_join_worker_is_retried_to_the_same_matches(cluster, example_family, tmp_path):
    full = ["--set", "matches.mode=full", *FAST]
    local = _run(example_family, "--out", tmp_path / "local", *full)
    _, err = local.communicate(timeout=RUN_TIMEOUT_S)
    assert local.returncode == 0, err
    proc = _run(example_family, "--out", tmp_path / "ray", *full, ray=cluster["address"])
    killed = _kill_when("ray::JoinRange.search")         # a range's actor, in the middle of its search
    stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert killed, "no join range was seen running: the kill did not happen"
    assert proc.returncode == 0, stderr
    _same_run(tmp_path / "local", tmp_path / "ray")
    assert pq.read_table(tmp_path / "ray" / "matches.parquet").num_rows > 5_000


def test_nightly_on_ray_equals_local_and_a_killed_family_is_retried(cluster, tmp_path):
    root = tmp_path / "families"
    examples.write_family(root / "plates", ["plate_hole", "plate_diagonal"])
    examples.write_family(root / "three")
    broken = root / "broken"
    examples.write_family(broken, ["plate_hole"])
    (broken / "cracked.stl").write_bytes(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0\n")
    local = _nightly(root, "--out", tmp_path / "local", "--quiet", *FAST)
    _, err = local.communicate(timeout=RUN_TIMEOUT_S)
    assert local.returncode == 1, err
    proc = _nightly(root, "--out", tmp_path / "ray", "--quiet", *FAST, ray=cluster["address"])
    # the family's worker dies after the family's window is written: the retry resumes
    def window_written(out=tmp_path / "ray" / "three"):        # in the generation the run is building
        gen = generations.building(out)
        manifest = gen / "manifest.json" if gen is not None else out / "none"
        try:
            return '"quality"' in manifest.read_text()
        except FileNotFoundError:
            return False
    killed = _kill_when("ray::smcog family three", ready=window_written)
    stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert killed and proc.returncode == 1, stderr
    assert "nightly: 3 families, 1 failed: broken" in stdout
    ray_rows, local_rows = (_rows(tmp_path / o / "nightly.parquet") for o in ("ray", "local"))
    assert [r[:-1] for r in ray_rows] == [r[:-1] for r in local_rows]   # all but the run folder
    for family in ("plates", "three"):
        assert _design(tmp_path / "ray" / family) == _design(tmp_path / "local" / family)
    _same_run(tmp_path / "local" / "three", tmp_path / "ray" / "three")


def test_family_whose_worker_dies_on_every_try_is_reported_failed(cluster, tmp_path):
    root = tmp_path / "families"
    examples.write_family(root / "doomed", ["plate_hole", "plate_diagonal"])
    examples.write_family(root / "plates", ["plate_hole", "plate_frame"])
    proc = _nightly(root, "--out", tmp_path / "out", "--quiet", *FAST, ray=cluster["address"])
    killed = _kill_when("ray::smcog family doomed", times=3)
    stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert len(killed) == 3 and proc.returncode == 1, stderr
    rows = {r["family"]: r for r in pq.read_table(tmp_path / "out" / "nightly.parquet").to_pylist()}
    assert rows["doomed"]["status"] == "failed" and "died on each of its 3 tries" in rows["doomed"]["error"]
    assert rows["plates"]["status"] == "designed"


def test_unreachable_cluster_is_a_clear_error_and_writes_nothing(example_family, tmp_path):
    address = f"127.0.0.1:{free_port()}"
    proc = _run(example_family, "--out", tmp_path / "out", ray=address)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 2 and f"--ray {address}: cannot reach a Ray cluster" in stderr
    assert not (tmp_path / "out").exists()
    proc = _nightly(tmp_path, "--out", tmp_path / "nightly", ray=address)
    proc.communicate(timeout=120)
    assert proc.returncode == 2 and not (tmp_path / "nightly").exists()


def test_without_ray_ray_is_not_imported():
    """Everything a run, the CLI and the nightly import, and a CLI that parses a run's
    arguments: no Ray (it is imported only with --ray)."""
    code = ("import sys; sys.path.insert(0, 'jobs'); import nightly, pipeline.cli, pipeline.run, pipeline.batch; "
            "pipeline.cli.parser().parse_args(['run', 'x']); print('ray' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.stdout.split()[-1:] == ["False"], proc.stderr


SPLIT_COVER_SEARCH = """
import json, pathlib, sys
sys.path.insert(0, 'tests')
import numpy as np
from helpers import family, join_and_brute_force
from pipeline.cluster import Cluster
from pipeline.core import config, sql, store
from pipeline.join import matches

address, folder = sys.argv[1], pathlib.Path(sys.argv[2])
rng = np.random.default_rng(2)
fam = family(rng, n_parts=3, per_part=40)
fam['p_far'] = (fam['p0'][0] * 7.0, fam['p0'][1])      # seven times larger: no match anywhere
cfg = config.load(None, ['matches.distance_tolerance=0.05', 'matches.friction=0.7'])
_, _, con, whole, _ = join_and_brute_force(fam, rng, cfg, folder, q_decimals=3)
rows = lambda c: sorted(map(repr, c.execute('select * from matches').fetchall()))
cluster = Cluster(address, quiet=True).for_run(lambda m: None, folder / 'work')
split_con = sql.connect()
sql.view_features(split_con, store.glob(folder / 'features'))
split_con.execute('create view candidates as select * from features where view = 0').fetchall()   # as a run has
split = matches.join(split_con, store.glob(folder / 'features'), cfg, log=lambda m: None, cluster=cluster)
print(json.dumps({'same': rows(con) == rows(split_con), 'rows': len(rows(con)),
                  'searched': [whole['searched'], split['searched']],
                  'singletons': [whole['singletons'], split['singletons']], 'cover': [whole['cover']['grasps'],
                  split['cover']['grasps'], whole['cover']['worst_q'], split['cover']['worst_q']]}))
"""


def test_the_cover_search_split_over_the_cluster_equals_the_whole_join(cluster, tmp_path):
    """No grasp common to all parts: the split join's cover search (each range's bounds
    gathered by the driver) searches the same grasps to the same matches as one process."""
    proc = subprocess.run([sys.executable, "-c", SPLIT_COVER_SEARCH, cluster["address"], str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["searched"] == ["cover", "cover"] and got["rows"] > 0
    assert got["same"] and got["singletons"][0] == got["singletons"][1]
    assert got["cover"][0] == got["cover"][1] == 2 and got["cover"][2] == got["cover"][3]

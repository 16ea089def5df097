"""The nightly batch over a folder of families: incremental, isolated failures, summary."""
import json
import shutil
import subprocess
import sys

import pyarrow.parquet as pq

from pipeline import batch, cli, run
from pipeline.core import config
from pipeline.mesh import examples

ROOT = run.Path(__file__).resolve().parent.parent
SETS = ["quality.beta=20000", "report.figures=false", "physics.sag_model=plate"]
FAST = [a for kv in SETS for a in ("--set", kv)]     # SETS on the command line


def nightly(*args):
    return cli.main(["nightly", *args])


def _design(out):
    doc = json.loads((out / "design.json").read_text())
    return [(sorted(g["parts"]), g["quality"], {n: p["faces"] for n, p in g["placements"].items()})
            for g in doc["grasps"]]


def test_nightly_incremental_and_isolated(tmp_path):
    root, out = tmp_path / "families", tmp_path / "out"
    examples.write_family(root / "plates", ["plate_hole", "plate_diagonal"])
    broken = root / "broken"
    examples.write_family(broken, ["plate_hole"])
    (broken / "cracked.stl").write_bytes(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0\n")

    assert nightly(str(root), "--out", str(out), "--quiet", *FAST) == 1
    rows = {r["family"]: r for r in pq.read_table(out / "nightly.parquet").to_pylist()}
    assert rows["plates"]["status"] == "designed" and rows["plates"]["grasps"] == 1
    assert rows["plates"]["search"] == "window"        # the window held a common grasp
    assert rows["broken"]["status"] == "failed" and "cracked.stl" in rows["broken"]["error"]

    # nothing changed: the family is read back, no stage output is rewritten
    stamp = {p: p.stat().st_mtime_ns for p in (out / "plates").rglob("*.parquet")}
    assert nightly(str(root), "--out", str(out), "--quiet", *FAST) == 1
    rows = {r["family"]: r for r in pq.read_table(out / "nightly.parquet").to_pylist()}
    assert rows["plates"]["status"] == "unchanged"
    assert {p: p.stat().st_mtime_ns for p in (out / "plates").rglob("*.parquet")} == stamp

    # a part added: the same design as a fresh run over the three parts
    examples.write_family(root / "plates", ["plate_frame"])
    shutil.rmtree(broken)
    assert nightly(str(root), "--out", str(out), "--quiet", *FAST) == 0
    rows = {r["family"]: r for r in pq.read_table(out / "nightly.parquet").to_pylist()}
    assert list(rows) == ["plates"] and rows["plates"]["parts"] == 3
    cfg = config.load(ROOT / "configs" / "default.toml", SETS)
    run.run(root / "plates", tmp_path / "fresh", cfg, log=lambda m: None)
    assert _design(out / "plates") == _design(tmp_path / "fresh")
    assert sorted(_design(out / "plates")[0][0]) == sorted(examples.SHAPES)


def test_search_depth_says_how_far_the_search_went():
    assert batch.search_depth({"enabled": False, "ran": False}) == "window only"
    assert batch.search_depth({"enabled": True, "ran": True, "stopped": "floor", "levels": [{}, {}],
                                 "lowest_q": 0.25}) == "descent: floor, 2 levels, down to Q = 0.25"


def test_the_nightly_job_is_the_cli_for_schedulers(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "jobs" / "nightly.py"), str(tmp_path / "none")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "families folder not found" in proc.stderr


def test_make_nightly_needs_root():
    proc = subprocess.run(["make", "--no-print-directory", "nightly"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode != 0 and "usage: make nightly ROOT=" in proc.stdout

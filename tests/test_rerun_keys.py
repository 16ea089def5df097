"""A rerun into a run folder with one config key changed gives the outputs of a fresh
run with that key: every cache key covers what its stage reads. The keys are walked
from the config defaults, so a new key is covered too (it needs an entry in OTHER)."""
import copy
import json
import shutil

import pyarrow.parquet as pq
import pytest

from pipeline import run
from pipeline.core import config

# the figures are test_report's; the plate keeps 90 runs fast (the shell's own keys are
# rerun from the shell's OTHER value below, and its runs in test_physics and test_shell);
# 12 grasps ranked by physics when a key sets a rank other than q (OTHER's 3 still differs)
BASE = ["quality.beta=5000", "report.figures=false", "physics.sag_model=plate", "cover.physics_top=12"]
# another valid value for every key of the stages that cache (a new key must be added)
OTHER = {
    "boundary.layers": 4,
    "boundary.forbidden": [{"part": "*", "sphere": [200.0, 150.0, 0.0, 40.0]}],
    "quality.measure": "paper",
    "quality.beta": 4000,
    "quality.histogram_bins": 4096,
    "quality.sample_size": 200000,
    "quality.seed": 1,
    "descent.enabled": False,
    "descent.q_floor": 0.6,
    "descent.beta": 1000,
    "descent.per_cell": 2,
    "descent.seconds": 100.0,
    "descent.candidates": 1000,
    "candidates.clamps": 4,
    "candidates.max_clamps": 4,
    "candidates.clamps_seconds": 100.0,
    "candidates.min_clamp_spacing": 60.0,
    "candidates.min_height_ratio": 0.1,
    "candidates.max_memory_gib": 5.0,
    "matches.distance_tolerance": 0.04,
    "matches.friction": 0.5,
    "matches.mode": "full",
    "matches.bins_per_range": 3,
    "matches.memory_gib": 3.0,
    "matches.position_tolerance_mm": 20.0,
    "cover.rank": "epsilon",
    "cover.physics_top": 3,
    "cover.targets_top": 3,
    "physics.cone_edges": 6,
    "physics.acceleration_g": 0.5,
    "physics.clamp_force_n": 300.0,
    "physics.pad_radius_mm": 25.0,
    "physics.sag_model": "shell",
    "physics.nonlinear": True,
    "physics.shell_mesh": "part",
    "physics.shell_element_mm": 40.0,
    "physics.shell_refine": 1,
    "physics.solver_timeout_s": 0.001,
    "physics.max_sag_mm": 5.0,
    "physics.min_safety_factor": 3.0,
    "physics.youngs_modulus_gpa": 70.0,
    "physics.poisson": 0.33,
    "physics.density_kg_m3": 2700.0,
    "physics.thickness_mm": 1.5,
    "report.figures": True,
}
KEYS = [f"{s}.{k}" for s in ("boundary", "quality", "candidates", "matches", "descent", "cover", "physics",
                                              "report")
        for k in config.DEFAULTS[s]]
# every table a stage after parts writes, with the columns that order its rows
TABLES = {"boundary": ["part", "face"], "quality/windows.parquet": ["part"],
          "candidates": ["part", "candidate"], "matches.parquet": ["part", "candidate", "match_part"],
          "cover.parquet": ["part", "candidate"], "ranking.parquet": ["part", "candidate"],
          "design.parquet": ["grasp", "part", "clamp"], "deflection.parquet": ["grasp", "part", "x", "y", "z"]}


def _outputs(out):
    got = {name: pq.read_table(out / name, partitioning=None).sort_by([(c, "ascending") for c in order])
           for name, order in TABLES.items()}
    got["design"] = json.loads((out / "design.json").read_text())["grasps"]
    return got


def _assert_same(a, b, key):
    for name in a:
        if name == "design":
            assert a[name] == b[name], f"{key}: design.json differs"
        else:
            assert a[name].equals(b[name]), f"{key}: {name} differs ({a[name].num_rows} vs {b[name].num_rows} rows)"


@pytest.fixture(scope="module")
def base_run(example_family, tmp_path_factory):
    out = tmp_path_factory.mktemp("base") / "r"
    run.run(example_family, out, config.load(None, BASE), log=lambda m: None)
    return out


def test_every_key_has_another_value():
    assert sorted(KEYS) == sorted(OTHER), "give each new config key another valid value in OTHER"


@pytest.mark.parametrize("key", KEYS)
def test_rerun_with_a_key_changed_equals_a_fresh_run(example_family, base_run, tmp_path, key):
    section, name = key.split(".")
    cfg = config.load(None, BASE)
    assert OTHER[key] != cfg[section][name]
    cfg[section][name] = copy.deepcopy(OTHER[key])
    config.validate(cfg)
    rerun = tmp_path / "rerun"
    shutil.copytree(base_run, rerun)
    run.run(example_family, rerun, cfg, log=lambda m: None)
    fresh = tmp_path / "fresh"
    run.run(example_family, fresh, copy.deepcopy(cfg), log=lambda m: None)
    _assert_same(_outputs(rerun), _outputs(fresh), key)


def test_every_config_key_is_read_by_a_stage():
    """The family key (the last stage's) covers the config only through the stages' keys,
    so every key must be declared by some stage of the table, or be the clamps search's
    (candidates.clamps = auto), which runs every stage once per n with those keys fixed."""
    declared = {k for s in run.STAGES for k in s.keys}
    for section, values in config.DEFAULTS.items():
        for name in values:
            key = f"{section}.{name}"
            assert key in declared or config.KEYS[key].stages == ("search",), f"no stage reads {key}"

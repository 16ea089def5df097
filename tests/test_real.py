"""The whole pipeline on real CAD and shell families (../shared): a verified design on
each, forbidden zones kept clear, a part with no grasp in the family window served."""
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline import run
from pipeline.core import config
from pipeline.mesh import boundary, examples, parts
from pipeline.core.errors import InputError

from helpers import assert_list_estimates

ROOT = run.Path(__file__).resolve().parent.parent


def _run(folder, out, overrides=()):
    cfg = config.load(ROOT / "configs" / "default.toml", list(overrides))
    return run.run(folder, out, cfg, log=lambda m: None), cfg


def _check_design(out, result, names):
    doc = json.loads((out / "design.json").read_text())
    assert result["grasps"] >= 1 and not result["uncovered"]
    served = {p for g in doc["grasps"] for p in g["placements"]}
    assert served == set(names)
    assert result["verified_placements"] == sum(len(g["placements"]) for g in doc["grasps"])
    return doc


def test_openamr_thin_solids(shared, tmp_path):
    folder = shared / "real" / "openamr"
    result, _ = _run(folder, tmp_path / "r")
    names = [f.name[: -len(".STEP")] for f in sorted(folder.iterdir())]
    doc = _check_design(tmp_path / "r", result, names)
    table = pq.read_table(tmp_path / "r" / "parts.parquet").to_pydict()
    assert set(table["sheet"]) == {"larger skin of a thin solid"}
    assert all(s.startswith("gmsh") for s in table["mesher"])
    assert all(0.7 < t < 2.2 for t in table["thickness_mm"])
    # every contact is a skin triangle's centroid: on the part's own surface
    for g in doc["grasps"]:
        for name, pl in g["placements"].items():
            p = parts.load(folder / f"{name}.STEP", config.load(None))
            tri = p.vertices[p.faces[pl["faces"]]]
            assert np.allclose(tri.mean(axis=1), pl["points"], atol=1e-6)
    for name in names:   # the figure of every band, to check the reduction by eye
        assert (tmp_path / "r" / "figures" / "boundary" / f"{name}.png").stat().st_size > 10_000
    # the paper's window keeps one Motor-bracket grasp and needs two grippers; the descent
    # below it, led by the Motor bracket, finds one gripper for all six parts
    motor = "MMP.03.00.00.003_Motor_bracket"
    d = result["descent"]
    assert d["ran"] and d["leader"] == motor and d["stopped"] == "common"
    assert result["candidates"][motor] > 10_000
    assert result["common"] and result["grasps"] == 1
    assert assert_list_estimates(result) >= 1, "the join's size estimate, checked on a list of 10,000 members or more"
    # the shell solved every placement (a 22-36 mm sag on the 0.79 mm side panel and cover)
    for pl in doc["grasps"][0]["placements"].values():
        assert pl["sag_model"].startswith("CalculiX S6") and pl["sag_mm"] > 0, pl["sag_reason"]


def test_step_family_with_a_forbidden_zone(shared, tmp_path):
    folder = shared / "parts" / "step3"
    free, _ = _run(folder, tmp_path / "free", ["report.figures=false"])
    _check_design(tmp_path / "free", free, ["angle_c", "plate_a", "plate_b"])
    doc = json.loads((tmp_path / "free" / "design.json").read_text())
    # forbid the spot where the free design puts its first clamp on plate_a
    spot = doc["grasps"][0]["placements"]["plate_a"]["points"][0]
    toml = tmp_path / "zone.toml"
    toml.write_text((ROOT / "configs" / "default.toml").read_text()
                    + f'\n[[boundary.forbidden]]\npart = "plate_a"\nsphere = [{spot[0]}, {spot[1]}, {spot[2]}, 40.0]\n')
    cfg = config.load(toml, ["report.figures=false"])
    zoned = run.run(folder, tmp_path / "zoned", cfg, log=lambda m: None)
    doc = _check_design(tmp_path / "zoned", zoned, ["angle_c", "plate_a", "plate_b"])
    for g in doc["grasps"]:
        pts = np.array(g["placements"]["plate_a"]["points"])
        assert (np.linalg.norm(pts - spot, axis=1) > 40.0).all()
    band = pq.read_table(tmp_path / "zoned" / "boundary" / "part=plate_a" / "data.parquet").to_pydict()
    xyz = np.column_stack([band["x"], band["y"], band["z"]])
    assert (np.linalg.norm(xyz - spot, axis=1) > 40.0).all()


def test_shells_mixed_family(shared, tmp_path):
    folder = shared / "real" / "shells"
    # the paper's single window: the coarse hood's own window serves it (the descent below
    # the window finds one grasp for all five, bench/bench_descent.py)
    result, _ = _run(folder, tmp_path / "r", ["descent.enabled=false", "report.figures=false"])
    names = [f.stem for f in sorted(folder.iterdir())]
    doc = _check_design(tmp_path / "r", result, names)
    # the coarse hood has no triple in the family window: it gets its own
    assert "04_lsopt_car6_hood_shell" in result["window"]["own"]
    # and the design says so, per placement, as does the report's design table
    sources = {n: pl["window_source"] for g in doc["grasps"] for n, pl in g["placements"].items()}
    assert sources["04_lsopt_car6_hood_shell"] == "own"
    assert sources == {n: "own" if n in result["window"]["own"] else "family" for n in names}
    rows = pq.read_table(tmp_path / "r" / "design.parquet").to_pydict()
    assert {(p, w) for p, w in zip(rows["part"], rows["window_source"])} == set(sources.items())
    assert "window_source" in (tmp_path / "r" / "report.html").read_text()
    table = pq.read_table(tmp_path / "r" / "parts.parquet").to_pydict()
    i = table["part"].index("03_ncac_taurus_wheel_rim_shell")
    assert table["t_junction_edges"][i] == 168
    # the shell solves every placement, T-junctions included; the 139 kg body shell at three
    # clamps is nearly free to turn, and the run says its sag is no shape
    for name, pl in doc["grasps"][0]["placements"].items():
        assert pl["sag_model"].startswith("CalculiX S6") and pl["sag_mm"] > 0, (name, pl["sag_reason"])
    body = [w for w in result["warnings"] if "05_lsopt_car6_body_shell" in w and "larger than the part" in w]
    assert len(body) == 1


def test_forbidden_zone_removes_band_triangles(example_family):
    p = parts.load(example_family / "plate_hole.stl")
    full = boundary.band(p, 3)
    zone = {"part": "plate_hole", "box": [[-1.0, -1.0, -50.0], [60.0, 60.0, 50.0]]}
    cut = boundary.band(p, 3, [zone])
    xyz = np.column_stack([full["x"], full["y"], full["z"]])
    inside = boundary.forbidden_mask(xyz, [zone])
    assert inside.sum() > 10
    assert sorted(cut["face"]) == sorted(np.asarray(full["face"])[~inside])


@pytest.mark.parametrize("zone, message", [
    ('part = "a"\nbox = [[0, 0, 0], [1, 1]]', "box must be"),
    ('part = "a"\nsphere = [0, 0, 0, -1]', "r > 0"),
    ('part = "a"', "exactly one of"),
    ('box = [[0, 0, 0], [1, 1, 1]]', "part ="),
])
def test_bad_forbidden_zone(tmp_path, zone, message):
    toml = tmp_path / "c.toml"
    toml.write_text(f"[[boundary.forbidden]]\n{zone}\n")
    with pytest.raises(InputError, match=message):
        config.load(toml)


def test_units_mistake_is_flagged(example_family):
    loaded = [parts.load(f) for f in parts.discover(example_family)]
    assert parts.scale_outliers(loaded) == []
    loaded[1].vertices = loaded[1].vertices * 1000.0     # a part exported in um
    flagged = parts.scale_outliers(loaded)
    assert [f[0] for f in flagged] == [loaded[1].name]
    assert flagged[0][2] == pytest.approx(1000.0, rel=0.5)
    assert examples.SHAPES

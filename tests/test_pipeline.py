"""The whole pipeline on real meshes: planted grasp, invariance, the paper's doors, bad input."""
import json
import shutil

import numpy as np
import pytest
import trimesh

from pipeline import cli, run
from pipeline.core import config
from pipeline.mesh import examples

from helpers import off, rotation

FAST = ["quality.beta=20000", "report.figures=false"]   # the figures are test_report's
PLATE = [*FAST, "physics.sag_model=plate"]   # where the subject is not the sag (the shell:
                                            # test_planted_common_grasp and test_shell's)


def _run(parts, out, overrides=FAST, path="configs/default.toml"):
    cfg = config.load(run.Path(__file__).resolve().parent.parent / path, overrides)
    return run.run(parts, out, cfg, log=lambda m: None)


def test_planted_common_grasp(example_family, tmp_path):
    result = _run(example_family, tmp_path / "r")
    assert result["common"] and result["grasps"] == 1
    doc = json.loads((tmp_path / "r" / "design.json").read_text())
    g = doc["grasps"][0]
    assert sorted(g["parts"]) == sorted(examples.SHAPES)
    c = examples.CORNER
    for name, pl in g["placements"].items():
        pts = np.array(pl["points"])
        # every clamp sits in one of the three shared corners, one clamp per corner
        corner = [(x < c and y < c, x > examples.WIDTH - c and y < c, x < c and y > examples.HEIGHT - c)
                  for x, y, _ in pts]
        assert all(any(k) for k in corner), name
        assert sorted(np.argmax(k) for k in corner) == [0, 1, 2], name
        assert max(abs(e) for e in pl["distance_error"]) <= 0.05
        assert max(pl["axis_angle_deg"]) <= 35.0
        # the gripper contacts are where the transform puts the part's points
        t = np.array(pl["transform"])
        moved = pts @ t[:3, :3].T + t[:3, 3]
        d_part = np.linalg.norm(moved[:, None] - moved[None], axis=2)
        d_grip = np.linalg.norm(np.array(g["contacts"])[:, None] - np.array(g["contacts"])[None], axis=2)
        assert np.allclose(d_part, d_grip, rtol=0.05, atol=1e-9)
    assert result["verified_placements"] == 3


def test_rigid_motion_and_shuffled_faces(example_family, tmp_path):
    family = tmp_path / "family"
    shutil.copytree(example_family, family)
    src = trimesh.load(family / "plate_hole.stl", process=False)
    rng = np.random.default_rng(5)
    v = src.vertices @ rotation(rng).T + rng.uniform(-500, 500, 3)
    (family / "moved.off").write_bytes(off(v, src.faces[rng.permutation(len(src.faces))]))
    _run(example_family, tmp_path / "base", PLATE)
    moved = _run(family, tmp_path / "moved", PLATE)
    assert moved["common"]
    assert moved["candidates"]["moved"] == moved["candidates"]["plate_hole"]
    import duckdb
    con = duckdb.connect()
    rows = con.execute(
        "select part, round(side_0, 3), round(side_1, 3), round(side_2, 3), round(q, 9) "
        "from read_parquet($1) where part in ('moved', 'plate_hole') order by all",
        [str(tmp_path / "moved" / "candidates" / "*" / "*.parquet")]).fetchall()
    a = [r[1:] for r in rows if r[0] == "plate_hole"]
    b = [r[1:] for r in rows if r[0] == "moved"]
    assert a == b
    # the best common grasp is as good as without the moved copy
    d_base = json.loads((tmp_path / "base" / "design.json").read_text())
    d_moved = json.loads((tmp_path / "moved" / "design.json").read_text())
    assert d_moved["grasps"][0]["worst_q"] == pytest.approx(d_base["grasps"][0]["worst_q"], rel=1e-9)


def test_doors4_paper(shared, tmp_path):
    # the doors' shells are test_viewer's and bench_physics' (this test reads no sag)
    result = _run(shared / "parts" / "doors4", tmp_path / "doors", overrides=["report.figures=false",
                  "physics.sag_model=plate"], path="configs/paper.toml")
    assert result["common"], result
    assert 2100 <= min(result["boundary_triangles"].values())
    assert max(result["boundary_triangles"].values()) <= 2450
    assert result["verified_placements"] == 4
    doc = json.loads((tmp_path / "doors" / "design.json").read_text())
    assert sorted(doc["grasps"][0]["parts"]) == ["door_1", "door_2", "door_3", "door_4"]


def _cli(capsys, *args):
    code = cli.main(["run", *map(str, args), "--quiet"])
    return code, capsys.readouterr().err


def _broken_stl(family):
    (family / "broken.stl").write_bytes(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 1 2\n")


def _empty_ply(family):
    (family / "empty.ply").write_bytes(b"")


def _solid(family):
    trimesh.creation.box(extents=(100, 100, 100)).export(family / "solid.stl")


def _no_change(family):
    pass


@pytest.mark.parametrize("folder, words", [
    ("nope", ["nope", "not found"]),
    ("empty", ["no part files"]),
    ("one", ["plate_hole.stl", "at least 2"])])
def test_bad_parts_folder(example_family, tmp_path, capsys, folder, words):
    if folder == "empty":
        (tmp_path / "empty").mkdir()
    if folder == "one":
        (tmp_path / "one").mkdir()
        shutil.copy(example_family / "plate_hole.stl", tmp_path / "one")
    code, err = _cli(capsys, tmp_path / folder)
    assert code == 2 and all(w in err for w in words), err


@pytest.fixture(scope="module")
def good_run(example_family, tmp_path_factory):
    """A complete run, the run folder that bad input must leave untouched."""
    out = tmp_path_factory.mktemp("good") / "out"
    assert cli.main(["run", str(example_family), "--out", str(out), "--quiet", "--set", "quality.beta=20000",
                     "--set", "report.figures=false", "--set", "physics.sag_model=plate"]) == 0
    return out


@pytest.mark.parametrize("spoil, extra, words", [
    (_broken_stl, [], ["broken.stl"]),
    (_empty_ply, [], ["empty.ply", "empty file"]),
    (_solid, [], ["solid.stl", "closed"]),
    (_no_change, ["--set", "quality.beta=1000000000"], ["quality.beta", "GiB"]),
    (_no_change, ["--set", "quality.measure=biggest"], ["quality.measure"])])
def test_bad_input_leaves_the_run_folder_untouched(example_family, good_run, tmp_path, capsys, spoil, extra, words):
    family = tmp_path / "family"
    shutil.copytree(example_family, family)
    out = tmp_path / "out"
    shutil.copytree(good_run, out)
    capsys.readouterr()
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    spoil(family)
    code, err = _cli(capsys, family, "--out", out, *extra)
    assert code == 2 and all(w in err for w in words), err
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before


def test_common_grasps_are_counted_once(example_family, tmp_path):
    """A part and a rigidly moved copy of it: every grasp of the one is a grasp of the
    other, found from both sides; it is one grasp, so the count is at most one part's
    candidates (not the reference rows of both parts)."""
    family = tmp_path / "family"
    family.mkdir()
    src = trimesh.load(example_family / "plate_hole.stl", process=False)
    trimesh.Trimesh(src.vertices, src.faces, process=False).export(family / "plate.ply")
    rng = np.random.default_rng(3)
    v = src.vertices @ rotation(rng).T + rng.uniform(-500, 500, 3)
    (family / "moved.off").write_bytes(off(v, src.faces))
    result = _run(family, tmp_path / "r", [*PLATE, "matches.mode=full"])
    assert result["common"]
    import duckdb
    both = duckdb.connect().execute("select count(*) from read_parquet($1) where n_parts = 2",
                                    [str(tmp_path / "r" / "cover.parquet")]).fetchall()[0][0]
    n = result["grasps_common_to_all"]
    assert 0 < n <= min(result["candidates"].values())
    assert both > 1.5 * n          # both parts' rows: each grasp found from both sides

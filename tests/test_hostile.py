"""Hostile part names: quotes, SQL fragments, spaces, unicode, leading dashes, dots.
They are only names: the run works, outputs stay inside the run folder, and the SQL
session treats them as data. And bad part files: one clear error naming the file."""
import io
import json
import shutil

import pyarrow.parquet as pq
import pytest

from pipeline import cli
from pipeline.mesh import parts
from pipeline.output import session

from helpers import off

NAMES = ["x'); drop table candidates; --", "-rf plate", "ünï cödé plate", "..dots..plate"]


@pytest.fixture(scope="module")
def hostile_run(example_family, tmp_path_factory):
    """The example family under hostile names, run once: (family folder, run folder, names)."""
    tmp = tmp_path_factory.mktemp("hostile")
    family = tmp / "family"
    family.mkdir()
    for src, name in zip(sorted(example_family.iterdir()), NAMES):
        shutil.copy(src, family / f"{name}.stl")
    out = tmp / "run"
    code = cli.main(["run", str(family), "--out", str(out), "--quiet", "--set", "quality.beta=20000"])
    return family, out, NAMES[: len(list(example_family.iterdir()))], code


def test_hostile_names_get_a_common_grasp(hostile_run):
    _, out, names, code = hostile_run
    assert code == 0
    doc = json.loads((out / "design.json").read_text())
    assert sorted(doc["grasps"][0]["parts"]) == sorted(names)
    assert sorted(pq.read_table(out / "parts.parquet")["part"].to_pylist()) == sorted(names)


def test_hostile_names_write_only_inside_the_run_folder(hostile_run):
    family, out, _, _ = hostile_run
    for f in out.parent.rglob("*"):
        if f.is_file() and not f.is_relative_to(family):
            assert f.resolve().is_relative_to(out.resolve()), f


def test_hostile_names_get_one_partition_folder_each(hostile_run):
    _, out, names, _ = hostile_run
    parts_dirs = sorted(p.name for p in (out / "candidates").iterdir())
    assert len(parts_dirs) == len(names) and all("/" not in d for d in parts_dirs)


def test_hostile_names_are_data_in_the_sql_session(hostile_run):
    _, out, _, _ = hostile_run
    con, _ = session.connect(out)
    buf = io.StringIO()
    session.execute(con, "select part, count(*) from candidates group by part order by part;", buf)
    assert "drop table candidates" in buf.getvalue()
    assert con.execute("select count(*) from candidates where part = $1", [NAMES[0]]).fetchone()[0] > 0


def _bad(tmp_path, example_family, name, data):
    family = tmp_path / "bad"
    shutil.copytree(example_family, family)
    (family / name).write_bytes(data)
    return family


CASES = {
    "nan coordinates": ("nan.off", off([[0, 0, 0], [1, 0, float("nan")], [0, 1, 0]], [[0, 1, 2]]), "NaN or infinity"),
    "infinite coordinates": ("inf.off", off([[0, 0, 0], [1, 0, float("inf")], [0, 1, 0]], [[0, 1, 2]]), "NaN or infinity"),
    "a single triangle": ("one.off", off([[0, 0, 0], [100, 0, 0], [0, 100, 0]], [[0, 1, 2]]), "fewer than 3 boundary triangles"),
    "a vertex that does not exist": ("ghost.off", off([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 7]]),
                                     "cannot read mesh: OFF file has a face index outside the range of its vertices"),
    "truncated PLY": ("cut.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n", "cannot read mesh"),
    "empty STEP": ("void.step", b"", "empty file"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_part_file(example_family, tmp_path, capsys, case):
    name, data, message = CASES[case]
    family = _bad(tmp_path, example_family, name, data)
    code = cli.main(["run", str(family), "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and name in err and message in err, err


def test_same_part_twice(example_family, tmp_path, capsys):
    family = tmp_path / "twice"
    shutil.copytree(example_family, family)
    shutil.copy(family / "plate_hole.stl", family / "plate_hole copy.stl")
    code = cli.main(["run", str(family), "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "plate_hole copy.stl" in err and "same part as" in err


def test_repairable_mesh_faults(example_family, tmp_path):
    """Zero-area and duplicate triangles, unmerged vertices, mixed winding and 1e9 mm
    coordinates in one part: dropped, merged or harmless, and the common grasp is found."""
    import numpy as np
    import trimesh

    family = tmp_path / "family"
    shutil.copytree(example_family, family)
    src = trimesh.load(family / "plate_hole.stl", process=False)     # STL: every corner its own vertex
    (family / "plate_hole.stl").unlink()
    v = np.asarray(src.vertices, dtype=np.float64) + 1e9               # far from the origin
    f = np.asarray(src.faces).copy()
    rng = np.random.default_rng(2)
    flip = rng.random(len(f)) < 0.5
    f[flip] = f[flip][:, ::-1]                                         # inconsistent winding
    f = np.vstack([f, f[:7][:, [1, 2, 0]], [[f[0, 0], f[0, 1], f[0, 1]]]])   # 7 duplicates, 1 degenerate
    (family / "plate_hole.off").write_bytes(off(v, f))
    out = tmp_path / "run"
    assert cli.main(["run", str(family), "--out", str(out), "--quiet", "--set", "quality.beta=20000",
                     "--set", "report.figures=false"]) == 0
    result = json.loads((out / "run.json").read_text())
    assert result["common"]
    assert any("dropped 1 zero-area and 7 duplicate triangles" in w for w in result["warnings"])
    row = {r["part"]: r for r in pq.read_table(out / "parts.parquet").to_pylist()}["plate_hole"]
    assert row["degenerate_triangles"] == 1 and row["duplicate_triangles"] == 7
    assert row["boundary_loops"] == 2          # outline and hole: the vertices were merged


def test_part_smaller_than_the_clamp_spacing(example_family, tmp_path, capsys):
    import trimesh

    family = tmp_path / "family"
    shutil.copytree(example_family, family)
    small = trimesh.load(family / "plate_hole.stl", process=False)
    small.vertices = small.vertices * 0.05                             # 20 x 15 mm
    small.export(family / "tiny.stl")
    code = cli.main(["run", str(family), "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "tiny.stl: no valid 3-clamp grasp" in err and "min_clamp_spacing" in err


def test_a_zero_area_sliver_makes_no_inner_boundary(tmp_path):
    """A 10 x 10 grid of 10 mm squares whose quad (p, q, r, s) at (50, 50) is split with a
    collinear sliver (p, m, r), m the midpoint of p-r (a CAD T-vertex fix-up): the sheet
    still has one boundary loop, no mid-sheet triangle is a boundary triangle, and the
    sliver is in the mesh (counted) but not in the band."""
    import numpy as np

    from pipeline.mesh import boundary

    n = 11
    verts = [(10.0 * i, 10.0 * j, 0.0) for j in range(n) for i in range(n)]
    vid = lambda i, j: j * n + i          # noqa: E731
    faces = []
    for j in range(n - 1):
        for i in range(n - 1):
            p, q, r, s = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
            if (i, j) == (5, 5):
                verts.append((55.0, 55.0, 0.0))
                m = len(verts) - 1
                faces += [(p, q, m), (m, q, r), (p, m, r), (p, r, s)]
            else:
                faces += [(p, q, r), (p, r, s)]
    path = tmp_path / "grid.off"
    path.write_bytes(off(verts, faces))
    part = parts.load(path)
    assert part.topology["boundary_loops"] == 1
    assert part.topology["sliver_triangles"] == 1
    b = boundary.band(part, 1)
    xy = np.column_stack([b["x"], b["y"]])
    edge_distance = np.minimum(xy, 100.0 - xy).min(axis=1)
    assert (edge_distance < 10.0).all(), xy[edge_distance >= 10.0]
    sliver = faces.index((vid(5, 5), len(verts) - 1, vid(6, 6)))
    assert sliver not in set(boundary.band(part, 10)["face"].tolist())


def test_one_line_escapes_what_a_terminal_would_not_print():
    from pipeline.core.errors import one_line

    assert one_line("a\nb\x1b[2J\u2028\u202ec\x85.stl") == "a\\nb\\x1b[2J\\u2028\\u202ec\\x85.stl"
    assert one_line("ünï cödé 🇺🇸 中.stl") == "ünï cödé 🇺🇸 中.stl"
    assert len(one_line("".join(map(chr, range(0x20)))).splitlines()) == 1


def test_an_error_naming_a_file_with_a_newline_is_one_line(example_family, tmp_path, capsys):
    family = _bad(tmp_path, example_family, "bad\nname\x1b[2J.stl", b"")
    code = cli.main(["run", str(family), "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "bad\\nname\\x1b[2J.stl: empty file" in err, err


def test_an_stl_far_from_the_origin_is_flagged_for_its_float32_step(example_family, tmp_path):
    """An STL moved 1e9 mm away holds its corners on a 64 mm float32 grid: a warning names
    the file and the step (the part in OFF at the same place, doubles, is fine)."""
    import trimesh

    from pipeline import run
    from pipeline.core import config
    from pipeline.core.errors import InputError

    src = trimesh.load(example_family / "plate_hole.stl", process=False)
    assert parts.float32_step_mm(parts.load(example_family / "plate_hole.stl")) is None    # at the origin
    family = tmp_path / "family"
    shutil.copytree(example_family, family)
    trimesh.Trimesh(src.vertices + 1e9, src.faces, process=False).export(family / "plate_hole.stl")
    (family / "plate_frame.stl").unlink()
    (family / "plate_frame.off").write_bytes(off(trimesh.load(example_family / "plate_frame.stl").vertices + 1e9,
                                                  trimesh.load(example_family / "plate_frame.stl").faces))
    step, largest, size = parts.float32_step_mm(parts.load(family / "plate_hole.stl"))
    assert step == 64.0 and largest > 1e9 and parts.float32_step_mm(parts.load(family / "plate_frame.off")) is None
    lines = []
    try:
        run.run(family, tmp_path / "r", config.load(None, ["quality.beta=20000"]), log=lines.append)
    except InputError:
        pass                                 # what the distorted part leaves may hold no grasp
    flagged = [m for m in lines if "single precision" in m]
    assert len(flagged) == 1 and "plate_hole.stl" in flagged[0] and "step between two values is 64 mm" in flagged[0]

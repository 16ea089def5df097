"""Hostile part names: quotes, SQL fragments, spaces, unicode, leading dashes, dots.
They are only names: the run works, outputs stay inside the run folder, and the SQL
session treats them as data."""
import io
import json
import shutil

import pyarrow.parquet as pq

from pipeline import cli
from pipeline.mesh import parts
from pipeline.output import session

NAMES = ["x'); drop table candidates; --", "-rf plate", "ünï cödé plate", "..dots..plate"]


def test_hostile_names(example_family, tmp_path, capsys):
    family = tmp_path / "family"
    family.mkdir()
    for src, name in zip(sorted(example_family.iterdir()), NAMES):
        shutil.copy(src, family / f"{name}.stl")
    out = tmp_path / "run"
    code = cli.main(["run", str(family), "--out", str(out), "--quiet", "--set", "quality.beta=20000"])
    assert code == 0, capsys.readouterr().err
    names = NAMES[: len(list(example_family.iterdir()))]
    doc = json.loads((out / "design.json").read_text())
    assert sorted(doc["grasps"][0]["parts"]) == sorted(names)
    assert sorted(pq.read_table(out / "parts.parquet")["part"].to_pylist()) == sorted(names)
    # every output lies inside the run folder, one partition folder per part
    for f in tmp_path.rglob("*"):
        if f.is_file() and not f.is_relative_to(family):
            assert f.resolve().is_relative_to(out.resolve()), f
    parts_dirs = sorted(p.name for p in (out / "candidates").iterdir())
    assert len(parts_dirs) == len(names) and all("/" not in d for d in parts_dirs)
    # the SQL session: names are data, the candidates table is still there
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


def _off(vertices, faces):
    lines = ["OFF", f"{len(vertices)} {len(faces)} 0"] + [" ".join(map(str, v)) for v in vertices]
    return ("\n".join(lines + [f"3 {a} {b} {c}" for a, b, c in faces]) + "\n").encode()


import pytest  # noqa: E402

CASES = {
    "nan coordinates": ("nan.off", _off([[0, 0, 0], [1, 0, float("nan")], [0, 1, 0]], [[0, 1, 2]]), "NaN or infinity"),
    "infinite coordinates": ("inf.off", _off([[0, 0, 0], [1, 0, float("inf")], [0, 1, 0]], [[0, 1, 2]]), "NaN or infinity"),
    "a single triangle": ("one.off", _off([[0, 0, 0], [100, 0, 0], [0, 100, 0]], [[0, 1, 2]]), "fewer than 3 boundary triangles"),
    "a vertex that does not exist": ("ghost.off", _off([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 7]]), "notexist"),
    "truncated PLY": ("cut.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n", "cut.ply"),
    "empty STEP": ("void.step", b"", "empty file"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_part_file(example_family, tmp_path, capsys, case):
    name, data, message = CASES[case]
    family = _bad(tmp_path, example_family, name, data)
    code = cli.main(["run", str(family), "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and name in err, err
    if message != "notexist":
        assert message in err, err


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
    lines = ["OFF", f"{len(v)} {len(f)} 0"] + [" ".join(map(repr, map(float, p))) for p in v]
    lines += [f"3 {a} {b} {c}" for a, b, c in f]
    (family / "plate_hole.off").write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    assert cli.main(["run", str(family), "--out", str(out), "--quiet", "--set", "quality.beta=20000"]) == 0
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
    assert code == 2 and "tiny" in err and "min_clamp_spacing" in err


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
    path.write_text("OFF\n" + f"{len(verts)} {len(faces)} 0\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in verts)
                    + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces))
    part = parts.load(path)
    assert part.topology["boundary_loops"] == 1
    assert part.topology["sliver_triangles"] == 1
    b = boundary.band(part, 1)
    xy = np.column_stack([b["x"], b["y"]])
    edge_distance = np.minimum(xy, 100.0 - xy).min(axis=1)
    assert (edge_distance < 10.0).all(), xy[edge_distance >= 10.0]
    sliver = faces.index((vid(5, 5), len(verts) - 1, vid(6, 6)))
    assert sliver not in set(boundary.band(part, 10)["face"].tolist())

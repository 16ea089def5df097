"""Real CAD and shell input: STEP meshing, thin solids reduced to a skin, stitching,
non-manifold shells, and the refusal of what is not a sheet."""
import numpy as np
import pytest
import trimesh

from pipeline.core import config, geometry
from pipeline.mesh import boundary, parts, sheet
from pipeline.core.errors import InputError

CFG = config.load(None)

# ../shared/real/SOURCES.md: thickness 2V/A of one OpenCASCADE tessellation, and the gauge
OPENAMR = {
    "MMP.00.00.00.003_Side_panel.STEP": (0.80, 0.8),
    "MMP.03.00.00.003_Motor_bracket.STEP": (1.90, 2.0),
    "MMP.07.00.00.001_Lidar_support.STEP": (1.17, 1.2),
}


@pytest.mark.parametrize("name", sorted(OPENAMR))
def test_thin_solid_reduced_to_one_skin(shared, name):
    path = shared / "real" / "openamr" / name
    p = parts.load(path, CFG)
    two_v_over_a, gauge = OPENAMR[name]
    assert p.name == name[: -len(".STEP")]            # several dots: only the extension goes
    assert p.sheet == "larger skin of a thin solid"
    assert p.thickness_mm == pytest.approx(two_v_over_a, rel=0.10)
    assert p.mesher["skin_depth_mm"] == pytest.approx(gauge, rel=0.10)
    assert p.mesher["mesher"].startswith("gmsh")
    # one open sheet: its boundary is closed loops, and it holds under half the solid
    topo = sheet.topology(p.faces)
    assert topo["boundary_edges"] > 0 and topo["t_junction_edges"] == 0 and topo["components"] == 1
    assert len(p.faces) < 0.5 * p.source_triangles
    # every skin normal points the same way through the sheet: neighbours agree
    c, n, _ = geometry.face_geometry(p.vertices, p.faces)
    graph, _ = boundary.adjacency(p.faces)
    i, j = graph.nonzero()
    assert np.median(np.einsum("ij,ij->i", n[i], n[j])) > 0.99


def test_thin_solid_boundary_loops_are_the_rims(shared):
    """The skin's boundary loops (outer edge + holes) are exactly the solid's rim bands."""
    path = shared / "real" / "openamr" / "MMP.07.00.00.001_Lidar_support.STEP"
    vertices, faces, surface, _ = parts.cad.mesh(path, CFG)
    vertices, faces = parts.merge_vertices(vertices, faces)
    faces = sheet.orient(vertices, faces)
    t = sheet.thickness(vertices, faces)
    skin, _ = sheet.skin_mask(vertices, faces, t, surface)
    edge_id, _ = geometry.edges(faces)
    rims, _ = sheet.components(faces, edge_id, ~skin)
    p = parts.load(path, CFG)
    loops = sheet.boundary_loops(p.faces)
    assert loops >= 2, "the lidar support has holes: more than its outer loop"
    assert loops == rims


def test_step_faces_sharing_an_edge_are_stitched(shared):
    """angle_c.step: a plate and a bent flange, two CAD faces meeting at one edge."""
    path = shared / "parts" / "step3" / "angle_c.step"
    vertices, faces, surface, _ = parts.cad.mesh(path, CFG)
    assert len(np.unique(surface)) == 2
    p = parts.load(path, CFG)
    edge_id, count = geometry.edges(p.faces)
    # edges whose two sides lie on different CAD faces: the bend line
    owner = np.repeat(surface, 3)
    eid = edge_id.reshape(-1)
    first = np.full(count.size, -1)
    first[eid[::-1]] = owner[::-1]
    crossing = np.zeros(count.size, dtype=bool)
    np.logical_or.at(crossing, eid, owner != first[eid])
    assert crossing.sum() >= 5
    assert (count[crossing] == 2).all(), "the shared edge must not be a boundary"
    # the L outline and its two round holes; unstitched, plate and flange would each
    # have an outline of their own (4 loops)
    assert sheet.boundary_loops(p.faces) == 3
    # and no boundary triangle (layer 1) touches the bend line away from the outline
    layer = boundary.layers(p.faces, 1)
    on_bend = np.isin(edge_id, np.flatnonzero(crossing)).any(axis=1)
    on_outline = np.isin(edge_id, np.flatnonzero(count == 1)).any(axis=1)
    assert not (layer[on_bend & ~on_outline] == 1).any()


def test_shell_holes_are_boundary_loops(shared):
    # SOURCES.md: the aluminium bracket shell has 12 boundary loops
    p = parts.load(shared / "real" / "shells" / "02_dynaexamples_al_bracket_shell.ply", CFG)
    assert p.sheet == "open surface"
    assert sheet.boundary_loops(p.faces) == 12
    band = boundary.band(p, 3)
    assert (band["layer"] == 1).sum() >= 288 // 2


def test_non_manifold_shell_loads(shared):
    # SOURCES.md: 168 T-junction edges; they count as interior, not as boundary
    p = parts.load(shared / "real" / "shells" / "03_ncac_taurus_wheel_rim_shell.ply", CFG)
    assert p.topology["t_junction_edges"] == 168
    edge_id, count = geometry.edges(p.faces)
    t_junction = np.isin(edge_id, np.flatnonzero(count >= 3)).any(axis=1)
    layer = boundary.layers(p.faces, 1)
    only_t = t_junction & ~np.isin(edge_id, np.flatnonzero(count == 1)).any(axis=1)
    assert only_t.any() and not (layer[only_t] == 1).any()
    assert len(boundary.band(p, 5)["face"]) > 0


def test_thick_solid_is_refused(tmp_path):
    path = tmp_path / "block.stl"
    trimesh.creation.box(extents=(100, 80, 20)).export(path)
    with pytest.raises(InputError, match="block.stl.*not a thin sheet"):
        parts.load(path, CFG)


def test_thin_box_solid_stl_is_reduced(tmp_path):
    """A closed thin plate given as STL (no CAD faces): reduced to one 200 x 100 skin."""
    path = tmp_path / "plate.stl"
    box = trimesh.creation.box(extents=(200, 100, 1.5))
    box = box.subdivide_to_size(8.0)
    box.export(path)
    p = parts.load(path, CFG)
    assert p.sheet == "larger skin of a thin solid"
    assert p.thickness_mm == pytest.approx(2 * box.volume / box.area, rel=1e-6)
    skin_area = geometry.face_geometry(p.vertices, p.faces)[2].sum()
    assert skin_area == pytest.approx(200 * 100, rel=1e-6)
    assert sheet.boundary_loops(p.faces) == 1


def test_corrupt_step_names_the_file(tmp_path):
    path = tmp_path / "broken part.step"
    path.write_text("ISO-10303-21;\nHEADER;\nthis is not a step file\n")
    with pytest.raises(InputError, match="broken part.step"):
        parts.load(path, CFG)

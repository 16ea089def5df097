"""The graded shell mesh (gmsh): on the part, fine at the pads, coarse away from them, the
same sag as a fine mesh of the part, and a surface gmsh cannot remesh solved on the
part's own triangulation with the reason."""
import numpy as np
import pytest

from pipeline.core import config
from pipeline.core.geometry import face_geometry
from pipeline.design import physics, remesh, shell

from helpers import ccx
from test_physics import _part, grid, square

CFG = config.load()
PADS = np.array([[60.0, 60, 0], [540, 60, 0], [300, 540, 0]])


def _longest_edges(v, f):
    t = v[f]
    return np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2).max(axis=1)


def test_the_graded_mesh_lies_on_the_curved_part_and_keeps_its_area():
    part = grid(800.0, 500.0, 40, 25, radius=1000.0)            # rolled about the y axis, axis at z = -1000
    pads = part.vertices[[0, 25, 41 * 26 - 26]]
    v, f, info = remesh.graded(part.vertices, part.faces, pads, CFG)
    radius = np.hypot(v[:, 0], v[:, 2] + 1000.0)
    chord_sag = 1000.0 * (1 - np.cos(0.5 * 20.0 / 1000.0))      # the part's 20 mm facets lie inside the arc
    assert radius.max() <= 1000.0 + 1e-6 and radius.min() >= 1000.0 - chord_sag - 1e-6
    assert v[:, 1].min() >= -1e-9 and v[:, 1].max() <= 500.0 + 1e-9
    area = face_geometry(part.vertices, part.faces)[2].sum()
    assert face_geometry(v, f)[2].sum() == pytest.approx(area, rel=0.005)
    assert info["triangles"] == len(f)


def test_the_graded_mesh_is_fine_at_the_pads_and_coarse_away_from_them():
    part = square(30, a=600.0)
    v, f, info = remesh.graded(part.vertices, part.faces, PADS, CFG)
    h_pad, h, r = info["h_pad_mm"], info["h_mm"], CFG["physics"]["pad_radius_mm"]
    assert (h_pad, h) == (r / remesh.PAD_ELEMENTS, 600.0 / remesh.EXTENT_ELEMENTS)
    centres = v[f].mean(axis=1)
    near = np.linalg.norm(centres[:, None] - PADS[None], axis=2).min(axis=1)
    longest = _longest_edges(v, f)
    assert longest[near <= r].max() <= 1.5 * h_pad
    far = near >= 2 * r + remesh.RAMP * h
    assert far.sum() > 0 and np.median(longest[far]) >= 0.8 * h and longest.max() <= 1.5 * h
    # the pad's disc holds nodes across it, not a handful
    assert all((np.linalg.norm(v - p, axis=1) <= r).sum() >= 12 for p in PADS)


def test_the_element_size_away_from_the_pads_is_the_key_when_set():
    part = square(30, a=600.0)
    cfg = config.load(None, ["physics.shell_element_mm=20"])
    _, _, info = remesh.graded(part.vertices, part.faces, PADS, cfg)
    assert info["h_mm"] == 20.0
    assert remesh.sizes(part.vertices, config.load(None, ["physics.shell_element_mm=1"])) == (7.5, 7.5)


def test_the_size_expression_is_the_size_function():
    pts = np.array([[0.0, 0, 0], [100, 0, 0], [0, 300, 50]])
    expr = remesh.size_expression(pts, 5.0, 40.0, 15.0)
    for q in ([3.0, 4, 0], [50, 0, 0], [0, 150, 20], [500, 500, 0]):
        d = np.linalg.norm(pts - q, axis=1).min()
        x, y, z = q
        got = eval(expr.replace("Sqrt", "np.sqrt").replace("Min", "min").replace("Max", "max").replace("^", "**"))
        assert got == pytest.approx(float(remesh.size_at(d, 5.0, 40.0, 15.0)))


def test_the_graded_sag_is_a_fine_meshs_sag_on_a_flat_square():
    ccx()
    part = square(96, a=600.0)                   # 18,432 triangles of 6 mm: the sag within 1 % of 144 x 144's
    centroids = part.vertices[part.faces].mean(axis=1)
    faces = [int(np.argmin(np.linalg.norm(centroids - p, axis=1))) for p in PADS]
    fine = shell.Shell(part, CFG, 1.0).sag(PADS, faces, [0.0, 0.0, -1.0])
    graded = shell.graded_sag(part, CFG, 1.0, PADS, faces, [0.0, 0.0, -1.0])
    assert graded["mesh"].startswith("a graded remesh")
    assert len(graded["nodes"]) < 0.15 * len(fine["nodes"])
    assert graded["sag_mm"] == pytest.approx(fine["sag_mm"], rel=0.03)


def test_the_graded_sag_of_a_curved_panel_held_at_its_corners_is_converged():
    # 800 x 500 rolled to R = 1 m: on the part's own grid the sag rises 1.24 / 1.66 / 1.78 mm at
    # 20 / 10 / 5 mm cells (the corner pads resolved ever better); the graded mesh is near the top
    ccx()
    part = grid(800.0, 500.0, 80, 50, radius=1000.0)
    pts = part.vertices[[0, 50, 81 * 51 - 51]]
    own = shell.Shell(part, CFG, 1.0)
    sag = {}
    for h in (0, 20):
        cfg = config.load(None, [f"physics.shell_element_mm={h}"])
        mesh = remesh.graded(part.vertices, part.faces, pts, cfg)[:2]
        sag[h] = shell.Shell(part, cfg, 1.0, mesh=mesh).sag(pts, None, [0.0, 0.0, -1.0])["sag_mm"]
    assert sag[0] == pytest.approx(sag[20], rel=0.03)       # 2x finer away from the pads: the same
    assert sag[0] > 1.05 * own.sag(pts, None, [0.0, 0.0, -1.0])["sag_mm"]


def test_a_part_not_finer_than_needed_is_not_remeshed():
    ccx()
    part = square(16, a=600.0)                              # 512 triangles of 53 mm
    assert len(part.faces) < remesh.COARSEN * remesh.fewest_triangles(part.vertices, part.faces, PADS, CFG)
    r = shell.graded_sag(part, CFG, 1.0, PADS, None, [0.0, 0.0, -1.0])
    assert r["not_graded"] and len(r["nodes"]) == len(shell.Shell(part, CFG, 1.0).nodes)
    assert "not graded: it is not finer than needed" in r["mesh"]


def test_a_remesh_that_holds_more_triangles_than_the_part_is_not_used():
    # a tube of R = 10 mm, 1.2 m long: its curvature asks elements of 2 pi R / 12 = 5 mm (7.5 mm,
    # the least size), about 3,000, more than the part's 2,400, which are 10x the fewest
    ccx()
    part = grid(1.8 * np.pi * 10.0, 1200.0, 24, 50, radius=10.0)
    pts = part.vertices[[0, 50, 24 * 51]]
    assert len(part.faces) >= remesh.COARSEN * remesh.fewest_triangles(part.vertices, part.faces, pts, CFG)
    r = shell.graded_sag(part, CFG, 1.0, pts, None, [0.0, 0.0, -1.0])
    assert r["not_graded"] and "not graded: the graded remesh held more" in r["mesh"]
    assert len(r["nodes"]) == len(shell.Shell(part, CFG, 1.0).nodes)


def test_the_fewest_triangles_is_below_what_gmsh_gives():
    for part, pts in ((square(30, a=600.0), PADS), (grid(800.0, 500.0, 40, 25, radius=1000.0), None)):
        pts = part.vertices[[0, 25, 41 * 26 - 26]] if pts is None else pts
        _, f, _ = remesh.graded(part.vertices, part.faces, pts, CFG)
        assert remesh.fewest_triangles(part.vertices, part.faces, pts, CFG) <= len(f)


def _fin(part):
    """``part`` with a fin: a triangle standing on an inner edge, whose third corner is off
    the sheet (three triangles on that edge)."""
    a, b = part.faces[0, 1], part.faces[0, 2]
    v = np.vstack([part.vertices, (part.vertices[a] + part.vertices[b]) / 2 + [0.0, 0.0, 50.0]])
    return v, np.vstack([part.faces, [[a, b, len(part.vertices)]]])


@pytest.mark.parametrize("why,surface", [
    ("a triangle appears twice", lambda p: (p.vertices, np.concatenate([p.faces, p.faces[:5]]))),
    ("an edge has three or more triangles", _fin),
])
def test_a_surface_gmsh_cannot_remesh_is_refused_with_the_reason(why, surface):
    # gmsh ran past a minute on the square with five triangles twice
    part = square(8, a=600.0)
    with pytest.raises(remesh.RemeshError, match=why):
        remesh.graded(*surface(part), PADS, CFG)


def test_zero_area_triangles_are_left_out_before_gmsh():
    part = square(8, a=600.0)
    n = len(part.vertices)
    v = np.vstack([part.vertices, [[700.0, 0, 0], [701, 0, 0], [702, 0, 0]]])     # a sliver: three points on a line
    f = np.vstack([part.faces, [[n, n + 1, n + 2]]])
    gv, gf, _ = remesh.graded(v, f, PADS, CFG)          # gmsh fails on the sliver ("Singular matrix 3x3")
    assert face_geometry(gv, gf)[2].sum() == pytest.approx(600.0 ** 2, rel=1e-6)
    assert gv[:, 0].max() <= 600.0 + 1e-9


def test_a_part_gmsh_cannot_remesh_gets_the_sag_of_its_own_triangulation_and_the_reason():
    ccx()
    part = square(60, a=600.0)
    twice = _part(part.vertices, np.concatenate([part.faces, part.faces[:3]]))
    ev = physics.Evaluator(CFG)
    out = ev.evaluate(twice, PADS, np.tile([0.0, 0.0, 1.0], (3, 1)),
                      [int(np.argmin(np.linalg.norm(part.vertices[part.faces].mean(axis=1) - p, axis=1))) for p in PADS],
                      np.eye(4), PADS)
    assert out["sag_mm"] > 0 and out["sag_reason"] is None
    assert "the part's triangulation" in out["sag_model"] and "not graded: a triangle appears twice" in out["sag_model"]


def test_the_evaluator_solves_each_placement_on_its_graded_mesh_and_keeps_that_field():
    ccx()
    part = square(60, a=600.0)
    faces = [int(np.argmin(np.linalg.norm(part.vertices[part.faces].mean(axis=1) - p, axis=1))) for p in PADS]
    ev = physics.Evaluator(CFG, keep_decks=True)
    out = ev.evaluate(part, PADS, np.tile([0.0, 0.0, 1.0], (3, 1)), faces, np.eye(4), PADS)
    assert "a graded remesh" in out["sag_model"]
    assert "S6 shells on a graded remesh of the part" in next(iter(ev.decks.values()))
    field = next(iter(ev.deflections.values()))
    assert len(field["points"]) == len(field["u"]) and len(field["points"]) < len(ev.shell(part).nodes) / 2
    assert field["w"].max() == pytest.approx(out["sag_mm"])
    own = physics.Evaluator(config.load(None, ["physics.shell_mesh=part"])).evaluate(
        part, PADS, np.tile([0.0, 0.0, 1.0], (3, 1)), faces, np.eye(4), PADS)
    assert "a graded remesh" not in own["sag_model"]
    assert out["sag_mm"] == pytest.approx(own["sag_mm"], rel=0.05)


def test_a_part_whose_remesh_did_not_serve_is_not_remeshed_at_its_next_placement():
    ccx()
    part = square(16, a=600.0)
    faces = [int(np.argmin(np.linalg.norm(part.vertices[part.faces].mean(axis=1) - p, axis=1))) for p in PADS]
    ev = physics.Evaluator(CFG)
    ev.evaluate(part, PADS, np.tile([0.0, 0.0, 1.0], (3, 1)), faces, np.eye(4), PADS)
    assert part.name in ev.not_graded
    moved = np.eye(4)
    moved[:3, 3] = 1.0                                     # another placement of the same part
    out = ev.evaluate(part, PADS, np.tile([0.0, 0.0, 1.0], (3, 1)), faces, moved, PADS)
    assert "(at an earlier placement)" in out["sag_model"] and out["sag_mm"] > 0

"""The shell sag (CalculiX S6) against known answers: the cantilever beam, Timoshenko's
squares, the plate model on a flat part, a curved panel against the same outline flat,
and NLGEOM's membrane stiffening; its failures are reasons, not crashes."""
import numpy as np
import pytest

from pipeline.core import config
from pipeline.design import physics, shell

from helpers import ccx
from test_physics import _part, _two_squares_touching_at_a_corner, grid, square

CFG = config.load()
E, NU, RHO_G = 210000.0, 0.3, 7.85e-9 * shell.G_MM        # MPa, -, N/mm^3 (steel, the defaults)


@pytest.fixture(autouse=True)
def _solver():
    ccx()


def _solve(sh, fixed=(), pinned=(), load_factor=1.0):
    text, model = sh.deck(fixed, [0.0, 0.0, -1.0], pinned=pinned, load_factor=load_factor)
    return sh.solve(text, model)


def _faces_at(part, pts):
    centroids = part.vertices[part.faces].mean(axis=1)
    return [int(np.argmin(np.linalg.norm(centroids - p, axis=1))) for p in pts]


def _edge_nodes(sh, a):
    x, y = sh.nodes[:, 0], sh.nodes[:, 1]
    return np.flatnonzero((x < 1e-9) | (x > a - 1e-9) | (y < 1e-9) | (y > a - 1e-9))


def test_a_cantilever_strip_matches_the_beam_formula():
    # 500 x 50 x 1 mm steel strip clamped at x = 0 under its own weight: q L^4 / 8 E I
    sh = shell.Shell(grid(500.0, 50.0, 100, 10), CFG, 1.0)
    u = _solve(sh, fixed=np.flatnonzero(sh.nodes[:, 0] < 1e-9))
    beam = RHO_G * 50.0 * 500.0 ** 4 / (8 * E * 50.0 / 12.0)
    assert np.abs(u[:, 2]).max() == pytest.approx(beam, rel=0.03)
    assert np.abs(u[:, 2]).argmax() in np.flatnonzero(sh.nodes[:, 0] > 500.0 - 1e-9)


@pytest.mark.parametrize("clamped,coefficient", [(False, 0.00406), (True, 0.00126)])
def test_a_square_matches_timoshenkos_sag(clamped, coefficient):
    sh = shell.Shell(square(32), CFG, 1.0)
    edge = _edge_nodes(sh, 1000.0)
    u = _solve(sh, fixed=edge) if clamped else _solve(sh, pinned=edge)
    d = E / (12 * (1 - NU ** 2))
    assert np.abs(u[:, 2]).max() == pytest.approx(coefficient * RHO_G * 1000.0 ** 4 / d, rel=0.03)


def test_the_shell_and_the_plate_agree_on_a_flat_part_held_at_three_pads():
    # the plate (Morley) converges slowly at the pads: it gets a finer mesh of the same square
    pts = np.array([[60.0, 60, 0], [540, 60, 0], [300, 540, 0]])
    coarse, fine = square(48, a=600.0), square(144, a=600.0)
    s = shell.Shell(coarse, CFG, 1.0).sag(pts, _faces_at(coarse, pts), [0.0, 0.0, -1.0])["sag_mm"]
    p = physics.Plate(fine, CFG).sag(pts, _faces_at(fine, pts))["sag_mm"]
    assert s == pytest.approx(p, rel=0.05)


def test_curvature_stiffens_the_shell_but_not_the_plate():
    # an 800 x 500 panel held at three corners, flat and rolled onto a cylinder of R = 1 m
    sags = {}
    for radius in (None, 1000.0):
        part = grid(800.0, 500.0, 40, 25, radius)
        pts = part.vertices[[0, 25, 41 * 26 - 26]]
        faces = _faces_at(part, pts)
        sags[radius] = (shell.Shell(part, CFG, 1.0).sag(pts, faces, [0.0, 0.0, -1.0])["sag_mm"],
                        physics.Plate(part, CFG).sag(pts, faces)["sag_mm"])
    (flat_shell, flat_plate), (curved_shell, curved_plate) = sags[None], sags[1000.0]
    assert curved_shell < 0.1 * flat_shell
    assert curved_plate == pytest.approx(flat_plate, rel=0.1)


def test_nlgeom_stiffens_a_large_sag_and_equals_the_linear_one_at_small_loads():
    # the simply supported square: a linear sag of 16 thicknesses
    linear = shell.Shell(square(12), CFG, 1.0)
    nonlinear = shell.Shell(square(12), config.load(None, ["physics.nonlinear=true"]), 1.0)
    edge = _edge_nodes(linear, 1000.0)
    sag = {(sh.nonlinear, f): np.abs(_solve(sh, pinned=edge, load_factor=f)[:, 2]).max()
           for sh in (linear, nonlinear) for f in (0.001, 1.0, 2.0)}
    assert sag[(True, 0.001)] == pytest.approx(sag[(False, 0.001)], rel=0.01)
    assert sag[(False, 2.0)] == pytest.approx(2 * sag[(False, 1.0)], rel=1e-6)
    assert sag[(False, 1.0)] > 10.0                    # several thicknesses of 1 mm
    assert sag[(True, 1.0)] < 0.5 * sag[(False, 1.0)]
    assert sag[(True, 2.0)] < 1.5 * sag[(True, 1.0)]   # less than linear growth


def test_triangles_wound_either_way_give_the_same_sag():
    part = square(16, a=600.0)
    flipped = part.faces.copy()
    flipped[::2] = flipped[::2, ::-1]
    pts = np.array([[60.0, 60, 0], [540, 60, 0], [300, 540, 0]])
    faces = _faces_at(part, pts)
    a = shell.Shell(part, CFG, 1.0).sag(pts, faces, [0.0, 0.0, -1.0])["sag_mm"]
    b = shell.Shell(_part(part.vertices, flipped), CFG, 1.0).sag(pts, faces, [0.0, 0.0, -1.0])["sag_mm"]
    assert b == pytest.approx(a, rel=1e-5)


def test_a_piece_no_pad_holds_is_left_out():
    part = _two_squares_touching_at_a_corner()
    pts = np.array([[50.0, 50, 0], [350, 50, 0], [200, 350, 0]])      # pads on the first square only
    r = shell.Shell(part, CFG, 1.0).sag(pts, _faces_at(part, pts), [0.0, 0.0, -1.0])
    assert r["held_area_fraction"] == pytest.approx(0.5)
    assert 0 < r["sag_mm"] < 50
    second = np.flatnonzero(r["displacement"].any(axis=1) == 0)
    assert len(second) > 0


def _placement(part):
    pts = np.array([[60.0, 60, 0], [540, 60, 0], [300, 540, 0]])
    return part, pts, np.tile([0.0, 0.0, 1.0], (3, 1)), _faces_at(part, pts), np.eye(4), pts


def test_a_solver_time_out_is_a_reason_and_the_rest_of_the_physics_stays():
    ev = physics.Evaluator(config.load(None, ["physics.solver_timeout_s=0.001"]))
    out = ev.evaluate(*_placement(square(16, a=600.0)))
    assert out["sag_mm"] is None and "physics.solver_timeout_s" in out["sag_reason"]
    assert out["epsilon"] > 0 and out["safety_factor"] > 0


def test_without_ccx_the_sag_is_the_plates_with_a_note_naming_the_package(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))                 # a PATH without ccx
    ev = physics.Evaluator(CFG)
    out = ev.evaluate(*_placement(square(16, a=600.0)))
    assert ev.sag_model == "plate" and out["sag_model"].startswith("Kirchhoff")
    assert len(ev.notes) == 1 and shell.PACKAGE in ev.notes[0]


def test_placements_solved_together_equal_those_solved_alone():
    a, b = square(16, a=600.0), square(20, a=600.0)
    b.name = "other"
    alone = [physics.Evaluator(CFG, workers=1).evaluate(*_placement(p))["sag_mm"] for p in (a, b)]
    together = physics.Evaluator(CFG, workers=2).evaluate_many([_placement(a), _placement(b)])
    assert [t["sag_mm"] for t in together] == alone


def test_subdivide_keeps_the_area_the_winding_and_each_triangles_centroid_in_its_middle_child():
    from pipeline.core.geometry import face_geometry, subdivide

    part = grid(300.0, 200.0, 3, 2, radius=400.0)
    v, f = subdivide(part.vertices, part.faces)
    c0, n0, a0 = face_geometry(part.vertices, part.faces)
    c1, n1, a1 = face_geometry(v, f)
    assert len(f) == 4 * len(part.faces)
    assert a1.reshape(-1, 4).sum(axis=1) == pytest.approx(a0, rel=0.02)     # curved: chords, not arcs
    assert np.abs(c1[3::4] - c0).max() < 1e-9
    assert (np.einsum("ij,ij->i", n1.reshape(-1, 4, 3)[:, 3], n0) > 0.99).all()


def test_shell_refine_solves_the_subdivided_part_with_each_contact_on_its_middle_child():
    from pipeline.core.geometry import subdivide

    part = square(8, a=600.0)
    pts = np.array([[60.0, 60, 0], [540, 60, 0], [300, 540, 0]])
    faces = _faces_at(part, pts)
    refined = shell.Shell(part, config.load(None, ["physics.shell_refine=1"]), 1.0)
    by_hand = shell.Shell(_part(*subdivide(part.vertices, part.faces)), CFG, 1.0)
    a = refined.sag(pts, faces, [0.0, 0.0, -1.0])["sag_mm"]
    b = by_hand.sag(pts, [4 * f + 3 for f in faces], [0.0, 0.0, -1.0])["sag_mm"]
    assert a == pytest.approx(b, rel=1e-6)
    assert a != pytest.approx(shell.Shell(part, CFG, 1.0).sag(pts, faces, [0.0, 0.0, -1.0])["sag_mm"], rel=1e-3)

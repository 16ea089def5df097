"""Physics of a grasp against known answers: epsilon against a brute-force facet
enumeration, clamp loads on a symmetric grasp, plate sag against the analytic plate
solutions, position error on the issue's reproducer."""
import math
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from pipeline.core import config
from pipeline.core.geometry import position_error
from pipeline.design import physics
from pipeline.mesh import parts

from helpers import rotation

CFG = config.load()


def _part(vertices, faces, name="sheet"):
    return parts.Part(name, Path(name), "", np.asarray(vertices, float), np.asarray(faces, np.int64), "mm")


def disc(radius=200.0, rings=12, sectors=48):
    """A flat disc in the xy plane, centred on the origin (rings of quads split in two)."""
    v = [(0.0, 0.0, 0.0)]
    for r in range(1, rings + 1):
        for s in range(sectors):
            a = 2 * np.pi * s / sectors
            v.append((radius * r / rings * math.cos(a), radius * r / rings * math.sin(a), 0.0))
    f = [(0, 1 + s, 1 + (s + 1) % sectors) for s in range(sectors)]
    for r in range(1, rings):
        a0, b0 = 1 + (r - 1) * sectors, 1 + r * sectors
        for s in range(sectors):
            s1 = (s + 1) % sectors
            f += [(a0 + s, b0 + s, b0 + s1), (a0 + s, b0 + s1, a0 + s1)]
    return _part(v, f, "disc")


def grid(lx, ly, nx, ny, radius=None, name="sheet"):
    """An lx x ly sheet in the xy plane, nx x ny cells split alternately; rolled about the
    y axis onto a cylinder of ``radius`` (through the line x = lx / 2) when given."""
    x, y = np.meshgrid(np.linspace(0, lx, nx + 1), np.linspace(0, ly, ny + 1), indexing="ij")
    x, y = x.ravel(), y.ravel()
    if radius is None:
        v = np.c_[x, y, np.zeros_like(x)]
    else:
        t = (x - lx / 2) / radius
        v = np.c_[radius * np.sin(t), y, radius * np.cos(t) - radius]
    f = []
    for i in range(nx):
        for j in range(ny):
            a0, b, c, d = i * (ny + 1) + j, (i + 1) * (ny + 1) + j, (i + 1) * (ny + 1) + j + 1, i * (ny + 1) + j + 1
            f += [(a0, b, c), (a0, c, d)] if (i + j) % 2 else [(a0, b, d), (b, c, d)]
    return _part(v, f, name)


def square(nx, a=1000.0):
    """A flat a x a square in the xy plane, an nx x nx grid of cells split alternately."""
    return grid(a, a, nx, nx, name="square")


def equilateral(r, z=0.0):
    a = 2 * np.pi * np.arange(3) / 3 + 0.3
    return np.c_[r * np.cos(a), r * np.sin(a), np.full(3, z)]


def brute_force_epsilon(w):
    """Distance from the origin to the nearest facet of conv(w), by trying every hyperplane
    through 6 of the points: those with every point on one side are the facets."""
    idx = np.array(list(combinations(range(len(w)), 6)))
    a = np.concatenate([w[idx], -np.ones((len(idx), 6, 1))], axis=2)       # u . x - b = 0
    _, s, vt = np.linalg.svd(a)
    unique = s[:, -1] > 1e-9 * s[:, 0]          # 6 affinely independent points: one plane
    plane = vt[unique, -1, :]
    plane /= np.linalg.norm(plane[:, :6], axis=1, keepdims=True)
    side = w @ plane[:, :6].T - plane[:, 6]
    facet = (side <= 1e-9).all(axis=0) | (side >= -1e-9).all(axis=0)
    return float(np.abs(plane[facet, 6]).min())


def _grasp(part, pts):
    """Contacts at ``pts`` on the flat part: normals +z, the part's centroid and radius."""
    mp = physics.mass_properties(part, CFG)
    return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), mp


def test_epsilon_matches_brute_force_facets_on_a_disc():
    part = disc()
    pts, nrm, mp = _grasp(part, equilateral(150.0))
    eps, reason = physics.epsilon(pts, nrm, mp["centroid"], mp["radius_mm"], 0.7, 4)
    w = physics.primitive_wrenches(pts, nrm, mp["centroid"], mp["radius_mm"], 0.7, 4)
    assert reason is None and eps > 0
    assert eps == pytest.approx(brute_force_epsilon(w), rel=1e-9)


def test_epsilon_matches_brute_force_facets_on_uneven_grasps():
    rng = np.random.default_rng(3)
    for _ in range(3):
        pts = np.c_[rng.uniform(-150, 150, (3, 2)), rng.uniform(-5, 5, 3)]
        nrm = rng.normal(size=(3, 3)) * [0.3, 0.3, 1.0]
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        c, radius = np.array([5.0, -3.0, 0.0]), 210.0
        eps, reason = physics.epsilon(pts, nrm, c, radius, 0.5, 4)
        w = physics.primitive_wrenches(pts, nrm, c, radius, 0.5, 4)
        assert eps == pytest.approx(brute_force_epsilon(w), rel=1e-9)


def test_epsilon_is_zero_for_collinear_contacts():
    part = disc()
    pts = np.array([[-150.0, 20, 0], [0, 20, 0], [150, 20, 0]])
    eps, reason = physics.epsilon(pts, np.tile([0.0, 0, 1], (3, 1)), physics.mass_properties(part, CFG)["centroid"],
                                  200.0, 0.7, 8)
    assert eps == 0.0 and "span" in reason


def test_epsilon_grows_with_friction_and_spread():
    part = disc()
    mp = physics.mass_properties(part, CFG)
    nrm = np.tile([0.0, 0, 1], (3, 1))
    e = lambda r, mu: physics.epsilon(equilateral(r), nrm, mp["centroid"], mp["radius_mm"], mu, 8)[0]
    assert e(150, 0.7) > e(150, 0.3) > 0
    assert e(150, 0.7) > e(50, 0.7) > 0


def test_epsilon_is_invariant_under_rigid_motion():
    rng = np.random.default_rng(5)
    part = disc()
    pts, nrm, mp = _grasp(part, equilateral(140.0) + [10.0, -20.0, 0.0])
    eps, _ = physics.epsilon(pts, nrm, mp["centroid"], mp["radius_mm"], 0.7, 8)
    r, t = rotation(rng), rng.uniform(-500, 500, 3)
    moved = _part(part.vertices @ r.T + t, part.faces)
    mm = physics.mass_properties(moved, CFG)
    eps2, _ = physics.epsilon(pts @ r.T + t, nrm @ r.T, mm["centroid"], mm["radius_mm"], 0.7, 8)
    assert eps2 == pytest.approx(eps, rel=1e-9)


def test_symmetric_clamps_carry_a_third_of_the_weight_each():
    part = disc()
    pts, nrm, mp = _grasp(part, equilateral(150.0))
    loads, _ = physics.clamp_loads(pts, nrm, mp["centroid"], mp["mass_kg"], np.eye(3), 0.7, 8, 0.0)
    weight = mp["mass_kg"] * physics.G
    assert mp["mass_kg"] == pytest.approx(math.pi * 200 ** 2 * 1.0 * 7850e-9, rel=0.01)   # 48-gon
    np.testing.assert_allclose(loads, weight / 3, rtol=1e-7)
    # 1 g more along the gripper's z: the worst direction doubles every load
    loads, direction = physics.clamp_loads(pts, nrm, mp["centroid"], mp["mass_kg"], np.eye(3), 0.7, 8, 1.0)
    assert direction in ("+z", "-z")
    np.testing.assert_allclose(loads, 2 * weight / 3, rtol=1e-7)


def test_collinear_clamps_cannot_hold_a_part_off_their_line():
    part = disc()
    mp = physics.mass_properties(part, CFG)
    pts = np.array([[-150.0, 60, 0], [0, 60, 0], [150, 60, 0]])
    loads, _ = physics.clamp_loads(pts, np.tile([0.0, 0, 1], (3, 1)), mp["centroid"], mp["mass_kg"], np.eye(3),
                                   0.7, 8, 0.0)
    assert np.isinf(loads).all()


def _supported(plate, clamped):
    m = plate.mesh
    vertex = np.zeros(m.p.shape[1], bool)
    vertex[m.boundary_nodes()] = True
    facet = np.zeros(m.facets.shape[1], bool)
    if clamped:
        facet[m.boundary_facets()] = True
    return plate.deflection(vertex, facet, plate.pressure)


@pytest.fixture(scope="module")
def fine_square():
    return physics.Plate(square(64), CFG)


@pytest.mark.parametrize("clamped,coefficient", [(False, 0.00406), (True, 0.00126)])
def test_square_plate_matches_the_analytic_sag(fine_square, clamped, coefficient):
    p = fine_square
    w = np.abs(_supported(p, clamped)).max()
    assert w == pytest.approx(coefficient * p.pressure * 1000.0 ** 4 / p.rigidity, rel=0.03)


def test_square_plate_converges_under_refinement():
    exact = 0.00126532 * 1000.0 ** 4       # clamped square, w D / q a^4 (Timoshenko)
    errors = []
    for nx in (8, 16, 32):
        p = physics.Plate(square(nx), CFG)
        errors.append(abs(np.abs(_supported(p, True)).max() * p.rigidity / p.pressure - exact) / exact)
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] / errors[2] > 2.5            # close to second order


def test_self_weight_sag_scales_as_inverse_thickness_squared_and_modulus():
    part = square(24, a=600.0)
    pts = np.array([[60.0, 60, 0], [540, 60, 0], [300, 540, 0]])
    faces = [int(np.argmin(np.linalg.norm(part.vertices[part.faces].mean(axis=1) - p, axis=1))) for p in pts]

    def sag(*sets):
        return physics.Plate(part, config.load(None, list(sets))).sag(pts, faces)["sag_mm"]

    base = sag("physics.thickness_mm=1.0")
    assert sag("physics.thickness_mm=2.0") == pytest.approx(base / 4, rel=1e-9)
    assert sag("physics.youngs_modulus_gpa=105") == pytest.approx(2 * base, rel=1e-9)
    assert physics.Plate(part, CFG).flat


def test_position_error_of_the_reproducer_is_9_4_mm():
    a = np.array([(0, 0, 0), (100, 0, 0), (50, 10, 0)], float)
    b = np.array([(0, 0, 0), (95.5, 0, 0), (47.75, 24.09, 0)], float)
    err = position_error(a, b)
    assert err.max() == pytest.approx(9.39, abs=0.01)


def test_position_error_of_a_congruent_pair_is_zero():
    rng = np.random.default_rng(2)
    a = rng.uniform(-100, 100, (4, 3))
    r, t = rotation(rng), rng.uniform(-500, 500, 3)
    assert position_error(a, a @ r.T + t).max() < 1e-9


def _grasp_frame(points):
    """The grasp frame's transform of ``points (n, 3)``, as the design builds it."""
    from pipeline.search import features

    rot, origin = features.frame(points)
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, -rot @ origin
    return t


def _scattered(rng, n, noise):
    """Gripper contacts (a grasp frame's image of ``n`` points) and a part's matching
    contacts: the same points moved by ``noise`` mm each, turned and shifted."""
    q = rng.uniform(-300, 300, (n, 3)) * [1, 1, 0.1]
    gripper = (q @ _grasp_frame(q)[:3, :3].T) + _grasp_frame(q)[:3, 3]
    part = (q + rng.normal(0, noise, q.shape)) @ rotation(rng).T + rng.uniform(-900, 900, 3)
    return gripper, part


def test_the_placement_is_the_best_rigid_fit_of_all_contacts():
    from pipeline.core.geometry import placed_errors
    from pipeline.design import gripper as gr

    rng = np.random.default_rng(5)
    cone = math.degrees(math.atan(0.7))
    for n in (3, 4, 6):
        contacts, pts = _scattered(rng, n, 8.0)
        frame = _grasp_frame(pts)
        normals = np.tile([0.0, 0.0, 1.0], (n, 1)) @ frame[:3, :3]     # along the gripper's z when placed
        t, how = gr.fit(pts, normals, contacts, np.tile([0.0, 0.0, 1.0], (n, 1)), frame, cone)
        assert how == "best"
        placed = placed_errors(t, contacts, pts)
        assert placed.max() == pytest.approx(position_error(contacts, pts).max(), abs=1e-9)
        sq = (placed ** 2).sum()
        assert sq < (placed_errors(frame, contacts, pts) ** 2).sum()
        for _ in range(200):        # no rigid motion near it fits the contacts better (least squares)
            step = np.eye(4)
            step[:3, :3], step[:3, 3] = _small_turn(rng, 0.01), rng.normal(0, 0.5, 3)
            assert (placed_errors(step @ t, contacts, pts) ** 2).sum() >= sq - 1e-9


def _small_turn(rng, angle):
    """A rotation by ``angle`` radians about a random axis."""
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=3)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def test_a_best_fit_that_turns_an_axis_out_of_the_cone_is_turned_toward_the_grasp_frame():
    from pipeline.core.geometry import placed_errors
    from pipeline.design import gripper as gr

    rng = np.random.default_rng(11)
    cone = math.degrees(math.atan(0.7))
    contacts, pts = _scattered(rng, 4, 12.0)
    frame = _grasp_frame(pts)
    axes = np.tile([0.0, 0.0, 1.0], (4, 1))
    best = gr.fit(pts, axes @ frame[:3, :3], contacts, axes, frame, cone)[0]
    # clamp 0's normal just inside the cone in the grasp frame, tipped the way the best fit
    # turns it further: out of the cone under the best fit
    turn = np.eye(4)
    turn[:3, :3] = best[:3, :3] @ frame[:3, :3].T
    alpha = math.radians(cone - 0.05)
    tips = [np.array([math.sin(alpha) * math.cos(b), math.sin(alpha) * math.sin(b), math.cos(alpha)])
            for b in np.linspace(0, 2 * math.pi, 72, endpoint=False)]
    tip = max(tips, key=lambda m: gr.axis_angles(turn, m[None], axes[:1])[0])
    normals = axes @ frame[:3, :3]
    normals[0] = frame[:3, :3].T @ tip
    assert gr.in_cone(frame, normals, axes, cone) and not gr.in_cone(best, normals, axes, cone)
    t, how = gr.fit(pts, normals, contacts, axes, frame, cone)
    assert how == "turned" and gr.in_cone(t, normals, axes, cone)
    r = t[:3, :3]
    assert np.abs(r @ r.T - np.eye(3)).max() < 1e-12 and np.linalg.det(r) == pytest.approx(1.0)
    placed = placed_errors(t, contacts, pts)
    # between the two fits: no better than the best, and no worse than the grasp frame
    assert position_error(contacts, pts).max() - 1e-9 <= placed.max()
    assert (placed ** 2).sum() <= (placed_errors(frame, contacts, pts) ** 2).sum() + 1e-9


# --- in a run -------------------------------------------------------------------------------

def test_every_design_placement_carries_its_physics(plates_run):
    import json

    import pyarrow.parquet as pq

    doc = json.loads((plates_run / "design.json").read_text())
    for g in doc["grasps"]:
        for name, pl in g["placements"].items():
            n = len(g["contacts"])
            assert pl["epsilon"] > 0 and pl["epsilon_reason"] is None, name
            assert len(pl["clamp_load_n"]) == n and min(pl["clamp_load_n"]) >= 0
            # |sum f_i| <= sqrt(1 + mu^2) sum N_i, and with 1 g along z the clamps hold 2 m g:
            # the worst direction's largest load is at least 2 m g / (n sqrt(1 + mu^2))
            assert n * max(pl["clamp_load_n"]) >= 2 * pl["mass_kg"] * physics.G / math.sqrt(1.49) * (1 - 1e-9)
            assert pl["safety_factor"] == pytest.approx(500.0 / max(pl["clamp_load_n"]))
            assert pl["sag_mm"] > 0 and len(pl["sag_at"]) == 3
            # the matched contacts are within 5 % per distance: a few mm on a 400 mm plate
            assert max(pl["position_error_mm"]) < 0.05 * 400
            # placed by the best rigid fit: no contact farther from the gripper's than it must be
            assert pl["fit"] == "best"
            assert max(pl["position_error_mm"]) == pytest.approx(
                position_error(np.array(g["contacts"]), np.array(pl["points"])).max(), abs=1e-6)
    rows = pq.read_table(plates_run / "design.parquet").to_pylist()
    assert {r["part"] for r in rows} == set(doc["grasps"][0]["placements"])
    assert all(r["clamp_load_n"] > 0 and r["sag_mm"] > 0 for r in rows)
    field = pq.read_table(plates_run / "deflection.parquet").to_pydict()
    for name, pl in doc["grasps"][0]["placements"].items():
        w = [abs(v) for p, v in zip(field["part"], field["w"]) if p == name]
        assert max(w) == pytest.approx(pl["sag_mm"])
    assert "Physics per part" in (plates_run / "report.html").read_text()


def test_each_placements_deck_reruns_to_its_sag(plates_run, tmp_path):
    import json
    import subprocess

    import pyarrow.parquet as pq

    from pipeline.core import store
    from pipeline.design import shell

    from helpers import ccx

    exe = ccx()
    doc = json.loads((plates_run / "design.json").read_text())
    field = pq.read_table(plates_run / "deflection.parquet").to_pydict()
    for gi, g in enumerate(doc["grasps"]):
        for name, pl in g["placements"].items():
            assert pl["sag_model"].startswith("CalculiX S6") and pl["sag_reason"] is None
            deck = plates_run / "fe" / f"grasp-{gi}" / f"{store.part_name(name)}.inp"
            (tmp_path / "again.inp").write_text(deck.read_text())
            subprocess.run([exe, "-i", "again"], cwd=tmp_path, check=True, capture_output=True)
            u = shell.last_displacements((tmp_path / "again.dat").read_text())[:, 1:]
            assert np.linalg.norm(u, axis=1).max() == pytest.approx(pl["sag_mm"], rel=1e-9)
            mine = [i for i, (p, k) in enumerate(zip(field["part"], field["grasp"])) if p == name and k == gi]
            uvw = np.array([[field[c][i] for c in ("ux", "uy", "uz")] for i in mine])
            assert np.linalg.norm(uvw, axis=1) == pytest.approx(np.array(field["w"])[mine], rel=1e-9)


@pytest.mark.parametrize("setting,says", [("physics.thickness_mm=0.3", "physics.nonlinear = true"),
                                          ("physics.solver_timeout_s=0.001", "physics.solver_timeout_s")])
def test_a_large_linear_sag_or_a_failed_solve_is_a_warning_naming_the_key(example_family, tmp_path, setting,
                                                                          says):
    import json

    from pipeline import run

    from helpers import ccx

    ccx()
    res = run.run(example_family, tmp_path / "r", config.load(None, ["quality.beta=5000", "report.figures=false",
                                                                     setting]), log=lambda m: None)
    doc = json.loads((tmp_path / "r" / "design.json").read_text())
    placements = [(gi, name) for gi, g in enumerate(doc["grasps"]) for name in g["placements"]]
    warned = [w for w in res["warnings"] if says in w]
    assert len(warned) >= 1 and all(w.startswith("grasp ") for w in warned)
    if "timeout" in setting:
        assert len(warned) == len(placements)
        assert all(pl["sag_mm"] is None for g in doc["grasps"] for pl in g["placements"].values())


@pytest.fixture(scope="module")
def ranked_run(example_family, tmp_path_factory):
    from pipeline import run

    out = tmp_path_factory.mktemp("ranked")
    cfg = config.load(Path(__file__).resolve().parent.parent / "configs" / "default.toml",
                      ["quality.beta=20000", "cover.rank=epsilon", "cover.physics_top=12",
                       "report.figures=false"])
    return out, run.run(example_family, out, cfg, log=lambda m: None)


def test_rank_by_epsilon_picks_the_best_worst_part_epsilon(ranked_run):
    import json

    import pyarrow.parquet as pq

    out, result = ranked_run
    ranking = pq.read_table(out / "ranking.parquet").to_pylist()
    assert 1 < len(ranking) <= 12
    assert result["physics"]["rank"]["evaluated"] == len(ranking)
    doc = json.loads((out / "design.json").read_text())
    worst = min(pl["epsilon"] for pl in doc["grasps"][0]["placements"].values())
    assert worst == pytest.approx(max(r["worst_epsilon"] for r in ranking), rel=1e-12)
    # the ranked grasps are the top ones by worst-part q
    qs = [r["worst_q"] for r in ranking]
    assert qs == sorted(qs, reverse=True)


def test_rank_by_sag_without_a_common_grasp_keeps_the_minimum_cover(tmp_path):
    import json

    import pyarrow.parquet as pq

    from pipeline import run
    from pipeline.mesh import examples

    examples.write_flange_family(tmp_path / "parts")
    # the plate: this is the rank's choice, whatever the model (30 shell solves per part cost a minute)
    sets = ["descent.enabled=false", "quality.beta=20000", "report.figures=false", "physics.sag_model=plate"]
    by_q = run.run(tmp_path / "parts", tmp_path / "q", config.load(None, sets), log=lambda m: None)
    res = run.run(tmp_path / "parts", tmp_path / "sag", config.load(None, sets + ["cover.rank=sag",
                                                                                  "cover.physics_top=30"]),
                  log=lambda m: None)
    assert not res["common"] and res["grasps"] == by_q["grasps"] == 2
    ranking = pq.read_table(tmp_path / "sag" / "ranking.parquet").to_pylist()
    assert len(ranking) <= 30 and len({tuple(r["parts"]) for r in ranking}) == 2
    doc = json.loads((tmp_path / "sag" / "design.json").read_text())
    for g in doc["grasps"]:
        mine = [r for r in ranking if r["parts"] == g["parts"]]
        # the set's grasp with the smallest largest sag stands for it, and the design agrees
        assert g["rank_value"] == max(r["rank_value"] for r in mine)
        assert -max(pl["sag_mm"] for pl in g["placements"].values()) == pytest.approx(g["rank_value"], rel=1e-9)


def _two_squares_touching_at_a_corner():
    a = square(8, a=400.0)
    v = np.concatenate([a.vertices, a.vertices + [400.0, 400.0, 0.0]])
    f = np.concatenate([a.faces, a.faces + len(a.vertices)])
    # merge the shared corner: (400, 400) of the first is (400, 400) of the second's origin
    corner_a = int(np.argmin(np.linalg.norm(a.vertices - [400.0, 400.0, 0.0], axis=1)))
    f = np.where(f == len(a.vertices), corner_a, f)
    return _part(v, f, "pinched")


def test_a_piece_touching_at_one_vertex_is_not_held_through_it():
    part = _two_squares_touching_at_a_corner()
    pts = np.array([[50.0, 50, 0], [350, 50, 0], [200, 350, 0]])      # pads on the first square only
    faces = [int(np.argmin(np.linalg.norm(part.vertices[part.faces].mean(axis=1) - p, axis=1))) for p in pts]
    r = physics.Plate(part, CFG).sag(pts, faces)
    # the second square would turn about the shared corner: it is left out, not a huge sag
    assert r["held_area_fraction"] == pytest.approx(0.5)
    assert 0 < r["sag_mm"] < 50

"""The DuckDB similarity join against a brute-force all-pairs check of the rule."""
import math

import numpy as np
import pyarrow as pa
import pytest

from pipeline import config, features, matches, sql, store
from pipeline.candidates import _feature_columns, bin_width


def _rot(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _family(rng, n_parts=3, per_part=700):
    """Candidates built around a few base grasps, perturbed in size, shape and axes."""
    bases = []
    for b in range(12):
        if b % 3 == 0:   # near-isosceles: two sides within 1 %
            a = rng.uniform(200, 400)
            apex = np.array([a * rng.uniform(0.495, 0.505), a * rng.uniform(0.8, 1.2), 0.0])
            tri = np.array([[0, 0, 0], [a, 0, 0], apex])
        else:
            tri = np.array([[0, 0, 0], [rng.uniform(200, 500), 0, 0],
                            [rng.uniform(0, 300), rng.uniform(100, 300), 0]])
        axes = rng.normal(size=(3, 3)) * 0.3 + [0, 0, 1]
        bases.append((tri, axes / np.linalg.norm(axes, axis=1, keepdims=True)))
    parts = {}
    for p in range(n_parts):
        pts, nrm = [], []
        for c in range(per_part):
            tri, axes = bases[rng.integers(len(bases))]
            t = tri * (1 + rng.uniform(-0.06, 0.06, size=(3, 1)))
            t = t + rng.normal(scale=4.0, size=(3, 3))
            ax = axes + rng.normal(scale=0.35, size=(3, 3))
            ax /= np.linalg.norm(ax, axis=1, keepdims=True)
            ax *= rng.choice([-1, 1], size=(3, 1))          # axis sign is meaningless
            r, s = _rot(rng), rng.uniform(-1000, 1000, 3)
            pts.append(t @ r.T + s)
            nrm.append(ax @ r.T)
        parts[f"p{p}"] = (np.concatenate(pts), np.concatenate(nrm))
    return parts


def _frame(p):
    ex = p[1] - p[0]
    ex /= np.linalg.norm(ex)
    ez = np.cross(p[1] - p[0], p[2] - p[0])
    ez /= np.linalg.norm(ez)
    return np.array([ex, np.cross(ez, ex), ez])


def _sides(p):
    return np.array([np.linalg.norm(p[1] - p[2]), np.linalg.norm(p[0] - p[2]), np.linalg.norm(p[0] - p[1])])


def brute_force(grasps, tol, cos_cone):
    """All pairs, all 6 relabellings of the other grasp, straight from points and axes."""
    import itertools

    perms = [list(p) for p in itertools.permutations(range(3))]
    keys = list(grasps)
    part = np.array([k[0] for k in keys])
    cand = np.array([k[1] for k in keys])
    q = np.array([grasps[k][2] for k in keys])
    # every relabelling of every grasp: sides (g, 6, 3) and axes in its frame (g, 6, 3, 3)
    sides = np.empty((len(keys), 6, 3))
    local = np.empty((len(keys), 6, 3, 3))
    for g, k in enumerate(keys):
        p, n, _ = grasps[k]
        for j, perm in enumerate(perms):
            sides[g, j] = _sides(p[perm])
            local[g, j] = n[perm] @ _frame(p[perm]).T
    best = {}
    for g, (pa_, ca) in enumerate(keys):
        sa, ua = sides[g, 0], local[g, 0]
        ok_side = np.all(np.abs(sides - sa) <= tol * sa, axis=2)
        ok_axis = np.all(np.abs((local * ua).sum(axis=3)) >= cos_cone, axis=2)
        ok = np.any(ok_side & ok_axis, axis=1) & (part != pa_)
        for pb in np.unique(part[ok]):
            sel = np.flatnonzero(ok & (part == pb))
            top = sel[np.lexsort((cand[sel], -q[sel]))[0]]
            best[(pa_, ca, pb)] = (cand[top], q[top])
    return best


def join_and_brute_force(family, rng, cfg, folder, q_decimals):
    """Features of ``family`` (random q, descending in candidate id as pipeline.candidates
    numbers them; rounding makes ties), the DuckDB join, and the brute force.

    Returns
    -------
    got, want : dict of (part, candidate, match_part) -> (match_candidate, match_q)
    con : the DuckDB connection holding ``matches``
    """
    tol = cfg["matches"]["distance_tolerance"]
    cos_cone = math.cos(math.atan(cfg["matches"]["friction"]))
    h = bin_width(cfg)
    tables, grasps = {}, {}
    for name, (pts, nrm) in family.items():
        c = len(pts) // 3
        triples = np.arange(3 * c).reshape(c, 3)
        order, sides, angles = features.canonical(pts, nrm, np.arange(3 * c), triples)
        q = np.sort(rng.uniform(0.5, 1.0, c).round(q_decimals))[::-1]
        vc, vv, vs, va = features.views(pts, nrm, order, sides, (1 + tol) / (1 - tol))
        cols = {"part": pa.array([name] * len(vc)), "candidate": vc, "view": vv, "q": q[vc]}
        cols.update(_feature_columns(vs, va, h))
        tables[name] = pa.table(cols)
        for i in range(c):
            grasps[(name, i)] = (pts[order[i]], nrm[order[i]], q[i])
    store.write_partitioned(tables, folder / "features")
    con = sql.connect()
    matches.join(con, store.glob(folder / "features"), cfg, log=lambda m: None)
    got = {(r[0], r[1], r[2]): (r[3], r[4]) for r in con.execute(
        "select part, candidate, match_part, match_candidate, match_q from matches").fetchall()}
    return got, brute_force(grasps, tol, cos_cone), con


@pytest.mark.parametrize("layout", [
    # (cells_per_range, sub_bins, cell_rounds): whole cells only, sub-cells only,
    # the default switch after a few rounds, and finer cells
    (1, 1, 64), (1, 4, 0), (1, 4, 2), (2, 5, 1)])
def test_join_equals_brute_force(tmp_path, layout):
    rng = np.random.default_rng(7)
    cpr, sub_bins, cell_rounds = layout
    cfg = config.load(None, ["matches.distance_tolerance=0.05", "matches.friction=0.7",
                             f"matches.cells_per_range={cpr}", f"matches.sub_bins={sub_bins}",
                             f"matches.cell_rounds={cell_rounds}"])
    got, want, con = join_and_brute_force(_family(rng), rng, cfg, tmp_path, q_decimals=3)
    assert len(want) > 200, "the family should produce many matches"
    assert set(got) == set(want)
    for key, (cand, q) in want.items():
        assert got[key][0] == cand, key
        assert got[key][1] == pytest.approx(q)
    # the near-isosceles bases must have needed a non-canonical view somewhere
    views = con.execute("select count(*) from matches where match_view <> 0").fetchone()[0]
    assert views > 0

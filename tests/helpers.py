"""Shared test helpers: random candidate families, the brute-force join and the join
under test run on the same features; a rotation, an OFF writer, the browser."""
import functools
import hashlib
import itertools
import math
import os
import shutil

import numpy as np
import pyarrow as pa
import pytest

from pipeline.core import sql, store
from pipeline.core.geometry import position_errors
from pipeline.core.rule import bin_width
from pipeline.design import cover
from pipeline.join import matches
from pipeline.search import features
from pipeline.search.candidates import feature_columns


def every_triple(points, spacing, height, measure):
    """Every valid triple of ``points`` by numpy: indices (c, 3), lexicographic, and
    their measure (``"paper"`` or ``"trace"``)."""
    idx = np.array(list(itertools.combinations(range(len(points)), 3)))
    p = points[idx]
    d = np.stack([p[:, 0] - p[:, 1], p[:, 0] - p[:, 2], p[:, 1] - p[:, 2]], axis=1) ** 2
    a, b, c = d.sum(axis=2).T
    a16 = 2 * (a * b + b * c + c * a) - (a * a + b * b + c * c)
    lmax = np.maximum(a, np.maximum(b, c))
    ok = (np.minimum(a, np.minimum(b, c)) >= spacing ** 2) & (a16 >= 4 * height ** 2 * lmax ** 2)
    var = d.sum(axis=1) / 9
    v = var.sum(axis=1) if measure == "trace" else np.linalg.norm(var, axis=1)
    return idx[ok], v[ok]


def rotation(rng):
    """A random proper rotation (3, 3)."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def off(vertices, faces):
    """An OFF mesh file's bytes, coordinates with every float64 digit (STL and trimesh's
    PLY round to float32); any values, NaN and infinity included."""
    lines = ["OFF", f"{len(vertices)} {len(faces)} 0"] + [" ".join(repr(float(c)) for c in v) for v in vertices]
    return ("\n".join(lines + [f"3 {a} {b} {c}" for a, b, c in faces]) + "\n").encode()


def _installed(path, msg, env):
    """``path``, or a skip with ``msg`` when it is None (a failure when ``env`` is set, as in CI)."""
    if path is None:
        if os.environ.get(env):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


def chromium():
    """The Debian chromium's path, or a skip (a failure when SMCOG_REQUIRE_BROWSER is set, as in CI)."""
    return _installed(shutil.which("chromium") or shutil.which("chromium-browser"),
                      "chromium is not installed (make test installs it with apt-get where it can)",
                      "SMCOG_REQUIRE_BROWSER")


def ccx():
    """CalculiX's ``ccx`` path, or a skip (a failure when SMCOG_REQUIRE_CCX is set, as in CI)."""
    return _installed(shutil.which("ccx"), "ccx is not installed (make test installs Debian's calculix-ccx with "
                                           "apt-get where it can)", "SMCOG_REQUIRE_CCX")


def family(rng, n_parts=3, per_part=700, flat=False):
    """Candidates built around a few base grasps, perturbed in size, shape and axes;
    ``flat``: every clamp axis is the contact plane's normal (a flat sheet), so every
    axis test passes and only the sides decide."""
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
            if flat:
                e = np.cross(t[1] - t[0], t[2] - t[0])
                ax = np.tile(e / np.linalg.norm(e), (3, 1))
            else:
                ax = axes + rng.normal(scale=0.35, size=(3, 3))
                ax /= np.linalg.norm(ax, axis=1, keepdims=True)
            ax *= rng.choice([-1, 1], size=(3, 1))          # axis sign is meaningless
            r, s = rotation(rng), rng.uniform(-1000, 1000, 3)
            pts.append(t @ r.T + s)
            nrm.append(ax @ r.T)
        parts[f"p{p}"] = (np.concatenate(pts), np.concatenate(nrm))
    return parts


def _position_ok(ok, grasps, keys, perms, g, pos_tol):
    """``ok (grasps, perms)`` less the relabellings of each grasp whose contacts are more
    than ``pos_tol`` from reference ``g``'s after the best rigid alignment (Kabsch)."""
    if not pos_tol:
        return ok
    rows, cols = np.nonzero(ok)
    if len(rows) == 0:
        return ok
    ref = grasps[keys[g]][0]
    moved = np.stack([grasps[keys[r]][0][perms[c]] for r, c in zip(rows, cols)])
    err = position_errors(np.broadcast_to(ref, moved.shape).copy(), moved).max(axis=1)
    out = ok.copy()
    out[rows[err > pos_tol], cols[err > pos_tol]] = False
    return out


def _remembered(fn):
    """``fn(grasps, tol, cos_cone, pos_tol)`` computed once per distinct input (the brute
    forces several tests check against: the same family drawn from the same seed is
    joined by each search path and mode). The key digests every grasp's points, axes and
    q; each caller gets its own copy of the answer."""
    seen = {}

    @functools.wraps(fn)
    def remembered(grasps, tol, cos_cone, pos_tol=0.0):
        h = hashlib.sha256()
        for k in grasps:
            pts, nrm, q = grasps[k]
            h.update(repr((k, q)).encode())
            h.update(np.ascontiguousarray(pts, dtype=np.float64).tobytes())
            h.update(np.ascontiguousarray(nrm, dtype=np.float64).tobytes())
        key = (h.hexdigest(), float(tol), float(cos_cone), float(pos_tol))
        if key not in seen:
            seen[key] = fn(grasps, tol, cos_cone, pos_tol)
        return dict(seen[key])
    return remembered


@_remembered
def brute_force(grasps, tol, cos_cone, pos_tol=0.0):
    """All pairs, all 6 relabellings of the other grasp, straight from points and axes;
    with ``pos_tol`` also the contacts within it after the best rigid alignment."""
    perms = np.array(list(itertools.permutations(range(3))))
    keys = list(grasps)
    part = np.array([k[0] for k in keys])
    cand = np.array([k[1] for k in keys])
    q = np.array([grasps[k][2] for k in keys])
    # every relabelling of every grasp: sides (g, 6, 3) and axes in its frame (g, 6, 3, 3)
    sides = np.empty((len(keys), 6, 3))
    local = np.empty((len(keys), 6, 3, 3))
    for g, k in enumerate(keys):                  # every relabelling at once: (6, 3, 3)
        p, n, _ = grasps[k]
        pp = p[perms]
        sides[g] = np.linalg.norm(pp[:, [1, 0, 0]] - pp[:, [2, 2, 1]], axis=2)
        local[g] = np.einsum("mkc,mjc->mkj", n[perms], _frames(pp))
    best = {}
    for g, (pa_, ca) in enumerate(keys):
        sa, ua = sides[g, 0], local[g, 0]
        ok_side = np.all(np.abs(sides - sa) <= tol * sa, axis=2)
        ok_axis = np.all(np.abs((local * ua).sum(axis=3)) >= cos_cone, axis=2)
        ok = _position_ok(ok_side & ok_axis & (part != pa_)[:, None], grasps, keys, perms, g, pos_tol)
        ok = np.any(ok, axis=1)
        for pb in np.unique(part[ok]):
            sel = np.flatnonzero(ok & (part == pb))
            top = sel[np.lexsort((cand[sel], -q[sel]))[0]]
            best[(pa_, ca, pb)] = (cand[top], q[top])
    return best


def join_and_brute_force(family, rng, cfg, folder, q_decimals):
    """Features of ``family`` (random q, descending in candidate id as pipeline.search.candidates
    numbers them; rounding makes ties), the DuckDB join, and the brute force.

    Returns
    -------
    got, want : dict of (part, candidate, match_part) -> (match_candidate, match_q)
    con : the DuckDB connection holding ``matches``
    stats : the join's statistics
    qs : dict of (part, candidate) -> q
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
        cols.update(feature_columns(vs, va, h))
        tables[name] = pa.table(cols)
        for i in range(c):
            grasps[(name, i)] = (pts[order[i]], nrm[order[i]], q[i])
    store.write_partitioned(tables, folder / "features")
    con = sql.connect()
    stats = matches.join(con, store.glob(folder / "features"), cfg, log=lambda m: None)
    got = {(r[0], r[1], r[2]): (r[3], r[4]) for r in con.execute(
        "select part, candidate, match_part, match_candidate, match_q from matches").fetchall()}
    qs = {k: g[2] for k, g in grasps.items()}
    return got, brute_force(grasps, tol, cos_cone, cfg["matches"]["position_tolerance_mm"]), con, stats, qs


def best_common(best, qs, parts):
    """The grasp serving every part with the highest worst-part q (ties: part, candidate)
    from per (part, candidate, match_part) best matches ``(match_candidate, match_q)``
    and each grasp's own q ``qs``; None when no grasp serves every part."""
    worst = {}
    for (p, c, _), (_, q) in best.items():
        worst.setdefault((p, c), []).append(q)
    common = [(min([qs[k]] + v), k) for k, v in worst.items() if len(v) == len(parts) - 1]
    if not common:
        return None
    w = max(c[0] for c in common)
    return w, min(k for q, k in common if q == w)




def check_cover(sets, parts):
    """``cover.minimum_cover`` against brute force over every combination of ``sets``:
    the fewest sets covering ``parts``, and among those the best worst grasp."""
    got = cover.minimum_cover(sets, parts)
    best = None
    for k in range(1, len(sets) + 1):
        for combo in itertools.combinations(sets, k):
            if set().union(*(s["parts"] for s in combo)) == set(parts):
                score = min(s["worst_q"] for s in combo)
                if best is None or score > best[1]:
                    best = (k, score)
        if best:
            break
    if best is None:
        assert got is None
    else:
        assert got is not None and len(got) == best[0]
        assert set().union(*(s["parts"] for s in got)) == set(parts)
        assert min(s["worst_q"] for s in got) == best[1]


# --- n clamps -----------------------------------------------------------------------------
def bases_n(rng, nc, count=8):
    """Base grasps of ``nc`` contacts (contacts (nc, 3), axes (nc, 3)): a rectangle's
    corners (n = 4: eight near-tied relabellings) or a regular pentagon (n = 5), random
    flat ones, and a pair of mirror images (a further contact lifted off the plane, then
    reflected: the chirality decides)."""
    out = []
    for b in range(count):
        if b == 0:
            if nc == 4:
                w, h = rng.uniform(300, 500), rng.uniform(200, 300)
                pts = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], dtype=float)
            else:
                t = 2 * np.pi * np.arange(nc) / nc
                pts = 250 * np.column_stack([np.cos(t), np.sin(t), np.zeros(nc)])
        else:
            pts = np.column_stack([rng.uniform(0, 500, nc), rng.uniform(0, 350, nc), np.zeros(nc)])
            if b >= count - 2:
                pts[3, 2] = 120.0 * (1 if b == count - 2 else -1)   # mirror images of each other
                if b == count - 1:
                    pts[:, :2] = prev[:, :2]
            prev = pts
        axes = rng.normal(size=(nc, 3)) * 0.3 + [0, 0, 1]
        out.append((pts, axes / np.linalg.norm(axes, axis=1, keepdims=True)))
    return out


def family_n(rng, nc, n_parts=3, per_part=120):
    """Candidates of ``nc`` contacts around :func:`bases_n`, perturbed in size, shape and
    axes and moved rigidly, contacts in random order: part -> (points (c * nc, 3), normals)."""
    bases = bases_n(rng, nc)
    parts = {}
    for p in range(n_parts):
        pts, nrm = [], []
        for c in range(per_part):
            base, axes = bases[rng.integers(len(bases))]
            t = base * (1 + rng.uniform(-0.03, 0.03, size=(nc, 1))) + rng.normal(scale=2.0, size=(nc, 3))
            ax = axes + rng.normal(scale=0.25, size=(nc, 3))
            ax /= np.linalg.norm(ax, axis=1, keepdims=True)
            ax *= rng.choice([-1, 1], size=(nc, 1))
            shuffle = rng.permutation(nc)
            r, s = rotation(rng), rng.uniform(-1000, 1000, 3)
            pts.append((t @ r.T + s)[shuffle])
            nrm.append((ax @ r.T)[shuffle])
        parts[f"p{p}"] = (np.concatenate(pts), np.concatenate(nrm))
    return parts


def _frames(p):
    """The frame of contacts 0, 1, 2 of each grasp ``p (..., n, 3)``: rows x, y, z (..., 3, 3)."""
    ex = p[..., 1, :] - p[..., 0, :]
    ex = ex / np.linalg.norm(ex, axis=-1, keepdims=True)
    ez = np.cross(p[..., 1, :] - p[..., 0, :], p[..., 2, :] - p[..., 0, :])
    ez = ez / np.linalg.norm(ez, axis=-1, keepdims=True)
    return np.stack([ex, np.cross(ez, ex), ez], axis=-2)


def _chirality(p, tol):
    """Side of the plane of contacts 0, 1, 2 of each further contact of ``p (..., n, 3)``:
    -1, +1, or 0 within ``tol`` x its distance to the nearest of the three (..., n - 3)."""
    ez = _frames(p)[..., 2, :]
    h = np.einsum("...kc,...c->...k", p[..., 3:, :] - p[..., :1, :], ez)
    near = np.linalg.norm(p[..., 3:, None, :] - p[..., None, :3, :], axis=-1).min(axis=-1)
    return np.where(np.abs(h) <= tol * near, 0.0, np.sign(h))


@_remembered
def brute_force_n(grasps, tol, cos_cone, pos_tol=0.0):
    """All pairs, all n! relabellings of the other grasp: every contact-to-contact
    distance within +-tol, every axis in the cone (frame of contacts 0, 1, 2), no further
    contact on the other side of the reference plane; with ``pos_tol`` the contacts
    within it after the best rigid alignment."""
    nc = len(next(iter(grasps.values()))[0])
    perms = np.array(list(itertools.permutations(range(nc))))
    ij = features.pairs(nc)
    keys = list(grasps)
    part = np.array([k[0] for k in keys])
    cand = np.array([k[1] for k in keys])
    q = np.array([grasps[k][2] for k in keys])
    dist = np.empty((len(keys), len(perms), len(ij)))
    local = np.empty((len(keys), len(perms), nc, 3))
    chir = np.empty((len(keys), len(perms), nc - 3))
    for g, k in enumerate(keys):                  # every relabelling at once: (n!, n, 3)
        p, n, _ = grasps[k]
        pp, nn = p[perms], n[perms]
        dist[g] = np.linalg.norm(pp[:, ij[:, 0]] - pp[:, ij[:, 1]], axis=2)
        local[g] = np.einsum("mkc,mjc->mkj", nn, _frames(pp))    # each axis in its relabelling's frame
        chir[g] = _chirality(pp, tol)
    best = {}
    for g, (pa_, ca) in enumerate(keys):
        da, ua, cha = dist[g, 0], local[g, 0], chir[g, 0]
        ok = (np.all(np.abs(dist - da) <= tol * da, axis=2)
              & np.all(np.abs((local * ua).sum(axis=3)) >= cos_cone, axis=2)
              & np.all(chir * cha >= 0, axis=2))
        ok = np.any(_position_ok(ok & (part != pa_)[:, None], grasps, keys, perms, g, pos_tol), axis=1)
        for pb in np.unique(part[ok]):
            sel = np.flatnonzero(ok & (part == pb))
            top = sel[np.lexsort((cand[sel], -q[sel]))[0]]
            best[(pa_, ca, pb)] = (cand[top], q[top])
    return best


def join_and_brute_force_n(family, rng, cfg, folder, q_decimals):
    """:func:`join_and_brute_force` for n-clamp candidates (``pipeline.search.candidates``' own
    feature builder, then the DuckDB join, then :func:`brute_force_n`).

    Returns
    -------
    got, want, con, stats, qs, views : as :func:`join_and_brute_force`, and the number of
    feature views written
    """
    from pipeline.search import candidates

    tol = cfg["matches"]["distance_tolerance"]
    cos_cone = math.cos(math.atan(cfg["matches"]["friction"]))
    nc = cfg["candidates"]["clamps"]
    tables, grasps, views = {}, {}, 0

    class Summary:
        v_max = 1.0

    for name, (pts, nrm) in family.items():
        c = len(pts) // nc
        band = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "nx": nrm[:, 0], "ny": nrm[:, 1],
                "nz": nrm[:, 2], "face": np.arange(len(pts))}
        q = np.sort(rng.uniform(0.5, 1.0, c).round(q_decimals))[::-1]
        cand, view = candidates.tables(name, np.arange(nc * c).reshape(c, nc), q, band, Summary, cfg)
        view = pa.concat_tables(list(view))
        tables[name] = view
        views += view.num_rows
        faces = np.column_stack([cand.column(f"face_{k}").to_numpy() for k in range(nc)])
        for i, cid in enumerate(cand.column("candidate").to_numpy()):
            grasps[(name, int(cid))] = (pts[faces[i]], nrm[faces[i]], cand.column("q")[i].as_py())
    store.write_partitioned(tables, folder / "features")
    con = sql.connect()
    stats = matches.join(con, store.glob(folder / "features"), cfg, log=lambda m: None)
    got = {(r[0], r[1], r[2]): (r[3], r[4]) for r in con.execute(
        "select part, candidate, match_part, match_candidate, match_q from matches").fetchall()}
    qs = {k: g[2] for k, g in grasps.items()}
    return (got, brute_force_n(grasps, tol, cos_cone, cfg["matches"]["position_tolerance_mm"]), con, stats, qs,
            views)


def split_join(glob, cfg, ranges, folder, parts=3):
    """The join split as on a Ray cluster (:mod:`pipeline.join.split`), every range here in
    this process: the driver's ranges of the references' first side bin, each searched by
    its own :class:`~pipeline.join.split.JoinRange` over the feature files ``glob``.

    Returns
    -------
    bins : list of (range_id, from_lo, from_hi, refs)
    rows : list of tuple
        The union of the ranges' matches rows.
    searched : list of int
        The references each range searched.
    driver : duckdb.DuckDBPyConnection
        The driver's connection (tables ``range_refs`` and ``ranges``).
    """
    import pyarrow.parquet as pq

    from pipeline.join import matches, split

    driver = sql.connect()
    sql.view_parquet(driver, "features", glob)
    driver.execute("create view candidates as select * from features where view = 0").fetchall()
    sql.script(driver, "match/00_macros")
    p = matches.params(cfg)
    sql.materialise(driver, "match/split/range_refs", {"tol": p["tol"], "u": p["u"]})
    sql.materialise(driver, "match/split/ranges", {"ranges": ranges})
    bins = driver.execute("select range_id, from_lo, from_hi, refs from ranges order by range_id").fetchall()
    rows, searched = [], []
    for k, (_, lo, hi, _) in enumerate(bins):
        todo = driver.sql("select part, candidate from range_refs where from_0 between $lo and $hi",
                          params={"lo": lo, "hi": hi}).to_arrow_table()
        searched.append(todo.num_rows)
        piece = split.JoinRange(glob, cfg, (lo, hi), str(folder / f"spill-{k}"), True)
        found = piece.search(todo, parts, "one range")[0]
        rows += [tuple(r.values()) for r in pq.read_table(piece.write(found, folder / f"m{k}.parquet")).to_pylist()]
    return bins, rows, searched, driver


def assert_list_estimates(result, least=10000):
    """The join's size estimate (run.json ``matches_lists``) within 2x of the members each
    list of at least ``least`` members holds; returns how many such lists there were."""
    big = [x for x in result["matches_lists"] if x["members"] >= least]
    for x in big:
        assert 0.5 <= x["estimate"] / x["members"] <= 2.0, x
    return len(big)

"""n clamps (candidates.clamps = 4..6): the window against numpy over every n-subset,
the features' invariance, the join against an all-relabellings brute force, and the
planted 4-corner and 5-corner families through the whole pipeline."""
import math
from itertools import combinations, product
from types import SimpleNamespace

import numpy as np
import pyarrow as pa
import pytest

from pipeline.core import config
from pipeline.search import features, quality, subsets

from helpers import best_common, family_n, join_and_brute_force_n, rotation, split_join


def _all_values(points, nc, spacing, height, measure):
    """Measure of every valid n-subset (numpy, from the population variances)."""
    idx = np.array(list(combinations(range(len(points)), nc)))
    p = points[idx]                                          # (s, n, 3)
    d2 = ((p[:, :, None, :] - p[:, None, :, :]) ** 2).sum(axis=3)
    a, b = np.triu_indices(nc, 1)
    ok = d2[:, a, b].min(axis=1) >= spacing ** 2
    fine = np.zeros(len(idx), dtype=bool)
    for i, j, k in combinations(range(nc), 3):
        s1, s2, s3 = d2[:, i, j], d2[:, i, k], d2[:, j, k]
        a16 = 2 * (s1 * s2 + s2 * s3 + s3 * s1) - (s1 * s1 + s2 * s2 + s3 * s3)
        fine |= a16 >= 4 * height ** 2 * np.maximum(s1, np.maximum(s2, s3)) ** 2
    var = p.var(axis=1)
    v = var.sum(axis=1) if measure == "trace" else np.linalg.norm(var, axis=1)
    return v[ok & fine], idx[ok & fine]


@pytest.mark.parametrize("nc,measure,beta,sample", [(4, "paper", 2000, 20000), (4, "trace", 2000, 20000),
                                                    (5, "trace", 2000, 20000), (6, "paper", 3, 1000)])
def test_window_is_exact_for_n_clamps(nc, measure, beta, sample):
    # n = 6 at beta 3 and a sample of 1,000: the sampled quantile for 4 beta is rank 0 of
    # C(21, 6) / 1000, the case where the old counted range held ~total / sample = 18 beta
    rng = np.random.default_rng(4)
    sizes = (("a", 30), ("b", 34), ("c", 26)) if nc == 4 else (("a", 21), ("b", 23), ("c", 19))
    bands = {}
    for name, n in sizes:
        pts = rng.uniform(0, 500, size=(n, 3)) * [1, 0.8, 0.1]
        bands[name] = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    cfg = config.load(None, [f"candidates.clamps={nc}", f"quality.measure={measure}", f"quality.beta={beta}",
                             "candidates.min_clamp_spacing=20", "candidates.min_height_ratio=0.05",
                             f"quality.sample_size={sample}"])
    windows, window = quality.find_window(bands, cfg, np.random.default_rng(0), log=lambda m: None)
    values = {w.name: _all_values(w.points, nc, 20, 0.05, measure) for w in windows}
    v_max = max(v.max() for v, _ in values.values())
    v_hi = min(v.max() for v, _ in values.values())
    assert window.v_max == pytest.approx(v_max, rel=1e-12)
    assert window.q_max == pytest.approx(v_hi / v_max, rel=1e-12)
    family = {n: _threshold(np.sort(v[v <= v_hi * (1 + 1e-10)])[::-1], beta) for n, (v, _) in values.items()}
    v_min = max(family.values())
    assert window.q_min == pytest.approx(v_min / v_max, rel=1e-12)
    for w in windows:
        v, idx = values[w.name]
        in_family = (v >= v_min * (1 - 1e-12)) & (v <= v_hi * (1 + 1e-10))
        # a part gets its own window (below its own maximum) only when the family's holds none of its grasps
        assert (w.name in window.own) == (not in_family.any()), w.name
        hi = (w.v_max if w.name in window.own else v_hi) * (1 + 1e-10)
        top = np.sort(v[v <= hi])[::-1]
        thr = _threshold(top, beta)
        assert w.v_min_part == pytest.approx(thr, rel=1e-12)
        # the counted range starts at the (beta + 1)-th largest value: it holds beta + 1
        # grasps (random points: no ties), not total / sample
        assert int(w.hist.sum()) == min(len(top), beta + 1), w.name
        # the window's grasps are exactly numpy's subsets in [threshold, v_hi]
        keep = quality.in_window(w.values, window, w.name)
        got = {tuple(sorted(s)) for s in w.subsets[keep].tolist()}
        want = in_family if w.name not in window.own else (v >= thr * (1 - 1e-12)) & (v <= hi)
        assert got == {tuple(s) for s in idx[want].tolist()}, w.name


def _threshold(top, beta):
    """The smallest threshold with at most ``beta`` of the values ``top`` (descending) at or above it."""
    thr = top[beta - 1] if len(top) > beta else top[-1]
    while (top >= thr).sum() > beta:
        thr = top[top > thr].min()
    return thr


@pytest.mark.parametrize("turned", [False, True], ids=["in its plane", "turned"])
@pytest.mark.parametrize("beta", [2, 15, 16, 40])
def test_top_window_with_exact_ties_equals_every_subset(beta, turned):
    """A regular 12-gon and its centre, 4 clamps, trace: every value comes in tied classes
    (on top the 15 rectangles, centroid at the centre). The one-pass window and every
    4-subset (each measured as the walk sums it, thresholded as the window does) keep the
    same grasps, threshold and tied top set, whether the tie is at the top (beta 2), just
    holds beta (15) or straddles the boundary (16, 40: the one-pass window then takes the
    tied range, a flat part in its principal frame), also with the 12-gon turned in space."""
    a = np.arange(12) * np.pi / 6
    pts = np.column_stack([100 * np.cos(a), 100 * np.sin(a), np.zeros(12)])
    pts = np.vstack([pts, [0.0, 0.0, 0.0]])
    if turned:
        pts = pts @ rotation(np.random.default_rng(2)).T + [300.0, -50.0, 20.0]
    band = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    cfg = config.load(None, ["candidates.clamps=4", "quality.measure=trace", f"quality.beta={beta}",
                             "candidates.min_clamp_spacing=5",
                             "quality.sample_size=1000"])
    one = quality.prepare({"p": band})[0]
    assert one.frame is not None
    quality.part_maximum(one, quality.sample_subsets(one.points, cfg, 1000, np.random.default_rng(0)), cfg)
    v_hi = one.v_max * (1 + quality.TIE)
    filled = []                     # the tied range's walk reports its rows (beta 15: no tie, no walk;
                                    # 40: the pass kept the whole range; 2, 16: a row's heap was full)
    quality.top_window(one, cfg, v_hi, range_progress=lambda done, n: filled.append((done, n)))
    assert (filled[-1] == (13, 13)) if beta in (2, 16) else not filled
    every = np.array(list(combinations(range(13), 4)), dtype=np.int32)
    values = subsets.subset_values(one.points, every, 5.0, 0.05, 1)
    inside = (values >= 0) & (values <= subsets._kept_below(v_hi))
    counted = SimpleNamespace(values=values[inside], subsets=every[inside])
    quality.threshold(counted, cfg, v_hi)
    assert (one.v_min_part, one.key_min_part, one.beta_exceeded) == \
        (counted.v_min_part, counted.key_min_part, counted.beta_exceeded)
    assert one.beta_exceeded == (15 if beta < 15 else 0)

    def kept(w):
        keys = quality.tie_key(w.values, v_hi / (1 + quality.TIE))
        return {tuple(s) for s in w.subsets[keys >= w.key_min_part].tolist()}

    assert kept(one) == kept(counted)
    if beta <= 16:
        assert len(kept(one)) == 15
    if beta < 16:
        return
    # where the tied range decided, the same window walked in the part's own frame: the
    # same range, histogram, grasps in the same order and values, to the bit
    own = quality.prepare({"p": band})[0]
    own.frame = own.frame_order = None
    quality.part_maximum(own, quality.sample_subsets(own.points, cfg, 1000, np.random.default_rng(0)), cfg)
    filled.clear()
    quality.top_window(own, cfg, v_hi, range_progress=lambda done, n: filled.append((done, n)))
    assert filled[-1] == (13, 13)
    assert (one.v_lo, one.bin_lo, one.v_min_part) == (own.v_lo, own.bin_lo, own.v_min_part)
    assert np.array_equal(one.hist.sum(axis=0), own.hist.sum(axis=0))
    assert np.array_equal(one.subsets, own.subsets) and np.array_equal(one.values, own.values)


def _outline(rng, n):
    """``n`` points near the outline of a 300 x 200 mm rectangle (2 mm noise, z within
    5 mm), sorted along x: a band, whose inside is far from every point."""
    t = rng.uniform(0, 1000, n)
    x = np.select([t < 300, t < 500, t < 800], [t, 300.0, 800 - t], 0.0)
    y = np.select([t < 300, t < 500, t < 800], [0.0, t - 300, 200.0], 1000 - t)
    pts = np.column_stack([x, y, rng.uniform(-5, 5, n)]) + rng.normal(scale=2.0, size=(n, 3)) * [1, 1, 0]
    return np.ascontiguousarray(pts[np.argsort(pts[:, 0])])


def _cloud(rng, n):
    pts = rng.normal(size=(n, 3)) * [100, 60, 10]
    return np.ascontiguousarray(pts[np.argsort(pts[:, 0])])


@pytest.mark.parametrize("measure,shape", [(0, _cloud), (1, _cloud), (1, _outline)], ids=["paper", "trace", "band"])
def test_kernel_passes_agree_with_numpy_on_every_subset(measure, shape):
    pts = shape(np.random.default_rng(9), 24)
    for nc in (4, 5, 6):
        v, idx = _all_values(pts, nc, 5.0, 0.05, ("paper", "trace")[measure])
        assert subsets.max_pass(pts, nc, 5.0, 0.05, measure, -1.0) == pytest.approx(v.max(), rel=1e-12)
        for lo, hi in ((np.quantile(v, 0.9), np.quantile(v, 0.95)), (np.quantile(v, 0.3), np.quantile(v, 0.35)),
                       (np.quantile(v, 0.9), v.max() * (1 + 1e-9))):
            values, got = subsets.range_pass(pts, nc, 5.0, 0.05, measure, lo, hi)
            inside = (v >= lo) & (v <= hi)
            assert {tuple(s) for s in got.tolist()} == {tuple(s) for s in idx[inside].tolist()}, (nc, lo)


@pytest.mark.parametrize("measure", [0, 1], ids=["paper", "trace"])
def test_a_thin_shell_far_below_the_top_comes_in_lexicographic_order(measure):
    """The last contact comes from the k-d tree's leaves, in its order; range_pass still
    takes exactly the subsets of the range, rows in (i_0, ..., i_{n-1}) order."""
    pts = _outline(np.random.default_rng(4), 44)
    for nc in (4, 5):
        v, idx = _all_values(pts, nc, 5.0, 0.05, ("paper", "trace")[measure])
        lo, hi = np.quantile(v, 0.4), np.quantile(v, 0.402)
        inside = (v >= lo) & (v <= hi)
        values, got = subsets.range_pass(pts, nc, 5.0, 0.05, measure, lo, hi)
        assert inside.sum() > 100 and np.array_equal(got, idx[inside]), nc
        np.testing.assert_allclose(values, v[inside], rtol=1e-12)


def test_the_top_pass_reports_its_rows_and_keeps_the_same_in_any_chunks():
    """The n >= 4 top pass (a minute and more per part at 6 clamps) reports rows done as
    it goes, up to every row, and its chunks (growing, or one row pair each) do not
    change what it keeps, ties within the margin included."""
    pts = _outline(np.random.default_rng(5), 30)
    v = np.sort(_all_values(pts, 4, 5.0, 0.05, "trace")[0])[::-1]
    seen = []
    got = subsets.top_ties(pts, 4, 5.0, 0.05, 1, 500, v[0], 0.01 * v[0], progress=lambda d, n: seen.append((d, n)))
    assert seen[0] == (0, 30) and seen[-1] == (30, 30) and len(seen) > 3
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))
    one = subsets.top_ties(pts, 4, 5.0, 0.05, 1, 500, v[0], 0.01 * v[0], chunk_bytes=1)
    assert len(got[0]) > 500 and got[2] == one[2]
    assert {tuple(r) for r in got[1].tolist()} == {tuple(r) for r in one[1].tolist()}


@pytest.mark.parametrize("measure,shape,rank", [(0, _cloud, 40), (1, _cloud, 40), (1, _outline, 40),
                                                (1, _outline, 3000)], ids=["paper", "trace", "band", "band deep"])
def test_top_pass_is_the_kth_largest_of_every_subset(measure, shape, rank):
    pts = shape(np.random.default_rng(11), 22)
    for nc in (4, 5, 6):
        v, idx = _all_values(pts, nc, 5.0, 0.05, ("paper", "trace")[measure])
        s = np.sort(v)[::-1]
        v_hi = (s[rank] + s[rank + 1]) / 2  # below the part's maximum, as a family's v_hi is
        below = s[s <= v_hi]
        for k in (1, 9, 700, len(below), len(below) + 3):
            # chunks of one row pair: the cut is carried across many merges
            values, got = subsets.top_pass(pts, nc, 5.0, 0.05, measure, k, v_hi, chunk_bytes=1)
            want = idx[v <= v_hi][np.argsort(-v[v <= v_hi], kind="stable")[:k]]
            assert len(values) == min(k, len(below)), (nc, k)
            assert {tuple(s) for s in got.tolist()} == {tuple(s) for s in want.tolist()}, (nc, k)
            assert np.sort(values)[::-1] == pytest.approx(below[:k], rel=1e-12)


@pytest.mark.parametrize("measure,shape", [(0, _cloud), (1, _outline)], ids=["paper", "band"])
def test_range_pass_takes_every_subset_of_a_range_in_lexicographic_order(measure, shape):
    """range_pass (the tied range's one walk) against numpy: exactly the subsets in
    [lo, hi] and their values, rows in (i_0, ..., i_{n-1}) order, also when its first
    guess is far too small (1: it keeps 8x, 64x, ... as many until the answer is not full)."""
    pts = shape(np.random.default_rng(6), 22)
    for nc in (4, 5):
        v, idx = _all_values(pts, nc, 5.0, 0.05, ("paper", "trace")[measure])
        lo, hi = np.quantile(v, 0.6), np.quantile(v, 0.62)
        inside = (v >= lo) & (v <= hi)
        for guess in (1, 4096):
            values, got = subsets.range_pass(pts, nc, 5.0, 0.05, measure, lo, hi, guess=guess)
            assert inside.sum() > 50 and np.array_equal(got, idx[inside]), (nc, guess)
            np.testing.assert_allclose(values, v[inside], rtol=1e-12)


@pytest.mark.parametrize("turned", [False, True], ids=["own frame", "principal frame"])
def test_top_ties_hold_every_subset_from_their_floor(turned):
    """top_ties (frame_ties: walked in the principal frame) against numpy: the k largest
    up to v_hi, nothing more than the margin below the k-th, and every subset from the
    floor it returns up to v_hi; the floor is the margin below the k-th, or (top_ties)
    just above the k-th where one row alone held k (chunks of one row pair: many merges)."""
    pts = _outline(np.random.default_rng(12), 24)
    frame, order, _ = subsets.principal_frame(pts)
    v, idx = _all_values(pts, 4, 5.0, 0.05, "trace")
    s = np.sort(v)[::-1]
    floors = set()
    for v_hi, k, margin in product((np.inf, float(s[5] + s[6]) / 2), (3, 40, 2500),   # (no row holds 2,500)
                                   (0.0, 0.001 * s[0], 0.05 * s[0])):
        if turned:
            got_v, got, floor = subsets.frame_ties(pts, frame, order, 4, 5.0, 0.05, 1, k, v_hi, margin)
        else:
            got_v, got, floor = subsets.top_ties(pts, 4, 5.0, 0.05, 1, k, v_hi, margin, chunk_bytes=1)
        below = s[s <= v_hi]
        v_k = below[k - 1]
        rows = {tuple(r) for r in got.tolist()}
        assert {tuple(r) for r in idx[(v >= v_k) & (v <= v_hi)].tolist()} <= rows, (v_hi, k, margin)
        assert {tuple(r) for r in idx[(v >= floor * (1 + 1e-12)) & (v <= v_hi)].tolist()} <= rows
        assert got_v.min() >= (v_k - margin) * (1 - 1e-12) and len(rows) == len(got)
        assert floor == pytest.approx(v_k - margin, rel=1e-9) or v_k * (1 - 1e-12) < floor <= v_k * (1 + 1e-9)
        if margin:
            floors.add(floor > v_k - margin / 2)   # just above the k-th, or the margin below it
    # both kinds of floor were met; frame_ties walks the range a full heap left open
    assert floors == ({False} if turned else {True, False})


def _turned_lattice():
    """A 9 x 5 lattice of 10 mm pitch (its short sides exactly 40 mm, the spacing limit
    used below at 4 clamps), turned 35 degrees and moved far from the origin, sorted along x."""
    g = np.array([(i * 10.0, j * 10.0, 0.0) for i in range(9) for j in range(5)])
    a = np.radians(35.0)
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    pts = g @ r.T + [1200.0, -700.0, 300.0]
    return np.ascontiguousarray(pts[np.argsort(pts[:, 0], kind="stable")])


@pytest.mark.parametrize("nc", [4, 5])
def test_principal_frame_passes_give_the_points_own_answer(nc):
    """frame_max and frame_top (the walk in the principal axes) return what max_pass and
    top_pass return on the points themselves, to the bit: the same maximum, the same
    multiset of top values and the same subsets above the k-th value, on a turned lattice
    whose exact ties and exact 40 mm spacings a rotation's float noise would move."""
    pts = _turned_lattice()
    sp = 40.0 if nc == 4 else 30.0
    frame, order, thickness = subsets.principal_frame(pts)
    assert thickness < 1e-12
    assert np.allclose(pts[order] - pts[order].mean(axis=0), frame @ np.linalg.svd(
        pts - pts.mean(axis=0), full_matrices=False)[2], atol=1e-9)
    v, idx = _all_values(pts, nc, sp, 0.05, "trace")
    near_v, near = _all_values(pts, nc, sp * (1 - 1e-9), 0.05, "trace")
    assert subsets.frame_max(pts, frame, order, nc, sp, 0.05, 1, -1.0) == subsets.max_pass(pts, nc, sp, 0.05, 1, -1.0)
    assert subsets.frame_max(pts, frame, order, nc, sp, 0.05, 1, -1.0) == pytest.approx(v.max(), rel=1e-12)
    s = np.unique(v)[::-1]
    for v_hi in (np.inf, float(s[3]), float(s[min(10, len(s) - 2)] + s[min(11, len(s) - 1)]) / 2):
        for k in (1, 50, 3000):
            want_v, want = subsets.top_pass(pts, nc, sp, 0.05, 1, k, v_hi)
            got_v, got = subsets.frame_top(pts, frame, order, nc, sp, 0.05, 1, k, v_hi)
            assert np.array_equal(np.sort(got_v), np.sort(want_v)), (v_hi, k)
            kth = want_v.min()
            assert {tuple(r) for r in got[got_v > kth].tolist()} == {tuple(r) for r in want[want_v > kth].tolist()}
            # (numpy sums in another order: an exact 40 mm pair may fall a hair below 40, a value a hair above v_hi)
            assert {tuple(r) for r in got.tolist()} <= {tuple(r) for r in near[near_v <= v_hi * (1 + 1e-12)].tolist()}


def test_frame_top_counts_the_thin_range_where_the_kth_value_is_tied(monkeypatch):
    """Where the k-th value is tied (a lattice), the walk's smallest value is within the
    noise of it and frame_top walks that thin range once (range_pass) instead of keeping
    more and walking again: the answer is still top_pass's, values and the subsets above the k-th."""
    pts = _turned_lattice()
    frame, order, _ = subsets.principal_frame(pts)
    ranges = []
    walk = subsets.range_pass
    monkeypatch.setattr(subsets, "range_pass", lambda *a, **k: ranges.append(a[5:7]) or walk(*a, **k))
    v = np.unique(_all_values(pts, 4, 40.0, 0.05, "trace")[0])[::-1]
    for v_hi, k in product((np.inf, float(v[3]), float(v[10] + v[11]) / 2), (20, 50, 400, 3000)):
        want_v, want = subsets.top_pass(pts, 4, 40.0, 0.05, 1, k, v_hi)
        got_v, got = subsets.frame_top(pts, frame, order, 4, 40.0, 0.05, 1, k, v_hi)
        assert np.array_equal(np.sort(got_v), np.sort(want_v)), (v_hi, k)
        kth = want_v.min()
        assert {tuple(r) for r in got[got_v > kth].tolist()} == {tuple(r) for r in want[want_v > kth].tolist()}
    assert ranges and all(hi - lo < 1e-8 * hi for lo, hi in ranges), ranges


def test_only_flat_parts_walk_their_principal_frame():
    """A flat turned lattice gets a principal frame; the same lattice bent on a cylinder
    (thickness 0.14; doors4's curved panels, 0.054-0.069, walked several times slower
    turned) keeps its own."""
    flat = _turned_lattice()
    x = flat[:, 0] - flat[:, 0].mean()
    bent = np.column_stack([x, flat[:, 1], 300.0 - np.sqrt(300.0 ** 2 - (2 * x) ** 2)])
    got = {name: w.frame is not None for name, w in zip(
        ("flat", "bent"), quality.prepare({n: {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2]}
                                           for n, p in (("flat", flat), ("bent", bent))}))}
    assert got == {"flat": True, "bent": False}
    assert subsets.principal_frame(bent)[2] > quality.FLAT


@pytest.mark.parametrize("pts", [np.zeros((0, 3)), np.array([[1.0, 2, 3], [4, 5, 6]]), np.full((5, 3), 7.0)],
                         ids=["empty", "two points", "one place"])
def test_principal_frame_keeps_points_that_have_no_axes(pts):
    """Fewer than three points, or all at one place, have no principal axes: they stay
    as they are, in their order, and are not called flat."""
    frame, order, thickness = subsets.principal_frame(pts)
    assert np.array_equal(frame, pts) and np.array_equal(order, np.arange(len(pts)))
    assert thickness == 1.0 > quality.FLAT


def test_principal_frame_refuses_the_paper_measure():
    pts = _turned_lattice()
    frame, order, _ = subsets.principal_frame(pts)
    with pytest.raises(ValueError, match="not the trace"):
        subsets.frame_top(pts, frame, order, 4, 40.0, 0.05, 0, 10, np.inf)


def _grasp(rng, nc):
    p = np.column_stack([rng.uniform(0, 500, nc), rng.uniform(0, 300, nc), rng.uniform(-40, 40, nc)])
    n = rng.normal(size=(nc, 3)) + [0, 0, 2]
    return p, n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("nc", [4, 5])
def test_features_invariant_under_rigid_motion_face_shuffle_relabelling_and_axis_sign(nc):
    rng = np.random.default_rng(nc)
    for _ in range(50):
        p, n = _grasp(rng, nc)
        faces = rng.permutation(100)[:nc]
        one = features.canonical_n(p, n, faces, np.arange(nc)[None, :], 0.05)
        perm = rng.permutation(nc)
        r, t = rotation(rng), rng.uniform(-800, 800, 3)
        q = (p @ r.T + t)[perm]
        m = (n @ r.T)[perm] * rng.choice([-1.0, 1.0], size=(nc, 1))
        two = features.canonical_n(q, m, faces[perm], np.arange(nc)[None, :], 0.05)
        assert np.array_equal(faces[one[0][0]], faces[perm][two[0][0]])    # the same contacts, same order
        for a, b in zip(one[1:4], two[1:4]):                             # sides, distances, chirality
            assert np.allclose(a, b, rtol=1e-9, atol=1e-9)
        polar = np.radians(one[4][0, 0::2])
        az1, az2 = np.radians(one[4][0, 1::2]), np.radians(two[4][0, 1::2])
        u1 = np.stack([np.sin(polar) * np.cos(az1), np.sin(polar) * np.sin(az1), np.cos(polar)], 1)
        p2 = np.radians(two[4][0, 0::2])
        u2 = np.stack([np.sin(p2) * np.cos(az2), np.sin(p2) * np.sin(az2), np.cos(p2)], 1)
        assert (np.abs((u1 * u2).sum(axis=1)) > 1 - 1e-9).all()


def test_a_mirror_image_is_a_different_gripper():
    p = np.array([[0, 0, 0], [400, 0, 0], [100, 300, 0], [250, 150, 90.0]])
    n = np.tile([0, 0, 1.0], (4, 1))
    one = features.canonical_n(p, n, np.arange(4), np.arange(4)[None, :], 0.05)
    two = features.canonical_n(p * [1, 1, -1], n, np.arange(4), np.arange(4)[None, :], 0.05)
    assert np.allclose(one[2], two[2]) and one[3][0, 0] == -two[3][0, 0] != 0


def _admissible_labellings(p, ratio):
    """Brute force: every labelling whose greedy choices (largest spread, then largest
    distance sum to the contacts before) are within ``ratio`` of the best at each step."""
    from itertools import permutations

    d = np.linalg.norm(p[:, None] - p[None, :], axis=2)
    count = 0
    for lab in permutations(range(len(p))):
        ok = True
        for m in range(len(p)):
            rest = lab[m:]
            key = {c: (d[c].sum() if m == 0 else d[c, list(lab[:m])].sum()) for c in rest}
            ok &= key[lab[m]] * ratio >= max(key.values())
        count += ok
    return count


def test_views_are_the_admissible_labellings_and_only_near_ties_open_them():
    """A rectangle's corners have 8 views, a regular pentagon's 40 (of 120); random
    grasps as many as the brute force of the rule."""
    rng = np.random.default_rng(1)
    t = 2 * np.pi * np.arange(5) / 5
    cases = [(np.array([[0, 0, 0], [400, 0, 0], [400, 250, 0], [0, 250, 0.0]]), 8),
             (250 * np.column_stack([np.cos(t), np.sin(t), np.zeros(5)]), 40)]
    cases += [(_grasp(rng, nc)[0], None) for nc in (4, 5, 6) for _ in range(6)]
    ratio = 1.05 / 0.95
    for p, want in cases:
        nc = len(p)
        n = np.tile([0, 0, 1.0], (nc, 1))
        order = features.canonical_n(p, n, np.arange(nc), np.arange(nc)[None, :], 0.05)[0]
        cand, view, *_ = features.views_n(p, n, order, ratio, 0.05)
        assert view[0] == 0 and len(set(view.tolist())) == len(view)
        assert len(cand) == _admissible_labellings(p[order[0]], ratio)
        if want is not None:
            assert len(cand) == want


def test_view_chunk_covers_the_candidates_and_follows_the_views_per_candidate():
    from pipeline.search import candidates

    def ranges(n, nc, views_per_candidate):
        a, got = 0, []
        while a < n:
            got.append((a, min(n, a + candidates.view_chunk(nc, a, views_per_candidate * a))))
            a = got[-1][1]
        return got

    assert ranges(1000, 3, 6) == [(0, 1000)]                       # 3 clamps: one chunk, as before
    got = ranges(10**6, 6, 43)                                        # step3's plate_b at 6 clamps
    assert got[0] == (0, candidates.VIEW_FIRST) and got[-1][1] == 10**6
    assert all(a == b for (_, b), (a, _) in zip(got, got[1:]))       # contiguous, in order
    assert max((b - a) * 43 for a, b in got) <= candidates.VIEW_ROWS  # a chunk's views stay in the budget
    assert len(got) < 2 * 43 * 10**6 / candidates.VIEW_ROWS + 2
    assert max(b - a for a, b in ranges(10**7, 4, 1)) == candidates.VIEW_CHUNK


def test_feature_views_in_small_chunks_are_those_of_one_chunk(monkeypatch):
    """A part's views built a few candidates at a time (chunks sized by the views per
    candidate so far) are row for row those built at once: near-regular pentagons (40
    views each) among random grasps (one or two)."""
    from pipeline.search import candidates

    rng = np.random.default_rng(5)
    t = 2 * np.pi * np.arange(5) / 5
    pentagon = 250 * np.column_stack([np.cos(t), np.sin(t), np.zeros(5)])
    pts = np.concatenate([pentagon + rng.normal(0, 0.01, (5, 3)) if i % 3 == 0 else _grasp(rng, 5)[0]
                          for i in range(120)])
    nrm = np.tile([0, 0, 1.0], (len(pts), 1))
    band = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "nx": nrm[:, 0], "ny": nrm[:, 1], "nz": nrm[:, 2],
            "face": np.arange(len(pts))}
    grasps, values = np.arange(len(pts)).reshape(-1, 5), rng.uniform(1.0, 2.0, 120)
    window = SimpleNamespace(v_max=2.0)
    cfg = _cfg(5)
    whole = pa.concat_tables(list(candidates.tables("p", grasps, values, band, window, cfg)[1]))
    monkeypatch.setattr(candidates, "VIEW_FIRST", 4)
    monkeypatch.setattr(candidates, "VIEW_ROWS", 100)
    monkeypatch.setattr(candidates, "VIEW_CHUNK", 16)
    chunks = list(candidates.tables("p", grasps, values, band, window, cfg)[1])
    assert len(chunks) > 8 and max(len(set(c.column("candidate").to_pylist())) for c in chunks) <= 16
    assert whole.num_rows > 1000 and pa.concat_tables(chunks).equals(whole)
    none = list(candidates.tables("p", grasps[:0], values[:0], band, window, cfg)[1])
    assert len(none) == 1 and none[0].num_rows == 0 and none[0].schema == whole.schema


def _cfg(nc, *more):
    return config.load(None, [f"candidates.clamps={nc}", "matches.distance_tolerance=0.05",
                              "matches.friction=0.7", *more])


@pytest.fixture(params=["contact cells", "group lists", "lists, then the cells"])
def search_path(request, monkeypatch):
    """Every n >= 4 search: the contact cells (every search, here), the group lists
    (steps 11-15: every search of fewer than matches.CELL_PROBES probes whose lists are
    short, here all), and the lists at level 1 with the cells for the probes left to
    level 2 (lists past matches.LISTS_PAST times the members: here level 2's estimate
    is taken as a billion times the real one)."""
    from pipeline.join import matches

    lists = request.param != "contact cells"
    monkeypatch.setattr(matches, "CELL_PROBES", 10**12 if lists else 0)
    monkeypatch.setattr(matches, "LISTS_PAST", math.inf)
    searched = {"path": request.param, "cells": 0}
    if request.param == "lists, then the cells":
        estimate, cells = matches.list_estimate, matches._cells
        monkeypatch.setattr(matches, "LISTS_PAST", 1.0)
        monkeypatch.setattr(matches, "list_estimate",
                            lambda con, p, level: estimate(con, p, level) + (1e18 if level == 2 else 0))

        def counted(*args):
            searched["cells"] += 1
            return cells(*args)

        monkeypatch.setattr(matches, "_cells", counted)
    return searched


@pytest.mark.parametrize("nc", [4, 5])
def test_full_join_equals_brute_force_for_n_clamps(tmp_path, nc, search_path):
    rng = np.random.default_rng(20 + nc)
    got, want, con, stats, _, views = join_and_brute_force_n(
        family_n(rng, nc), rng, _cfg(nc, "matches.mode=full"), tmp_path, q_decimals=2)
    assert stats["searched"] == "all"
    assert len(want) > 150, "the family should produce many matches"
    assert set(got) == set(want)
    for key, (cand, q) in want.items():
        assert got[key][0] == cand and got[key][1] == pytest.approx(q), key
    # the symmetric base needed non-canonical views, and the views stayed few
    assert con.execute("select count(*) from matches where match_view <> 0").fetchone()[0] > 0
    assert views < 360 * math.factorial(nc) / 6, views        # far from all n! relabellings


def test_bounded_mode_finds_the_brute_force_best_common_grasp_for_4_clamps(tmp_path, search_path):
    rng = np.random.default_rng(31)
    fam = family_n(rng, 4, per_part=200)
    got, want, _, stats, qs, _ = join_and_brute_force_n(fam, rng, _cfg(4), tmp_path, q_decimals=2)
    assert best_common(want, qs, list(fam)) is not None
    assert best_common(got, qs, list(fam)) == best_common(want, qs, list(fam))


def test_bounded_mode_without_a_common_grasp_finds_the_cover_for_4_clamps(tmp_path, search_path):
    """A third part of shapes mostly its own: no grasp serves all three. The threshold
    loop refutes each grasp in one part first, the cover search searches what the cover
    needs, and the cover of what was searched is the cover of every grasp."""
    from test_matches import _cover_of

    rng = np.random.default_rng(41)
    fam = family_n(rng, 4, n_parts=2, per_part=150)
    fam["p2"] = family_n(np.random.default_rng(42), 4, n_parts=1, per_part=150)["p0"]
    got, want, _, stats, qs, _ = join_and_brute_force_n(fam, rng, _cfg(4), tmp_path, q_decimals=2)
    assert best_common(want, qs, list(fam)) is None and stats["searched"] == "cover"
    assert all(want[k] == v for k, v in got.items())            # what it searched, exactly
    assert sum(s.get("refuted", 0) for s in stats["searches"]) > 0
    if search_path["path"] == "lists, then the cells":
        assert search_path["cells"] > 0, "some probes should have been left to level 2"
    chosen = {k[:2] for k in got} | {tuple(s) for s in stats["singletons"]}
    assert _cover_of(got, qs, chosen) == _cover_of(want, qs, qs)


def _corner_of(p):
    """Which corner square of the example plates a point (plate frame) lies in, or None."""
    from pipeline.mesh import examples as ex

    c = ex.CORNER
    sx = 0 if p[0] < c else 1 if p[0] > ex.WIDTH - c else None
    sy = 0 if p[1] < c else 1 if p[1] > ex.HEIGHT - c else None
    return None if sx is None or sy is None else (sx, sy)


@pytest.fixture(scope="module")
def corner_runs(tmp_path_factory):
    """The planted 4-corner family run with 4 clamps, as made and with one part rotated."""
    import json

    from pipeline import run
    from pipeline.mesh import examples

    tilt = rotation(np.random.default_rng(8))
    moved = np.eye(4)
    moved[:3, :3], moved[:3, 3] = tilt, [250.0, -900.0, 40.0]
    out = {}
    for label, rotate in (("as made", None), ("rotated", {"corners_slots": moved})):
        folder = tmp_path_factory.mktemp("corners")
        examples.write_corner_family(folder / "parts", rotate=rotate)
        cfg = config.load(None, ["candidates.clamps=4", "quality.beta=20000", "report.figures=false"])
        result = run.run(folder / "parts", folder / "run", cfg, log=lambda m: None)
        result["folder"] = folder / "run"
        out[label] = (result, json.loads((folder / "run" / "design.json").read_text()), rotate or {})
    return out


@pytest.mark.parametrize("label", ["as made", "rotated"])
def test_the_planted_4_clamp_grasp_is_found_and_verified(corner_runs, label):
    result, doc, rotate = corner_runs[label]
    assert doc["common"] and len(doc["grasps"]) == 1
    g = doc["grasps"][0]
    assert sorted(g["parts"]) == ["corners_hole", "corners_slots", "corners_window"]
    assert len(g["contacts"]) == 4 and len(g["axes"]) == 4
    assert result["verified_placements"] == 3
    for name, pl in g["placements"].items():
        pts = np.array(pl["points"])
        if name in rotate:                          # back to the plate's own frame
            t = np.linalg.inv(rotate[name])
            pts = pts @ t[:3, :3].T + t[:3, 3]
        assert sorted(_corner_of(p) for p in pts) == [(0, 0), (0, 1), (1, 0), (1, 1)], name
        assert len(pl["distance_error"]) == 6 and max(abs(e) for e in pl["distance_error"]) <= 0.05


@pytest.fixture(scope="module")
def house_run(tmp_path_factory):
    """The planted 5-clamp family (three flat house-shaped plates sharing five corner
    squares, 20 mm grid) run with 5 clamps, default config at beta 20,000."""
    import json

    from pipeline import run
    from pipeline.mesh import examples

    folder = tmp_path_factory.mktemp("house")
    examples.write_house_family(folder / "parts", pitch=20.0)
    cfg = config.load(None, ["candidates.clamps=5", "quality.beta=20000", "report.figures=false"])
    result = run.run(folder / "parts", folder / "run", cfg, log=lambda m: None)
    return result, json.loads((folder / "run" / "design.json").read_text())


def test_the_planted_5_clamp_grasp_is_found_and_verified(house_run):
    """One gripper for the three plates, its five clamps in the shared corner squares
    (the same squares on every plate) and every contact distance matched."""
    from pipeline.mesh import examples

    result, doc = house_run
    assert doc["common"] and len(doc["grasps"]) == 1
    g = doc["grasps"][0]
    assert sorted(g["parts"]) == ["house_hole", "house_slots", "house_window"]
    assert len(g["contacts"]) == 5 and result["verified_placements"] == 3
    squares = {}
    for name, pl in g["placements"].items():
        where = [next((c for c, (cx, cy) in enumerate(examples.HOUSE_CORNERS)
                       if abs(p[0] - cx) < examples.CORNER and abs(p[1] - cy) < examples.CORNER), None)
                 for p in pl["points"]]
        assert None not in where, (name, pl["points"])
        squares[name] = sorted(where)
        assert len(pl["distance_error"]) == 10 and max(abs(e) for e in pl["distance_error"]) <= 0.05
    assert len({tuple(v) for v in squares.values()}) == 1 and len(set(squares["house_hole"])) >= 4, squares


def test_four_clamp_design_table_has_a_row_per_clamp(corner_runs):
    import pyarrow.parquet as pq

    result, doc, _ = corner_runs["as made"]
    rows = pq.read_table(result["folder"] / "design.parquet").to_pydict()
    assert result["clamps"] == 4
    assert sorted(set(rows["clamp"])) == [0, 1, 2, 3] and len(rows["clamp"]) == 12


@pytest.mark.parametrize("value", ["2", "7"])
def test_a_clamp_count_out_of_range_names_the_key_and_the_range(value):
    from pipeline.core.errors import InputError

    with pytest.raises(InputError, match=r"candidates.clamps = .*from 3 to 6"):
        config.load(None, [f"candidates.clamps={value}"])


def test_full_join_with_a_position_tolerance_equals_brute_force_for_4_clamps(tmp_path, search_path):
    rng = np.random.default_rng(24)
    got, want, con, _, _, _ = join_and_brute_force_n(
        family_n(rng, 4), rng, _cfg(4, "matches.mode=full", "matches.position_tolerance_mm=5"), tmp_path,
        q_decimals=2)
    assert 100 < len(want) < 300, "the tolerance should remove some matches (316 without it)"
    assert set(got) == set(want)
    for key, (cand, q) in want.items():
        assert got[key][0] == cand and got[key][1] == pytest.approx(q), key
    assert con.execute("select max(position_error_mm) from matches").fetchone()[0] <= 5


def test_distance_keys_rule_out_only_grasps_and_parts_without_a_match(tmp_path, search_path):
    """The sorted distance key (sql/match/distance_key/) refutes (grasp, part) pairs before
    any search: on a family whose third part has shapes of its own it refutes most of that
    part's pairs, and never one that the all-relabellings brute force matches."""
    rng = np.random.default_rng(41)
    fam = family_n(rng, 4, n_parts=2, per_part=150)
    fam["p2"] = family_n(np.random.default_rng(42), 4, n_parts=1, per_part=150)["p0"]
    got, want, con, _, _, _ = join_and_brute_force_n(fam, rng, _cfg(4, "matches.mode=full"), tmp_path, q_decimals=2)
    assert set(got) == set(want)
    ruled = set(con.execute("select part, candidate, match_part from ruled_out").fetchall())
    third = sum(1 for part, _, match in ruled if "p2" in (part, match))
    assert third > 400, (third, len(ruled))          # of 600 pairs with p2 on one side
    assert not ruled & set(want)


def test_contact_cells_hold_every_match_within_the_cone_of_tilt_bins():
    """A probe's contact cells (sql/match/n_clamps/probe_cells.sql) reach the polar-angle
    bins tilt_from..tilt_to of each axis: every axis within the friction cone of another
    has its tilt bin in that range (random axes, near the plane and near the normal)."""
    from pipeline.core import sql

    con = sql.connect()
    sql.script(con, "match/00_macros")
    rng = np.random.default_rng(3)
    cone = math.degrees(math.atan(0.7)) + 1e-6
    a = rng.normal(size=(20000, 3))
    a[::3, 2] *= 0.02                      # a third near the plane: polar angles near 90
    b = a + rng.normal(scale=0.4, size=a.shape)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    within = np.abs((a * b).sum(axis=1)) >= math.cos(math.radians(cone - 1e-6))
    polar = lambda v: np.degrees(np.arccos(np.abs(v[:, 2])))
    pa, pb = polar(a[within]), polar(b[within])
    assert within.sum() > 5000 and (pa > 80).sum() > 500
    rows = con.execute("select bool_and(tilt_of(pb, $w) between tilt_from(pa, $c, $w) and tilt_to(pa, $c, $w)), "
                       "avg((tilt_to(pa, $c, $w) - tilt_from(pa, $c, $w))::double) "
                       "from (select unnest($pa) as pa, unnest($pb) as pb)",
                       {"pa": pa.tolist(), "pb": pb.tolist(), "w": cone, "c": cone}).fetchone()
    assert rows[0], "an axis inside the cone fell outside the reached tilt bins"
    assert rows[1] < 3, "a probe should reach two or three tilt bins, not every one"


def test_split_join_equals_the_whole_join_for_4_clamps(tmp_path, search_path):
    """The split join's ranges (pipeline.join.split, as on a Ray cluster) take the distance
    keys from every candidate, not only the range's members, and find the same matches."""
    from pipeline.core import store

    rng = np.random.default_rng(43)
    cfg = _cfg(4, "matches.mode=full")
    got, want, con, _, _, _ = join_and_brute_force_n(family_n(rng, 4), rng, cfg, tmp_path, q_decimals=2)
    assert set(got) == set(want)
    whole = sorted(con.execute("select * from matches").fetchall())
    _, rows, _, _ = split_join(store.glob(tmp_path / "features"), cfg, 3, tmp_path)
    assert len(whole) > 100 and sorted(rows) == whole

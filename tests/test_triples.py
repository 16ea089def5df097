"""The 3-clamp count and fill against numpy over every triple, and the k-d tree they walk."""
import numpy as np
import pytest

from pipeline.search import measure, triples

from helpers import every_triple

SPACING, HEIGHT = 8.0, 0.05


def _wire(n, seed=5):
    """(n, 3) points along the edges of a bent flanged sheet (like a band: curves, not a
    cloud), sorted along x as :func:`pipeline.search.quality.prepare` sorts them."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 1, n)
    edge = rng.integers(0, 4, n)
    pts = np.column_stack([400 * t, np.where(edge % 2 == 0, 0.0, 150.0), np.where(edge < 2, 0.0, 60.0)])
    pts[:, 2] += 30 * np.sin(3 * t) * (edge < 2)
    pts += rng.normal(0, 0.5, pts.shape)
    return pts[np.argsort(pts[:, 0], kind="stable")]


@pytest.fixture(scope="module")
def wire():
    pts = _wire(260)
    return pts, {m: every_triple(pts, SPACING, HEIGHT, ("paper", "trace")[m]) for m in (0, 1)}


def _range(values, where):
    """A thin shell of values: about 0.2 % of the triples, at the top or far below it."""
    q = {"top": (0.998, 1.0), "middle": (0.30, 0.302)}[where]
    return float(np.quantile(values, q[0])), float(np.quantile(values, q[1]))


@pytest.mark.parametrize("where", ["top", "middle"])
@pytest.mark.parametrize("measure_code", [0, 1])
def test_fill_writes_every_triple_of_the_range_in_order(wire, measure_code, where):
    pts, every = wire
    idx, v = every[measure_code]
    v_lo, v_hi = _range(v, where)
    nbins = 64
    hist = triples.histogram_pass(pts, SPACING, HEIGHT, measure_code, v_lo, v_hi, nbins, chunks=3)
    bin_lo = 20
    cap = hist[:, bin_lo:].sum(axis=1, dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(cap)]).astype(np.int64)
    got, values, counts = triples.fill_pass(pts, SPACING, HEIGHT, measure_code, v_lo, v_hi, nbins, bin_lo, offsets)
    assert np.array_equal(counts, cap)
    edge = v_lo + bin_lo * (v_hi - v_lo) / nbins
    want = (v >= edge) & (v <= v_hi)
    assert want.sum() > 50
    # the same triples in lexicographic (i, j, k) order, whatever order the tree walks
    assert np.array_equal(got, idx[want])
    np.testing.assert_allclose(values, v[want], rtol=1e-12)


@pytest.mark.parametrize("measure_code", [0, 1])
def test_histogram_counts_each_row_and_bin(wire, measure_code):
    pts, every = wire
    idx, v = every[measure_code]
    v_lo, v_hi = _range(v, "middle")
    nbins = 16
    hist = triples.histogram_pass(pts, SPACING, HEIGHT, measure_code, v_lo, v_hi, nbins, chunks=2)
    inside = (v >= v_lo) & (v <= v_hi)
    b = np.minimum(((v[inside] - v_lo) * (nbins / (v_hi - v_lo))).astype(np.int64), nbins - 1)
    want = np.zeros_like(hist, dtype=np.int64)
    np.add.at(want, (idx[inside, 0], b), 1)
    assert np.array_equal(hist, want)


def test_kd_boxes_hold_each_point_in_one_small_leaf():
    pts = _wire(1000, seed=2)
    perm, start, end, child, kmax, lo, hi = measure.kd_boxes(*(np.ascontiguousarray(pts[:, c]) for c in range(3)))
    assert np.array_equal(np.sort(perm), np.arange(len(pts)))
    assert start[0] == 0 and end[0] == len(pts)
    leaves = child < 0
    assert (end[leaves] - start[leaves]).max() <= measure.LEAF
    assert (end[leaves] - start[leaves]).sum() == len(pts)          # every point in one leaf
    inner = np.flatnonzero(~leaves)
    c = child[inner]
    assert np.array_equal(start[c], start[inner]) and np.array_equal(end[c + 1], end[inner])
    assert np.array_equal(end[c], start[c + 1])                      # the children split the node
    for r in range(len(start)):
        p = pts[perm[start[r]:end[r]]]
        assert np.array_equal(lo[r], p.min(axis=0)) and np.array_equal(hi[r], p.max(axis=0))
        assert kmax[r] == perm[start[r]:end[r]].max()
    # leaves are small in every direction, not slabs across the part as the blocks of
    # consecutive x-sorted points are
    blo, bhi = measure.block_boxes(*(np.ascontiguousarray(pts[:, c]) for c in range(3)))
    assert np.median((hi - lo)[leaves].max(axis=1)) < 0.25 * np.median((bhi - blo).max(axis=1))

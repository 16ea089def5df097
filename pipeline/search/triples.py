"""numba kernels that enumerate every 3-subset of a part's boundary triangles.

Three passes over the same triple loop, all parallel over the first index ``i``
(rows are paired ``t`` with ``n-1-t`` so every parallel item does the same work), all
exact, all pruned by :func:`_pair_bound` (an upper bound of the measure over every
third contact ``k`` once ``i, j`` are fixed):

1. :func:`max_pass`: the part's largest valid measure (branch and bound from a seed).
2. :func:`histogram_pass` counts, per row ``i``, every valid triple with measure in
   ``[v_lo, v_hi]`` into ``nbins`` equal bins. The row histograms give the exact window
   (eqs. 6-8) and an exact upper bound of how many rows the fill can write, so it can
   allocate before it runs.
3. :func:`fill_pass` writes the triples whose bin is ``>= bin_lo`` (the top of the
   counted range) and whose value is ``<= v_hi`` into each row's own slice (count,
   prefix-sum, fill), in (i, j, k) order.

The maximum tries third contacts in blocks of consecutive sorted points. The count and
the fill walk a k-d tree for them (:func:`_third_contacts`): a range far below the
part's maximum (openamr's Center bracket: the window at 1/11 of its maximum) is a thin
shell of large triangles, and the blocks' boxes, slabs across the part, all cross it.

:func:`sample_pass` measures given triples (the sampled histogram, the pruning seeds).
The measure and validity of a triple, and the boxes the bounds use, are
:mod:`pipeline.search.measure`'s; n >= 4 clamps run :mod:`pipeline.search.subsets`.
"""
import numpy as np
from numba import njit, prange

from .measure import (BLOCK, FASTMATH, SLACK, STACK, block_boxes, is_sorted, kd_boxes, open_node, pair_squares,
                      row_chunks, row_of, sorted_slot, suffix_boxes, triple_measure)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _axis_bound(xi, xj, lo, hi):
    """Largest population variance * 9 of {xi, xj, xk} over xk in [lo, hi] (convex in xk)."""
    d = xi - xj
    e = xi - lo
    f = xj - lo
    g = xi - hi
    h = xj - hi
    return d * d + max(e * e + f * f, g * g + h * h)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _pair_bound(x, y, z, i, j, lo, hi, r, measure):
    """Upper bound of the measure of (i, j, k) over every k in box ``lo[r], hi[r]``.

    With the suffix boxes (``r = j``) it bounds every k > j; with the block boxes
    (``r`` = a block of :data:`BLOCK` consecutive points) every k in that block.
    Points sorted along their longest extent make both kinds of box small.
    """
    bx = _axis_bound(x[i], x[j], lo[r, 0], hi[r, 0]) * (1.0 / 9.0)
    by = _axis_bound(y[i], y[j], lo[r, 1], hi[r, 1]) * (1.0 / 9.0)
    bz = _axis_bound(z[i], z[j], lo[r, 2], hi[r, 2]) * (1.0 / 9.0)
    if measure == 1:
        return bx + by + bz
    return np.sqrt(bx * bx + by * by + bz * bz)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _axis_lower(xi, xj, lo, hi):
    """Smallest population variance * 9 of {xi, xj, xk} over xk in [lo, hi] (convex in xk)."""
    m = min(max(0.5 * (xi + xj), lo), hi)
    d = xi - xj
    e = xi - m
    f = xj - m
    return d * d + e * e + f * f


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _pair_lower(x, y, z, i, j, lo, hi, r, measure):
    """Lower bound of the measure of (i, j, k) over every k in box ``lo[r], hi[r]``."""
    bx = _axis_lower(x[i], x[j], lo[r, 0], hi[r, 0]) * (1.0 / 9.0)
    by = _axis_lower(y[i], y[j], lo[r, 1], hi[r, 1]) * (1.0 / 9.0)
    bz = _axis_lower(z[i], z[j], lo[r, 2], hi[r, 2]) * (1.0 / 9.0)
    if measure == 1:
        return bx + by + bz
    return np.sqrt(bx * bx + by * by + bz * bz)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _outside(x, y, z, i, j, lo, hi, r, measure, cut, top):
    """Every triple (i, j, k) with k in box ``lo[r], hi[r]`` is below ``cut`` or above ``top``."""
    return (_pair_bound(x, y, z, i, j, lo, hi, r, measure) < cut
            or _pair_lower(x, y, z, i, j, lo, hi, r, measure) > top)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _third_contacts(x, y, z, i, j, tree, measure, cut, top, stack, ks):
    """Write into ``ks`` every k > j in a leaf of ``tree`` (:func:`pipeline.search.measure.kd_boxes`)
    whose box may hold a triple (i, j, k) in ``[cut, top]``; returns how many (in the
    tree's order, not ascending). The measure's bounds over a box are exact per axis, and
    a small box is a tight bound: the window's triples of a pair lie on a thin shell about
    its midpoint (the trace is (1.5 |ij|^2 + 2 |km|^2) / 9), which crosses few leaves."""
    kmax, tlo, thi = tree[4], tree[5], tree[6]
    m = 0
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        r = stack[sp]
        if kmax[r] > j and not _outside(x, y, z, i, j, tlo, thi, r, measure, cut, top):
            sp, m = open_node(tree, r, j, stack, sp, ks, m)
    return m


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def max_pass(points, spacing, height_ratio, measure, seed):
    """Largest measure of a valid triple.

    Parameters
    ----------
    points : (n, 3) float64
        Contact sites (triangle centroids).
    spacing : float
        Minimum distance between any two contacts.
    height_ratio : float
        Minimum height / longest side (collinearity rejection).
    measure : int
        0 paper (eq. 2), 1 trace.
    seed : float
        A value no larger than the answer (the measure of some valid triple, or -1);
        pairs whose bound is below it are skipped.

    Returns
    -------
    float
        The maximum, or -1.0 when the part has no valid triple.
    """
    n = points.shape[0]
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    lo, hi = suffix_boxes(x, y, z)
    blo, bhi = block_boxes(x, y, z)
    nb = blo.shape[0]
    row_max = np.full(n, -1.0)
    spacing2 = spacing * spacing
    height2 = height_ratio * height_ratio
    for t in prange((n + 1) // 2):
        for side in range(2):
            i = row_of(np.int64(t), side, np.int64(n))
            if i < 0:
                continue
            best = seed
            for j in range(i + 1, n):
                ax, ay, az = pair_squares(x, y, z, i, j)
                if ax + ay + az < spacing2:
                    continue
                if _pair_bound(x, y, z, i, j, lo, hi, j, measure) < best * (1.0 - SLACK):
                    continue
                for kb in range((j + 1) // BLOCK, nb):
                    if _pair_bound(x, y, z, i, j, blo, bhi, kb, measure) < best * (1.0 - SLACK):
                        continue
                    for k in range(max(j + 1, kb * BLOCK), min(n, kb * BLOCK + BLOCK)):
                        v = triple_measure(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure)
                        if v > best:
                            best = v
            row_max[i] = best
    if n == 0:
        return -1.0
    return row_max.max()


def histogram_pass(points, spacing, height_ratio, measure, v_lo, v_hi, nbins, progress=None, chunks=16):
    """Count every valid triple with measure in [v_lo, v_hi] into per-row bins.

    Bin ``b`` holds values in ``[v_lo + b w, v_lo + (b + 1) w)`` with
    ``w = (v_hi - v_lo) / nbins``; ``v_hi`` itself falls in the last bin. The rows run
    in ``chunks`` parallel calls; after each, ``progress(rows_done, rows)`` is called.

    Returns
    -------
    hist : (n, nbins) uint32
        ``hist[i, b]`` counts valid triples i < j < k in bin ``b``.
    """
    n = points.shape[0]
    hist = np.zeros((n, nbins), dtype=np.uint32)
    tree = kd_boxes(*(np.ascontiguousarray(points[:, c]) for c in range(3)))
    for t0, t1 in row_chunks(n, chunks, progress):
        _histogram_rows(points, spacing, height_ratio, measure, v_lo, v_hi, nbins, hist, t0, t1, tree)
    return hist


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def _histogram_rows(points, spacing, height_ratio, measure, v_lo, v_hi, nbins, hist, t0, t1, tree):
    """:func:`histogram_pass` on row pairs ``t0 <= t < t1`` (rows t and n-1-t), into ``hist``;
    ``tree``: :func:`pipeline.search.measure.kd_boxes` of the points."""
    n = points.shape[0]
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    lo, hi = suffix_boxes(x, y, z)
    scale = nbins / (v_hi - v_lo)
    cut = v_lo * (1.0 - SLACK)
    spacing2 = spacing * spacing
    height2 = height_ratio * height_ratio
    # every triple with two contacts further apart than sqrt(6 v_hi) along x exceeds
    # v_hi (var_x >= dx^2 / 6): with points sorted by x the loops stop there
    top = v_hi * (1.0 + SLACK)
    reach2 = 6.0 * top if is_sorted(x) else np.inf
    for t in prange(t0, t1):
        stack = np.empty(STACK, np.int64)
        ks = np.empty(n, np.int64)
        for side in range(2):
            i = row_of(np.int64(t), side, np.int64(n))
            if i < 0:
                continue
            for j in range(i + 1, n):
                if (x[j] - x[i]) * (x[j] - x[i]) > reach2:
                    break
                ax, ay, az = pair_squares(x, y, z, i, j)
                if ax + ay + az < spacing2:
                    continue
                if _outside(x, y, z, i, j, lo, hi, j, measure, cut, top):
                    continue
                for q in range(_third_contacts(x, y, z, i, j, tree, measure, cut, top, stack, ks)):
                    v = triple_measure(x, y, z, ax, ay, az, i, j, ks[q], spacing2, height2, measure)
                    if v < v_lo or v > v_hi:
                        continue
                    b = min(np.int64((v - v_lo) * scale), nbins - 1)
                    hist[i, b] += 1


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def fill_pass(points, spacing, height_ratio, measure, v_lo, v_hi, nbins, bin_lo, offsets):
    """Write every valid triple with ``v_lo + bin_lo w <= bin(v)`` and ``v <= v_hi``.

    ``v_lo, v_hi, nbins`` are those given to :func:`histogram_pass`, so the bins agree
    exactly and ``offsets`` (the prefix sum of each row's count over bins
    ``bin_lo..nbins-1``) is an exact upper bound of what each row writes.

    Returns
    -------
    triples : (offsets[-1], 3) int32
        Point indices i < j < k; only the first ``counts[i]`` rows of each slice are set.
    values : (offsets[-1],) float64
        Their measure.
    counts : (n,) int64
        Rows written per first index.
    """
    n = points.shape[0]
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    lo, hi = suffix_boxes(x, y, z)
    tree = kd_boxes(x, y, z)
    total = offsets[n]
    triples = np.empty((total, 3), dtype=np.int32)
    values = np.empty(total, dtype=np.float64)
    counts = np.zeros(n, dtype=np.int64)
    scale = nbins / (v_hi - v_lo)
    v_cut = v_lo + bin_lo / scale
    cut = v_cut * (1.0 - SLACK) - 1e-300   # v_cut may round a hair above the bin edge
    spacing2 = spacing * spacing
    height2 = height_ratio * height_ratio
    # every triple with two contacts further apart than sqrt(6 v_hi) along x exceeds
    # v_hi (var_x >= dx^2 / 6): with points sorted by x the loops stop there
    top = v_hi * (1.0 + SLACK)
    reach2 = 6.0 * top if is_sorted(x) else np.inf
    for t in prange((n + 1) // 2):
        stack = np.empty(STACK, np.int64)
        ks = np.empty(n, np.int64)
        for side in range(2):
            i = row_of(np.int64(t), side, np.int64(n))
            if i < 0:
                continue
            w = offsets[i]
            end = offsets[i + 1]
            if w == end:
                continue
            for j in range(i + 1, n):
                if (x[j] - x[i]) * (x[j] - x[i]) > reach2:
                    break
                if w >= end:
                    break
                ax, ay, az = pair_squares(x, y, z, i, j)
                if ax + ay + az < spacing2:
                    continue
                if _outside(x, y, z, i, j, lo, hi, j, measure, cut, top):
                    continue
                w0 = w
                for q in range(_third_contacts(x, y, z, i, j, tree, measure, cut, top, stack, ks)):
                    k = ks[q]
                    v = triple_measure(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure)
                    if v < v_lo or v > v_hi:
                        continue
                    b = min(np.int64((v - v_lo) * scale), nbins - 1)
                    if b < bin_lo or w >= end:
                        continue
                    # in ascending k (the tree gives them in its order): each row's
                    # triples come out in (j, k) order, whatever the walk
                    p = sorted_slot(triples, values, w0, w, k)
                    triples[p, 0] = i
                    triples[p, 1] = j
                    triples[p, 2] = k
                    values[p] = v
                    w += 1
            counts[i] = w - offsets[i]
    return triples, values, counts


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def sample_pass(points, idx, spacing, height_ratio, measure):
    """Measure of each given triple ``idx (s, 3) int64`` (any order), -1.0 when not valid."""
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    spacing2 = spacing * spacing
    height2 = height_ratio * height_ratio
    out = np.empty(idx.shape[0])
    for r in prange(idx.shape[0]):
        i, j, k = idx[r, 0], idx[r, 1], idx[r, 2]
        out[r] = -1.0
        if i == j or i == k or j == k:
            continue
        ax, ay, az = pair_squares(x, y, z, i, j)
        if ax + ay + az < spacing2:
            continue
        out[r] = triple_measure(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure)
    return out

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
   prefix-sum, fill).

A fourth pass, :func:`compatible_best`, serves the descent below the window
(:mod:`pipeline.descent`): it keeps, per cell of sorted-side bins and class of polar
angles, the best few valid triples (per parallel item: its own list, then merged).

A triple is *valid* when all three contact spacings are ``>= spacing`` and it is not
near-collinear: the height onto its longest side is ``>= height_ratio`` times that
side. Both tests use squared side lengths only.

Measures (``measure``): 0 = ``paper``, eq. (2), the norm of the per-axis population
variances; 1 = ``trace``, their sum (rotation invariant: sum of squared sides / 9).
"""
import numpy as np
from numba import njit, prange

MEASURES = {"paper": 0, "trace": 1}
# LLVM fast-math flags of the kernels: contraction (fused multiply-add), reassociation,
# reciprocals and signed zeros, but not nnan / ninf (the kernels use np.inf as "no
# value" and compare against it, so the compiler may not assume it away) nor afn.
FASTMATH = {"contract", "reassoc", "arcp", "nsz"}
BLOCK = 16      # third contacts are tested in blocks of consecutive (sorted) points
SLACK = 1e-9    # bounds are compared with this relative slack, so float rounding of a
                # bound can only keep a triple in the loop, never prune one


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _triple(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure):
    """Return the measure of triple (i, j, k), or -1.0 when it is not valid.

    ``ax, ay, az`` are the squared coordinate differences of the pair (i, j).
    """
    dxik = x[i] - x[k]
    dyik = y[i] - y[k]
    dzik = z[i] - z[k]
    dxjk = x[j] - x[k]
    dyjk = y[j] - y[k]
    dzjk = z[j] - z[k]
    bx = dxik * dxik
    by = dyik * dyik
    bz = dzik * dzik
    cx = dxjk * dxjk
    cy = dyjk * dyjk
    cz = dzjk * dzjk
    a = ax + ay + az
    b = bx + by + bz
    c = cx + cy + cz
    if b < spacing2 or c < spacing2:
        return -1.0
    # 16 area^2 from squared sides; height/longest = 2 area / L^2
    a16 = 2.0 * (a * b + b * c + c * a) - (a * a + b * b + c * c)
    lmax = max(a, max(b, c))
    if a16 < 4.0 * height2 * lmax * lmax:
        return -1.0
    if measure == 1:
        return (a + b + c) * (1.0 / 9.0)
    vx = (ax + bx + cx) * (1.0 / 9.0)
    vy = (ay + by + cy) * (1.0 / 9.0)
    vz = (az + bz + cz) * (1.0 / 9.0)
    return np.sqrt(vx * vx + vy * vy + vz * vz)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _pair(x, y, z, i, j):
    dx = x[i] - x[j]
    dy = y[i] - y[j]
    dz = z[i] - z[j]
    return dx * dx, dy * dy, dz * dz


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


@njit(cache=True)
def _is_sorted(x):
    for k in range(1, x.shape[0]):
        if x[k] < x[k - 1]:
            return False
    return True


@njit(cache=True)
def _suffix_boxes(x, y, z):
    """Row j: the bounding box of points j+1..n-1 (every k the loops pair with j)."""
    n = x.shape[0]
    lo = np.full((n + 1, 3), np.inf)
    hi = np.full((n + 1, 3), -np.inf)
    for j in range(n - 1, 0, -1):
        lo[j - 1, 0] = min(lo[j, 0], x[j])
        lo[j - 1, 1] = min(lo[j, 1], y[j])
        lo[j - 1, 2] = min(lo[j, 2], z[j])
        hi[j - 1, 0] = max(hi[j, 0], x[j])
        hi[j - 1, 1] = max(hi[j, 1], y[j])
        hi[j - 1, 2] = max(hi[j, 2], z[j])
    return lo, hi


@njit(cache=True)
def _block_boxes(x, y, z):
    """Row b: the bounding box of points b * BLOCK .. (b + 1) * BLOCK - 1."""
    n = x.shape[0]
    nb = (n + BLOCK - 1) // BLOCK
    lo = np.full((nb, 3), np.inf)
    hi = np.full((nb, 3), -np.inf)
    for k in range(n):
        b = k // BLOCK
        lo[b, 0] = min(lo[b, 0], x[k])
        lo[b, 1] = min(lo[b, 1], y[k])
        lo[b, 2] = min(lo[b, 2], z[k])
        hi[b, 0] = max(hi[b, 0], x[k])
        hi[b, 1] = max(hi[b, 1], y[k])
        hi[b, 2] = max(hi[b, 2], z[k])
    return lo, hi


@njit(cache=True, inline="always")
def _row_of(t, side, n):
    if side == 0:
        return t
    i = n - 1 - t
    if i == t:
        return -1
    return i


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
    lo, hi = _suffix_boxes(x, y, z)
    blo, bhi = _block_boxes(x, y, z)
    nb = blo.shape[0]
    row_max = np.full(n, -1.0)
    spacing2 = spacing * spacing
    height2 = height_ratio * height_ratio
    for t in prange((n + 1) // 2):
        for side in range(2):
            i = _row_of(np.int64(t), side, np.int64(n))
            if i < 0:
                continue
            best = seed
            for j in range(i + 1, n):
                ax, ay, az = _pair(x, y, z, i, j)
                if ax + ay + az < spacing2:
                    continue
                if _pair_bound(x, y, z, i, j, lo, hi, j, measure) < best * (1.0 - SLACK):
                    continue
                for kb in range((j + 1) // BLOCK, nb):
                    if _pair_bound(x, y, z, i, j, blo, bhi, kb, measure) < best * (1.0 - SLACK):
                        continue
                    for k in range(max(j + 1, kb * BLOCK), min(n, kb * BLOCK + BLOCK)):
                        v = _triple(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure)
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
    pairs = (n + 1) // 2
    edges = np.linspace(0, pairs, max(1, min(chunks, pairs)) + 1).astype(np.int64)
    for t0, t1 in zip(edges[:-1], edges[1:]):
        _histogram_rows(points, spacing, height_ratio, measure, v_lo, v_hi, nbins, hist, t0, t1)
        if progress is not None:
            progress(min(n, 2 * int(t1)), n)
    return hist


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def _histogram_rows(points, spacing, height_ratio, measure, v_lo, v_hi, nbins, hist, t0, t1):
    """:func:`histogram_pass` on row pairs ``t0 <= t < t1`` (rows t and n-1-t), into ``hist``."""
    n = points.shape[0]
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    lo, hi = _suffix_boxes(x, y, z)
    blo, bhi = _block_boxes(x, y, z)
    nb = blo.shape[0]
    scale = nbins / (v_hi - v_lo)
    cut = v_lo * (1.0 - SLACK)
    spacing2 = spacing * spacing
    height2 = height_ratio * height_ratio
    # every triple with two contacts further apart than sqrt(6 v_hi) along x exceeds
    # v_hi (var_x >= dx^2 / 6): with points sorted by x the loops stop there
    top = v_hi * (1.0 + SLACK)
    reach2 = 6.0 * top if _is_sorted(x) else np.inf
    for t in prange(t0, t1):
        for side in range(2):
            i = _row_of(np.int64(t), side, np.int64(n))
            if i < 0:
                continue
            for j in range(i + 1, n):
                if (x[j] - x[i]) * (x[j] - x[i]) > reach2:
                    break
                ax, ay, az = _pair(x, y, z, i, j)
                if ax + ay + az < spacing2:
                    continue
                if _outside(x, y, z, i, j, lo, hi, j, measure, cut, top):
                    continue
                for kb in range((j + 1) // BLOCK, nb):
                    k0 = max(j + 1, kb * BLOCK)
                    if (x[k0] - x[i]) * (x[k0] - x[i]) > reach2:
                        break
                    if _outside(x, y, z, i, j, blo, bhi, kb, measure, cut, top):
                        continue
                    for k in range(k0, min(n, kb * BLOCK + BLOCK)):
                        v = _triple(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure)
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
    lo, hi = _suffix_boxes(x, y, z)
    blo, bhi = _block_boxes(x, y, z)
    nb = blo.shape[0]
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
    reach2 = 6.0 * top if _is_sorted(x) else np.inf
    for t in prange((n + 1) // 2):
        for side in range(2):
            i = _row_of(np.int64(t), side, np.int64(n))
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
                ax, ay, az = _pair(x, y, z, i, j)
                if ax + ay + az < spacing2:
                    continue
                if _outside(x, y, z, i, j, lo, hi, j, measure, cut, top):
                    continue
                for kb in range((j + 1) // BLOCK, nb):
                    k0 = max(j + 1, kb * BLOCK)
                    if (x[k0] - x[i]) * (x[k0] - x[i]) > reach2:
                        break
                    if w >= end:
                        break
                    if _outside(x, y, z, i, j, blo, bhi, kb, measure, cut, top):
                        continue
                    for k in range(k0, min(n, kb * BLOCK + BLOCK)):
                        v = _triple(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure)
                        if v < v_lo or v > v_hi:
                            continue
                        b = min(np.int64((v - v_lo) * scale), nbins - 1)
                        if b < bin_lo:
                            continue
                        triples[w, 0] = i
                        triples[w, 1] = j
                        triples[w, 2] = k
                        values[w] = v
                        w += 1
                        if w >= end:
                            break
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
        ax, ay, az = _pair(x, y, z, i, j)
        if ax + ay + az < spacing2:
            continue
        out[r] = _triple(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure)
    return out


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def floor_pass(points):
    """The enumeration floor: evaluate eq. (2) on every 3-subset once, nothing else.

    Returns the largest value so the work cannot be optimised away.
    """
    n = points.shape[0]
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    best = np.zeros(n)
    for t in prange((n + 1) // 2):
        for side in range(2):
            i = _row_of(np.int64(t), side, np.int64(n))
            if i < 0:
                continue
            m = 0.0
            for j in range(i + 1, n):
                ax, ay, az = _pair(x, y, z, i, j)
                for k in range(j + 1, n):
                    dxik = x[i] - x[k]
                    dyik = y[i] - y[k]
                    dzik = z[i] - z[k]
                    dxjk = x[j] - x[k]
                    dyjk = y[j] - y[k]
                    dzjk = z[j] - z[k]
                    vx = ax + dxik * dxik + dxjk * dxjk
                    vy = ay + dyik * dyik + dyjk * dyjk
                    vz = az + dzik * dzik + dzjk * dzjk
                    v = np.sqrt(vx * vx + vy * vy + vz * vz) * (1.0 / 9.0)
                    m = max(m, v)
            best[i] = m
    return best.max()


# --- compatible grasps (the descent, :mod:`pipeline.descent`) ---------------------------
# A cell is a box of the sorted-side space: bins ``floor(ln(s) / u)`` of a triple's three
# sides in ascending order, packed into one int64 (:func:`cell_key`).
CELL_OFFSET = 1 << 20
CELL_BITS = 21


def cell_key(b0, b1, b2):
    """One int64 of the three sorted-side bins ``b0 <= b1 <= b2`` (each within +-2**20;
    int64 scalars or arrays)."""
    return (((b0 + CELL_OFFSET) << (2 * CELL_BITS)) | ((b1 + CELL_OFFSET) << CELL_BITS)
            | (b2 + CELL_OFFSET))


def cell_bins(keys):
    """The three bins of each cell key: the inverse of :func:`cell_key`.

    Returns
    -------
    (m, 3) int64
    """
    mask = (1 << CELL_BITS) - 1
    return np.stack([(keys >> (2 * CELL_BITS)) - CELL_OFFSET, ((keys >> CELL_BITS) & mask) - CELL_OFFSET,
                     (keys & mask) - CELL_OFFSET], axis=1).astype(np.int64)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _cell_of(a, b, c, u, table, origin):
    """Row of the cell holding squared sides ``a, b, c`` (any order) in the dense cell
    ``table`` (its bins start at ``origin``, see :func:`cell_table`), -1 when none."""
    lo = min(a, min(b, c))
    hi = max(a, max(b, c))
    mid = a + b + c - lo - hi
    # ln(sqrt(s2)) / u = 0.5 ln(s2) / u
    b0 = np.int64(np.floor(0.5 * np.log(lo) / u)) - origin[0]
    b1 = np.int64(np.floor(0.5 * np.log(mid) / u)) - origin[1]
    b2 = np.int64(np.floor(0.5 * np.log(hi) / u)) - origin[2]
    if (b0 < 0 or b1 < 0 or b2 < 0 or b0 >= table.shape[0] or b1 >= table.shape[1]
            or b2 >= table.shape[2]):
        return -1
    return table[b0, b1, b2]


def cell_table(keys):
    """The dense lookup of sorted cell ``keys``: ``table[b0, b1, b2]`` (bins less
    ``origin``) is the row of that cell in ``keys``, -1 for a cell not there.

    Returns
    -------
    table : (n0, n1, n2) int32
    origin : (3,) int64
    """
    bins = cell_bins(keys)
    if len(keys) == 0:
        return np.full((1, 1, 1), -1, dtype=np.int32), np.zeros(3, dtype=np.int64)
    origin = bins.min(axis=0)
    shape = bins.max(axis=0) - origin + 1
    table = np.full(tuple(shape), -1, dtype=np.int32)
    b = bins - origin
    table[b[:, 0], b[:, 1], b[:, 2]] = np.arange(len(keys), dtype=np.int32)
    return table, origin


# the sorted polar angles' class: each angle in 30-degree bins (0-30, 30-60, 60-90), the
# ten sorted combinations numbered 0..9 (POLAR_CODE[b0 * 9 + b1 * 3 + b2], b0 <= b1 <= b2)
POLAR_BIN = 30.0
COS_30 = float(np.cos(np.radians(30.0)))
POLAR_CODES = 10
POLAR_CODE = np.full(27, -1, dtype=np.int64)
_c = 0
for _b0 in range(3):
    for _b1 in range(_b0, 3):
        for _b2 in range(_b1, 3):
            POLAR_CODE[_b0 * 9 + _b1 * 3 + _b2] = _c
            _c += 1


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _polar_bin(ex, ey, ez, nx, ny, nz, k):
    """Contact k's polar class: 0, 1, 2 for an axis 0-30, 30-60, 60-90 deg from the unit
    grasp-plane normal e (|cos| against cos 30 and cos 60: no arccos)."""
    c = abs(ex * nx[k] + ey * ny[k] + ez * nz[k])
    if c > COS_30:
        return 0
    if c > 0.5:
        return 1
    return 2


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _polar_class(x, y, z, nx, ny, nz, i, j, k, codes):
    """The class (0..9) of triple (i, j, k)'s sorted polar angles (see :data:`POLAR_CODE`)."""
    ux, uy, uz = x[j] - x[i], y[j] - y[i], z[j] - z[i]
    vx, vy, vz = x[k] - x[i], y[k] - y[i], z[k] - z[i]
    ex, ey, ez = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    norm = max(np.sqrt(ex * ex + ey * ey + ez * ez), 1e-300)
    ex, ey, ez = ex / norm, ey / norm, ez / norm
    b0 = _polar_bin(ex, ey, ez, nx, ny, nz, i)
    b1 = _polar_bin(ex, ey, ez, nx, ny, nz, j)
    b2 = _polar_bin(ex, ey, ez, nx, ny, nz, k)
    lo = min(b0, min(b1, b2))
    hi = max(b0, max(b1, b2))
    mid = b0 + b1 + b2 - lo - hi
    return codes[lo * 9 + mid * 3 + hi]


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def compatible_best(points, normals, spacing, height_ratio, measure, v_hi, side_lo, side_hi, u, table,
                    origin, codes, per_slot, chunks):
    """The ``per_slot`` highest-measure valid triples with measure ``<= v_hi`` in every
    slot: a cell of ``table`` (the dense lookup of the cells' sorted-side bins, see
    :func:`cell_table`) times the class of the triple's sorted polar angles (each clamp axis against the grasp
    plane's normal, see :func:`_polar_class`). Only sides in ``[side_lo, side_hi]`` can
    reach a cell. The rows run in ``chunks`` parallel items, each keeping its own best
    per slot (insertion into a descending list; ties: the first found), so the result
    does not depend on the thread count.

    Returns
    -------
    values : (chunks, slots, per_slot) float64
        ``-inf`` where a slot holds fewer.
    triples : (chunks, slots, per_slot, 3) int32
    found : (chunks,) int64
        How many triples fell in some slot (before keeping the best).
    """
    n = points.shape[0]
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    nx = np.ascontiguousarray(normals[:, 0])
    ny = np.ascontiguousarray(normals[:, 1])
    nz = np.ascontiguousarray(normals[:, 2])
    cells = table.max() + 1
    slots = cells * POLAR_CODES
    values = np.full((chunks, slots, per_slot), -np.inf)
    # per chunk and cell the lowest value its classes keep: a triple at or below it
    # cannot enter, whatever its class (no polar angles computed)
    floor = np.full((chunks, cells), -np.inf)
    triples = np.zeros((chunks, slots, per_slot, 3), dtype=np.int32)
    found = np.zeros(chunks, dtype=np.int64)
    spacing2 = spacing * spacing
    height2 = height_ratio * height_ratio
    lo2 = side_lo * side_lo * (1.0 - SLACK)
    hi2 = side_hi * side_hi * (1.0 + SLACK)
    sorted_x = _is_sorted(x)
    pairs = (n + 1) // 2
    for c in prange(chunks):
        for t in range(c * pairs // chunks, (c + 1) * pairs // chunks):
            for side in range(2):
                i = _row_of(np.int64(t), side, np.int64(n))
                if i < 0:
                    continue
                for j in range(i + 1, n):
                    if sorted_x and (x[j] - x[i]) * (x[j] - x[i]) > hi2:
                        break
                    ax, ay, az = _pair(x, y, z, i, j)
                    a = ax + ay + az
                    if a < spacing2 or a < lo2 or a > hi2:
                        continue
                    for k in range(j + 1, n):
                        if sorted_x and (x[k] - x[i]) * (x[k] - x[i]) > hi2:
                            break
                        dx = x[i] - x[k]
                        dy = y[i] - y[k]
                        dz = z[i] - z[k]
                        b = dx * dx + dy * dy + dz * dz
                        dx = x[j] - x[k]
                        dy = y[j] - y[k]
                        dz = z[j] - z[k]
                        cc = dx * dx + dy * dy + dz * dz
                        if b < lo2 or b > hi2 or cc < lo2 or cc > hi2:
                            continue
                        v = _triple(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure)
                        if v < 0.0 or v > v_hi:
                            continue
                        at = _cell_of(a, b, cc, u, table, origin)
                        if at < 0:
                            continue
                        found[c] += 1
                        if v <= floor[c, at]:
                            continue
                        s = at * POLAR_CODES + _polar_class(x, y, z, nx, ny, nz, i, j, k, codes)
                        if v <= values[c, s, per_slot - 1]:
                            continue
                        r = per_slot - 1
                        while r > 0 and values[c, s, r - 1] < v:
                            values[c, s, r] = values[c, s, r - 1]
                            triples[c, s, r, 0] = triples[c, s, r - 1, 0]
                            triples[c, s, r, 1] = triples[c, s, r - 1, 1]
                            triples[c, s, r, 2] = triples[c, s, r - 1, 2]
                            r -= 1
                        values[c, s, r] = v
                        triples[c, s, r, 0] = i
                        triples[c, s, r, 1] = j
                        triples[c, s, r, 2] = k
                        lowest = np.inf
                        for q in range(at * POLAR_CODES, at * POLAR_CODES + POLAR_CODES):
                            lowest = min(lowest, values[c, q, per_slot - 1])
                        floor[c, at] = lowest
    return values, triples, found

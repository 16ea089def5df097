"""The pieces every enumeration kernel shares (:mod:`pipeline.search.triples`,
:mod:`pipeline.search.subsets`, :mod:`pipeline.search.cells`): the measure and validity of
one triple, the squared coordinate differences of a pair, the bounding boxes that the
branch and bound prunes with (of sorted points, and of a k-d tree's nodes), and the
pairing of rows that balances the parallel loops and the chunks a pass's driver runs them
in (reporting its progress).

A triple is *valid* when all three contact spacings are ``>= spacing`` and it is not
near-collinear: the height onto its longest side is ``>= height_ratio`` times that side.
Both tests use squared side lengths only.

Measures (``measure``, :data:`pipeline.core.config.MEASURES`): 0 = ``paper``, eq. (2), the
norm of the per-axis population variances; 1 = ``trace``, their sum (rotation invariant:
sum of squared sides / 9).
"""
import numpy as np
from numba import njit

# LLVM fast-math flags of the kernels: contraction (fused multiply-add), reassociation,
# reciprocals and signed zeros, but not nnan / ninf (the kernels use np.inf as "no
# value" and compare against it, so the compiler may not assume it away) nor afn.
FASTMATH = {"contract", "reassoc", "arcp", "nsz"}
BLOCK = 16      # third contacts are tested in blocks of consecutive (sorted) points
SLACK = 1e-9    # bounds are compared with this relative slack, so float rounding of a
                # bound can only keep a triple in the loop, never prune one




@njit(cache=True, inline="always", fastmath=FASTMATH)
def triple_measure(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure):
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
def pair_squares(x, y, z, i, j):
    dx = x[i] - x[j]
    dy = y[i] - y[j]
    dz = z[i] - z[j]
    return dx * dx, dy * dy, dz * dz


@njit(cache=True)
def is_sorted(x):
    for k in range(1, x.shape[0]):
        if x[k] < x[k - 1]:
            return False
    return True


@njit(cache=True)
def suffix_boxes(x, y, z):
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
def block_boxes(x, y, z):
    """Row b: the bounding box of points b * BLOCK .. (b + 1) * BLOCK - 1."""
    n = x.shape[0]
    nb = (n + BLOCK - 1) // BLOCK
    lo = np.full((nb, 3), np.inf)
    hi = np.full((nb, 3), -np.inf)
    for k in range(n):
        _grow(lo, hi, k // BLOCK, x, y, z, k)
    return lo, hi


@njit(cache=True, inline="always")
def _grow(lo, hi, r, x, y, z, k):
    """Grow box ``lo[r], hi[r]`` to hold point ``k``."""
    lo[r, 0] = min(lo[r, 0], x[k])
    lo[r, 1] = min(lo[r, 1], y[k])
    lo[r, 2] = min(lo[r, 2], z[k])
    hi[r, 0] = max(hi[r, 0], x[k])
    hi[r, 1] = max(hi[r, 1], y[k])
    hi[r, 2] = max(hi[r, 2], z[k])


LEAF = 8        # most points in a leaf of :func:`kd_boxes`
STACK = 128     # depth of a walk down :func:`kd_boxes` (its depth is about log2(n / LEAF))


@njit(cache=True)
def kd_boxes(x, y, z):
    """A k-d tree of the points: nested bounding boxes, each point in one leaf.

    Node 0 is the root; a node of more than :data:`LEAF` points is split at the median of
    its longest extent into children ``child[r]`` and ``child[r] + 1`` (``-1`` at a leaf).
    Unlike the blocks of consecutive sorted points, whose boxes are slabs across the
    part, the leaves are small in every direction, so a bound over a box is tight.

    Returns
    -------
    perm : (n,) int64
        Point indices, each node's points at ``perm[start[r]:end[r]]``.
    start, end, child : (m,) int64
    kmax : (m,) int64
        The largest point index in node ``r`` (a walk over k > j skips nodes with
        ``kmax <= j``).
    lo, hi : (m, 3) float64
        Node ``r``'s bounding box.
    """
    n = x.shape[0]
    m_cap = 4 * (n // LEAF + 1)
    perm = np.arange(n)
    start = np.zeros(m_cap, np.int64)
    end = np.zeros(m_cap, np.int64)
    child = np.full(m_cap, -1, np.int64)
    kmax = np.full(m_cap, -1, np.int64)
    lo = np.full((m_cap, 3), np.inf)
    hi = np.full((m_cap, 3), -np.inf)
    end[0] = n
    m = 1
    todo = np.empty(m_cap, np.int64)
    todo[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        r = todo[sp]
        for q in range(start[r], end[r]):
            _grow(lo, hi, r, x, y, z, perm[q])
            kmax[r] = max(kmax[r], perm[q])
        if end[r] - start[r] <= LEAF:
            continue
        axis = 0
        if hi[r, 1] - lo[r, 1] > hi[r, axis] - lo[r, axis]:
            axis = 1
        if hi[r, 2] - lo[r, 2] > hi[r, axis] - lo[r, axis]:
            axis = 2
        seg = perm[start[r]:end[r]]
        coord = x[seg] if axis == 0 else (y[seg] if axis == 1 else z[seg])
        perm[start[r]:end[r]] = seg[np.argsort(coord, kind="mergesort")]
        mid = (start[r] + end[r]) // 2
        child[r] = m
        start[m], end[m] = start[r], mid
        start[m + 1], end[m + 1] = mid, end[r]
        todo[sp] = m
        todo[sp + 1] = m + 1
        sp += 2
        m += 2
    return perm, start[:m], end[:m], child[:m], kmax[:m], lo[:m], hi[:m]


@njit(cache=True, inline="always")
def open_node(tree, r, j, stack, sp, ks, m):
    """One step of a walk down ``tree`` (:func:`kd_boxes`) over the points k > j, at a node
    ``r`` its caller's bound kept: push its children onto ``stack[:sp]``, or at a leaf
    append its points k > j to ``ks[:m]``. Returns the new ``sp, m``."""
    perm, start, end, child = tree[0], tree[1], tree[2], tree[3]
    c = child[r]
    if c >= 0:
        stack[sp] = c + 1
        stack[sp + 1] = c
        return sp + 2, m
    for q in range(start[r], end[r]):
        k = perm[q]
        if k > j:
            ks[m] = k
            m += 1
    return sp, m


@njit(cache=True, inline="always")
def sorted_slot(rows, values, first, w, key):
    """Free a row for a new one whose last column is ``key`` among ``rows[first:w]``
    (ascending in their last column) by moving the larger ones, and their ``values``,
    up one; returns the row to write. A walk in the tree's order writes each prefix's
    completions in ascending order this way."""
    last = rows.shape[1] - 1
    p = w
    while p > first and rows[p - 1, last] > key:
        for m in range(last + 1):
            rows[p, m] = rows[p - 1, m]
        values[p] = values[p - 1]
        p -= 1
    return p


@njit(cache=True, inline="always")
def row_of(t, side, n):
    if side == 0:
        return t
    i = n - 1 - t
    if i == t:
        return -1
    return i


def row_chunks(n, chunks, progress):
    """The row pairs ``t0..t1-1`` (rows ``t`` and ``n - 1 - t``, :func:`row_of`) of a pass
    over ``n`` rows in at most ``chunks`` parts, each one parallel call of a kernel,
    reporting ``progress(rows done, n)`` as the pass starts (its rate is timed from there)
    and after each part."""
    pairs = (n + 1) // 2
    edges = np.linspace(0, pairs, max(1, min(chunks, pairs)) + 1).astype(np.int64)
    if progress is not None and n:
        progress(0, n)
    for t0, t1 in zip(edges[:-1], edges[1:]):
        yield t0, t1
        if progress is not None:
            progress(min(n, 2 * int(t1)), n)

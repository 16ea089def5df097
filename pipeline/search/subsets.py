"""numba kernels that enumerate every n-subset (n = 4..6 clamps) of a part's boundary
triangles by branch and bound: the n-clamp counterparts of :mod:`pipeline.search.triples`'
max and sample passes, and a top and a range pass in place of the histogram and fill
(n = 3 keeps its own tuned triple loops).

For n contacts and one axis the sum of squared pairwise differences is
``P = sum_{p<q} (x_p - x_q)^2`` and the population variance ``var = P / n^2``. Measures
(``measure``): 0 = ``paper``, eq. (2), ``sqrt(var_x^2 + var_y^2 + var_z^2)``; 1 =
``trace``, ``var_x + var_y + var_z`` (for n = 3 both equal :mod:`pipeline.search.triples`').

The search walks subsets ``i_0 < i_1 < ... < i_{n-1}`` depth first, rows of ``i_0`` in
parallel (paired ``t`` with ``n-1-t`` as the triple loops do). A prefix of ``l``
contacts with per-axis mean ``mu`` and pair sum ``P_l`` is completed by ``r`` contacts
``u_k`` of a box ``[lo, hi]``::

    P = P_l + r P_l / l + l sum_k (u_k - mu)^2 + sum_{k<k'} (u_k - u_k')^2

* **upper bound**: ``P`` is convex in each ``u_k``, so its maximum over the box puts
  every new contact at ``lo`` or ``hi``; only how many sit at ``lo`` matters, so the
  ``r + 1`` splits (times two for a next contact in a block box of its own) are tried;
* **lower bound**: ``P`` is jointly convex and symmetric in the ``u_k``, so its minimum
  puts them all at one value, ``mu`` clamped to ``[lo, hi]``.

Per axis these are exact; the measure's bound combines the three. A prefix is skipped
when its bound is below the range searched (or its lower bound above it); the next
contact is tried in blocks of :data:`pipeline.search.measure.BLOCK` consecutive sorted points,
each block bounded by its own box (the next contact) and the suffix box (the rest).
Points sorted along column 0 stop the walk at a contact further than ``sqrt(2 n v)``
from the first along x (``var_x >= R^2 / (2 n)`` for a range ``R``).

The trace measure does not change under a rotation, and a flat part is seldom aligned
with its coordinate axes (a blank turned 35 degrees in its drawing): its axis-aligned
boxes then hold much empty space and prune little. :func:`frame_top` and
:func:`frame_max` (and :func:`frame_range`, every subset of a range) walk the part
in its principal axes (:func:`principal_frame`) instead, and give exactly what
:func:`top_pass` and :func:`max_pass` (:func:`range_pass`) give
on the points' own frame: every value is recomputed there (:func:`subset_values`, the walk's own sums), and a
range widened by :data:`FRAME_NOISE` and checked afterwards absorbs the rotation's float
noise.

A subset is *valid* when every pair of contacts is ``>= spacing`` apart and some triple
of it is not near-collinear: its height onto its longest side is ``>= height_ratio``
times that side (Theorem 2 needs three non-collinear contacts; the best-conditioned
triple decides).
"""
import numpy as np
from numba import njit, prange

from .measure import (BLOCK, FASTMATH, SLACK, STACK, block_boxes, is_sorted, kd_boxes, open_node, row_chunks,
                      row_of, suffix_boxes)

MODE_MAX, MODE_TOP = 0, 3
FRAME_EXTRA = 1 / 64  # frame_top keeps this fraction more than asked (64 at least): the float
                      # noise at the k-th shows, and grasps at an exact limit in the points' own
                      # frame (a spacing of 50 mm between two centroids: 49.99999999999999)
                      # that the frame's walk let in do not leave it short
FRAME_NOISE = 1e-9   # relative: a subset's measure in the principal frame is within this of
                     # its measure in the points' own frame (a rotation's float noise is ~1e-14)


@njit(cache=True, inline="always")
def _heap_put(heap, rows, size, pos, v, idx):
    """Sift value ``v`` (subset ``idx``) down from ``pos`` into the min-heap ``heap[:size]``
    (a parent is <= its children), moving each heap row's subset in ``rows`` with it."""
    nc = idx.shape[0]
    while True:
        c = 2 * pos + 1
        if c >= size:
            break
        if c + 1 < size and heap[c + 1] < heap[c]:
            c += 1
        if heap[c] >= v:
            break
        heap[pos] = heap[c]
        for m in range(nc):
            rows[pos, m] = rows[c, m]
        pos = c
    heap[pos] = v
    for m in range(nc):
        rows[pos, m] = idx[m]


@njit(cache=True, inline="always")
def _heap_push(heap, rows, size, v, idx):
    """Add ``v`` (subset ``idx``) to the min-heap ``heap[:size]``, which has room; returns
    the new size."""
    nc = idx.shape[0]
    pos = size
    while pos > 0:
        parent = (pos - 1) // 2
        if heap[parent] <= v:
            break
        heap[pos] = heap[parent]
        for m in range(nc):
            rows[pos, m] = rows[parent, m]
        pos = parent
    heap[pos] = v
    for m in range(nc):
        rows[pos, m] = idx[m]
    return size + 1


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _axis_max(p_l, l, mu, e_lo, e_hi, r1, lo, hi):
    """Largest pair sum over a next contact ``e`` in ``[e_lo, e_hi]`` and ``r1`` more in
    ``[lo, hi]`` (module docstring: every contact at an end of its box)."""
    best = -np.inf
    base = p_l + (1 + r1) * p_l / l
    for side in range(2):
        e = e_lo if side == 0 else e_hi
        de = e - mu
        if r1 == 0:                     # (the rest's box may be empty: no inf * 0)
            best = max(best, base + l * de * de)
            continue
        dl = lo - mu
        dh = hi - mu
        for m in range(r1 + 1):
            k = r1 - m
            v = (base + l * (de * de + m * dl * dl + k * dh * dh)
                 + m * (e - lo) * (e - lo) + k * (e - hi) * (e - hi) + m * k * (hi - lo) * (hi - lo))
            best = max(best, v)
    return best


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _axis_min(p_l, l, mu, r, lo, hi):
    """Smallest pair sum over ``r`` new contacts in ``[lo, hi]`` (all at ``mu`` clamped)."""
    t = min(max(mu, lo), hi)
    return p_l + r * p_l / l + l * r * (t - mu) * (t - mu)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _measure(px, py, pz, inv, measure):
    """The measure from the three pair sums (``inv = 1 / n^2``)."""
    vx = px * inv
    vy = py * inv
    vz = pz * inv
    if measure == 1:
        return vx + vy + vz
    return np.sqrt(vx * vx + vy * vy + vz * vz)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _bounds(P, mu, l, nc, elo, ehi, r1, slo, shi, llo, lhi, measure):
    """Upper and lower bound of the measure of a prefix of ``l`` contacts completed by a
    next contact in box ``elo..ehi`` and ``r1`` more in ``slo..shi`` (the lower bound
    uses ``llo..lhi``, a box holding all of them)."""
    inv = 1.0 / (nc * nc)
    ux = _axis_max(P[l, 0], l, mu[l, 0], elo[0], ehi[0], r1, slo[0], shi[0])
    uy = _axis_max(P[l, 1], l, mu[l, 1], elo[1], ehi[1], r1, slo[1], shi[1])
    uz = _axis_max(P[l, 2], l, mu[l, 2], elo[2], ehi[2], r1, slo[2], shi[2])
    lx = _axis_min(P[l, 0], l, mu[l, 0], r1 + 1, llo[0], lhi[0])
    ly = _axis_min(P[l, 1], l, mu[l, 1], r1 + 1, llo[1], lhi[1])
    lz = _axis_min(P[l, 2], l, mu[l, 2], r1 + 1, llo[2], lhi[2])
    return _measure(ux, uy, uz, inv, measure), _measure(lx, ly, lz, inv, measure)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _non_collinear(d2, nc, height2):
    """Some triple of the subset has height / longest side >= sqrt(height2)."""
    for a in range(nc):
        for b in range(a + 1, nc):
            for c in range(b + 1, nc):
                s1 = d2[b, a]
                s2 = d2[c, a]
                s3 = d2[c, b]
                a16 = 2.0 * (s1 * s2 + s2 * s3 + s3 * s1) - (s1 * s1 + s2 * s2 + s3 * s3)
                lmax = max(s1, max(s2, s3))
                if a16 >= 4.0 * height2 * lmax * lmax:
                    return True
    return False


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _last_contacts(P, mu, level, nc, tree, j, measure, low, top, stack, ks):
    """Write into ``ks`` every point k > j in a leaf of ``tree``
    (:func:`pipeline.search.measure.kd_boxes`) whose box may complete the prefix of
    ``level = nc - 1`` contacts to a measure in ``[low, top]``; returns how many (in the
    tree's order). With one contact left the trace is ``P_l + P_l / l + l |u - mu|^2``
    over ``n^2``: the range is a thin shell about the prefix's mean, which the blocks'
    boxes, slabs across the part, all cross, and the small leaves mostly do not."""
    kmax, tlo, thi = tree[4], tree[5], tree[6]
    m = 0
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        r = stack[sp]
        if kmax[r] <= j:
            continue
        ub, lb = _bounds(P, mu, level, nc, tlo[r], thi[r], 0, tlo[r], thi[r], tlo[r], thi[r], measure)
        if ub >= low and lb <= top:
            sp, m = open_node(tree, r, j, stack, sp, ks, m)
    return m


@njit(cache=True, fastmath=FASTMATH)
def _walk(x, y, z, slo, shi, blo, bhi, tree, i, nc, spacing2, height2, measure, cut, top, reach2, mode,
          v_lo, subsets, values, w, end, shared):
    """Every valid subset with first contact ``i`` and measure in ``[cut, top]``, by mode:
    ``MODE_MAX`` returns the largest measure (``cut`` rises with it); ``MODE_TOP``
    keeps the ``end`` largest measures ``>= v_lo`` in the min-heap ``values[:w]`` (their
    subsets in ``subsets[:w]``) and returns its size: once it is full, ``cut`` rises to its minimum, and to ``shared[0]``,
    a cut any other row may raise (every row's heap minimum is at most the part's
    ``end``-th largest measure, so pruning below it loses none of them).

    The last contact is taken from the leaves of ``tree`` that may complete the prefix
    (:func:`_last_contacts`), the others in blocks of consecutive sorted points."""
    n = x.shape[0]
    idx = np.empty(nc, dtype=np.int64)
    cur = np.empty(nc, dtype=np.int64)
    first = np.empty(nc, dtype=np.int64)    # the first candidate tried since the level began
    P = np.zeros((nc + 1, 3))
    mu = np.zeros((nc + 1, 3))
    d2 = np.zeros((nc, nc))
    elo = np.empty(3)
    ehi = np.empty(3)
    rlo = np.empty(3)
    rhi = np.empty(3)
    inv = 1.0 / (nc * nc)
    stack = np.empty(STACK, np.int64)
    ks = np.empty(n, np.int64)          # the last contacts of the current prefix
    nks = 0
    last = nc - 1
    best = cut
    idx[0] = i
    P[1, 0] = 0.0
    P[1, 1] = 0.0
    P[1, 2] = 0.0
    mu[1, 0] = x[i]
    mu[1, 1] = y[i]
    mu[1, 2] = z[i]
    level = 1
    cur[1] = i + 1
    first[1] = i + 1
    while level >= 1:
        rest = nc - 1 - level               # contacts still to place after this one
        if mode == MODE_TOP and shared[0] > best:
            best = shared[0]
        if level == last:
            if cur[level] >= nks:
                level -= 1
                continue
            j = ks[cur[level]]
            cur[level] += 1
        else:
            j = cur[level]
            if j > n - 1 - rest:
                level -= 1
                continue
            if (x[j] - x[i]) * (x[j] - x[i]) > reach2:
                level -= 1
                continue
        low = best * (1.0 - SLACK)
        if level < last and (j % BLOCK == 0 or j == first[level]):
            # the block of j: a next contact in its box, the rest after j
            b = j // BLOCK
            b_end = min(n, (b + 1) * BLOCK)
            for a in range(3):
                elo[a] = blo[b, a]
                ehi[a] = bhi[b, a]
                rlo[a] = min(slo[j, a], blo[b, a])
                rhi[a] = max(shi[j, a], bhi[b, a])
            ub, lb = _bounds(P, mu, level, nc, elo, ehi, rest, slo[j], shi[j], rlo, rhi, measure)
            if ub < low or lb > top:
                cur[level] = b_end
                continue
        if level < last:
            cur[level] = j + 1
        # contact j against the prefix: spacing, pair sums
        ok = True
        ax = 0.0
        ay = 0.0
        az = 0.0
        for m in range(level):
            p = idx[m]
            dx = x[j] - x[p]
            dy = y[j] - y[p]
            dz = z[j] - z[p]
            s = dx * dx + dy * dy + dz * dz
            if s < spacing2:
                ok = False
                break
            d2[level, m] = s
            ax += dx * dx
            ay += dy * dy
            az += dz * dz
        if not ok:
            continue
        l1 = level + 1
        P[l1, 0] = P[level, 0] + ax
        P[l1, 1] = P[level, 1] + ay
        P[l1, 2] = P[level, 2] + az
        mu[l1, 0] = (level * mu[level, 0] + x[j]) / l1
        mu[l1, 1] = (level * mu[level, 1] + y[j]) / l1
        mu[l1, 2] = (level * mu[level, 2] + z[j]) / l1
        idx[level] = j
        if rest == 0:
            v = _measure(P[nc, 0], P[nc, 1], P[nc, 2], inv, measure)
            if mode == MODE_MAX:
                if v > best and _non_collinear(d2, nc, height2):
                    best = v
                continue
            if v < v_lo or v > top / (1.0 + SLACK):
                continue
            if w == end and v <= values[0]:
                continue
            if not _non_collinear(d2, nc, height2):
                continue
            if w < end:
                w = _heap_push(values, subsets, w, v, idx)
            else:
                _heap_put(values, subsets, w, 0, v, idx)
            if w == end and values[0] > best:
                best = values[0]
                if best > shared[0]:
                    shared[0] = best
            continue
        # descend if the completions of the new prefix can reach the range
        ub, lb = _bounds(P, mu, l1, nc, slo[j], shi[j], rest - 1, slo[j], shi[j], slo[j], shi[j], measure)
        low = best * (1.0 - SLACK)
        if ub < low or lb > top:
            continue
        level = l1
        cur[level] = j + 1
        first[level] = j + 1
        if level == last:
            nks = _last_contacts(P, mu, level, nc, tree, j, measure, low, top, stack, ks)
            cur[level] = 0
    return best, w


@njit(cache=True)
def _columns(points):
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    slo, shi = suffix_boxes(x, y, z)
    blo, bhi = block_boxes(x, y, z)
    return x, y, z, slo, shi, blo, bhi, kd_boxes(x, y, z)


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def max_pass(points, nc, spacing, height_ratio, measure, seed):
    """Largest measure of a valid ``nc``-subset (``-1.0`` when none); ``seed`` is a value no
    larger than the answer (a valid subset's measure, or -1)."""
    n = points.shape[0]
    x, y, z, slo, shi, blo, bhi, tree = _columns(points)
    row_max = np.full(max(n, 1), -1.0)
    sub = np.zeros((1, nc), dtype=np.int32)
    val = np.zeros(1)
    for t in prange((n + 1) // 2):
        for side in range(2):
            i = row_of(np.int64(t), side, np.int64(n))
            if i < 0:
                continue
            best, _ = _walk(x, y, z, slo, shi, blo, bhi, tree, i, nc, spacing * spacing, height_ratio * height_ratio,
                            measure, seed, np.inf, np.inf, MODE_MAX, 0.0, sub, val, 0, 0, val)
            row_max[i] = best
    return row_max.max()


def largest(values, k):
    """Indices of the ``k`` largest of ``values (m,)`` (all when ``m <= k``), in no order;
    among values tied at the ``k``-th, which are taken is not fixed."""
    if len(values) <= k:
        return np.arange(len(values))
    return np.argpartition(values, len(values) - k)[len(values) - k:]


def kth_largest(values, k):
    """The ``k``-th largest of ``values (m,)``, ``m >= k``."""
    return float(np.partition(values, len(values) - k)[len(values) - k])


def lexicographic(rows):
    """The order of ``rows (m, nc)`` by first column, then second, ... (the order the n = 3
    fill writes its rows in)."""
    return np.lexsort(rows.T[::-1]) if len(rows) else np.arange(0)


def top_pass(points, nc, spacing, height_ratio, measure, k, v_hi, cut=0.0, progress=None, chunk_bytes=2**28):
    """The ``k`` valid ``nc``-subsets of largest measure in ``[cut, v_hi]`` (all of them when
    there are fewer), in no order: the ``k`` largest up to ``v_hi`` whenever ``k`` are found
    (a ``cut`` too high returns fewer). Exact above the ``k``-th largest value ``v_k``:
    every subset of measure ``> v_k`` is returned; of those *at* ``v_k`` (ties) some may be
    left out, which one is not fixed (:func:`top_ties` keeps them).

    Returns
    -------
    values : (m,) float64
        ``m = min(k, count)``.
    subsets : (m, nc) int32
        Point indices, ascending.
    """
    values, rows, _ = top_ties(points, nc, spacing, height_ratio, measure, k, v_hi, 0.0, cut, progress, chunk_bytes)
    keep = largest(values, k)
    return values[keep], rows[keep]


def top_ties(points, nc, spacing, height_ratio, measure, k, v_hi, margin, cut=0.0, progress=None, chunk_bytes=2**28):
    """The ``k`` valid ``nc``-subsets of largest measure in ``[cut, v_hi]`` and every one
    within ``margin`` below the ``k``-th largest value ``v_k`` (its ties), with the floor
    from which the answer holds every subset.

    Rows (first contacts) run in chunks of 2, 4, 8, ... row pairs; each row keeps its own
    ``k`` largest in a min-heap. Between chunks the kept subsets are merged, keeping every
    one ``>= v_k - margin``, which is the next chunk's cut. A row whose heap is full prunes
    below its minimum, and so does every other row (the best such minimum, ``shared``;
    each is at most ``v_k``), so the answer then holds every subset only above ``v_k``. A
    chunk's heaps take at most ``chunk_bytes``.

    Returns
    -------
    values : (m,) float64
        ``m >= min(k, count)``: every kept value ``>= v_k - margin``.
    subsets : (m, nc) int32
        Point indices, ascending.
    floor : float
        Every valid subset with measure in ``[floor, v_hi]`` is in the answer: ``v_k -
        margin``, ``cut`` when fewer than ``k`` were found, just above ``v_k`` when a row's
        heap was full.
    """
    n = points.shape[0]
    pairs = (n + 1) // 2
    per = int(max(1, min(32, chunk_bytes // (2 * k * (8 + 4 * nc)))))
    values = np.empty(0)
    rows = np.empty((0, nc), dtype=np.int32)
    full = False
    low = cut
    if progress is not None and n:
        progress(0, n)                  # the pass starts: its rate is timed from here
    t0, step = 0, 2
    while t0 < pairs:
        # growing chunks: the first rows' kept subsets raise the cut before most rows are
        # walked (a row's own cut rises only once its heap is full)
        t1 = min(pairs, t0 + step)
        step = min(per, 2 * step)
        heaps, subs, sizes = _top_rows(points, nc, spacing, height_ratio, measure, k, v_hi, low, t0, t1)
        full = full or bool((sizes == k).any())
        values = np.concatenate([values] + [heaps[r, :sizes[r]] for r in range(len(sizes))])
        rows = np.concatenate([rows] + [subs[r, :sizes[r]] for r in range(len(sizes))])
        if len(values) >= k:
            v_k = kth_largest(values, k)
            keep = values >= v_k - margin
            values, rows = values[keep], rows[keep]
            low = max(low, v_k - margin)
        if progress is not None:
            progress(min(n, 2 * t1), n)
        t0 = t1
    if len(values) < k:
        floor = cut                     # (no row's heap was full: it would hold k)
    else:                               # (v_k: the last merge's, whose answer this is)
        floor = float(np.nextafter(v_k, np.inf)) if full else v_k - margin
    return values, rows, floor


def range_pass(points, nc, spacing, height_ratio, measure, v_lo, v_hi, guess=4096, progress=None):
    """Every valid ``nc``-subset with measure in ``[v_lo, v_hi]``, in one walk (the n = 3
    window counts them and then fills them, two walks): :func:`top_pass` from a cut of
    ``v_lo``, keeping ``guess``, rerun keeping 8x as many while it comes back full (only a
    full answer can have left one out).

    Returns
    -------
    values : (m,) float64
    subsets : (m, nc) int32
        Point indices, ascending; rows in lexicographic order (the n = 3 fill's).
    """
    k = max(1, int(guess))
    while True:
        values, rows = top_pass(points, nc, spacing, height_ratio, measure, k, v_hi, cut=v_lo, progress=progress)
        if len(values) < k:
            break
        k *= 8
    lex = lexicographic(rows)
    return values[lex], rows[lex]


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def _top_rows(points, nc, spacing, height_ratio, measure, k, v_hi, cut, t0, t1):
    """:func:`top_pass` on the row pairs ``t0..t1-1``: each row's ``k`` largest measures
    in ``[cut, v_hi]`` and their subsets, rows ``2 (t - t0) + side`` of ``heaps`` and
    ``subs`` (``sizes``: how many)."""
    n = points.shape[0]
    x, y, z, slo, shi, blo, bhi, tree = _columns(points)
    top = v_hi * (1.0 + SLACK)
    reach2 = 2.0 * nc * top if is_sorted(x) else np.inf
    heaps = np.empty((2 * (t1 - t0), k))
    subs = np.empty((2 * (t1 - t0), k, nc), dtype=np.int32)
    sizes = np.zeros(2 * (t1 - t0), dtype=np.int64)
    shared = np.full(1, cut)
    for t in prange(t0, t1):
        for side in range(2):
            i = row_of(np.int64(t), side, np.int64(n))
            if i < 0:
                continue
            r = 2 * (t - t0) + side
            _, w = _walk(x, y, z, slo, shi, blo, bhi, tree, i, nc, spacing * spacing, height_ratio * height_ratio,
                         measure, cut, top, reach2, MODE_TOP, cut, subs[r], heaps[r], 0, k,
                         shared)
            sizes[r] = w
    return heaps, subs, sizes


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def sample_pass(points, idx, spacing, height_ratio, measure):
    """Measure of each given subset ``idx (s, nc) int64`` (any order), -1.0 when not valid
    (a repeated contact is not valid)."""
    nc = idx.shape[1]
    out = np.empty(idx.shape[0])
    spacing2 = spacing * spacing
    height2 = height_ratio * height_ratio
    inv = 1.0 / (nc * nc)
    for r in prange(idx.shape[0]):
        d2 = np.zeros((nc, nc))
        px = 0.0
        py = 0.0
        pz = 0.0
        ok = True
        for a in range(nc):
            for b in range(a):
                p = idx[r, a]
                q = idx[r, b]
                dx = points[p, 0] - points[q, 0]
                dy = points[p, 1] - points[q, 1]
                dz = points[p, 2] - points[q, 2]
                s = dx * dx + dy * dy + dz * dz
                if p == q or s < spacing2:
                    ok = False
                d2[a, b] = s
                px += dx * dx
                py += dy * dy
                pz += dz * dz
        if ok and _non_collinear(d2, nc, height2):
            out[r] = _measure(px, py, pz, inv, measure)
        else:
            out[r] = -1.0
    return out


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def subset_values(points, idx, spacing, height_ratio, measure):
    """Measure of each subset ``idx (s, nc)`` (point indices ascending), summed in the
    order :func:`_walk` sums it, so it is the value the walk gives; -1.0 when it is not
    valid.

    ``P[l + 1] = P[l] + sum_{m < l} (x_{i_l} - x_{i_m})^2`` per axis, ``l = 1 .. nc - 1``.
    """
    nc = idx.shape[1]
    out = np.empty(idx.shape[0])
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    spacing2 = spacing * spacing
    height2 = height_ratio * height_ratio
    inv = 1.0 / (nc * nc)
    for r in prange(idx.shape[0]):
        d2 = np.zeros((nc, nc))
        P = np.zeros((nc + 1, 3))
        ok = True
        for level in range(1, nc):
            j = idx[r, level]
            ax = 0.0
            ay = 0.0
            az = 0.0
            for m in range(level):
                p = idx[r, m]
                dx = x[j] - x[p]
                dy = y[j] - y[p]
                dz = z[j] - z[p]
                s = dx * dx + dy * dy + dz * dz
                if s < spacing2:
                    ok = False
                    break
                d2[level, m] = s
                ax += dx * dx
                ay += dy * dy
                az += dz * dz
            if not ok:
                break
            P[level + 1, 0] = P[level, 0] + ax
            P[level + 1, 1] = P[level, 1] + ay
            P[level + 1, 2] = P[level, 2] + az
        if ok and _non_collinear(d2, nc, height2):
            out[r] = _measure(P[nc, 0], P[nc, 1], P[nc, 2], inv, measure)
        else:
            out[r] = -1.0
    return out


@njit(cache=True, fastmath=FASTMATH)
def _kept_below(v_hi):
    """The largest value :func:`_walk` keeps under ``v_hi`` is the one ``<=`` this (its
    own arithmetic)."""
    top = v_hi * (1.0 + SLACK)
    return top / (1.0 + SLACK)


def principal_frame(points):
    """``points (n, 3)`` in their principal axes, centred and sorted along the first (the
    longest); ``order (n,) int64``: frame row ``r`` is ``points[order[r]]``; and the
    part's thickness, its third principal extent over its first (singular values; 0 for
    a flat part; 1.0 for fewer than three points or all at one place, which stay as
    they are)."""
    if len(points) < 3:
        return np.ascontiguousarray(points, dtype=np.float64), np.arange(len(points)), 1.0
    centred = points - points.mean(axis=0)
    _, spread, axes = np.linalg.svd(centred, full_matrices=False)
    if spread[0] <= 0:
        return np.ascontiguousarray(points, dtype=np.float64), np.arange(len(points)), 1.0
    turned = centred @ axes.T
    order = np.argsort(turned[:, 0], kind="stable")
    return np.ascontiguousarray(turned[order]), order, float(spread[2] / spread[0])


def _trace_only(name, measure):
    if measure != 1:
        raise ValueError(f"{name}: measure {measure} is not the trace (1); only the trace is rotation invariant")


def _own_values(points, order, rows, walked, nc, spacing, height_ratio, measure, lo, hi):
    """The subsets ``rows`` of a principal frame (values ``walked`` there) as point indices
    of ``points``, ascending, measured there (:func:`subset_values`): those within the
    exact limits and ``[lo, hi]``, and their values. Raises when the frame moved a value
    by more than a quarter of :data:`FRAME_NOISE`."""
    g = FRAME_NOISE
    subs = np.sort(order[rows], axis=1).astype(np.int32) if len(rows) else np.empty((0, nc), np.int32)
    values = subset_values(points, subs, spacing, height_ratio, measure)
    valid = values >= 0.0
    noise = np.abs(values[valid] - walked[valid])
    if np.any(noise > g / 4 * walked[valid]):
        worst = int(np.argmax(noise / walked[valid]))
        raise RuntimeError(f"the principal frame moved a measure {values[valid][worst]:.17g} "
                           f"to {walked[valid][worst]:.17g}, more than FRAME_NOISE / 4 = {g / 4:g} of it")
    keep = valid & (values >= lo) & (values <= hi)
    return values[keep], subs[keep]


def frame_range(points, frame, order, nc, spacing, height_ratio, measure, v_lo, v_hi, guess=4096, progress=None):
    """Every valid ``nc``-subset of ``points`` with measure in ``[v_lo, v_hi]`` (those
    :func:`range_pass` takes there), walked on ``frame``
    (:func:`principal_frame`) for the trace measure: walked once (:func:`range_pass`,
    ``guess`` as there, reported to ``progress``) on the range and limits widened by :data:`FRAME_NOISE`,
    then measured on ``points`` and held to the exact ones.

    Returns
    -------
    values : (m,) float64
    subsets : (m, nc) int32
        Point indices of ``points``, ascending; rows in lexicographic order.
    """
    _trace_only("frame_range", measure)
    g = FRAME_NOISE
    walked, rows = range_pass(frame, nc, spacing * (1 - g), height_ratio * (1 - g), measure, v_lo * (1 - g),
                              v_hi * (1 + g), guess=guess, progress=progress)
    values, subs = _own_values(points, order, rows, walked, nc, spacing, height_ratio, measure, v_lo,
                               _kept_below(v_hi))
    lex = lexicographic(subs)
    return values[lex], subs[lex]


def frame_top(points, frame, order, nc, spacing, height_ratio, measure, k, v_hi, cut=0.0, progress=None):
    """:func:`top_pass` on ``points`` (same arguments and answer), walked on ``frame``
    (``points`` turned, rows ``order``: :func:`principal_frame`), for the trace measure
    (:func:`frame_ties`, its ``k`` largest).

    Returns
    -------
    values : (m,) float64
    subsets : (m, nc) int32
        Point indices of ``points``, ascending.
    """
    values, subs, _ = frame_ties(points, frame, order, nc, spacing, height_ratio, measure, k, v_hi, 0.0, cut,
                                 progress)
    top = largest(values, k)
    return values[top], subs[top]


def frame_ties(points, frame, order, nc, spacing, height_ratio, measure, k, v_hi, margin, cut=0.0, progress=None):
    """:func:`top_ties` on ``points`` (same arguments and answer: the ``k`` largest, every
    subset within ``margin`` below the ``k``-th ``v_k``, and a floor from which every
    subset is in the answer), walked on ``frame`` (``points`` turned, rows ``order``:
    :func:`principal_frame`), for the trace measure.

    The frame's walk (:func:`top_ties`) runs with the range and the spacing and height
    limits widened by :data:`FRAME_NOISE`, keeps a fraction :data:`FRAME_EXTRA` more than
    ``k`` and a margin wider by three times the noise; each subset it returns is then
    measured on ``points`` (:func:`subset_values`) and held to the exact limits. A subset
    whose exact value is above the walk's floor by the noise was found, so the answer is
    complete when that exact floor is at most ``v_k - margin``. Otherwise values are tied
    (or nearly) at the boundary, as on a regular mesh: every subset the walk may have
    dropped lies in the thin range from ``(v_k - margin)`` less the noise to the walk's
    floor, which is walked once more (:func:`range_pass`) and merged. Only when fewer
    than ``k`` of the kept subsets pass the exact limits does ``extra`` grow and the walk
    rerun.

    Returns
    -------
    values : (m,) float64
    subsets : (m, nc) int32
        Point indices of ``points``, ascending.
    floor : float
    """
    _trace_only("frame_ties", measure)
    g = FRAME_NOISE
    hi = _kept_below(v_hi)
    sp, hr = spacing * (1 - g), height_ratio * (1 - g)
    wider = margin + 3 * g * v_hi if np.isfinite(v_hi) else margin

    def own(rows, walked):
        return _own_values(points, order, rows, walked, nc, spacing, height_ratio, measure, cut, hi)

    extra = max(64, int(k * FRAME_EXTRA))
    while True:
        want = k + extra
        walked, rows, walk_floor = top_ties(frame, nc, sp, hr, measure, want, v_hi * (1 + g), wider,
                                            cut=cut - g * abs(cut), progress=progress)
        values, subs = own(rows, walked)
        floor = walk_floor + g * abs(walk_floor)       # a subset of this exact value or more was found
        if len(walked) < want:
            return values, subs, cut                    # every subset in the range
        if len(values) >= k:
            v_k = kth_largest(values, k)
            if floor <= v_k - margin:
                break
            # the thin range the dropped ones may hold
            lo = (v_k - margin) * (1 - 2 * g)
            thin_v, thin = range_pass(frame, nc, sp, hr, measure, lo, walk_floor * (1 + g))
            v2, s2 = own(thin, thin_v)
            subs, first = np.unique(np.concatenate([subs, s2]), axis=0, return_index=True)
            values = np.concatenate([values, v2])[first]
            break                                       # (now whole from lo on)
        extra *= 8
    keep = values >= v_k - margin                       # (floor <= v_k - margin)
    return values[keep], subs[keep], max(v_k - margin, cut)


def frame_max(points, frame, order, nc, spacing, height_ratio, measure, seed):
    """:func:`max_pass` on ``points`` (same answer), walked on ``frame``
    (:func:`frame_top` with ``k = 1`` above ``seed``)."""
    values, _ = frame_top(points, frame, order, nc, spacing, height_ratio, measure, 1, np.inf, cut=seed)
    return max(float(seed), float(values.max())) if len(values) else float(seed)

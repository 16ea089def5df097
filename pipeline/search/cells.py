"""numba kernels of the descent below the window (:mod:`pipeline.join.descent`): the
cells of sorted-side space, and the compatible pass that keeps the best few valid
triples of every cell and class of polar angles.

A cell is a box of the sorted-side space: bins ``floor(ln(s) / u)`` of a triple's three
sides in ascending order (:func:`pipeline.core.rule.side_bin`), packed into one int64
(:func:`cell_key`); :func:`reached` gives the cells the match ranges of grasps reach.
:func:`compatible_best` keeps, per cell and class of the triple's
sorted polar angles, the best ``per_slot`` valid triples (per parallel item: its own
list, then merged by the caller). It walks every pair of points once; :func:`pair_ranges`
gives, per bin of the pair's side, the range the other two sides of a triple must lie
in to fall in some cell, and per bins of two sides the range of the third, so a third
point outside them is passed over before its cell is looked up (12 mixed-size plates of
``bench_family --no-common``: a descent level of 43.7 s took 17.6 s, the same triples).
"""
import numpy as np
from numba import njit, prange

from ..core import rule
from .measure import FASTMATH, SLACK, is_sorted, pair_squares, row_of, triple_measure

CELL_BATCH = 20000   # grasps whose cells are made at once (memory)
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


def reached(sides, tol, u):
    """The cells the match ranges of grasps with sorted ``sides (c, 3)`` reach.

    A side ``s`` reaches bins ``floor(ln(s (1 - tol)) / u)`` .. ``floor(ln(s (1 + tol)) / u)``,
    widened as in the join (:func:`pipeline.core.rule.bin_range`).

    Returns
    -------
    keys : (m,) int64, sorted and unique (see :func:`cell_key`)
    """
    keys_all = [np.empty(0, np.int64)]
    for lo in range(0, len(sides), CELL_BATCH):
        s = sides[lo:lo + CELL_BATCH]
        first, last = rule.bin_range(s, tol, u)
        span = int((last - first).max()) + 1
        d = np.arange(span)
        b = [first[:, k, None] + d[None, :] for k in range(3)]          # (c, span) each
        ok = [b[k] <= last[:, k, None] for k in range(3)]
        shape = (len(s), span, span, span)
        b0 = np.broadcast_to(b[0][:, :, None, None], shape)
        b1 = np.broadcast_to(b[1][:, None, :, None], shape)
        b2 = np.broadcast_to(b[2][:, None, None, :], shape)
        mask = ok[0][:, :, None, None] & ok[1][:, None, :, None] & ok[2][:, None, None, :]
        # a sorted triple has b0 <= b1 <= b2: cells out of that order hold nothing
        mask &= (b0 <= b1) & (b1 <= b2)
        keys_all.append(np.unique(cell_key(b0[mask], b1[mask], b2[mask])))
    return np.unique(np.concatenate(keys_all))


def side_range(keys, u):
    """The shortest and longest side any cell of ``keys`` holds (whole bins), so the
    compatible pass may skip pairs outside it without changing what a cell holds."""
    if len(keys) == 0:
        return 1.0, 0.0
    bins = cell_bins(keys)
    return float(np.exp(bins[:, 0].min() * u)), float(np.exp((bins[:, 2].max() + 1) * u))


PAIR_TABLE_BINS = 2048   # bins per side of the table of two sides' ranges (past it: no such table)


def pair_ranges(keys, u):
    """The ranges a triple's sides must lie in for the triple to fall in a cell of
    ``keys``, so the compatible pass can pass over a third point before its cell is looked
    up: per bin ``t`` of one side, the range of the cells' other two sides; per bins
    ``(t, r)`` of two sides, the range of the third.

    Returns
    -------
    first : int
        The bin of row 0 (bins as :func:`side_bin2`).
    one_lo2, one_hi2 : (m,) float64
        Per bin of a side, the squared shortest and longest other side of the cells
        holding it (``lo > hi``: no cell holds the bin).
    two_lo2, two_hi2 : (m, m) float64
        Per bins of two sides (either order), the squared range of the third side of the
        cells holding both; ``(1, 1)`` of ``0, inf`` when the cells span more than
        :data:`PAIR_TABLE_BINS` bins (no such test).
    """
    bins = cell_bins(keys)
    if len(keys) == 0:
        return 0, np.ones(1), np.zeros(1), np.ones((1, 1)), np.zeros((1, 1))
    first = int(bins.min())
    size = int(bins.max()) + 1 - first
    r = bins - first
    big, small = np.iinfo(np.int64).max, np.iinfo(np.int64).min
    lo1, hi1 = np.full(size, big), np.full(size, small)
    others = {0: (1, 2), 1: (0, 2), 2: (0, 1)}
    for k, (o1, o2) in others.items():
        np.minimum.at(lo1, r[:, k], r[:, o1])
        np.maximum.at(hi1, r[:, k], r[:, o2])
    if size <= PAIR_TABLE_BINS:
        lo2d, hi2d = np.full((size, size), big), np.full((size, size), small)
        for k, (o1, o2) in others.items():       # the third side k of the pair (o1, o2)
            for x, y in ((o1, o2), (o2, o1)):
                np.minimum.at(lo2d, (r[:, x], r[:, y]), r[:, k])
                np.maximum.at(hi2d, (r[:, x], r[:, y]), r[:, k])
    else:
        lo2d, hi2d = None, None

    def squared(lo, hi):
        held = lo <= hi
        lo2, hi2 = np.ones(lo.shape), np.zeros(lo.shape)
        lo2[held] = np.exp(2.0 * (lo[held] + first) * u)
        hi2[held] = np.exp(2.0 * (hi[held] + first + 1) * u)
        return lo2, hi2
    one = squared(lo1, hi1)
    two = squared(lo2d, hi2d) if lo2d is not None else (np.zeros((1, 1)), np.full((1, 1), np.inf))
    return (first, *one, *two)


@njit(cache=True, inline="always", fastmath=FASTMATH)
def side_bin2(s2, u):
    """The bin ``floor(ln(s) / u)`` of a side from its square ``s2`` (one expression for
    every use, so a side's bin is the same wherever it is taken)."""
    return np.int64(np.floor(0.5 * np.log(s2) / u))


@njit(cache=True, inline="always", fastmath=FASTMATH)
def cell_of(a, b, c, u, table, origin):
    """Row of the cell holding squared sides ``a, b, c`` (any order) in the dense cell
    ``table`` (its bins start at ``origin``, see :func:`cell_table`), -1 when none: each
    side's :func:`side_bin2`, as the compatible pass takes them."""
    return _cell_at(side_bin2(a, u), side_bin2(b, u), side_bin2(c, u), 0, table, origin)


@njit(cache=True, inline="always")
def _cell_at(t0, t1, t2, first, table, origin):
    """Row of the cell of three sides' bins (less ``first``, any order) in the dense
    cell ``table`` (see :func:`cell_table`), -1 when none."""
    lo = min(t0, min(t1, t2))
    hi = max(t0, max(t1, t2))
    mid = t0 + t1 + t2 - lo - hi
    b0 = lo + first - origin[0]
    b1 = mid + first - origin[1]
    b2 = hi + first - origin[2]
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
                    origin, codes, per_slot, chunks, pair_first, one_lo2, one_hi2, two_lo2, two_hi2):
    """The ``per_slot`` highest-measure valid triples with measure ``<= v_hi`` in every
    slot: a cell of ``table`` (the dense lookup of the cells' sorted-side bins, see
    :func:`cell_table`) times the class of the triple's sorted polar angles (each clamp axis against the grasp
    plane's normal, see :func:`_polar_class`). Only sides in ``[side_lo, side_hi]`` can
    reach a cell; a pair's other two sides only the range of its bin, and the third side
    only the range of the two bins (``pair_first``, ``one_*``, ``two_*``: :func:`pair_ranges`),
    each side's bin taken once (:func:`side_bin2`). Each row ``i`` lists once its later
    points in ``[side_lo, side_hi]`` with their squared distance and bin, and its pairs
    walk that list in ascending ``k``: the same triples, in the same order, as a walk
    over every later point, with the points out of range left out once per row. The rows run in ``chunks`` parallel items, each keeping its own best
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
    sorted_x = is_sorted(x)
    m = one_lo2.shape[0]
    two = two_lo2.shape[0] == m and m > 1
    pairs = (n + 1) // 2
    for c in prange(chunks):
        # row i's possible third points: every k > i at a distance in [side_lo, side_hi],
        # ascending, with its squared distance and that side's bin, so each pair (i, j)
        # walks only those (the same triples in the same order as a walk over every k)
        near_k = np.empty(n, dtype=np.int64)
        near_b = np.empty(n)
        near_t = np.empty(n, dtype=np.int64)
        for t in range(c * pairs // chunks, (c + 1) * pairs // chunks):
            for side in range(2):
                i = row_of(np.int64(t), side, np.int64(n))
                if i < 0:
                    continue
                near = -1          # the list, made at the first pair of row i in range
                first_k = 0        # near_k[first_k:] are the k > j
                for j in range(i + 1, n):
                    if sorted_x and (x[j] - x[i]) * (x[j] - x[i]) > hi2:
                        break
                    ax, ay, az = pair_squares(x, y, z, i, j)
                    a = ax + ay + az
                    if a < spacing2 or a < lo2 or a > hi2:
                        continue
                    ta = side_bin2(a, u) - pair_first
                    if ta < 0 or ta >= m or one_lo2[ta] > one_hi2[ta]:
                        continue
                    if near < 0:
                        near = 0
                        for k in range(i + 1, n):
                            if sorted_x and (x[k] - x[i]) * (x[k] - x[i]) > hi2:
                                break
                            bx, by, bz = pair_squares(x, y, z, i, k)
                            b = bx + by + bz
                            if b < lo2 or b > hi2:
                                continue
                            near_k[near] = k
                            near_b[near] = b
                            near_t[near] = side_bin2(b, u) - pair_first
                            near += 1
                    while first_k < near and near_k[first_k] <= j:
                        first_k += 1
                    plo2 = max(lo2, one_lo2[ta] * (1.0 - SLACK))
                    phi2 = min(hi2, one_hi2[ta] * (1.0 + SLACK))
                    for q in range(first_k, near):
                        k = near_k[q]
                        if sorted_x and (x[k] - x[i]) * (x[k] - x[i]) > phi2:
                            break
                        b = near_b[q]
                        if b < plo2 or b > phi2:
                            continue
                        cx, cy, cz = pair_squares(x, y, z, j, k)
                        cc = cx + cy + cz
                        if cc < plo2 or cc > phi2:
                            continue
                        tb = near_t[q]
                        if tb < 0 or tb >= m:
                            continue
                        if two and (cc < two_lo2[ta, tb] * (1.0 - SLACK) or cc > two_hi2[ta, tb] * (1.0 + SLACK)):
                            continue
                        v = triple_measure(x, y, z, ax, ay, az, i, j, k, spacing2, height2, measure)
                        if v < 0.0 or v > v_hi:
                            continue
                        tc = side_bin2(cc, u) - pair_first
                        at = _cell_at(ta, tb, tc, pair_first, table, origin)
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
                        for w in range(at * POLAR_CODES, at * POLAR_CODES + POLAR_CODES):
                            lowest = min(lowest, values[c, w, per_slot - 1])
                        floor[c, at] = lowest
    return values, triples, found

"""Stage 4, candidates (its feature vectors): the frame-invariant feature vector of a grasp (d = 9 for n = 3).

For contacts p_k with clamp axes a_k (a normal and its opposite are one axis):

* canonical order: contact k is opposite side ``side_k``, sides ascending
  (ties broken by face id), so ``p_0 p_1`` is the longest side;
* ``side_0 <= side_1 <= side_2`` (mm) fix the contact triangle up to rigid motion;
* the grasp frame: origin at the contact centroid, x along ``p_0 -> p_1``, z along
  ``(p_1 - p_0) x (p_2 - p_0)``; each axis in that frame, flipped to z >= 0, as
  ``polar_k`` (deg from z) and ``azimuth_k`` (deg).

A *view* is a relabelling of the contacts whose sides are still sorted within the
match tolerance (``side_k <= r side_{k+1}``, ``r = (1 + tol) / (1 - tol)``). Any
relabelling under which two grasps can match is such a view of the matched grasp, so
joining the canonical view (view 0) of one grasp against every view of the others is
exact even when two sides are within tolerance of each other.
"""
from itertools import permutations

import numpy as np
from numba import njit, prange

PERMS = np.array([[0, 1, 2], [1, 0, 2], [0, 2, 1], [2, 1, 0], [1, 2, 0], [2, 0, 1]], dtype=np.int64)


@njit(cache=True)
def _frame(p0, p1, p2):
    ex = p1 - p0
    ex = ex / np.sqrt((ex * ex).sum())
    ez = np.cross(p1 - p0, p2 - p0)
    ez = ez / np.sqrt((ez * ez).sum())
    ey = np.cross(ez, ex)
    rot = np.empty((3, 3))
    rot[0] = ex
    rot[1] = ey
    rot[2] = ez
    return rot


@njit(cache=True, inline="always")
def _axis(ex0, ex1, ex2, ey0, ey1, ey2, ez0, ez1, ez2, a0, a1, a2):
    """Polar and azimuth (deg) of axis ``a`` in the frame, its sign flipped to z >= 0."""
    u0 = ex0 * a0 + ex1 * a1 + ex2 * a2
    u1 = ey0 * a0 + ey1 * a1 + ey2 * a2
    u2 = ez0 * a0 + ez1 * a1 + ez2 * a2
    if u2 < 0.0 or (u2 == 0.0 and (u1 < 0.0 or (u1 == 0.0 and u0 < 0.0))):
        u0, u1, u2 = -u0, -u1, -u2
    return np.degrees(np.arccos(min(1.0, max(-1.0, u2)))), np.degrees(np.arctan2(u1, u0))


@njit(cache=True, inline="always")
def _frame_rows(points, l0, l1, l2):
    """The grasp frame's rows ex, ey, ez of labelled contacts ``l0, l1, l2`` (x along
    ``p_0 -> p_1``, z along ``(p_1 - p_0) x (p_2 - p_0)``), as nine floats."""
    dx0 = points[l1, 0] - points[l0, 0]
    dx1 = points[l1, 1] - points[l0, 1]
    dx2 = points[l1, 2] - points[l0, 2]
    d20 = points[l2, 0] - points[l0, 0]
    d21 = points[l2, 1] - points[l0, 1]
    d22 = points[l2, 2] - points[l0, 2]
    nx = np.sqrt(dx0 * dx0 + dx1 * dx1 + dx2 * dx2)
    ex0, ex1, ex2 = dx0 / nx, dx1 / nx, dx2 / nx
    z0 = dx1 * d22 - dx2 * d21
    z1 = dx2 * d20 - dx0 * d22
    z2 = dx0 * d21 - dx1 * d20
    nz = np.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    ez0, ez1, ez2 = z0 / nz, z1 / nz, z2 / nz
    ey0 = ez1 * ex2 - ez2 * ex1
    ey1 = ez2 * ex0 - ez0 * ex2
    ey2 = ez0 * ex1 - ez1 * ex0
    return ex0, ex1, ex2, ey0, ey1, ey2, ez0, ez1, ez2


@njit(cache=True, inline="always")
def _features(points, normals, l0, l1, l2, out, w):
    """Angles of labelled contacts ``l0, l1, l2`` into ``out[w, 0:6]`` (allocation free)."""
    ex0, ex1, ex2, ey0, ey1, ey2, ez0, ez1, ez2 = _frame_rows(points, l0, l1, l2)
    k = 0
    for lab in (l0, l1, l2):
        p, a = _axis(ex0, ex1, ex2, ey0, ey1, ey2, ez0, ez1, ez2,
                     normals[lab, 0], normals[lab, 1], normals[lab, 2])
        out[w, 2 * k] = p
        out[w, 2 * k + 1] = a
        k += 1


@njit(cache=True, inline="always")
def _dist(points, a, b):
    d0 = points[a, 0] - points[b, 0]
    d1 = points[a, 1] - points[b, 1]
    d2 = points[a, 2] - points[b, 2]
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit(cache=True, inline="always")
def _before(s, f, a, b):
    """Contact a comes before b: shorter opposite side, ties by smaller face id."""
    return s[a] < s[b] or (s[a] == s[b] and f[a] < f[b])


@njit(parallel=True, cache=True)
def canonical(points, normals, faces, triples):
    """Canonical order and feature vector of every candidate.

    Parameters
    ----------
    points, normals : (n, 3) float64
        Band contact sites and unit normals.
    faces : (n,) int64
        Face id of each site (tie-break of the order).
    triples : (c, 3) int64
        Site indices of each candidate.

    Returns
    -------
    order : (c, 3) int64
        Site indices in canonical order.
    sides : (c, 3) float64
    angles : (c, 6) float64
        polar_0, azimuth_0, polar_1, azimuth_1, polar_2, azimuth_2 in degrees.
    """
    c = triples.shape[0]
    order = np.empty((c, 3), dtype=np.int64)
    sides = np.empty((c, 3))
    angles = np.empty((c, 6))
    for r in prange(c):
        t0, t1, t2 = triples[r, 0], triples[r, 1], triples[r, 2]
        s = (_dist(points, t1, t2), _dist(points, t0, t2), _dist(points, t0, t1))
        f = (faces[t0], faces[t1], faces[t2])
        a, b, e = 0, 1, 2                       # sort the three labels (network of 3)
        if _before(s, f, b, a):
            a, b = b, a
        if _before(s, f, e, b):
            b, e = e, b
        if _before(s, f, b, a):
            a, b = b, a
        tri = (t0, t1, t2)
        order[r, 0], order[r, 1], order[r, 2] = tri[a], tri[b], tri[e]
        sides[r, 0], sides[r, 1], sides[r, 2] = s[a], s[b], s[e]
        _features(points, normals, tri[a], tri[b], tri[e], angles, r)
    return order, sides, angles


@njit(cache=True, inline="always")
def _admissible(s0, s1, s2, ratio):
    return s0 <= ratio * s1 and s1 <= ratio * s2


@njit(parallel=True, cache=True)
def views(points, normals, order, sides, ratio):
    """Every admissible relabelling of every candidate (view 0 is the canonical one).

    Returns
    -------
    candidate : (v,) int64
        Row of the candidate each view belongs to.
    view : (v,) int8
        Index into :data:`PERMS`.
    vsides : (v, 3) float64
    vangles : (v, 6) float64
    """
    c = order.shape[0]
    counts = np.zeros(c, dtype=np.int64)
    for r in prange(c):
        for v in range(6):
            if _admissible(sides[r, PERMS[v, 0]], sides[r, PERMS[v, 1]], sides[r, PERMS[v, 2]], ratio):
                counts[r] += 1
    offsets = np.zeros(c + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(counts)
    total = offsets[c]
    cand = np.empty(total, dtype=np.int64)
    view = np.empty(total, dtype=np.int8)
    vsides = np.empty((total, 3))
    vangles = np.empty((total, 6))
    for r in prange(c):
        w = offsets[r]
        for v in range(6):
            p0, p1, p2 = PERMS[v, 0], PERMS[v, 1], PERMS[v, 2]
            if not _admissible(sides[r, p0], sides[r, p1], sides[r, p2], ratio):
                continue
            cand[w] = r
            view[w] = v
            vsides[w, 0], vsides[w, 1], vsides[w, 2] = sides[r, p0], sides[r, p1], sides[r, p2]
            _features(points, normals, order[r, p0], order[r, p1], order[r, p2], vangles, w)
            w += 1
    return cand, view, vsides, vangles


def frame(p):
    """The grasp frame of labelled contacts ``p (3, 3)``: rotation rows and origin."""
    return _frame(p[0], p[1], p[2]), p.mean(axis=0)


# --- n >= 4 clamps ------------------------------------------------------------------------
# Contacts 0, 1, 2 (the *reference triangle*) carry the n = 3 columns: ``side_k`` is the
# distance between the two of them other than k, and the grasp frame is theirs. Every
# further contact k = 3..n-1 adds, in list columns:
#
# * ``further_dist``: its distances to contacts 0..k-1, contact by contact (with the three
#   sides: every contact-to-contact distance, as the paper's tolerance rule reads them);
# * ``further_chirality``: the side of the reference plane it lies on, the sign of its
#   height ``h`` over it (+1 or -1), 0 when ``|h| <= tol * (its least distance to 0, 1, 2)``:
#   mirroring it through the plane then moves it less than twice the tolerance, so both
#   sides are the same gripper (6 distances fix a tetrahedron only up to this mirror);
# * ``further_polar``, ``further_azimuth``: its clamp axis in the grasp frame;
# * ``further_height``: its signed height ``h`` (mm) over the reference plane, which with
#   the distances fixes the contacts up to a rigid motion even where the chirality is 0
#   (the position error, :func:`pipeline.join.matches.position_error`).
#
# The 3 + 3 (n - 3) distances to the reference contacts, the n - 3 signs and the 2 n
# angles are the 5 n - 6 numbers of the paper; the distances between further contacts
# (n >= 5) are kept for the exact test.
#
# Canonical order, greedy: contact 0 has the largest *spread* ``D_k`` (the sum of its
# distances to the others); contact m >= 1 the largest sum of distances to contacts
# 0..m-1 (so contact 1 is the farthest from 0); ties by smaller face id. For n = 3 this
# is the n = 3 order (ascending opposite sides). A *view* is a relabelling in which every
# choice is within the match tolerance of the best: the key of the contact at position m
# is ``>= 1 / r`` times that of every contact after it, ``r = (1 + tol) / (1 - tol)``.
# Under a labelling in which two grasps match, every distance, so every key (a sum of
# distances), is within ``+-tol`` of the reference's, whose choices are exact: that
# labelling is such a view. Only near-ties open views: a rectangle's four corners have 8
# (not 24), a regular pentagon's 40 (not 120).
PERMS_N = {n: np.array(list(permutations(range(n))), dtype=np.int64) for n in range(4, 7)}


@njit(cache=True, inline="always")
def _keys(dm, lab, m, used, out):
    """Greedy key of every unused contact c at position m (``dm`` the distance matrix):
    its spread for m = 0, else its distance sum to the contacts at positions 0..m-1."""
    nc = dm.shape[0]
    for c in range(nc):
        out[c] = -1.0
        if used[c]:
            continue
        t = 0.0
        if m == 0:
            for j in range(nc):
                t += dm[c, j]
        else:
            for j in range(m):
                t += dm[c, lab[j]]
        out[c] = t


@njit(cache=True, inline="always")
def _distance_matrix(points, sites, dm):
    nc = sites.shape[0]
    for a in range(nc):
        dm[a, a] = 0.0
        for b in range(a + 1, nc):
            d = _dist(points, sites[a], sites[b])
            dm[a, b] = d
            dm[b, a] = d


@njit(cache=True)
def _features_n(points, normals, lab, tol, sides, dist, chir, angles, height, w):
    """Every feature of labelled contacts ``lab`` into row ``w`` of the outputs."""
    nc = lab.shape[0]
    l0, l1, l2 = lab[0], lab[1], lab[2]
    sides[w, 0] = _dist(points, l1, l2)
    sides[w, 1] = _dist(points, l0, l2)
    sides[w, 2] = _dist(points, l0, l1)
    e = 0
    for k in range(3, nc):
        for j in range(k):
            dist[w, e] = _dist(points, lab[k], lab[j])
            e += 1
    ex0, ex1, ex2, ey0, ey1, ey2, ez0, ez1, ez2 = _frame_rows(points, l0, l1, l2)
    for k in range(nc):
        lk = lab[k]
        p, a = _axis(ex0, ex1, ex2, ey0, ey1, ey2, ez0, ez1, ez2,
                     normals[lk, 0], normals[lk, 1], normals[lk, 2])
        angles[w, 2 * k] = p
        angles[w, 2 * k + 1] = a
        if k >= 3:
            h = ((points[lk, 0] - points[l0, 0]) * ez0 + (points[lk, 1] - points[l0, 1]) * ez1
                 + (points[lk, 2] - points[l0, 2]) * ez2)
            near = min(_dist(points, lk, l0), min(_dist(points, lk, l1), _dist(points, lk, l2)))
            chir[w, k - 3] = 0 if abs(h) <= tol * near else (1 if h > 0 else -1)
            height[w, k - 3] = h


@njit(cache=True)
def _feature_arrays(rows, nc):
    """The feature outputs of ``rows`` n-clamp grasps or views: sides (rows, 3), further
    distances (rows, C(n, 2) - 3), chirality (rows, n - 3) int8, angles (rows, 2 n),
    heights (rows, n - 3)."""
    return (np.empty((rows, 3)), np.empty((rows, nc * (nc - 1) // 2 - 3)),
            np.empty((rows, nc - 3), dtype=np.int8), np.empty((rows, 2 * nc)), np.empty((rows, nc - 3)))


@njit(parallel=True, cache=True)
def canonical_n(points, normals, faces, grasps, tol):
    """Canonical order and features of every n-clamp candidate (n = ``grasps.shape[1]``).

    Returns
    -------
    order : (c, n) int64
        Site indices in canonical order (greedy, see above; ties by face id).
    sides : (c, 3) float64
    dist : (c, C(n, 2) - 3) float64
    chirality : (c, n - 3) int8
    angles : (c, 2 n) float64
        polar_0, azimuth_0, ..., polar_{n-1}, azimuth_{n-1} in degrees.
    height : (c, n - 3) float64
        Each further contact's signed height over the reference plane (mm).
    """
    c, nc = grasps.shape
    order = np.empty((c, nc), dtype=np.int64)
    sides, dist, chir, angles, height = _feature_arrays(c, nc)
    for r in prange(c):
        dm = np.empty((nc, nc))
        _distance_matrix(points, grasps[r], dm)
        used = np.zeros(nc, dtype=np.bool_)
        lab = np.empty(nc, dtype=np.int64)
        key = np.empty(nc)
        for m in range(nc):
            _keys(dm, lab, m, used, key)
            best = -1
            for q in range(nc):
                if used[q]:
                    continue
                if best < 0 or key[q] > key[best] or (key[q] == key[best]
                                                       and faces[grasps[r, q]] < faces[grasps[r, best]]):
                    best = q
            lab[m] = best
            used[best] = True
        for m in range(nc):
            order[r, m] = grasps[r, lab[m]]
        _features_n(points, normals, order[r], tol, sides, dist, chir, angles, height, r)
    return order, sides, dist, chir, angles, height


@njit(cache=True)
def _view_walk(dm, ratio, fill, labs):
    """Depth-first over the admissible views of one candidate (``dm``: its canonical
    contacts' distance matrix); with ``fill`` writes each view's labels into ``labs``.
    Returns how many there are."""
    nc = dm.shape[0]
    lab = np.empty(nc, dtype=np.int64)
    used = np.zeros(nc, dtype=np.bool_)
    nxt = np.zeros(nc, dtype=np.int64)          # the next contact to try at each position
    key = np.empty((nc, nc))
    top = np.empty(nc)
    count = 0
    m = 0
    _keys(dm, lab, 0, used, key[0])
    top[0] = key[0].max()
    while m >= 0:
        c = nxt[m]
        if c >= nc:
            nxt[m] = 0
            m -= 1
            if m >= 0:
                used[lab[m]] = False
            continue
        nxt[m] = c + 1
        if used[c] or key[m, c] * ratio < top[m]:
            continue
        lab[m] = c
        used[c] = True
        if m == nc - 1:
            if fill:
                labs[count] = lab
            count += 1
            used[c] = False
            continue
        m += 1
        _keys(dm, lab, m, used, key[m])
        top[m] = key[m].max()
    return count


@njit(cache=True, inline="always")
def _perm_rank(lab):
    """Row of permutation ``lab`` in :data:`PERMS_N` (lexicographic order: Lehmer code)."""
    nc = lab.shape[0]
    rank = 0
    for a in range(nc):
        smaller = 0
        for b in range(a + 1, nc):
            if lab[b] < lab[a]:
                smaller += 1
        f = 1
        for q in range(2, nc - a):
            f *= q
        rank += smaller * f
    return rank


@njit(parallel=True, cache=True)
def views_n(points, normals, order, ratio, tol):
    """Every admissible relabelling of every n-clamp candidate (view 0: the canonical one;
    a view's number is the row of its permutation in :data:`PERMS_N` ``[n]``: position k
    of the view holds canonical contact ``PERMS_N[n][view][k]``).

    Returns
    -------
    candidate : (v,) int64
    view : (v,) int16
    sides, dist, chirality, angles, height : as :func:`canonical_n`, per view
    """
    c, nc = order.shape
    counts = np.zeros(c, dtype=np.int64)
    for r in prange(c):
        dm = np.empty((nc, nc))
        _distance_matrix(points, order[r], dm)
        counts[r] = _view_walk(dm, ratio, False, np.empty((1, nc), dtype=np.int64))
    offsets = np.zeros(c + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(counts)
    total = offsets[c]
    cand = np.empty(total, dtype=np.int64)
    view = np.empty(total, dtype=np.int16)
    sides, dist, chir, angles, height = _feature_arrays(total, nc)
    for r in prange(c):
        dm = np.empty((nc, nc))
        _distance_matrix(points, order[r], dm)
        labs = np.empty((counts[r], nc), dtype=np.int64)
        _view_walk(dm, ratio, True, labs)
        sites = np.empty(nc, dtype=np.int64)
        for v in range(counts[r]):
            w = offsets[r] + v
            for k in range(nc):
                sites[k] = order[r, labs[v, k]]
            cand[w] = r
            view[w] = _perm_rank(labs[v])
            _features_n(points, normals, sites, tol, sides, dist, chir, angles, height, w)
    return cand, view, sides, dist, chir, angles, height


def pairs(n):
    """The contact pairs of an n-clamp grasp in feature order: the sides (the pair opposite
    contact 0, 1, 2 of the reference triangle), then each further contact k with 0..k-1.

    Returns
    -------
    (C(n, 2), 2) int64
    """
    out = [(1, 2), (0, 2), (0, 1)] + [(k, j) for k in range(3, n) for j in range(k)]
    return np.array(out, dtype=np.int64)


def relabel(faces, view):
    """The contacts of a candidate (canonical ``faces``, n of them) in its view ``view``."""
    faces = np.asarray(faces)
    perm = PERMS[view] if len(faces) == 3 else PERMS_N[len(faces)][view]
    return faces[perm]


def contacts_from_features(sides, dist=None, height=None):
    """The labelled contacts of grasps in their grasp frame, rebuilt from their features
    (exact up to rounding: the sides fix the reference triangle, each further contact's
    distances to contacts 0, 1, 2 and its signed height fix it).

    Parameters
    ----------
    sides : (g, 3) float
    dist : (g, C(n, 2) - 3) float or None
        ``further_dist`` (None for n = 3).
    height : (g, n - 3) float or None
        ``further_height``.

    Returns
    -------
    (g, n, 3) float64
        Contact 0 at the origin, contact 1 on +x, contact 2 in the xy plane with y > 0.
    """
    sides = np.asarray(sides, dtype=np.float64)
    g = len(sides)
    nf = 0 if height is None else np.asarray(height).shape[1]
    p = np.zeros((g, 3 + nf, 3))
    s0, s1, s2 = sides[:, 0], sides[:, 1], sides[:, 2]
    x2 = (s2 * s2 + s1 * s1 - s0 * s0) / (2 * s2)
    y2 = np.sqrt(np.maximum(s1 * s1 - x2 * x2, 0.0))
    p[:, 1, 0] = s2
    p[:, 2, 0], p[:, 2, 1] = x2, y2
    e = 0
    for k in range(3, 3 + nf):
        r0, r1, r2 = dist[:, e], dist[:, e + 1], dist[:, e + 2]
        x = (r0 * r0 - r1 * r1 + s2 * s2) / (2 * s2)
        p[:, k, 0] = x
        p[:, k, 1] = (r0 * r0 - r2 * r2 + x2 * x2 + y2 * y2 - 2 * x2 * x) / (2 * y2)
        p[:, k, 2] = height[:, k - 3]
        e += k
    return p

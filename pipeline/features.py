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
def _features(points, normals, l0, l1, l2, out, w):
    """Angles of labelled contacts ``l0, l1, l2`` into ``out[w, 0:6]`` (allocation free)."""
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

"""Stage 4b, features: the frame-invariant feature vector of a grasp (d = 9 for n = 3).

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


@njit(cache=True)
def _angles(rot, a, out, k):
    u = rot @ a
    if u[2] < 0.0 or (u[2] == 0.0 and (u[1] < 0.0 or (u[1] == 0.0 and u[0] < 0.0))):
        u = -u
    out[2 * k] = np.degrees(np.arccos(min(1.0, max(-1.0, u[2]))))
    out[2 * k + 1] = np.degrees(np.arctan2(u[1], u[0]))


@njit(cache=True)
def _sides(p, labels):
    s = np.empty(3)
    for k in range(3):
        d = p[labels[(k + 1) % 3]] - p[labels[(k + 2) % 3]]
        s[k] = np.sqrt((d * d).sum())
    return s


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
    ident = np.array([0, 1, 2])
    for r in prange(c):
        p = points[triples[r]]
        s = _sides(p, ident)
        lab = np.argsort(s)
        # ties: smaller face id first, so the order does not depend on input order
        for a in range(2):
            for b in range(2 - a):
                x, y = lab[b], lab[b + 1]
                if s[x] == s[y] and faces[triples[r, x]] > faces[triples[r, y]]:
                    lab[b], lab[b + 1] = y, x
        for k in range(3):
            order[r, k] = triples[r, lab[k]]
            sides[r, k] = s[lab[k]]
        q = points[order[r]]
        rot = _frame(q[0], q[1], q[2])
        for k in range(3):
            _angles(rot, normals[order[r, k]], angles[r], k)
    return order, sides, angles


@njit(cache=True)
def _admissible(s, perm, ratio):
    return s[perm[0]] <= ratio * s[perm[1]] and s[perm[1]] <= ratio * s[perm[2]]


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
            if _admissible(sides[r], PERMS[v], ratio):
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
            perm = PERMS[v]
            if not _admissible(sides[r], perm, ratio):
                continue
            cand[w] = r
            view[w] = v
            lab = order[r][perm]
            q = points[lab]
            rot = _frame(q[0], q[1], q[2])
            for k in range(3):
                vsides[w, k] = sides[r, perm[k]]
                _angles(rot, normals[lab[k]], vangles[w], k)
            w += 1
    return cand, view, vsides, vangles


def frame(p):
    """The grasp frame of labelled contacts ``p (3, 3)``: rotation rows and origin."""
    return _frame(p[0], p[1], p[2]), p.mean(axis=0)

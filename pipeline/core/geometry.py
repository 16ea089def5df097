"""Triangle-mesh geometry shared by every stage: per-face centroids, normals and areas,
the sides and edges of a mesh, its boundary edges, collapsed and zero-area triangles,
and the best rigid alignment of two labelled point sets (Kabsch).

Meshes are ``vertices : (v, 3) float64`` and ``faces : (f, 3) int64``.
"""
import numpy as np

SIDES = [0, 1, 1, 2, 2, 0]   # corner pairs of sides 0, 1, 2 (side k joins corners k and k+1)
SLIVER_AREA = 1e-12          # a triangle with area <= this x (the mesh size)^2 has none


def face_geometry(vertices, faces):
    """Centroids, unit normals and areas.

    Returns
    -------
    centroids : (f, 3) float64
    normals : (f, 3) float64
        Unit normals; zero rows for zero-area triangles.
    areas : (f,) float64
    """
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    normals = np.divide(cross, norm[:, None], out=np.zeros_like(cross), where=norm[:, None] > 0)
    return tri.mean(axis=1), normals, norm / 2.0


def side_pairs(faces):
    """The two corners of every triangle side.

    Returns
    -------
    (f, 3, 2) int64
        ``[t, k]`` holds the vertices of side ``k`` of triangle ``t``, in the face's order.
    """
    return faces[:, SIDES].reshape(-1, 3, 2)


def edges(faces):
    """Undirected edges of a mesh.

    Returns
    -------
    edge_id : (f, 3) int64
        Edge of each triangle side (side k joins corners k and k+1); edges are numbered
        in ascending order of their (smaller, larger) vertex pair.
    count : (e,) int64
        Triangles using each edge: 1 a boundary edge, 2 an interior one, 3 or more a
        T-junction of a non-manifold mesh.
    """
    key = np.sort(side_pairs(faces), axis=2).reshape(-1, 2)
    _, edge_id, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return edge_id.reshape(-1, 3), count


def edge_midpoints(vertices, faces):
    """One new vertex at the midpoint of every edge.

    Returns
    -------
    midpoints : (e, 3) float64
        In :func:`edges` order.
    edge_id : (f, 3) int64
        The edge of each triangle side (side k joins corners k and k+1), :func:`edges`'.
    """
    edge_id, _ = edges(faces)
    first = np.unique(edge_id.reshape(-1), return_index=True)[1]
    ends = side_pairs(faces).reshape(-1, 2)[first]
    return 0.5 * (vertices[ends[:, 0]] + vertices[ends[:, 1]]), edge_id


def subdivide(vertices, faces):
    """Every triangle split into four at its edge midpoints.

    Returns
    -------
    vertices : (v + e, 3) float64
        The vertices, then one midpoint per edge (:func:`edge_midpoints`).
    faces : (4 f, 3) int64
        Triangle ``k``'s children are ``4 k .. 4 k + 3``, wound as ``k``; the last is the
        middle one, whose centroid is ``k``'s.
    """
    midpoints, edge_id = edge_midpoints(vertices, faces)
    mid = len(vertices) + edge_id                 # the midpoint of side k (corners k, k + 1)
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
    kids = np.stack([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]], axis=1)
    return np.vstack([vertices, midpoints]), kids.reshape(-1, 3)


def boundary_edges(faces):
    """The edges used by one triangle only.

    Returns
    -------
    (b, 2) int64
        Their two vertices, as the triangle runs the side, in edge-id order (:func:`edges`).
    """
    edge_id, count = edges(faces)
    first = np.unique(edge_id.reshape(-1), return_index=True)[1]
    return side_pairs(faces).reshape(-1, 2)[first][count == 1]


def collapsed(faces):
    """Triangles with a repeated corner (at most one real edge).

    Returns
    -------
    (f,) bool
    """
    return (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])


def slivers(vertices, faces):
    """Triangles with (numerically) no area: ``area <= SLIVER_AREA x size^2``, ``size``
    the mesh's largest extent. With three distinct corners that is a collinear sliver,
    the usual T-vertex fix-up of CAD-exported meshes.

    Returns
    -------
    (f,) bool
    """
    size = float(np.ptp(vertices, axis=0).max()) if len(vertices) else 1.0
    return face_geometry(vertices, faces)[2] <= SLIVER_AREA * (size or 1.0) ** 2


def rigid_fits(gripper, part):
    """Per grasp, the best rigid motion of the part's contacts onto the gripper's: the
    rotation ``r`` and translation ``t`` minimising ``sum |r x + t - y|^2`` over labelled
    pairs ``(x, y)``.

    It is Kabsch's: the SVD ``u s vt`` of the centred cross-covariance,
    ``r = vt^T diag(1, 1, d) u^T`` with ``d = sign det(vt^T u^T)`` (a proper rotation), and
    ``t = mean(y) - r mean(x)``.

    Parameters
    ----------
    gripper, part : (g, n, 3) float
        Labelled contacts of ``g`` grasps (any frames).

    Returns
    -------
    r : (g, 3, 3) float64
    t : (g, 3) float64
    """
    r, _, _, gc, pc = _fit(gripper, part)
    return r, gc[:, 0] - np.einsum("gij,gj->gi", r, pc[:, 0])


def _fit(gripper, part):
    """Kabsch's rotation (:func:`rigid_fits`), the centred contacts and their means."""
    gc, pc = gripper.mean(axis=1, keepdims=True), part.mean(axis=1, keepdims=True)
    a, b = part - pc, gripper - gc
    u, _, vt = np.linalg.svd(np.einsum("gni,gnj->gij", a, b))
    d = np.sign(np.linalg.det(np.einsum("gji,gkj->gik", vt, u)))
    d[d == 0] = 1.0
    fix = np.ones((len(a), 3))
    fix[:, 2] = d
    r = np.einsum("gji,gj,gkj->gik", vt, fix, u)          # vt^T diag(fix) u^T
    return r, a, b, gc, pc


def rigid_fit(gripper, part):
    """:func:`rigid_fits` of one grasp as a 4 x 4 transform (part -> gripper):
    ``gripper, part (n, 3)`` -> ``(4, 4)``."""
    r, t = rigid_fits(np.asarray(gripper, float)[None], np.asarray(part, float)[None])
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r[0], t[0]
    return out


def position_errors(gripper, part):
    """Per grasp and contact, the distance between the gripper's contact and the part's
    after the best rigid motion of the part's contacts onto the gripper's
    (:func:`rigid_fits`, whose arguments these are): ``(g, n)`` float64."""
    r, a, b, _, _ = _fit(gripper, part)
    return np.linalg.norm(np.einsum("gij,gnj->gni", r, a) - b, axis=2)


def position_error(gripper, part):
    """:func:`position_errors` of one grasp: ``gripper, part (n, 3)`` -> ``(n,)``."""
    return position_errors(np.asarray(gripper, float)[None], np.asarray(part, float)[None])[0]


def placed_errors(transform, gripper, part):
    """The distance of each contact of ``part (n, 3)`` moved by ``transform (4, 4)`` (part
    -> gripper) from the gripper's ``(n, 3)``: the position error of that placement, ``(n,)``."""
    t = np.asarray(transform, float)
    return np.linalg.norm(np.asarray(part, float) @ t[:3, :3].T + t[:3, 3] - np.asarray(gripper, float), axis=1)

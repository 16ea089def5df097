"""Triangle-mesh geometry shared by every stage: per-face centroids, normals and areas,
and the vertex pairs of every triangle side.

Meshes are ``vertices : (v, 3) float64`` and ``faces : (f, 3) int64``.
"""
import numpy as np

SIDES = [0, 1, 1, 2, 2, 0]   # corner pairs of sides 0, 1, 2 (side k joins corners k and k+1)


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

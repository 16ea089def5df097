"""Stage 2, boundary: the paper's mesh reduction to a band along the part's boundaries.

Two triangles are neighbours when they share an edge. A triangle with fewer than 3
neighbours is a boundary triangle (layer 1); every triangle reached from one in at most
``m - 1`` further steps is kept with its layer (2..m). That keeps a band along the outer
boundary and along every inner one (holes, a door's window opening).

An edge shared by three or more triangles (a T-junction) counts as interior here.

Forbidden zones (``boundary.forbidden``: boxes or spheres in part coordinates that
clamps may not touch, the paper's optional manual step) remove the band triangles whose
centroid lies inside them, after the layers are found.
"""
import numpy as np
import scipy.sparse as sp

from ..core.errors import InputError
from ..core.geometry import collapsed, edges, face_geometry, slivers


def adjacency(faces):
    """Edge-sharing adjacency of triangles.

    Parameters
    ----------
    faces : (f, 3) int64

    Returns
    -------
    graph : (f, f) scipy.sparse.csr_matrix
        1 where two triangles share an edge.
    neighbours : (f,) int64
        How many of each triangle's three edges it shares with another triangle.
    """
    f = len(faces)
    edge_id, edge_count = edges(faces)
    edge_id = edge_id.reshape(-1)
    owner = np.repeat(np.arange(f), 3)
    neighbours = (edge_count[edge_id] >= 2).reshape(f, 3).sum(axis=1)
    inc = sp.csr_matrix((np.ones(len(edge_id)), (owner, edge_id)), shape=(f, len(edge_count)))
    graph = (inc @ inc.T).tocsr()
    graph.setdiag(0)
    graph.eliminate_zeros()
    graph.data[:] = 1
    return graph, neighbours


def layers(faces, m):
    """Layer of every triangle in the boundary band: 1 boundary, up to ``m``; 0 outside.

    Returns
    -------
    layer : (f,) int8
    """
    graph, neighbours = adjacency(faces)
    layer = np.zeros(len(faces), dtype=np.int8)
    front = neighbours < 3
    layer[front] = 1
    for k in range(2, m + 1):
        if not front.any():
            break
        reached = (graph @ front.astype(np.float64)) > 0
        front = reached & (layer == 0)
        layer[front] = k
    return layer


def forbidden_mask(points, zones):
    """Points inside any zone (``boundary.forbidden``, see docs/config.md for the format).

    Parameters
    ----------
    points : (n, 3) float64
    zones : list of dict
    """
    inside = np.zeros(len(points), dtype=bool)
    for z in zones:
        if "box" in z:
            lo, hi = np.asarray(z["box"], dtype=np.float64)
            inside |= np.all((points >= lo) & (points <= hi), axis=1)
        else:
            c = np.asarray(z["sphere"][:3], dtype=np.float64)
            inside |= np.linalg.norm(points - c, axis=1) <= float(z["sphere"][3])
    return inside


def band(part, m, zones=(), log=None):
    """The boundary band of a part, as columns of the boundary table.

    ``zones`` are the forbidden zones that apply to this part; ``log`` (optional) is told
    how many band triangles they removed.

    The layers are labelled on the mesh as given (zero-area slivers included, so one
    never makes a fake boundary inside the sheet: the paper's adjacency, a sliver has its 3
    neighbours); slivers are then left out of the band, since a clamp cannot sit on a
    triangle with no normal (:func:`pipeline.core.geometry.slivers`).

    Raises
    ------
    InputError
        The mesh has no boundary (a closed surface) or no triangle of non-zero area in it.
    """
    faces = part.faces
    ok = ~collapsed(faces)
    layer = np.zeros(len(faces), dtype=np.int8)
    if ok.any():
        layer[ok] = layers(faces[ok], m)
    centroids, normals, areas = face_geometry(part.vertices, faces)
    keep = (layer > 0) & (areas > 0) & ~slivers(part.vertices, faces)
    if not (layer == 1).any():
        raise InputError(
            f"{part.path}: the mesh is closed (no boundary edge), so it has no boundary band; "
            "a sheet part must be an open surface"
        )
    if zones:
        inside = keep & forbidden_mask(centroids, zones)
        keep &= ~inside
        if log is not None:
            log(f"boundary: part {part.name}: {int(inside.sum())} band triangles inside "
                f"{len(zones)} forbidden zone(s) removed")
    if keep.sum() < 3:
        raise InputError(f"{part.path}: fewer than 3 boundary triangles of non-zero area"
                         + (" outside its forbidden zones" if zones else ""))
    face = np.flatnonzero(keep)
    return {
        "part": [part.name] * len(face),
        "face": face.astype(np.int64),
        "x": centroids[face, 0], "y": centroids[face, 1], "z": centroids[face, 2],
        "nx": normals[face, 0], "ny": normals[face, 1], "nz": normals[face, 2],
        "layer": layer[face],
    }

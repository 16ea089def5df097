"""Sheet surfaces: mesh topology, and the reduction of a closed thin solid to one skin.

Real sheet-metal CAD exports are closed solids: two skins a thickness ``t`` apart plus
narrow rim faces of width ``t`` around every outer and inner edge. SM-COG needs the
sheet as an open surface whose boundary is the sheet's edges, so a closed mesh is:

1. oriented consistently (outward), then ``t = 2 V / A`` (volume, area);
2. refused unless thin: ``t <= mesh.thin_ratio`` times the median extent;
3. split: a triangle is *skin* when the solid's other side lies straight behind it
   (a triangle at depth ``t +- 50 %`` along its inward normal, facing the opposite
   way); rim triangles have nothing there. With B-rep face tags, every CAD face is
   skin or rim as a whole (area-weighted vote);
4. reduced to the **larger skin**: the skin triangles fall into two connected sides
   (they meet only through the rim), and the side with the larger area is kept.

One real skin rather than the mid-surface: contacts then lie on a face of the part
(the verification checks them on it), the clamp jaw touches that skin, and the other
skin is ``t`` (0.8-2 mm) behind it, far inside the 5 % distance tolerance. The larger
skin is the outer one at bends, where a clamp is placed from outside.

Topology conventions for open surfaces (see docs/pipeline.md): an edge used by one triangle is
a boundary edge; an edge used by three or more (a T-junction of a non-manifold mesh)
is interior, since the sheet continues across it; separate components are one rigid
part, each with its own boundaries.
"""
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.spatial import cKDTree

from ..core.errors import InputError
from ..core.geometry import boundary_edges, edges, face_geometry


def boundary_loops(faces):
    """Number of boundary loops: connected chains of boundary edges (an outer edge, a hole).

    Two loops touching at one vertex count as one.
    """
    if len(faces) == 0:
        return 0
    b = boundary_edges(faces)
    if len(b) == 0:
        return 0
    nodes, inv = np.unique(b, return_inverse=True)
    inv = inv.reshape(-1, 2)
    g = sp.csr_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])), shape=(len(nodes), len(nodes)))
    return int(connected_components(g, directed=False)[0])


def topology(faces):
    """Counts a user checks a mesh by: boundary and T-junction edges, loops, components.

    Returns
    -------
    dict
        ``boundary_edges``, ``t_junction_edges``, ``boundary_loops``, ``components``
        (connected through shared edges, T-junctions included).
    """
    if len(faces) == 0:
        return {"boundary_edges": 0, "t_junction_edges": 0, "boundary_loops": 0, "components": 0}
    edge_id, count = edges(faces)
    return {"boundary_edges": int((count == 1).sum()), "t_junction_edges": int((count >= 3).sum()),
            "boundary_loops": boundary_loops(faces),
            "components": int(components(faces, edge_id, np.ones(len(faces), bool))[0])}


def components(faces, edge_id, keep):
    """Connected components of the kept triangles through shared edges."""
    f = len(faces)
    idx = np.flatnonzero(keep)
    owner = np.repeat(idx, 3)
    inc = sp.csr_matrix((np.ones(len(owner)), (owner, edge_id[idx].reshape(-1))),
                        shape=(f, int(edge_id.max()) + 1))
    graph = inc @ inc.T
    n, label = connected_components(graph, directed=False)
    label = np.where(keep, label, -1)
    used = np.unique(label[keep])
    remap = np.full(n, -1)
    remap[used] = np.arange(len(used))
    return len(used), np.where(keep, remap[np.maximum(label, 0)], -1)


def orient(vertices, faces):
    """Faces re-wound so every edge is traversed in opposite directions by its two
    triangles, and each component encloses positive volume (outward normals).

    Only meaningful for a closed manifold mesh (every edge used exactly twice).
    """
    faces = faces.copy()
    edge_id, count = edges(faces)
    if not (count == 2).all():
        return faces
    f = len(faces)
    # the two triangles of every edge, and whether they traverse it the same way
    side = np.repeat(np.arange(f), 3)
    eid = edge_id.reshape(-1)
    start = faces.reshape(-1)
    order = np.argsort(eid, kind="stable")
    a, b = order[0::2], order[1::2]
    same = start[a] == start[b]                 # same start vertex -> same direction
    fa, fb = side[a], side[b]
    graph = sp.csr_matrix((np.ones(len(fa)), (fa, fb)), shape=(f, f))
    graph = graph + graph.T
    relation = sp.csr_matrix((same.astype(np.int8) + 1, (fa, fb)), shape=(f, f))
    relation = relation + relation.T
    # breadth-first trees; a triangle flips when it and its parent run their shared
    # edge the same way, composed along the path to the root by pointer jumping
    parent = np.full(f, -1)
    seen = np.zeros(f, dtype=bool)
    for root in range(f):
        if seen[root]:
            continue
        nodes, pred = breadth_first_order(graph, root, directed=False, return_predecessors=True)
        seen[nodes] = True
        parent[nodes[1:]] = pred[nodes[1:]]
    child = np.flatnonzero(parent >= 0)
    flip = np.zeros(f, dtype=bool)
    flip[child] = np.asarray(relation[child, parent[child]]).ravel() == 2
    acc = flip.copy()
    anc = parent.copy()
    while (anc >= 0).any():
        has = np.flatnonzero(anc >= 0)
        acc[has] ^= acc[anc[has]]
        anc[has] = anc[anc[has]]
    flip = acc
    faces[flip] = faces[flip][:, ::-1]
    # each component: outward (positive enclosed volume)
    n, label = components(faces, edges(faces)[0], np.ones(f, bool))
    vol = _signed_volumes(vertices, faces)
    per = np.bincount(label, weights=vol, minlength=n)
    inward = per[label] < 0
    faces[inward] = faces[inward][:, ::-1]
    return faces


def _signed_volumes(vertices, faces):
    t = vertices[faces]
    return np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0


def thickness(vertices, faces):
    """``2 V / A`` of a closed, outward-oriented mesh."""
    area = face_geometry(vertices, faces)[2].sum()
    return 2.0 * abs(_signed_volumes(vertices, faces).sum()) / area if area > 0 else 0.0


def skin_mask(vertices, faces, t, surface=None):
    """Triangles with the solid's other skin straight behind them (see module doc).

    Parameters
    ----------
    t : float
        Sheet thickness (mm).
    surface : (f,) int64, optional
        B-rep face tag of each triangle: the vote is then per CAD face.

    Returns
    -------
    skin : (f,) bool
    depth : (f,) float64
        Distance to the triangle behind (NaN where none).
    """
    centroids, normals, areas = face_geometry(vertices, faces)
    tree = cKDTree(centroids)
    probe = centroids - t * normals
    k = min(24, len(faces))
    dist, idx = tree.query(probe, k=k)
    if k == 1:
        idx = idx[:, None]
    behind = centroids[idx] - centroids[:, None, :]                  # (f, k, 3)
    depth = -np.einsum("fkj,fj->fk", behind, normals)                # along the inward normal
    lateral = np.linalg.norm(behind + depth[..., None] * normals[:, None, :], axis=2)
    facing = np.einsum("fkj,fj->fk", normals[idx], normals) < -0.7
    # the triangle behind must be about t deep and, sideways, within the triangle size
    size = np.sqrt(np.maximum(areas, 1e-300) * 4 / np.sqrt(3))      # edge of an equal-area triangle
    reach = np.maximum(size, 2 * t)[:, None]
    ok = facing & (np.abs(depth - t) <= 0.5 * t) & (lateral <= reach)
    skin = ok.any(axis=1)
    d = np.where(ok, depth, np.inf).min(axis=1)
    d[~np.isfinite(d)] = np.nan
    if surface is not None and len(surface) == len(faces):
        tags, inv = np.unique(surface, return_inverse=True)
        vote = np.bincount(inv, weights=areas * skin, minlength=len(tags))
        total = np.bincount(inv, weights=areas, minlength=len(tags))
        skin = (vote > 0.5 * total)[inv]
    return skin, d


def reduce_solid(vertices, faces, cfg, where, surface=None):
    """One open skin of a closed thin solid.

    Returns
    -------
    faces : (k, 3) int64
        The kept triangles (the larger skin), outward-oriented, in their original order.
    keep : (k,) int64
        Their indices in ``faces`` as given.
    info : dict
        ``thickness_mm`` (2V/A), ``skin_depth_mm`` (median depth of the skin pairs),
        ``solid_triangles``, ``sheet``.

    Raises
    ------
    InputError
        A closed mesh that is not a thin sheet, or whose two skins cannot be told apart.
    """
    faces = orient(vertices, faces)
    edge_id, count = edges(faces)
    if not (count == 2).all():
        raise InputError(f"{where}: closed mesh is not manifold ({int((count != 2).sum())} edges "
                         "not shared by exactly two triangles); cannot reduce it to a sheet")
    t = thickness(vertices, faces)
    ext = np.sort(np.ptp(vertices, axis=0))
    ratio = float(cfg["mesh"]["thin_ratio"])
    if not t > 0 or t > ratio * ext[1]:
        raise InputError(
            f"{where}: a closed solid {ext[2]:.1f} x {ext[1]:.1f} x {ext[0]:.1f} mm with thickness "
            f"2V/A = {t:.2f} mm is not a thin sheet (limit mesh.thin_ratio = {ratio:g} of its median "
            "extent); give the sheet as an open surface or a thin solid")
    skin, depth = skin_mask(vertices, faces, t, surface)
    n, label = components(faces, edge_id, skin)
    areas = face_geometry(vertices, faces)[2]
    if n < 2:
        raise InputError(f"{where}: thin solid (t = {t:.2f} mm) whose two skins are not separated "
                         "by rim faces; cannot choose one skin")
    comp_area = np.bincount(label[skin], weights=areas[skin], minlength=n)
    best = int(np.argmax(comp_area))
    second = np.sort(comp_area)[-2]
    if second < 0.5 * comp_area[best]:
        raise InputError(f"{where}: thin solid (t = {t:.2f} mm): the skin pairs found cover "
                         f"{comp_area[best]:.0f} and {second:.0f} mm^2; the two skins do not face "
                         "each other, so this is not a sheet")
    keep = np.flatnonzero(label == best)
    return faces[keep], keep, {
        "thickness_mm": float(t),
        "skin_depth_mm": float(np.nanmedian(depth[keep])),
        "solid_triangles": int(len(faces)),
        "sheet": "larger skin of a thin solid",
    }

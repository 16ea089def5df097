"""Sag from a shell model: CalculiX S6 shells on the part in 3D.

The part as it is (walls, flanges and bends included, nothing projected), on its own
triangulation or on a placement's graded remesh of it (:func:`graded_sag`,
:mod:`pipeline.design.remesh`): each triangle is one S6 element (a 6-node shell
triangle, quadratic), its midside nodes at the edge midpoints of that triangulation, so
the deck's corner nodes are its vertices.
Thickness as for every placement (given: :func:`pipeline.design.physics.thickness_mm`), E, nu
and density from ``[physics]``, gravity along the gripper's -z axis (the loads' frame),
each clamp's pad fixed in all six degrees of freedom: every node within
``physics.pad_radius_mm`` of the contact, and the contact triangle's own nodes. Linear by
default; ``physics.nonlinear`` adds NLGEOM (large deflection: membrane stiffening). The
sag is the largest displacement ``|u|`` of any node.

Edge-connected pieces that no pad holds are left out (nothing holds them), and the whole
part's weight is carried by what remains, as in the plate (:class:`pipeline.design.physics.Plate`).
The triangles are oriented consistently first (CalculiX averages the element normals at
each node; two neighbours of opposite orientation cancel there). Not S3: the 3-node
shell is expanded to one layer of wedges and locks in bending (12.4 mm against the beam
formula's 34.4 mm on a cantilever strip).

Units in the deck: mm, N, tonne, s (E in MPa, density in t/mm^3, g = 9806.65 mm/s^2), the
Abaqus-compatible input a user can open in their own FE tool.

    ccx -i <deck>            # the solver (Debian package calculix-ccx)
"""
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..core.geometry import edge_midpoints, edges, face_geometry, side_pairs, subdivide
from . import remesh

CCX = "ccx"
PACKAGE = "calculix-ccx"
G_MM = 9806.65                 # mm/s^2


def solver():
    """The path of ``ccx``, or None when it is not installed."""
    return shutil.which(CCX)


class SolverError(RuntimeError):
    """ccx failed, timed out or wrote no displacements (the message says which)."""


def oriented(faces):
    """``faces (f, 3)`` with each edge-connected piece wound one way: a triangle is flipped
    where its neighbour across an edge of two triangles runs that edge the same way
    (breadth first from each piece's first triangle; on a piece that cannot be oriented, a
    Moebius strip, the tree's edges decide). Edges of three or more triangles do not
    propagate."""
    from scipy.sparse.csgraph import breadth_first_order

    f = len(faces)
    if f == 0:
        return faces
    edge_id, count = edges(faces)
    sides = side_pairs(faces).reshape(-1, 2)
    eid = edge_id.reshape(-1)
    inner = np.flatnonzero(count[eid] == 2)
    inner = inner[np.argsort(eid[inner], kind="stable")]
    a, b = inner[0::2], inner[1::2]                   # the two sides of each two-triangle edge
    same = (sides[a, 0] == sides[b, 0]).astype(np.int8)   # run the edge the same way: one flips
    ta, tb = a // 3, b // 3
    lo, hi = np.minimum(ta, tb), np.maximum(ta, tb)
    pair, first = np.unique(lo * f + hi, return_index=True)     # one edge per pair of triangles
    keys = np.concatenate([pair, hi[first] * f + lo[first]])
    flips = np.concatenate([same[first], same[first]])
    by_key = np.argsort(keys)
    keys, flips = keys[by_key], flips[by_key]
    graph = sp.csr_matrix((np.ones(len(first)), (lo[first], hi[first])), shape=(f, f))
    _, piece = connected_components(graph, directed=False)
    starts = np.unique(piece, return_index=True)[1]
    flip = [0] * f
    for start in starts.tolist():
        order, pred = breadth_first_order(graph, start, directed=False, return_predecessors=True)
        if len(order) < 2:
            continue
        child = order[1:]
        across = flips[np.searchsorted(keys, pred[child] * f + child)].tolist()
        for t, p, x in zip(child.tolist(), pred[child].tolist(), across):
            flip[t] = flip[p] ^ x
    flip = np.array(flip, dtype=bool)
    out = faces.copy()
    out[flip] = out[flip][:, ::-1]
    return out


class Shell:
    """A part as S6 shells of ``thickness`` (mm) under its own weight, ready to be held at
    pads.

    ``nodes (m, 3) float`` (part coordinates: the part's used vertices, then one midside
    node per edge), ``elements (k, 6) int`` (0-based node ids, corners then the midsides of
    sides 1-2, 2-3, 3-1), ``element_of (f,) int``: the element of each part face (-1 for a
    zero-area triangle, left out). With ``physics.shell_refine = r`` the triangulation is
    first split into four r times (:func:`pipeline.core.geometry.subdivide`), and a part
    face's element is its middle descendant, which holds its centroid. ``mesh`` (``vertices
    (v, 3), faces (f, 3)``, a graded remesh of the part: :mod:`pipeline.design.remesh`)
    replaces the part's triangulation; faces are then that mesh's.
    """

    def __init__(self, part, cfg, thickness, mesh=None):
        ph = cfg["physics"]
        self.part_name = part.name
        self.thickness = float(thickness)
        self.youngs_mpa = float(ph["youngs_modulus_gpa"]) * 1e3
        self.poisson = float(ph["poisson"])
        self.density = float(ph["density_kg_m3"]) * 1e-12          # t/mm^3
        self.pad_radius = float(ph["pad_radius_mm"])
        self.nonlinear = bool(ph["nonlinear"])
        self.timeout = float(ph["solver_timeout_s"])
        self.refine = int(ph["shell_refine"])
        vertices, faces = (part.vertices, part.faces) if mesh is None else mesh
        self.mesh_words = "the part's triangulation" if mesh is None else "a graded remesh of the part (gmsh)"
        middle = np.arange(len(faces))
        for _ in range(self.refine):          # a contact's triangle becomes its middle child
            vertices, faces = subdivide(vertices, faces)
            middle = 4 * middle + 3
        _, _, areas = face_geometry(vertices, faces)
        keep = areas > 0
        self.total_area = float(areas.sum())
        element = np.full(len(faces), -1)
        element[keep] = np.arange(int(keep.sum()))
        self.element_of = element[middle]
        used, inv = np.unique(faces[keep], return_inverse=True)
        corners = inv.reshape(-1, 3)
        corners = oriented(corners)
        v = vertices[used]
        midpoints, edge_id = edge_midpoints(v, corners)
        n_edges = len(midpoints)
        self.nodes = np.vstack([v, midpoints])
        self.elements = np.hstack([corners, len(v) + edge_id])
        self.element_area = areas[keep]
        # pieces through shared edges (a shared vertex alone is a hinge: two pieces)
        k = len(corners)
        tri = np.repeat(np.arange(k), 3)
        side = sp.csr_matrix((np.ones(3 * k), (tri, edge_id.reshape(-1))), shape=(k, max(n_edges, 1)))
        self.piece = connected_components(side @ side.T, directed=False)[1]

    def pad_nodes(self, point, face=None):
        """Nodes a pad at ``point`` (part coordinates) on face ``face`` of the shell's
        triangulation fixes (None: the element nearest ``point``)."""
        d = np.linalg.norm(self.nodes - point, axis=1)
        fixed = set(np.flatnonzero(d <= self.pad_radius).tolist())
        if face is None:
            centres = self.nodes[self.elements[:, :3]].mean(axis=1)
            fixed.update(self.elements[int(np.argmin(np.linalg.norm(centres - point, axis=1)))].tolist())
        elif self.element_of[face] >= 0:
            fixed.update(self.elements[self.element_of[face]].tolist())
        if len(fixed) < 3:
            fixed.update(np.argsort(d)[:3].tolist())
        return np.array(sorted(fixed))

    def deck(self, fixed, gravity, pinned=(), load_factor=1.0, title=""):
        """The CalculiX input deck (text) and what it models.

        Parameters
        ----------
        fixed : (p,) int
            Nodes held in all six degrees of freedom.
        gravity : (3,) float
            Direction of gravity (part coordinates; normalised here).
        pinned : (r,) int
            Nodes held in displacement only (a simple support; for the checks).
        load_factor : float
            Gravity times this (for the checks).

        Returns
        -------
        text : str
        model : dict
            ``nodes (m',) int``: the deck's nodes (ids into :attr:`nodes`; node ``i`` of the
            deck is ``nodes[i - 1]``), ``held_area_fraction``.
        """
        held_nodes = np.zeros(len(self.nodes), dtype=bool)
        held_nodes[np.asarray(fixed, int)] = True
        held_nodes[np.asarray(pinned, int)] = True
        touched = np.unique(self.piece[held_nodes[self.elements].any(axis=1)])
        keep = np.isin(self.piece, touched)
        held_area = float(self.element_area[keep].sum())
        used = np.unique(self.elements[keep])
        number = np.zeros(len(self.nodes), dtype=np.int64)
        number[used] = np.arange(1, len(used) + 1)
        g = np.asarray(gravity, float)
        g = (g / np.linalg.norm(g)).tolist()
        scale = self.total_area / held_area if held_area > 0 else 1.0
        fixed_n = number[np.intersect1d(np.asarray(fixed, int), used)]
        pinned_n = number[np.setdiff1d(np.intersect1d(np.asarray(pinned, int), used), np.asarray(fixed, int))]
        lines = ["*HEADING", title or f"smcog sag of {self.part_name}",
                 f"** units: mm, N, tonne, s; S6 shells on {self.mesh_words}",
                 "*NODE, NSET=NALL"]
        lines += [f"{i + 1}, {x:.12g}, {y:.12g}, {z:.12g}" for i, (x, y, z) in enumerate(self.nodes[used].tolist())]
        lines.append("*ELEMENT, TYPE=S6, ELSET=EALL")
        el = number[self.elements[keep]]
        lines += [f"{i + 1}, " + ", ".join(map(str, row)) for i, row in enumerate(el.tolist())]
        for name, ids in (("PADS", fixed_n), ("PINS", pinned_n)):
            if len(ids):
                lines.append(f"*NSET, NSET={name}")
                lines += [", ".join(map(str, ids[i:i + 16].tolist())) for i in range(0, len(ids), 16)]
        lines.append("*BOUNDARY")
        if len(fixed_n):
            lines.append("PADS, 1, 6")
        if len(pinned_n):
            lines.append("PINS, 1, 3")
        lines += ["*MATERIAL, NAME=SHEET", "*ELASTIC", f"{self.youngs_mpa:.12g}, {self.poisson:.12g}",
                  "*DENSITY", f"{self.density * scale:.12g}",
                  "*SHELL SECTION, ELSET=EALL, MATERIAL=SHEET", f"{self.thickness:.12g}",
                  "*STEP, NLGEOM" if self.nonlinear else "*STEP", "*STATIC"]
        if self.nonlinear:
            lines.append("1.0, 1.0")
        lines += ["*DLOAD", f"EALL, GRAV, {G_MM * load_factor:.12g}, {g[0]:.12g}, {g[1]:.12g}, {g[2]:.12g}",
                  "*NODE PRINT, NSET=NALL", "U", "*END STEP", ""]
        return "\n".join(lines), {"nodes": used, "held_area_fraction": held_area / self.total_area}

    def solve(self, text, model, workdir=None, timeout=None):
        """Run ccx on a deck from :meth:`deck` in a temporary folder under ``workdir``.

        Returns
        -------
        u : (m, 3) float64
            The displacement of every node (zero at nodes the deck left out).
        """
        u = np.zeros((len(self.nodes), 3))
        timeout = self.timeout if timeout is None else timeout
        exe = solver()
        if exe is None:
            raise SolverError(f"ccx is not installed (Debian package {PACKAGE})")
        if workdir is not None:
            Path(workdir).mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix="ccx-", dir=workdir) as tmp:
            Path(tmp, "sag.inp").write_text(text)
            env = dict(os.environ, OMP_NUM_THREADS="1", CCX_NPROC_EQUATION_SOLVER="1")
            try:
                run = subprocess.run([exe, "-i", "sag"], cwd=tmp, env=env, capture_output=True, text=True,
                                     timeout=timeout)
            except subprocess.TimeoutExpired:
                raise SolverError(f"ccx passed its time limit of {timeout:g} s (physics.solver_timeout_s)") from None
            dat = Path(tmp, "sag.dat")
            errors = [ln.strip() for ln in (run.stdout + run.stderr).splitlines() if "ERROR" in ln]
            if errors or run.returncode != 0 or not dat.exists():
                why = errors[0] if errors else f"exit status {run.returncode}"
                raise SolverError(f"ccx failed: {why}")
            values = last_displacements(dat.read_text())
        if values is None or len(values) != len(model["nodes"]):
            raise SolverError("ccx wrote no displacement for every node (the solve did not converge)")
        u[model["nodes"][values[:, 0].astype(np.int64) - 1]] = values[:, 1:]
        return u

    def sag(self, points, faces, gravity, workdir=None, timeout=None):
        """The largest displacement under the part's weight held at pads around ``points
        (n, 3)`` (part coordinates) on ``faces (n,)`` of the shell's triangulation (None:
        the nearest), gravity along ``gravity (3,)``; ``timeout`` overrides
        ``physics.solver_timeout_s``.

        Returns
        -------
        dict
            ``sag_mm``, ``sag_at`` (3,) where it is (part coordinates), ``displacement``
            (m, 3) at ``nodes`` (:attr:`nodes`), ``held_area_fraction``, ``deck`` (the input
            text), ``mesh`` (what the shell's triangulation is, in words).
        """
        faces = [None] * len(points) if faces is None else faces
        fixed = np.unique(np.concatenate([self.pad_nodes(p, f) for p, f in zip(points, faces)]))
        text, model = self.deck(fixed, gravity)
        u = self.solve(text, model, workdir, timeout)
        size = np.linalg.norm(u, axis=1)
        k = int(np.argmax(size))
        return {"sag_mm": float(size[k]), "sag_at": self.nodes[k].tolist(), "displacement": u, "nodes": self.nodes,
                "held_area_fraction": model["held_area_fraction"], "deck": text,
                "mesh": f"the part's triangulation ({len(self.elements)} elements)"}


def graded_sag(part, cfg, thickness, points, faces, gravity, workdir=None, own=None, not_graded=None, workers=None):
    """:meth:`Shell.sag` of one placement on its graded mesh (:mod:`pipeline.design.remesh`,
    meshed by one of ``workers`` when given), ``points (n, 3)`` on part ``faces (n,)``.

    The graded mesh only coarsens. The sag is the part's own triangulation's (``own``, its
    :class:`Shell`, built here when None) where the part's triangulation is not
    :data:`pipeline.design.remesh.COARSEN` times the fewest triangles a graded mesh holds,
    where the remesh would hold more triangles than the part's own triangulation, where
    gmsh cannot remesh the part, or where ``not_graded`` (why the remesh did not serve at an
    earlier placement of the part) is given; the result's ``not_graded`` then says why
    (None: graded), and so does ``mesh``.
    """
    own = own or Shell(part, cfg, thickness)
    why, count = not_graded, int((own.element_of >= 0).sum())
    if why is None:
        fewest = remesh.fewest_triangles(part.vertices, part.faces, points, cfg)
        if count < remesh.COARSEN * fewest:
            why = f"it is not finer than needed (a graded mesh holds {fewest:.0f} triangles or more)"
    if why is None:
        try:
            v, f, info = remesh.graded(part.vertices, part.faces, points, cfg, workdir, workers=workers)
        except remesh.RemeshError as e:
            why = str(e)
        else:
            if len(f) >= count:
                why = f"the graded remesh held more ({len(f)} triangles)"
    if why is not None:
        r = own.sag(points, faces, gravity, workdir)
        earlier = " (at an earlier placement)" if not_graded is not None else ""
        r.update(mesh=f"{r['mesh']}, not graded: {why}{earlier}", not_graded=why)
        return r
    r = Shell(part, cfg, thickness, mesh=(v, f)).sag(points, None, gravity, workdir)
    r.update(mesh=f"a graded remesh ({len(f)} triangles of {info['h_pad_mm']:.3g} mm at the pads to "
                  f"{info['h_mm']:.3g} mm, physics.shell_element_mm)", not_graded=None)
    return r


def last_displacements(text):
    """The last displacement block of a ccx ``.dat`` file: ``(m, 4)`` rows of node, ux,
    uy, uz, or None."""
    blocks = text.split(" displacements (vx,vy,vz)")
    if len(blocks) < 2:
        return None
    body = blocks[-1].split("\n", 1)[1] if "\n" in blocks[-1] else ""
    rows = [ln.split() for ln in body.splitlines() if ln.strip()]
    rows = [r for r in rows if len(r) == 4]
    if not rows:
        return None
    return np.array(rows, dtype=float)

"""Physics of a grasp on one part: wrench-space epsilon, clamp loads, sag under gravity,
and position error.

Each function takes one placement: the part (``pipeline.mesh.parts.Part``, mm) and its
labelled contacts ``points, normals : (n, 3) float`` in part coordinates.

* **epsilon** (Ferrari-Canny, L1): each clamp is two opposed frictional point contacts
  at ``p`` with inward normals ``+n`` and ``-n``; each friction cone is linearised with
  ``s = physics.cone_edges`` edges ``f_k = n + mu (cos(2 pi k / s) t1 + sin(2 pi k / s) t2)``
  (the unit normal component kept, not normalised), ``mu = matches.friction``, ``t1`` the
  direction from ``p`` to the part's area centroid ``c`` in the tangent plane (so that a
  rigid motion of the part moves the cones with it) and ``t2 = n x t1``. The primitive
  wrenches are ``(f, (p - c) x f / L)`` with ``L`` the largest distance from ``c`` to a
  vertex; epsilon is the distance from the origin to the nearest facet of their convex
  hull (Qhull), 0 with a reason when they do not span R^6 or the origin is not strictly
  inside.
* **clamp loads**: the part's weight (area x thickness x density) and an acceleration of
  ``physics.acceleration_g`` along each of the six axis directions of the gripper frame
  (gravity along its z axis, normal to the reference contacts' plane) are held by clamp
  forces inside their bilateral linearised cones, ``f_i = sum_k a_ik e_ik``, ``a >= 0``,
  with the force and moment balance about ``c``. A clamp's load is the normal force its
  two jaws press with, ``sum_k a_ik`` (its reaction force is at most ``sqrt(1 + mu^2)``
  times that); the linear program (HiGHS) minimises the largest load, and the worst of
  the six directions is reported. ``safety_factor = physics.clamp_force_n / max load``.
* **sag**: the largest displacement under the part's own weight, each clamp holding a pad
  of ``physics.pad_radius_mm`` fixed in displacement and rotation. ``physics.sag_model``:
  ``shell`` (the default) solves CalculiX S6 shells on the part as it is, in 3D, gravity
  along the gripper's -z axis (:mod:`pipeline.design.shell`); ``plate`` is a Kirchhoff
  plate, Morley elements (scikit-fem), on the part's own triangulation projected onto its
  best-fit plane (:class:`Plate`, with its limits on sheets that are not flat), and the
  fallback without ``ccx``.
* **position error**: per clamp, the distance between the gripper's contact and the
  part's as the placement puts it (its transform: the best rigid fit of all n contacts,
  :func:`pipeline.design.gripper.fit`; :func:`pipeline.core.geometry.placed_errors`).
"""
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from ..core import child
from ..core.geometry import face_geometry, placed_errors
from . import remesh, shell

G = 9.80665                 # m/s^2
RANK_TOL = 1e-9             # relative singular value below which wrenches do not span a direction
INSIDE_TOL = 1e-12          # the origin is strictly inside when every facet is farther than this
FLAT_RISE = 2.0             # a sheet whose out-of-plane rise is at most this x its thickness is flat
WALL_COS = 0.5              # triangles steeper than 60 deg to the best-fit plane are walls


# --- the part ----------------------------------------------------------------------------

def thickness_mm(part, cfg):
    """The sheet thickness: measured (2V/A) for a thin solid, ``physics.thickness_mm`` for an
    open surface."""
    t = float(part.thickness_mm)
    return t if math.isfinite(t) and t > 0 else float(cfg["physics"]["thickness_mm"])


def mass_properties(part, cfg):
    """Area (mm^2), area centroid ``c`` (3,), the largest distance ``L`` from it to a vertex
    (mm), thickness (mm) and mass (kg) of a part's sheet."""
    centroids, _, areas = face_geometry(part.vertices, part.faces)
    area = float(areas.sum())
    c = (centroids * areas[:, None]).sum(axis=0) / area
    t = thickness_mm(part, cfg)
    mass = area * t * 1e-9 * float(cfg["physics"]["density_kg_m3"])
    return {"area_mm2": area, "centroid": c, "radius_mm": float(np.linalg.norm(part.vertices - c, axis=1).max()),
            "thickness_mm": t, "mass_kg": mass}


# --- epsilon -------------------------------------------------------------------------------

def _tangents(p, n, c):
    """Unit tangents ``t1, t2`` at contacts ``p`` with unit normals ``n`` (each (n, 3)):
    ``t1`` toward ``c`` in the tangent plane (another fixed direction when ``c - p`` is
    normal to the sheet), ``t2 = n x t1``."""
    d = c[None, :] - p
    t1 = d - np.einsum("ij,ij->i", d, n)[:, None] * n
    for i in np.flatnonzero(np.linalg.norm(t1, axis=1) <= 1e-9 * np.linalg.norm(d, axis=1)):
        e = np.eye(3)[np.argmin(np.abs(n[i]))]
        t1[i] = e - np.dot(e, n[i]) * n[i]
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(n, t1)


def cone_edges(points, normals, centroid, mu, s):
    """The linearised bilateral friction cones of n clamps.

    Returns
    -------
    (n, 2 s, 3) float64
        Per clamp the ``s`` edges of the cone about ``+n`` and the ``s`` about ``-n``.
    """
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    t1, t2 = _tangents(points, n, centroid)
    a = 2 * np.pi * np.arange(s) / s
    ring = mu * (np.cos(a)[None, :, None] * t1[:, None, :] + np.sin(a)[None, :, None] * t2[:, None, :])
    return np.concatenate([n[:, None, :] + ring, -n[:, None, :] + ring], axis=1)


def primitive_wrenches(points, normals, centroid, radius, mu, s):
    """``(f, (p - c) x f / L)`` for every cone edge ``f`` of every clamp.

    Returns
    -------
    (2 n s, 6) float64
    """
    f = cone_edges(points, normals, centroid, mu, s)
    tau = np.cross((points - centroid)[:, None, :], f) / radius
    return np.concatenate([f, tau], axis=2).reshape(-1, 6)


def epsilon(points, normals, centroid, radius, mu, s):
    """Ferrari-Canny epsilon (L1) of a grasp; see the module docstring.

    Returns
    -------
    eps : float
    reason : str or None
        Why epsilon is 0, or None.
    """
    w = primitive_wrenches(points, normals, centroid, radius, mu, s)
    sv = np.linalg.svd(w, compute_uv=False)
    if len(sv) < 6 or sv[5] <= RANK_TOL * sv[0]:
        return 0.0, "the contact wrenches do not span R^6 (the grasp cannot resist every load)"
    try:
        hull = ConvexHull(w)
    except QhullError as e:
        return 0.0, f"Qhull failed on the contact wrenches: {str(e).splitlines()[0]}"
    dist = -hull.equations[:, -1]          # unit outward normals: n.x + b <= 0 inside
    eps = float(dist.min())
    if eps <= INSIDE_TOL:
        return 0.0, "the origin is not strictly inside the contact wrenches' hull"
    return eps, None


# --- clamp loads ---------------------------------------------------------------------------

def clamp_loads(points, normals, centroid, mass_kg, axes, mu, s, accel_g):
    """The clamp loads that hold the part against its weight plus ``accel_g`` in the worst
    of the six axis directions (module docstring).

    Parameters
    ----------
    axes : (3, 3) float
        Rows: the gripper frame's x, y, z axes in part coordinates (gravity along z).

    Returns
    -------
    loads : (n,) float64
        Newtons per clamp, in the worst direction; inf when the clamps cannot hold it.
    direction : str
        The worst direction, ``+x`` .. ``-z`` (the acceleration's, gripper frame).
    """
    e = cone_edges(points, normals, centroid, mu, s)            # (n, 2s, 3)
    n, m = e.shape[0], e.shape[1]
    arm = points - centroid
    tau = np.cross(arm[:, None, :], e)
    a_eq = np.zeros((6, n * m + 1))
    a_eq[:3, :-1] = e.reshape(-1, 3).T
    a_eq[3:, :-1] = tau.reshape(-1, 3).T / 1000.0               # N m: balanced with the forces
    a_ub = np.zeros((n, n * m + 1))
    for i in range(n):
        a_ub[i, i * m:(i + 1) * m] = 1.0
    a_ub[:, -1] = -1.0
    c = np.zeros(n * m + 1)
    c[-1] = 1.0
    weight = mass_kg * G
    worst = (-1.0, None, None)
    for k, name in enumerate(("+x", "-x", "+y", "-y", "+z", "-z")):
        accel = axes[k // 2] * (1.0 if k % 2 == 0 else -1.0)
        force = weight * (axes[2] + accel_g * accel)         # what the clamps must supply
        res = linprog(c, A_ub=a_ub, b_ub=np.zeros(n), A_eq=a_eq, b_eq=np.r_[force, np.zeros(3)],
                      bounds=[(0, None)] * (n * m + 1), method="highs")
        if res.status == 2:                                     # infeasible: not held
            return np.full(n, np.inf), name
        if res.status != 0:
            raise RuntimeError(f"clamp loads: HiGHS stopped: {res.message}")
        loads = res.x[:-1].reshape(n, m).sum(axis=1)
        if loads.max() > worst[0]:
            worst = (loads.max(), loads, name)
    return worst[1], worst[2]


# --- sag ------------------------------------------------------------------------------------

def best_fit_plane(part):
    """Area-weighted best-fit plane of a part: origin (3,), in-plane axes (2, 3), normal (3,)."""
    centroids, _, areas = face_geometry(part.vertices, part.faces)
    o = (centroids * areas[:, None]).sum(axis=0) / areas.sum()
    d = (centroids - o) * np.sqrt(areas)[:, None]
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    return o, vt[:2], vt[2]


class Plate:
    """A part as a Kirchhoff plate under its own weight, ready to be held at pads.

    The model: the part's triangles are projected onto its best-fit plane; triangles
    steeper than 60 deg to it (walls, flanges) cannot be projected and are left out, and
    so are components (through shared edges) that no pad holds. The whole part's weight is
    spread uniformly over what remains (its area weight scaled by the whole area over the
    held one). Morley elements on that triangulation, ``D = E t^3 / (12 (1 - nu^2))``,
    gravity normal to the plane. A pad fixes the deflection at every vertex within
    ``physics.pad_radius_mm`` of the contact (and at the contact triangle's corners) and
    the rotation at every edge between two such vertices.

    On a flat sheet (out-of-plane rise at most ``FLAT_RISE`` x the thickness) this is the
    plate. On a sheet that is not flat it is an estimate that errs high but is not a proven
    bound: the curvature's membrane stiffness and the left-out walls both stiffen the real
    part. Linear plate theory itself errs high once the sag exceeds the thickness
    (membrane action stiffens a sheet in large deflection).
    """

    def __init__(self, part, cfg):
        from skfem import Basis, BilinearForm, ElementTriMorley, LinearForm, MeshTri, asm
        from skfem.helpers import dd, ddot, eye, trace

        ph = cfg["physics"]
        self.thickness = t = thickness_mm(part, cfg)
        o, axes, normal = best_fit_plane(part)
        self.normal = normal
        self.rise_mm = float(np.ptp((part.vertices - o) @ normal))
        self.flat = self.rise_mm <= FLAT_RISE * t
        _, normals, areas = face_geometry(part.vertices, part.faces)
        keep = (np.abs(normals @ normal) >= WALL_COS) & (areas > 0)
        self.total_area = float(areas.sum())
        self.face_row = np.full(len(part.faces), -1)
        self.face_row[keep] = np.arange(int(keep.sum()))
        used, inv = np.unique(part.faces[keep], return_inverse=True)
        self.points = part.vertices[used]                   # mesh vertex -> part coordinates
        self.mesh = MeshTri(np.ascontiguousarray(((self.points - o) @ axes.T).T),
                            np.ascontiguousarray(inv.reshape(-1, 3).T))
        self.basis = Basis(self.mesh, ElementTriMorley(), intorder=2)   # exact for P2: dd(u) is constant
        e_mpa = float(ph["youngs_modulus_gpa"]) * 1e3
        nu = float(ph["poisson"])
        self.rigidity = e_mpa * t ** 3 / (12.0 * (1.0 - nu ** 2))   # D, N mm

        @BilinearForm
        def bending(u, v, w):
            def c(tt):
                return e_mpa / (1 + nu) * (tt + nu / (1 - nu) * eye(trace(tt), 2))
            return t ** 3 / 12.0 * ddot(c(dd(u)), dd(v))

        @LinearForm
        def unit(v, w):
            return v

        self.stiffness = asm(bending, self.basis)
        self.unit_load = asm(unit, self.basis)
        self.pressure = float(ph["density_kg_m3"]) * 1e-9 * G * t      # N/mm^2 of sheet
        self.pad_radius = float(ph["pad_radius_mm"])
        # components of triangles through shared edges (two pieces that touch at a vertex
        # only are two components: a plate cannot carry a moment through a point)
        m = self.mesh
        inner = m.f2t[1] >= 0
        nt = m.t.shape[1]
        g = sp.csr_matrix((np.ones(int(inner.sum())), (m.f2t[0, inner], m.f2t[1, inner])), shape=(nt, nt))
        self.tri_component = connected_components(g, directed=False)[1]
        a, b, c = m.p[:, m.t[0]], m.p[:, m.t[1]], m.p[:, m.t[2]]
        self.tri_area = 0.5 * np.abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    @property
    def model(self):
        return ("Kirchhoff plate (Morley), flat sheet" if self.flat else
                "Kirchhoff plate (Morley) on the sheet projected onto its best-fit plane: the sheet is not flat "
                f"(rise {self.rise_mm:.1f} mm = {self.rise_mm / self.thickness:.0f} x its thickness), "
                "an estimate that errs high, not a proven bound")

    def deflection(self, vertex_fixed, facet_fixed, pressure):
        """Deflection ``w`` (mm) at the mesh vertices under a uniform ``pressure`` (N/mm^2)
        with ``w = 0`` at ``vertex_fixed`` and ``dw/dn = 0`` at ``facet_fixed`` (masks)."""
        from skfem import condense, solve

        dofs = np.concatenate([self.basis.nodal_dofs[0][vertex_fixed], self.basis.facet_dofs[0][facet_fixed]])
        w = solve(*condense(self.stiffness, self.unit_load * pressure, D=dofs))
        return w[self.basis.nodal_dofs[0]]

    def _pad_vertices(self, point, face):
        """Mesh vertices a pad at ``point`` (part coordinates) on part face ``face`` fixes."""
        d = np.linalg.norm(self.points - point, axis=1)
        fixed = set(np.flatnonzero(d <= self.pad_radius).tolist())
        if self.face_row[face] >= 0:
            fixed.update(self.mesh.t[:, self.face_row[face]].tolist())
        if len(fixed) < 3:                          # a contact on a wall, or a coarse mesh
            fixed.update(np.argsort(d)[:3].tolist())
        return np.array(sorted(fixed))

    def _vertices_of(self, triangles):
        """Mask of the mesh vertices of the triangles in mask ``triangles``."""
        out = np.zeros(self.mesh.p.shape[1], dtype=bool)
        out[self.mesh.t[:, triangles].reshape(-1)] = True
        return out

    def _holds(self, fixed):
        """Whether fixed vertices ``fixed`` (of one component) hold it: three or more, not on
        one line (a plate fixed along a line only, or at a point, turns about it)."""
        if len(fixed) < 3:
            return False
        xy = self.mesh.p[:, fixed].T
        sv = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)
        return bool(sv[1] > 1e-3 * max(sv[0], 1e-12))

    def sag(self, points, faces):
        """Deflection under the part's weight held at pads around ``points (n, 3)`` (part
        coordinates) on part ``faces (n,)``.

        Returns
        -------
        dict
            ``sag_mm`` (the largest |w|), ``sag_at`` (3,) where it is (part coordinates),
            ``deflection`` (mesh vertices,) w in mm, ``model``, ``held_area_fraction``.
        """
        m = self.mesh
        fixed = np.unique(np.concatenate([self._pad_vertices(p, f) for p, f in zip(points, faces)]))
        pad = np.zeros(m.p.shape[1], dtype=bool)
        pad[fixed] = True
        comp = self.tri_component
        # a component is held when its pads fix three or more of its vertices off one line
        touched = np.unique(comp[pad[m.t].any(axis=0)])
        held_comp = [c for c in touched if self._holds(np.flatnonzero(pad & self._vertices_of(comp == c)))]
        held_tri = np.isin(comp, held_comp)
        in_held = self._vertices_of(held_tri)
        # the pieces no pad holds are left out: every degree of freedom not shared with a held piece fixed
        vertex_fixed = pad | ~in_held
        facet_held = held_tri[m.f2t[0]] | ((m.f2t[1] >= 0) & held_tri[np.maximum(m.f2t[1], 0)])
        facet_fixed = (pad[m.facets[0]] & pad[m.facets[1]]) | ~facet_held
        held_area = float(self.tri_area[held_tri].sum())
        if held_area == 0:
            return {"sag_mm": None, "sag_at": None, "deflection": np.zeros(m.p.shape[1]),
                    "model": self.model + "; no piece of the plate is held at three points off one line, "
                                          "so there is no plate value", "held_area_fraction": 0.0}
        w = self.deflection(vertex_fixed, facet_fixed, self.pressure * self.total_area / held_area)
        k = int(np.argmax(np.abs(w)))
        model = self.model
        if held_area < 0.5 * self.total_area:
            model += (f"; the plate holds only {100 * held_area / self.total_area:.0f} % of the part's area (the "
                      "rest is walls or pieces no pad holds), so the value describes that piece only")
        return {"sag_mm": float(abs(w[k])), "sag_at": self.points[k].tolist(), "deflection": w,
                "model": model, "held_area_fraction": held_area / self.total_area}


# --- one placement ---------------------------------------------------------------------------

RANK_SIGN = {"epsilon": 1.0, "sag": -1.0, "load": 1.0}    # larger is better after the sign
RANK_NEEDS = {"epsilon": ("epsilon",), "sag": ("sag",), "load": ("load",), "targets": ("epsilon", "load", "sag")}


def placement_key(name, faces, transform):
    """The key of one placement's physics: the part, its labelled faces and the transform
    (part -> gripper; the loads and the sag follow the gripper's z)."""
    return name, tuple(int(f) for f in faces), np.asarray(transform, np.float64).tobytes()


class Evaluator:
    """The physics of placements, with each part's mass properties, plate and shell built
    once.

    ``evaluate(part, points, normals, faces, transform, gripper)`` gives one placement's
    values (the part's labelled contacts in part coordinates, ``transform`` part ->
    gripper, ``gripper`` the gripper's contacts); :meth:`evaluate_many` gives several, the
    shell solves in parallel, ``workers`` ccx processes at a time. ``only`` (a tuple of ``epsilon``,
    ``load``, ``sag``: what a rank compares, :data:`RANK_NEEDS`) computes those values alone. ``seconds`` is the time spent
    in it, ``placements`` the number computed (a placement met again is not recomputed),
    ``deflections[key]`` the sag field (``points (m, 3)``, ``w (m,)`` and
    ``u (m, 3)``; ``key`` is :func:`placement_key`), ``decks[key]`` the CalculiX input of each shell solve (with
    ``keep_decks``), ``notes`` what the run should warn about once. The solver runs in
    temporary folders under ``workdir`` (the system's when None).
    """

    def __init__(self, cfg, only=None, workdir=None, keep_decks=False, workers=None):
        self.cfg, self.only, self.workdir, self.keep_decks = cfg, only, workdir, keep_decks
        self.workers = workers or max(1, min(os.cpu_count() or 1, 8))
        self.props, self.plates, self.shells, self.seconds, self.placements = {}, {}, {}, 0.0, 0
        self._memo, self.deflections, self.decks, self.notes = {}, {}, {}, []
        self.not_graded = {}                 # part name -> why its graded shell mesh did not serve
        self.sag_model = cfg["physics"]["sag_model"]
        if self.sag_model == "shell" and shell.solver() is None and self._wants("sag"):
            self.sag_model = "plate"
            self.notes.append(f"ccx is not installed (Debian package {shell.PACKAGE}): the sag is the plate's "
                              "(physics.sag_model = \"shell\" needs CalculiX; `make run` and `make test` "
                              "install it where apt-get can)")

    def plate(self, part):
        if part.name not in self.plates:
            self.plates[part.name] = Plate(part, self.cfg)
        return self.plates[part.name]

    def shell(self, part):
        if part.name not in self.shells:
            self.shells[part.name] = shell.Shell(part, self.cfg, thickness_mm(part, self.cfg))
        return self.shells[part.name]

    def _wants(self, what):
        return self.only is None or what in self.only

    def evaluate(self, part, points, normals, faces, transform, gripper):
        """Epsilon, clamp loads and safety factor, sag, and position error of one placement
        (a JSON-ready dict)."""
        return self.evaluate_many([(part, points, normals, faces, transform, gripper)])[0]

    def evaluate_many(self, jobs):
        """:meth:`evaluate` of each ``(part, points, normals, faces, transform, gripper)``
        of ``jobs``, in order; the shell solves of new placements run in parallel."""
        t0 = time.perf_counter()
        keys, todo = [], {}
        for part, points, normals, faces, transform, gripper in jobs:
            key = placement_key(part.name, faces, transform)
            keys.append(key)
            if key not in self._memo and key not in todo:
                todo[key] = (part, np.asarray(points, float), np.asarray(normals, float), faces, transform)
        for key, (part, points, normals, faces, transform) in todo.items():
            self._memo[key] = self._physics(part, points, normals, faces, transform)
        if self._wants("sag"):
            for key, r in self._sags(todo).items():
                self._memo[key].update(r)
        self.placements += len(todo)
        outs = []
        for key, (part, points, normals, faces, transform, gripper) in zip(keys, jobs):
            out = dict(self._memo[key])
            out["position_error_mm"] = placed_errors(transform, gripper, points).tolist()
            outs.append(out)
        self.seconds += time.perf_counter() - t0
        return outs

    def _physics(self, part, points, normals, faces, transform):
        cfg, ph = self.cfg, self.cfg["physics"]
        if part.name not in self.props:
            self.props[part.name] = mass_properties(part, cfg)
        mp = self.props[part.name]
        mu, s = float(cfg["matches"]["friction"]), int(ph["cone_edges"])
        out = {"mass_kg": mp["mass_kg"], "thickness_mm": mp["thickness_mm"]}
        if self._wants("epsilon"):
            eps, why = epsilon(points, normals, mp["centroid"], mp["radius_mm"], mu, s)
            out.update({"epsilon": eps, "epsilon_reason": why})
        if self._wants("load"):
            loads, direction = clamp_loads(points, normals, mp["centroid"], mp["mass_kg"],
                                           np.asarray(transform)[:3, :3], mu, s, float(ph["acceleration_g"]))
            held = bool(np.isfinite(loads).all())
            out.update({
                "clamp_load_n": loads.tolist() if held else None,
                "load_direction": direction if held else None,
                "safety_factor": float(ph["clamp_force_n"]) / float(loads.max()) if held else 0.0,
                "load_reason": None if held else "the clamps cannot hold the part in its friction cones",
            })
        return out

    def _sags(self, todo):
        """The sag of each new placement ``key -> (part, points, normals, faces, transform)``."""
        if self.sag_model == "plate":
            return {key: self._plate_sag(key, part, points, faces) for key, (part, points, _, faces, _) in todo.items()}
        graded = self.cfg["physics"]["shell_mesh"] == "graded"
        solves = {}
        for key, (part, points, _, faces, transform) in todo.items():
            sh = self.shell(part)                     # built here, once per part, before the pool
            gravity = -np.asarray(transform, float)[:3, :3][2]    # the gripper's -z in part coordinates
            solves[key] = (part, sh, points, faces, gravity)
        out = {}
        # the remeshes run in gmsh children kept from one placement to the next (one per
        # thread), and from one run to the next in this process
        meshers = child.shared(remesh.MODULE)
        with ThreadPoolExecutor(max_workers=min(self.workers, max(len(solves), 1))) as pool:
            # a part whose remesh did not serve once is not remeshed again (self.not_graded)
            futures = {key: pool.submit(shell.graded_sag, part, self.cfg, sh.thickness, points, faces, gravity,
                                        self.workdir, sh, self.not_graded.get(part.name), meshers) if graded else
                       pool.submit(sh.sag, points, faces, gravity, self.workdir)
                       for key, (part, sh, points, faces, gravity) in solves.items()}
            for key, fut in futures.items():
                out[key] = self._shell_result(key, solves[key][0], solves[key][1], fut)
        return out

    def _plate_sag(self, key, part, points, faces):
        plate = self.plate(part)
        r = plate.sag(points, faces)
        w = r["deflection"]
        self.deflections[key] = {"points": plate.points, "w": w, "u": w[:, None] * plate.normal[None, :]}
        return {"sag_mm": r["sag_mm"], "sag_at": r["sag_at"], "sag_model": r["model"], "sag_flat": plate.flat,
                "sag_held_area_fraction": r["held_area_fraction"],
                "sag_reason": None if r["sag_mm"] is not None else "no piece of the plate is held at three points "
                                                                   "off one line"}

    def _shell_result(self, key, part, sh, fut):
        model = "CalculiX S6 shells on the part in 3D" + (", NLGEOM" if sh.nonlinear else ", linear")
        try:
            r = fut.result()
        except shell.SolverError as e:
            self.deflections[key] = {"points": np.empty((0, 3)), "w": np.empty(0), "u": np.empty((0, 3))}
            return {"sag_mm": None, "sag_at": None, "sag_model": model, "sag_flat": None,
                    "sag_held_area_fraction": None, "sag_reason": str(e)}
        if r["held_area_fraction"] < 0.5:
            model += (f"; the pads hold only {100 * r['held_area_fraction']:.0f} % of the part's area (pieces no "
                      "pad holds are left out), so the value describes those pieces only")
        if r.get("not_graded") is not None:
            self.not_graded.setdefault(part.name, r["not_graded"])
        model += f", on {r['mesh']}"
        u = r["displacement"]
        self.deflections[key] = {"points": r["nodes"], "w": np.linalg.norm(u, axis=1), "u": u}
        if self.keep_decks:
            self.decks[key] = r["deck"]
        return {"sag_mm": r["sag_mm"], "sag_at": r["sag_at"], "sag_model": model, "sag_flat": None,
                "sag_held_area_fraction": r["held_area_fraction"], "sag_reason": None}


def safety_shortfall(placements, cfg):
    """``physics.min_safety_factor`` over the least safety factor of ``placements`` (a list of
    physics dicts): above 1 the targets are missed whatever the sag (infinite when no
    clamp force holds a part)."""
    least = min(float(p["safety_factor"]) for p in placements)
    return float(cfg["physics"]["min_safety_factor"]) / least if least > 0 else math.inf


def targets(placements, cfg):
    """How a grasp's placements (name -> physics) stand against the targets
    ``physics.max_sag_mm`` and ``physics.min_safety_factor``.

    The shortfall is the worst ratio over the placements of value to target, sag over
    ``max_sag_mm`` and ``min_safety_factor`` over the safety factor, so that the targets are
    met when it is at most 1 (a placement with no sag, or one no clamp force holds, is
    infinitely short).

    Returns
    -------
    dict
        ``met``, ``shortfall``, ``largest_sag_mm`` and ``sag_part`` (the part with the
        largest sag, a missing one counting as infinite), ``least_safety_factor`` and
        ``safety_part``, and ``reason`` (None when met): one line naming the part, its value,
        the target and its key.
    """
    ph = cfg["physics"]
    max_sag, min_sf = float(ph["max_sag_mm"]), float(ph["min_safety_factor"])
    sags = {n: math.inf if p["sag_mm"] is None else float(p["sag_mm"]) for n, p in placements.items()}
    sfs = {n: float(p["safety_factor"]) for n, p in placements.items()}
    sag_part = max(sorted(sags), key=lambda n: sags[n])
    safety_part = min(sorted(sfs), key=lambda n: sfs[n])
    sag_ratio = sags[sag_part] / max_sag
    sf_ratio = safety_shortfall(list(placements.values()), cfg)
    reasons = []
    if sag_ratio > 1:
        p = placements[sag_part]
        reasons.append(f"part {sag_part} sags {p['sag_mm']:.3g} mm, more than physics.max_sag_mm = {max_sag:g}"
                       if p["sag_mm"] is not None else
                       f"part {sag_part} has no sag ({p['sag_reason']}), so physics.max_sag_mm = {max_sag:g} is "
                       "not shown to hold")
    if sf_ratio > 1:
        reasons.append(f"part {safety_part}'s safety factor is {sfs[safety_part]:.3g}, less than "
                       f"physics.min_safety_factor = {min_sf:g}")
    return {"met": not reasons, "shortfall": max(sag_ratio, sf_ratio),
            "largest_sag_mm": None if math.isinf(sags[sag_part]) else sags[sag_part], "sag_part": sag_part,
            "least_safety_factor": sfs[safety_part], "safety_part": safety_part,
            "reason": "; ".join(reasons) or None}


SHORTFALL_CAP = 1e6    # a shortfall past it (a sag of kilometres, no sag at all) ranks as this: the cover's
#                        integer program compares values in one big-M constraint


def rank_value(placements, rank, cfg=None):
    """The worst-part value of ``rank`` over a grasp's placements, signed so that larger is
    better: the least epsilon, minus the largest sag, the least safety factor; for
    ``targets`` 0 when the targets are met, else minus how far the shortfall (:func:`targets`)
    passes 1 (``cfg`` holds the targets), so that every grasp that meets them ties and q decides."""
    if rank == "targets":
        t = targets(dict(enumerate(placements)), cfg)
        return 0.0 if t["met"] else -(min(t["shortfall"], SHORTFALL_CAP) - 1.0)
    field = {"epsilon": "epsilon", "sag": "sag_mm", "load": "safety_factor"}[rank]
    # a part with no plate value (no piece held at three points) ranks as an infinite sag
    values = [RANK_SIGN[rank] * (float(p[field]) if p[field] is not None else math.inf) for p in placements]
    return min(values)

"""The graded shell mesh: a part's surface remeshed with gmsh, fine at the pads and coarse
away from them, for one placement's shell sag.

A CAD or scan triangulation is uniform and often much finer than the sag needs (a door:
9,700 triangles of about 16 mm), yet no finer than a pad at the pads (a 15 mm pad then
fixes a handful of nodes). The shell sag is decided at the pads and by the shape, so the
placement's mesh is made for it: gmsh reparametrizes the triangulation (patches split at
edges sharper than :data:`FEATURE_ANGLE_DEG`, their boundaries at corners as sharp,
``classifySurfaces`` and ``createGeometry``)
and meshes every patch with the element size, at distance ``d`` from the nearest contact,

    h(d) = h_pad                                   for d <= 2 r,
    h(d) = h_pad + (h - h_pad) (d - 2 r) / (RAMP h)   up to h,

``r = physics.pad_radius_mm``, ``h_pad = r / PAD_ELEMENTS`` (a pad's diameter holds four
elements), ``h = physics.shell_element_mm`` (0: the part's largest extent over
:data:`EXTENT_ELEMENTS`), never below ``h_pad``; and where the sheet curves with radius
``R``, at most ``2 pi R / CURVATURE_ELEMENTS`` (a bent flange needs its elements: without
this a 0.79 mm bent panel of openamr sagged 20 % less than on a fine mesh). The new nodes
lie on the part's triangulation, so the shape is the part's; a remesh whose area is not
the part's within :data:`AREA_TOL` is refused. The remesh is for parts finer than needed:
one whose triangulation is not :data:`COARSEN` times :func:`fewest_triangles` is not
remeshed (on openamr's Center bracket gmsh took 18 s to give twice its 7,938
triangles). Measured (benchmarks.md, "The shell sag"): a door's 9,700 triangles become
about 1,200, its solve 3-4x faster, the sag within the refinement check.

The meshing runs in a child process (``python -m pipeline.design.remesh in.npz out.npz``,
:func:`pipeline.core.child.run_module`), as the CAD mesher does, so that gmsh failing, crashing or hanging on a strange surface
costs that placement its remesh (:class:`RemeshError`; the shell then uses the part's own
triangulation and says so), not the run. A design's placements are remeshed by
:class:`pipeline.core.child.Workers` (``workers``): one such child per thread, kept for
the next placement, so Python, numpy and gmsh start once (0.2 s of a 0.45 s remesh on a
4,500-triangle plate), not per placement; a placement that crashes or hangs its child still
costs that placement alone.
"""
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..core.child import SERVE, run_module, serve
from ..core.geometry import edges, face_geometry
from ..mesh.cad import triangles

FEATURE_ANGLE_DEG = 40.0     # edges sharper than this bound gmsh's patches (bends, flange edges)
PAD_ELEMENTS = 2.0          # h_pad = pad radius / this
EXTENT_ELEMENTS = 20.0       # h (auto) = the part's largest extent / this
RAMP = 2.0                   # h reaches h at 2 r + RAMP h from a contact
CURVATURE_ELEMENTS = 12      # and no more than 2 pi R / this where the sheet curves with radius R
COARSEN = 4.0                # remesh only a part with this x fewest_triangles or more
AREA_TOL = 0.02              # the remesh's area must be the part's within this fraction
MODULE = "pipeline.design.remesh"   # the child process: python -m MODULE (its Workers: Workers(MODULE))
TIMEOUT_S = 60.0             # gmsh's time limit (s), or physics.solver_timeout_s when shorter


class RemeshError(RuntimeError):
    """gmsh could not remesh the surface (the message says why)."""


def sizes(vertices, cfg):
    """``(h_pad, h)``: the element size at the pads and away from them (mm)."""
    ph = cfg["physics"]
    h_pad = float(ph["pad_radius_mm"]) / PAD_ELEMENTS
    h = float(ph["shell_element_mm"])
    if h <= 0:
        extent = float(np.ptp(vertices, axis=0).max()) if len(vertices) else 0.0
        h = extent / EXTENT_ELEMENTS
    return h_pad, max(h, h_pad)


def size_at(distance, h_pad, h, pad_radius):
    """``h(d)`` of the module docstring at distances ``distance (k,)`` from the nearest
    contact."""
    ramp = h_pad + (h - h_pad) * (np.asarray(distance, float) - 2 * pad_radius) / (RAMP * h)
    return np.clip(ramp, h_pad, h)


def surface(vertices, faces):
    """The triangulation gmsh is given: ``faces`` without its zero-area triangles.

    Raises
    ------
    RemeshError
        A triangle appears twice, or an edge has three or more triangles: gmsh cannot
        reparametrize such a surface (and may not stop trying).
    """
    faces = np.asarray(faces, np.int64)
    faces = faces[face_geometry(vertices, faces)[2] > 0]
    if len(np.unique(np.sort(faces, axis=1), axis=0)) < len(faces):
        raise RemeshError("a triangle appears twice in the triangulation")
    if len(faces) and edges(faces)[1].max() > 2:
        raise RemeshError("an edge has three or more triangles (a non-manifold surface)")
    return vertices, faces


def fewest_triangles(vertices, faces, points, cfg):
    """About the fewest triangles a graded mesh for pads at ``points (n, 3)`` can hold: the
    sum over the part's triangles of area / (sqrt(3) / 4 h(d)^2), ``d`` from the centroid
    (equilateral triangles at the size the pads allow, no curvature). gmsh gave 1.1-1.3x
    this on the shared flat and curved sheets, and up to 4.6x on bent CAD parts."""
    centroids, _, areas = face_geometry(vertices, faces)
    h_pad, h = sizes(vertices, cfg)
    d = np.linalg.norm(centroids[:, None, :] - np.asarray(points, float)[None], axis=2).min(axis=1)
    size = size_at(d, h_pad, h, float(cfg["physics"]["pad_radius_mm"]))
    return float((areas / (np.sqrt(3) / 4 * size ** 2)).sum())


def size_expression(points, h_pad, h, pad_radius):
    """:func:`size_at` as a gmsh ``MathEval`` expression in ``x, y, z``."""
    d = [f"Sqrt((x-({x!r}))^2+(y-({y!r}))^2+(z-({z!r}))^2)" for x, y, z in np.asarray(points, float).tolist()]
    while len(d) > 1:
        d = [f"Min({a},{b})" for a, b in zip(d[0::2], d[1::2])] + ([d[-1]] if len(d) % 2 else [])
    ramp = f"{h_pad!r}+({(h - h_pad) / (RAMP * h)!r})*({d[0]}-{2 * pad_radius!r})"
    return f"Max({h_pad!r},Min({h!r},{ramp}))"


def graded(vertices, faces, points, cfg, workdir=None, timeout=None, workers=None):
    """The graded mesh of a part's surface ``vertices (v, 3), faces (f, 3)`` for pads at
    ``points (n, 3)`` (part coordinates), meshed in a child process: one of ``workers``
    (:class:`pipeline.core.child.Workers` of this module), else a new one.

    Returns
    -------
    vertices : (v', 3) float64
    faces : (f', 3) int64
    info : dict
        ``h_pad_mm``, ``h_mm``, ``triangles``.

    Raises
    ------
    RemeshError
        The surface is not one gmsh can remesh (:func:`surface`), or gmsh failed, crashed,
        passed ``timeout`` s (default: :data:`TIMEOUT_S` or ``physics.solver_timeout_s``,
        the shorter), gave no triangles, or an area that is not the part's.
    """
    vertices, faces = surface(vertices, faces)
    h_pad, h = sizes(vertices, cfg)
    r = float(cfg["physics"]["pad_radius_mm"])
    timeout = min(float(cfg["physics"]["solver_timeout_s"]), TIMEOUT_S) if timeout is None else timeout
    if workdir is not None:
        Path(workdir).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="remesh-", dir=workdir) as tmp:
        src, dst = Path(tmp, "in.npz"), Path(tmp, "out.npz")
        np.savez(src, vertices=np.asarray(vertices, float), faces=np.asarray(faces, np.int64),
                 points=np.asarray(points, float), sizes=np.array([h_pad, h, r]))
        try:
            why = (workers.run([src, dst], timeout, dst) if workers is not None
                   else run_module(MODULE, [src, dst], timeout, dst))
        except subprocess.TimeoutExpired:
            raise RemeshError(f"gmsh passed its time limit of {timeout:g} s (remesh.TIMEOUT_S, or "
                              "physics.solver_timeout_s when shorter)") from None
        if why is not None:
            raise RemeshError(f"gmsh failed: {why}")
        with np.load(dst) as z:
            v, f = z["vertices"].astype(np.float64), z["faces"].astype(np.int64)
    if len(f) == 0:
        raise RemeshError("gmsh gave no triangles")
    area = float(face_geometry(vertices, faces)[2].sum())
    new = float(face_geometry(v, f)[2].sum())
    if not area > 0 or abs(new - area) > AREA_TOL * area:
        raise RemeshError(f"the remesh's area {new:.6g} mm^2 is not the part's {area:.6g} mm^2 "
                          f"within {100 * AREA_TOL:g} %")
    return v, f, {"h_pad_mm": h_pad, "h_mm": h, "triangles": int(len(f))}


def _child(src, dst):
    """Remesh ``src`` (.npz: vertices, faces, points, sizes) with gmsh into ``dst``; runs in
    the child process."""
    import gmsh

    with np.load(src) as z:
        vertices, faces, points = z["vertices"], z["faces"], z["points"]
        h_pad, h, r = (float(x) for x in z["sizes"])
    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.model.add("shell")
        surface = gmsh.model.addDiscreteEntity(2)
        gmsh.model.mesh.addNodes(2, surface, list(range(1, len(vertices) + 1)), vertices.reshape(-1).tolist())
        gmsh.model.mesh.addElementsByType(surface, 2, [], (faces + 1).reshape(-1).tolist())
        gmsh.model.mesh.classifySurfaces(math.radians(FEATURE_ANGLE_DEG), True, True,
                                          math.radians(FEATURE_ANGLE_DEG))   # corners kept
        gmsh.model.mesh.createGeometry()
        gmsh.model.geo.synchronize()      # without it the old triangulation's sizes bound the new mesh
        gmsh.option.setNumber("Mesh.MeshSizeMin", h_pad)
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", CURVATURE_ELEMENTS)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)

        field = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(field, "F", size_expression(points, h_pad, h, r))
        gmsh.model.mesh.field.setAsBackgroundMesh(field)
        gmsh.model.mesh.generate(2)
        coords, f, _ = triangles(gmsh)
        used, inv = np.unique(f, return_inverse=True)          # the nodes of triangles alone
        np.savez(dst, vertices=coords[used], faces=inv.reshape(-1, 3))
    finally:
        gmsh.finalize()


if __name__ == "__main__":
    if sys.argv[1:] == [SERVE]:       # a Worker's child: one surface after another
        serve(_child)
        sys.exit(0)
    try:
        _child(sys.argv[1], sys.argv[2])
    except Exception as e:  # the parent reports the last stderr line
        print(f"{type(e).__name__}: {e}", file=sys.stderr)
        sys.exit(1)

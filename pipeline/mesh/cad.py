"""CAD input: mesh a STEP or IGES file with gmsh (OpenCASCADE) into triangles, in mm.

The meshing runs in a child process (``python -m pipeline.mesh.cad``), so a CAD kernel that
crashes or hangs on a bad file costs that file an error message, not the run. The
B-rep is converted to millimetres by OpenCASCADE from the units the file declares
(``Geometry.OCCTargetUnit``); every B-rep face is meshed with target edge length
``mesh.edge_length`` (no refinement from curvature or small features: the pipeline only
needs the sheet's boundary at that resolution). Each triangle keeps the tag of the
B-rep face it lies on.
"""
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..core.child import run_module
from ..core.errors import InputError

CAD_SUFFIXES = (".step", ".stp", ".iges", ".igs")
MESHER = "gmsh (OpenCASCADE)"

_STEP_UNIT = re.compile(rb"SI_UNIT\s*\(\s*(?:\.(\w+)\.|\$)\s*,\s*\.METRE\.\s*\)")
_STEP_PREFIX = {b"MILLI": "mm", b"CENTI": "cm", b"DECI": "dm", None: "m", b"KILO": "km", b"MICRO": "um"}


def declared_units(data):
    """Length unit a STEP file declares (``mm``, ``m``, ``in``...), or ``None`` if unknown."""
    if b"CONVERSION_BASED_UNIT" in data and b"'INCH'" in data.upper():
        return "in"
    m = _STEP_UNIT.search(data)
    if m is None:
        return None
    return _STEP_PREFIX.get(m.group(1), None)


def settings(cfg):
    """The mesher settings recorded in the parts table (and part of the stage key)."""
    return {"mesher": MESHER, "edge_length_mm": float(cfg["mesh"]["edge_length"]),
            "target_unit": "mm", "curvature_refinement": False}


def mesh(path, cfg):
    """Mesh a CAD file.

    Returns
    -------
    vertices : (v, 3) float64
        In mm.
    faces : (f, 3) int64
    surface : (f,) int64
        B-rep face tag of each triangle.
    info : dict
        Mesher, settings, gmsh version, seconds, B-rep entity counts, declared units.

    Raises
    ------
    InputError
        The CAD kernel cannot read or mesh the file, or gives no triangles.
    """
    path = Path(path)
    data = path.read_bytes()
    if not data:
        raise InputError(f"{path}: empty file")
    h = float(cfg["mesh"]["edge_length"])
    timeout = float(cfg["mesh"]["cad_timeout_s"])
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="smcog-cad-") as tmp:
        out = Path(tmp) / "mesh.npz"
        try:
            why = run_module("pipeline.mesh.cad", [path, out, repr(h)], timeout, out)
        except subprocess.TimeoutExpired:
            raise InputError(f"{path}: the CAD kernel did not finish meshing within "
                             f"mesh.cad_timeout_s = {timeout:g} s") from None
        if why is not None:
            raise InputError(f"{path}: cannot read or mesh the CAD file: {why}")
        with np.load(out) as z:
            vertices, faces, surface = z["vertices"], z["faces"], z["surface"]
            info = json.loads(str(z["info"]))
    if len(faces) == 0:
        raise InputError(f"{path}: the CAD file has no surface to mesh")
    info.update(settings(cfg))
    info["seconds"] = time.perf_counter() - t
    info["declared_units"] = declared_units(data) if path.suffix.lower() in (".step", ".stp") else None
    return vertices.astype(np.float64), faces.astype(np.int64), surface.astype(np.int64), info


def triangles(gmsh):
    """The 3-node triangles of every surface of gmsh's current model: ``vertices (v, 3)``
    (every node), ``faces (f, 3) int64`` into them and ``surface (f,) int64``, the tag of
    each triangle's surface."""
    tags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.full(int(tags.max()) + 1 if len(tags) else 1, -1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    tris, surf = [np.empty((0, 3), np.int64)], [np.empty(0, np.int64)]
    for _, tag in gmsh.model.getEntities(2):
        types, _, nodes = gmsh.model.mesh.getElements(2, tag)
        for ty, nn in zip(types, nodes):
            if ty == 2:     # 3-node triangle
                tris.append(index[np.asarray(nn, dtype=np.int64).reshape(-1, 3)])
                surf.append(np.full(len(tris[-1]), tag, dtype=np.int64))
    return coords.reshape(-1, 3), np.concatenate(tris), np.concatenate(surf)


def _child(src, dst, h):
    """Mesh ``src`` with gmsh and write ``dst`` (.npz); runs in the child process."""
    import gmsh

    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setString("Geometry.OCCTargetUnit", "MM")
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        gmsh.model.occ.importShapes(src)
        gmsh.model.occ.synchronize()
        ents = gmsh.model.getEntities()
        if not gmsh.model.getEntities(2):
            raise ValueError("no surfaces in the CAD model")
        gmsh.model.mesh.generate(2)
        vertices, faces, surface = triangles(gmsh)
        info = {"gmsh_version": gmsh.__version__,
                "brep": {"vertices": sum(1 for e in ents if e[0] == 0),
                         "edges": sum(1 for e in ents if e[0] == 1),
                         "faces": sum(1 for e in ents if e[0] == 2),
                         "solids": sum(1 for e in ents if e[0] == 3)}}
        np.savez(dst, vertices=vertices, faces=faces, surface=surface, info=json.dumps(info))
    finally:
        gmsh.finalize()


if __name__ == "__main__":
    try:
        _child(sys.argv[1], sys.argv[2], float(sys.argv[3]))
    except Exception as e:  # the parent reports the last stderr line with the file name
        print(f"{type(e).__name__}: {e}", file=sys.stderr)
        sys.exit(1)

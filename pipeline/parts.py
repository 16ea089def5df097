"""Stage 1, parts: find and load the part meshes of a family, one row per part.

A part is a triangle mesh file (STL, OBJ, PLY, OFF); its name is the file name without
the extension. Vertices are merged by position (STL stores every triangle's corners
separately) so triangles that share an edge are adjacent; the file's triangle order is
kept, so a face id is the triangle's index in the file.
"""
import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")


@dataclass
class Part:
    """A loaded part: ``vertices (v, 3) float64`` in mm, ``faces (f, 3) int64`` merged."""

    name: str
    path: Path
    sha256: str
    vertices: np.ndarray
    faces: np.ndarray
    units: str


def discover(folder):
    """Mesh files of a parts folder, sorted by name.

    Raises
    ------
    InputError
        Missing folder, no mesh file, fewer than two parts, or two files with one name.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: parts folder not found")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise InputError(f"{folder}: no part meshes ({', '.join(MESH_SUFFIXES)}) in this folder")
    if len(files) < 2:
        raise InputError(f"{folder}: only one part ({files[0].name}); a common grasp needs at least 2")
    names = {}
    for f in files:
        if f.stem in names:
            raise InputError(f"{f}: same part name as {names[f.stem]}")
        names[f.stem] = f
    return files


def merge_vertices(vertices, faces):
    """Merge vertices that coincide to 1e-7 of the mesh size.

    Returns
    -------
    vertices : (u, 3) float64
    faces : (f, 3) int64
        Re-indexed into the merged vertices.
    """
    if len(vertices) == 0:
        return vertices, faces
    size = float(np.ptp(vertices, axis=0).max()) or 1.0
    key = np.round(vertices / (size * 1e-7)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return vertices[first], inverse.reshape(-1)[faces]


def load(path, units="mm"):
    """Load one part mesh.

    Raises
    ------
    InputError
        Unreadable or corrupt file, no triangles, non-finite coordinates.
    """
    import trimesh

    from .config import UNITS

    path = Path(path)
    data = path.read_bytes()
    if not data:
        raise InputError(f"{path}: empty file")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as e:  # trimesh raises many types for corrupt files
        raise InputError(f"{path}: cannot read mesh: {e}") from None
    vertices = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.empty((0, 3))), dtype=np.int64)
    if faces.ndim != 2 or len(faces) == 0:
        raise InputError(f"{path}: no triangles in the file")
    if not np.isfinite(vertices).all():
        raise InputError(f"{path}: coordinates contain NaN or infinity")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"{path}: a face refers to a vertex that does not exist")
    vertices = vertices * UNITS[units]
    vertices, faces = merge_vertices(vertices, faces)
    return Part(path.stem, path, hashlib.sha256(data).hexdigest(), vertices, faces, units)


def table(parts):
    """The parts table: one row per part."""
    import pyarrow as pa

    lo = np.array([p.vertices.min(0) for p in parts])
    hi = np.array([p.vertices.max(0) for p in parts])
    return pa.table(
        {
            "part": [p.name for p in parts],
            "source": [str(p.path) for p in parts],
            "sha256": [p.sha256 for p in parts],
            "triangles": np.array([len(p.faces) for p in parts], dtype=np.int64),
            "units": [p.units for p in parts],
            "min_x": lo[:, 0], "min_y": lo[:, 1], "min_z": lo[:, 2],
            "max_x": hi[:, 0], "max_y": hi[:, 1], "max_z": hi[:, 2],
        }
    )

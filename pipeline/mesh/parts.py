"""Stage 1, parts: find and load the parts of a family, one row per part.

A part is a triangle mesh file (STL, OBJ, PLY, OFF) or a CAD file (STEP, IGES: meshed
by :mod:`pipeline.mesh.cad`); its name is the file name without the last extension.
Vertices are merged by position (STL stores every triangle's corners separately) so
triangles that share an edge are adjacent, and faces of a CAD model that share an edge
are stitched. A closed mesh is a solid: a thin one is reduced to its larger skin
(:mod:`pipeline.mesh.sheet`), a thick one is refused. A face id is the triangle's index in
the part's sheet (the file's triangle order, or the mesher's, less any rim triangles and
any collapsed or duplicate triangles, which are dropped and counted; zero-area slivers
stay in the mesh, counted, and out of the band).
"""
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.geometry import collapsed, slivers
from . import cad, sheet

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")
PART_SUFFIXES = MESH_SUFFIXES + cad.CAD_SUFFIXES
_CAD_CACHE = {}     # (path, sha256, settings) -> mesher output, for the verification


@dataclass
class Part:
    """A loaded part: ``vertices (v, 3) float64`` in mm, ``faces (f, 3) int64`` merged."""

    name: str
    path: Path
    sha256: str
    vertices: np.ndarray
    faces: np.ndarray
    units: str
    sheet: str = "open surface"         # or "larger skin of a thin solid" (column `sheet`)
    thickness_mm: float = float("nan")   # 2V/A of a thin solid
    source_triangles: int = 0            # triangles before the reduction
    mesher: dict = field(default_factory=dict)   # CAD files: mesher, settings, seconds
    topology: dict = field(default_factory=dict)  # of the sheet: boundary / T-junction edges, components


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
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in PART_SUFFIXES)
    if not files:
        raise InputError(f"{folder}: no part files ({', '.join(PART_SUFFIXES)}) in this folder")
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


def _read_mesh(path, units):
    import trimesh

    from ..core.config import UNITS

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
    return vertices * UNITS[units], faces


def file_sha256(path):
    """Content hash of a part file (what a rerun compares)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _read_cad(path, sha, cfg, cache=None):
    """The mesher's output for a CAD file: from memory, from ``cache`` (a folder of
    Parquet tessellations keyed by content hash and mesher settings), or meshed now."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..core import store

    settings = json.dumps(cad.settings(cfg), sort_keys=True)
    key = (str(Path(path).resolve()), sha, settings)
    if key in _CAD_CACHE:
        return _CAD_CACHE[key]
    tag = hashlib.sha256((sha + settings).encode()).hexdigest()[:16]
    file = None if cache is None else Path(cache) / f"{store.part_name(Path(path).stem)}-{tag}.parquet"
    if file is not None and file.exists():
        t = pq.read_table(file)
        v = np.column_stack([t[c].to_numpy() for c in ("x", "y", "z")])
        meta = {**json.loads(t.schema.metadata[b"smcog"]), "cached": True}
        faces = np.arange(len(v), dtype=np.int64).reshape(-1, 3)
        result = (v, faces, t["surface"].to_numpy()[::3].astype(np.int64), meta)
    else:
        result = cad.mesh(path, cfg)
        if file is not None:
            v, faces, surface, meta = result
            corners = v[faces].reshape(-1, 3)
            table = pa.table({"x": corners[:, 0], "y": corners[:, 1], "z": corners[:, 2],
                              "surface": np.repeat(surface, 3)})
            table = table.replace_schema_metadata({"smcog": json.dumps(meta)})
            for old in Path(cache).glob(f"{store.part_name(Path(path).stem)}-*.parquet"):
                old.unlink(missing_ok=True)
            store.write_table(table, file)
    if len(_CAD_CACHE) > 64:
        _CAD_CACHE.clear()
    _CAD_CACHE[key] = result
    return result


def load(path, cfg=None, cache=None):
    """Load one part as an open sheet surface in mm.

    Parameters
    ----------
    path : path of a mesh or CAD file
    cfg : dict, optional
        The run config (``mesh`` section: units, edge_length, thin_ratio...).
    cache : path, optional
        Folder of CAD tessellations (a rerun does not mesh an unchanged file again).

    Raises
    ------
    InputError
        Unreadable or corrupt file, no triangles, non-finite coordinates, a closed solid
        that is not a thin sheet.
    """
    from ..core import config

    cfg = cfg or config.load(None)
    path = Path(path)
    data = path.read_bytes()
    if not data:
        raise InputError(f"{path}: empty file")
    sha = hashlib.sha256(data).hexdigest()
    surface, mesher = None, {}
    if path.suffix.lower() in cad.CAD_SUFFIXES:
        vertices, faces, surface, mesher = _read_cad(path, sha, cfg, cache)
        units = mesher["declared_units"] or "mm"
    else:
        units = cfg["mesh"]["units"]
        vertices, faces = _read_mesh(path, units)
    vertices, faces = merge_vertices(vertices, faces)
    source_triangles = len(faces)
    # a repeated corner (collapsed: at most one real edge) or the same three corners as
    # an earlier triangle (duplicate) is dropped and counted; a zero-area sliver with three
    # distinct corners stays, so the adjacency stays the file's (geometry.slivers)
    repeated = collapsed(faces)
    duplicate = np.ones(len(faces), dtype=bool)
    duplicate[np.unique(np.sort(faces, axis=1), axis=0, return_index=True)[1]] = False
    duplicate &= ~repeated
    drop = repeated | duplicate
    flat = slivers(vertices, faces) & ~drop
    if (drop | flat).all():
        raise InputError(f"{path}: every triangle has zero area; there is no surface")
    faces = faces[~drop]
    if surface is not None:
        surface = surface[~drop]
    repaired = {"degenerate_triangles": int(repeated.sum()), "duplicate_triangles": int(duplicate.sum()),
                "sliver_triangles": int(flat.sum())}
    kind_of_sheet, thickness = "open surface", float("nan")
    topology = sheet.topology(faces)
    if topology["boundary_edges"] == 0:
        faces, _, info = sheet.reduce_solid(vertices, faces, cfg, str(path), surface)
        kind_of_sheet, thickness = info["sheet"], info["thickness_mm"]
        mesher = {**mesher, "skin_depth_mm": info["skin_depth_mm"]}
        topology = sheet.topology(faces)
    return Part(path.stem, path, sha, vertices, faces, units, kind_of_sheet, thickness, source_triangles,
                mesher, {**topology, **repaired})


SINGLE_PRECISION = (".stl",)     # mesh formats that store coordinates as float32
FLOAT32_STEP = 1e-4              # ... a step past this fraction of the part's size is a warning


def float32_step_mm(part):
    """The step (mm) between neighbouring coordinates a single-precision file (STL) can hold
    at the part's largest coordinate, when it is more than :data:`FLOAT32_STEP` of the part's
    size (a part 1e9 mm from the origin: 64 mm, the mesh distorted); else None.

    Returns
    -------
    (step_mm, largest_mm, size_mm) or None
    """
    from ..core.config import UNITS

    if part.path.suffix.lower() not in SINGLE_PRECISION or len(part.vertices) == 0:
        return None
    scale = UNITS.get(part.units, 1.0)
    largest = float(np.abs(part.vertices).max())
    step = float(np.spacing(np.float32(largest / scale))) * scale
    size = float(np.ptp(part.vertices, axis=0).max())
    return (step, largest, size) if step > FLOAT32_STEP * size else None


def scale_outliers(parts, factor=300.0):
    """Parts whose size is off from the family's by about 1000x (a units mistake).

    Returns
    -------
    list of (name, size_mm, ratio)
        Parts whose bounding-box diagonal is ``>= factor`` times, or ``<= 1 / factor`` of,
        the median diagonal of the family.
    """
    if len(parts) < 2:
        return []
    size = np.array([float(np.linalg.norm(np.ptp(p.vertices, axis=0))) for p in parts])
    med = float(np.median(size))
    if med <= 0:
        return []
    ratio = size / med
    return [(p.name, float(d), float(r)) for p, d, r in zip(parts, size, ratio)
            if r >= factor or r <= 1.0 / factor]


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
            "source_triangles": np.array([p.source_triangles for p in parts], dtype=np.int64),
            "units": [p.units for p in parts],
            "sheet": [p.sheet for p in parts],
            "thickness_mm": np.array([p.thickness_mm for p in parts], dtype=np.float64),
            "boundary_edges": np.array([p.topology.get("boundary_edges", 0) for p in parts], dtype=np.int64),
            "t_junction_edges": np.array([p.topology.get("t_junction_edges", 0) for p in parts], dtype=np.int64),
            "boundary_loops": np.array([p.topology.get("boundary_loops", 0) for p in parts], dtype=np.int64),
            "degenerate_triangles": np.array([p.topology.get("degenerate_triangles", 0) for p in parts], dtype=np.int64),
            "duplicate_triangles": np.array([p.topology.get("duplicate_triangles", 0) for p in parts], dtype=np.int64),
            "sliver_triangles": np.array([p.topology.get("sliver_triangles", 0) for p in parts], dtype=np.int64),
            "components": np.array([p.topology.get("components", 0) for p in parts], dtype=np.int64),
            "mesher": [p.mesher.get("mesher") for p in parts],
            "mesher_settings": [json.dumps({k: v for k, v in p.mesher.items()
                                            if k not in ("seconds", "mesher")}, sort_keys=True)
                                if p.mesher else None for p in parts],
            "meshing_seconds": np.array([p.mesher.get("seconds", np.nan) for p in parts], dtype=np.float64),
            "min_x": lo[:, 0], "min_y": lo[:, 1], "min_z": lo[:, 2],
            "max_x": hi[:, 0], "max_y": hi[:, 1], "max_z": hi[:, 2],
        }
    )

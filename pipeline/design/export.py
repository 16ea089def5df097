"""The design for other tools: ``design.glb`` (glTF 2.0 binary) and ``design.step``.

* ``design.glb`` (trimesh's exporter): per grasp, one node per served part, its mesh
  placed in the gripper frame (the placement's transform) and named
  ``grasp <g>: <part>``, and one node per clamp, ``grasp <g>: clamp <k>``: a 5 mm sphere at
  the contact and a 40 mm rod along the clamp axis. **Units: metres**, as glTF 2.0
  specifies (every viewer and Blender read it so): the design's millimetres times
  :data:`METRES_PER_MM` (``design.json`` keeps the millimetres); the asset's ``extras``
  say ``"units": "m"``.
* ``design.step`` (gmsh / OpenCASCADE): per clamp of every grasp a line segment from its
  contact along its axis (the contact is the segment's first vertex), and the gripper
  frame: three 100 mm segments from the origin along x, y and z. Millimetres. This is the
  clamp layout a designer imports to model the end-effector. gmsh runs in a child
  process, so the CAD kernel's console output stays out of the run's log; the child is
  kept for the next design written in the same process (:func:`pipeline.core.child.shared`).
"""
import json
import sys
from pathlib import Path

import numpy as np

from ..core import store
from ..core.child import SERVE, serve, shared

MARKER_MM = 5.0
ROD_MM = 40.0
FRAME_MM = 100.0
METRES_PER_MM = 1e-3
MODULE = "pipeline.design.export"   # the child process that writes the STEP file


def _rod(axis, length, radius):
    import trimesh

    rod = trimesh.creation.cylinder(radius=radius, height=length, sections=12)
    rod.apply_translation([0, 0, length / 2])
    z = np.array([0.0, 0.0, 1.0])
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    rod.apply_transform(trimesh.geometry.align_vectors(z, a))
    return rod


def scene(doc, loaded, scale=1.0):
    """The design as a ``trimesh.Scene`` (see the module docstring), every length times
    ``scale`` (1: millimetres, :data:`METRES_PER_MM`: metres); each node's transform is a
    rigid motion (its translation scaled), so a node sits where the design puts it."""
    import trimesh

    def placed(transform):
        t = np.array(transform, dtype=float)
        t[:3, 3] *= scale
        return t

    sc = trimesh.Scene()
    for gi, g in enumerate(doc["grasps"]):
        for name, pl in g["placements"].items():
            part = loaded[name]
            mesh = trimesh.Trimesh(part.vertices * scale, part.faces, process=False)
            sc.add_geometry(mesh, node_name=f"grasp {gi}: {name}", geom_name=f"grasp {gi}: {name}",
                            transform=placed(pl["transform"]))
        for k, (c, a) in enumerate(zip(g["contacts"], g["axes"])):
            marker = trimesh.util.concatenate([trimesh.creation.icosphere(subdivisions=2, radius=MARKER_MM * scale),
                                               _rod(a, ROD_MM * scale, MARKER_MM / 4 * scale)])
            t = np.eye(4)
            t[:3, 3] = c
            sc.add_geometry(marker, node_name=f"grasp {gi}: clamp {k}", geom_name=f"grasp {gi}: clamp {k}",
                            transform=placed(t))
    return sc


def write_glb(doc, loaded, path):
    """Write ``design.glb`` (metres, glTF's unit) atomically."""
    from trimesh.exchange.gltf import export_glb

    def note_units(tree):
        tree["asset"]["extras"] = {"units": "m", "frame": "gripper (the reference grasp's frame)",
                                   "generator": "smcog"}

    store.write_bytes(export_glb(scene(doc, loaded, METRES_PER_MM), tree_postprocessor=note_units), path)
    return Path(path)


def segments(doc):
    """The STEP file's segments: ``(start, end, name)`` per clamp axis, then the frame."""
    out = []
    for gi, g in enumerate(doc["grasps"]):
        for k, (c, a) in enumerate(zip(g["contacts"], g["axes"])):
            c, a = np.asarray(c, float), np.asarray(a, float)
            out.append((c.tolist(), (c + ROD_MM * a / np.linalg.norm(a)).tolist(), f"grasp {gi} clamp {k}"))
    for axis, name in zip(np.eye(3), "xyz"):
        out.append(([0.0, 0.0, 0.0], (FRAME_MM * axis).tolist(), f"gripper frame {name}"))
    return out


def _write_step(spec, dst):
    """In the child process: the segments of ``spec`` (JSON) to STEP file ``dst``."""
    import gmsh

    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("design")
        for start, end, name in json.loads(Path(spec).read_text()):
            line = gmsh.model.occ.addLine(gmsh.model.occ.addPoint(*start), gmsh.model.occ.addPoint(*end))
            gmsh.model.occ.synchronize()
            gmsh.model.setEntityName(1, line, name)
        gmsh.model.occ.synchronize()
        gmsh.write(str(dst))
    finally:
        gmsh.finalize()


def write_step(doc, path):
    """Write ``design.step`` atomically (gmsh in a child process)."""
    path = Path(path)
    with store.atomic(path) as tmp:
        spec = tmp.with_suffix(".json")
        spec.write_text(json.dumps(segments(doc)))
        step = tmp.with_suffix(".step")
        try:
            why = shared(MODULE).run([spec, step], 120, step)
            if why is not None:
                raise RuntimeError(f"{path}: gmsh could not write the STEP file: {why}")
            step.replace(tmp)
        finally:
            spec.unlink(missing_ok=True)
            step.unlink(missing_ok=True)
    return path


if __name__ == "__main__":
    if sys.argv[1:] == [SERVE]:       # a Worker's child: one design after another
        serve(_write_step)
        sys.exit(0)
    _write_step(sys.argv[1], sys.argv[2])

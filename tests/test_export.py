"""The design for other tools: design.glb (metres, as glTF says) read back with trimesh and
design.step (mm) read back with gmsh put every design contact where the design says."""
import json
import struct
import subprocess
import sys

import numpy as np


def _glb_json(path):
    data = path.read_bytes()
    n = struct.unpack("<I", data[12:16])[0]
    return json.loads(data[20:20 + n])


def test_glb_places_every_part_and_contact_in_the_gripper_frame(plates_run):
    import trimesh

    doc = json.loads((plates_run / "design.json").read_text())
    scene = trimesh.load(plates_run / "design.glb", force="scene")
    assert _glb_json(plates_run / "design.glb")["asset"]["extras"]["units"] == "m"
    for gi, g in enumerate(doc["grasps"]):
        for name, pl in g["placements"].items():
            transform, geom = scene.graph[f"grasp {gi}: {name}"]
            mesh = scene.geometry[geom].copy()
            mesh.apply_transform(transform)
            tri = mesh.vertices[mesh.faces[pl["faces"]]]
            # each contact is its face's centroid: on the placed part, within 1 mm of the gripper's contact
            assert np.abs(tri.mean(axis=1) - np.array(g["contacts"]) / 1000).max() < 1e-3, name
        for k, c in enumerate(g["contacts"]):
            transform, geom = scene.graph[f"grasp {gi}: clamp {k}"]
            assert np.allclose(transform[:3, 3], np.array(c) / 1000)
            # the marker, in metres: its 40 mm rod along the clamp axis reaches 0.04 m from the contact
            assert 0.0399 < np.linalg.norm(scene.geometry[geom].vertices, axis=1).max() < 0.0401


def test_step_holds_every_contact_within_a_micrometre(plates_run, tmp_path):
    doc = json.loads((plates_run / "design.json").read_text())
    code = ("import gmsh, json, sys\n"
            "gmsh.initialize(readConfigFiles=False, interruptible=False)\n"
            "gmsh.option.setNumber('General.Terminal', 0)\n"
            "gmsh.model.occ.importShapes(sys.argv[1])\n"
            "gmsh.model.occ.synchronize()\n"
            "pts = [list(gmsh.model.getValue(0, t, [])) for _, t in gmsh.model.getEntities(0)]\n"
            "open(sys.argv[2], 'w').write(json.dumps(pts))\n"
            "gmsh.finalize()\n")
    out = tmp_path / "points.json"
    subprocess.run([sys.executable, "-c", code, str(plates_run / "design.step"), str(out)], check=True,
                   capture_output=True, timeout=120)
    points = np.array(json.loads(out.read_text()))
    contacts = np.array([c for g in doc["grasps"] for c in g["contacts"]])
    gap = np.linalg.norm(points[None, :, :] - contacts[:, None, :], axis=2).min(axis=1)
    assert gap.max() < 1e-3                                     # mm: 1 micrometre
    assert np.linalg.norm(points, axis=1).min() < 1e-9          # the gripper frame's origin
    # 2 vertices per segment: each clamp axis and the frame's x, y and z
    assert len(points) == 2 * (len(contacts) + 3)

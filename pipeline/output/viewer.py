"""The report's interactive 3D view.

* :func:`section`: an HTML section with a WebGL view (three.js 0.147.0, vendored in
  ``pipeline/output/vendor`` and inlined with its licence: no network, no other file), driven
  by ``viewer.js`` (this folder). Per grasp
  it shows every part it serves, placed in the gripper frame, as a shaded surface with
  its boundary band in a stronger colour (or, with "colour by sag", coloured by each
  vertex's sag from ``deflection.parquet``), and the clamps: a sphere at each contact, a
  rod along its axis, and per part its approach direction. Drag rotates, the wheel
  zooms, a right drag (or shift-drag) pans; a checkbox per part shows or hides it. After
  it has drawn a frame the page reads the pixels back and sets
  ``<body data-viewer-frames="N">`` (N frames drawn) only when the frame holds pixels
  other than the background, for headless checks.
* Display meshes: a part of more than :data:`MAX_TRIANGLES` triangles is decimated by
  vertex clustering (vertices snapped to a grid, merged, collapsed triangles dropped),
  with the cell grown until it fits, so the page stays small; the report says so.

The overlay (every part's outline seen along the gripper's z axis) is a PNG:
:func:`pipeline.output.figures.overlay_figure`.
"""
import base64
import hashlib
import html
import json
from pathlib import Path

import numpy as np

from ..core.geometry import collapsed
from .figures import CLAMP_COLOURS, natural_key, part_colour, placed_in_order

VENDOR = Path(__file__).resolve().parent / "vendor"
SCRIPT = Path(__file__).resolve().parent / "viewer.js"
THREE = VENDOR / "three-0.147.0.min.js"
THREE_SHA256 = "f34446bf875b5fb0dcd93819ffe1d9e182d46634ee855f5d904c6c4ac7cdbc95"
MAX_TRIANGLES = 40000


def decimate(vertices, faces, max_triangles=MAX_TRIANGLES):
    """Vertex clustering: ``(vertices (v, 3), faces (f, 3))`` with at most
    ``max_triangles`` faces (unchanged when it has no more)."""
    if len(faces) <= max_triangles:
        return vertices, faces
    size = float(np.ptp(vertices, axis=0).max())
    cell = size / np.sqrt(max_triangles)
    while True:
        key = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
        _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
        f = inv.reshape(-1)[faces]
        f = f[~collapsed(f)]
        f = np.unique(np.sort(f, axis=1), axis=0) if len(f) else f
        if len(f) <= max_triangles:
            return vertices[first], f
        cell *= 1.25


def _b64(a, dtype):
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode()


def vertex_sag(vertices, field):
    """The sag ``|w|`` (mm) at each of ``vertices (v, 3)`` (part coordinates): that of the
    nearest node of one placement's sag field (``deflection.parquet`` rows: ``x, y, z,
    w``; the shell's and the plate's nodes include the part's vertices).

    Returns
    -------
    (v,) float64
    """
    from scipy.spatial import cKDTree

    nodes = np.c_[field["x"], field["y"], field["z"]]
    return np.abs(np.asarray(field["w"], float))[cKDTree(nodes).query(vertices)[1]]


def scene_data(doc, loaded, bands, deflection=None):
    """The view's data (JSON-ready): per grasp its parts (placed vertices, faces, band
    flags per face, colour, and with ``deflection`` (``deflection.parquet``'s columns) the
    sag at each vertex, :func:`vertex_sag`) and clamps (contact, axis, per part approach)."""
    grasps, decimated = [], {}
    for gi, g in enumerate(doc["grasps"]):
        parts = []
        for pi, (name, pl) in enumerate(placed_in_order(g)):
            part = loaded[name]
            t = np.array(pl["transform"])
            band = np.zeros(len(part.faces), dtype=bool)
            band[np.asarray(bands.get(name, []), dtype=np.int64)] = True
            v, f = part.vertices, part.faces
            if len(f) > MAX_TRIANGLES:
                v, f = decimate(v, f)
                decimated[name] = (len(part.faces), len(f))
                band = np.zeros(len(f), dtype=bool)         # the band is not kept through clustering
            placed = v @ t[:3, :3].T + t[:3, 3]
            parts.append({"name": name, "colour": part_colour(pi),
                          "vertices": _b64(placed, np.float32), "faces": _b64(f, np.uint32),
                          "band": _b64(band, np.uint8),
                          "approach": pl["approach"]})
            if deflection is not None:
                mine = (deflection["grasp"] == gi) & (deflection["part"] == name)
                if mine.any():
                    parts[-1]["sag"] = _b64(vertex_sag(v, {c: deflection[c][mine] for c in "xyzw"}), np.float32)
        grasps.append({"parts": parts, "contacts": g["contacts"], "axes": g["axes"],
                       "size": float(max(np.ptp(np.frombuffer(base64.b64decode(p["vertices"]), np.float32)
                                                .reshape(-1, 3), axis=0).max() for p in parts))})
    return {"grasps": grasps, "clamp_colours": CLAMP_COLOURS}, decimated


def section(doc, loaded, bands, deflection=None):
    """The report's 3D section (HTML, with the vendored three.js inlined), or "" when the
    design has no grasp."""
    if not doc["grasps"]:
        return ""
    data, decimated = scene_data(doc, loaded, bands, deflection)
    three = THREE.read_text()
    licence = (VENDOR / "three-LICENSE").read_text().replace("*/", "* /")
    boxes = "".join(f'<h3>Grasp {gi}: {", ".join(html.escape(p) for p in sorted(g["parts"], key=natural_key))}</h3>'
                    f'<div id="viewer-toggles-{gi}" class="toggles"></div>'
                    f'<div id="viewer-{gi}" class="viewer"></div>' for gi, g in enumerate(doc["grasps"]))
    note = ("".join(f" {html.escape(n)}: {a:,} triangles shown as {b:,} (vertex clustering), without its band."
                    for n, (a, b) in decimated.items()))
    payload = json.dumps(data).replace("</", "<\\/")
    return ("<section><h2>The design in 3D (gripper frame, mm)</h2><p>Every part a grasp serves, placed in "
            "the gripper frame (its boundary band darker); each clamp a sphere at its contact and an arrow along "
            "its axis; per part an arrow in its colour for the approach direction. Drag to rotate, wheel to "
            f"zoom, right-drag or shift-drag to pan; the checkboxes show or hide a part (&ldquo;all&rdquo; and "
            f"&ldquo;none&rdquo; every part), and &ldquo;colour by "
            f"sag&rdquo; colours each part by its sag (dark: none, yellow: the grasp's largest).{note}</p>" + boxes
            + f'<script type="application/json" id="viewer-data">{payload}</script>'
            + f"<script>/* three.js 0.147.0 (npm package three), MIT licence:\n{licence}\n*/\n{three}</script>"
            + f"<script>{SCRIPT.read_text()}</script></section>")


def vendored_sha256():
    return hashlib.sha256(THREE.read_bytes()).hexdigest()

"""The report's interactive 3D view and the overlay figure.

* :func:`section`: an HTML section with a WebGL view (three.js 0.147.0, vendored in
  ``pipeline/vendor`` and inlined with its licence: no network, no other file). Per grasp
  it shows every part it serves, placed in the gripper frame, as a shaded surface with
  its boundary band in a stronger colour, and the clamps: a sphere at each contact, a
  rod along its axis, and per part its approach direction. Drag rotates, the wheel
  zooms, a right drag (or shift-drag) pans; a checkbox per part shows or hides it. After
  it has drawn a frame the page reads the pixels back and sets
  ``<body data-viewer-frames="N">`` (N frames drawn) only when the frame holds pixels
  other than the background, for headless checks.
* Display meshes: a part of more than :data:`MAX_TRIANGLES` triangles is decimated by
  vertex clustering (vertices snapped to a grid, merged, collapsed triangles dropped),
  with the cell grown until it fits, so the page stays small; the report says so.
* :func:`overlay_figure`: the paper's Fig. 8 made useful: every part's outline (its
  boundary edges) seen along the gripper's z axis, one colour per part, and the clamps at
  their common positions (PNG, for print).
"""
import base64
import hashlib
import html
import json
from pathlib import Path

import numpy as np

VENDOR = Path(__file__).resolve().parent / "vendor"
THREE = VENDOR / "three-0.147.0.min.js"
THREE_SHA256 = "f34446bf875b5fb0dcd93819ffe1d9e182d46634ee855f5d904c6c4ac7cdbc95"
MAX_TRIANGLES = 40000
COLOURS = ["#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#b07aa1", "#76b7b2", "#edc948", "#9c755f"]
CLAMP_COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]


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
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        f = np.unique(np.sort(f, axis=1), axis=0) if len(f) else f
        if len(f) <= max_triangles:
            return vertices[first], f
        cell *= 1.25


def _b64(a, dtype):
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode()


def scene_data(doc, loaded, bands):
    """The view's data (JSON-ready): per grasp its parts (placed vertices, faces, band
    flags per face, colour) and clamps (contact, axis, per part approach)."""
    grasps, decimated = [], {}
    for gi, g in enumerate(doc["grasps"]):
        parts = []
        for pi, (name, pl) in enumerate(g["placements"].items()):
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
            parts.append({"name": name, "colour": COLOURS[pi % len(COLOURS)],
                          "vertices": _b64(placed, np.float32), "faces": _b64(f, np.uint32),
                          "band": _b64(band, np.uint8),
                          "approach": pl["approach"]})
        grasps.append({"parts": parts, "contacts": g["contacts"], "axes": g["axes"],
                       "size": float(max(np.ptp(np.frombuffer(base64.b64decode(p["vertices"]), np.float32)
                                                .reshape(-1, 3), axis=0).max() for p in parts))})
    return {"grasps": grasps, "clamp_colours": CLAMP_COLOURS}, decimated


VIEWER_JS = r"""
(function () {
  var DATA = JSON.parse(document.getElementById("viewer-data").textContent);
  var frames = 0;
  function decode(b64, Type) {
    var s = atob(b64), n = s.length, u = new Uint8Array(n);
    for (var i = 0; i < n; i++) u[i] = s.charCodeAt(i);
    return new Type(u.buffer);
  }
  function view(gi, g) {
    var box = document.getElementById("viewer-" + gi);
    var w = box.clientWidth || 800, h = 520;
    var renderer = new THREE.WebGLRenderer({antialias: true, preserveDrawingBuffer: true});
    renderer.setSize(w, h);
    renderer.setClearColor(0xffffff, 1);
    box.appendChild(renderer.domElement);
    var scene = new THREE.Scene();
    scene.add(new THREE.AmbientLight(0xffffff, 0.45));
    var sun = new THREE.DirectionalLight(0xffffff, 0.7);
    sun.position.set(1, 1, 2);
    scene.add(sun);
    var size = g.size || 1000;
    var camera = new THREE.PerspectiveCamera(40, w / h, size / 100, size * 20);
    var target = new THREE.Vector3(0, 0, 0), dist = size * 1.6, theta = 0.6, phi = 0.9;
    var toggles = document.getElementById("viewer-toggles-" + gi);
    g.parts.forEach(function (p) {
      var pos = decode(p.vertices, Float32Array), idx = decode(p.faces, Uint32Array), band = decode(p.band, Uint8Array);
      var geo = new THREE.BufferGeometry();
      // unindexed, so each face carries its own colour (band or not)
      var nf = idx.length / 3, P = new Float32Array(nf * 9), C = new Float32Array(nf * 9);
      var base = new THREE.Color(p.colour), strong = new THREE.Color(p.colour).multiplyScalar(0.55);
      for (var f = 0; f < nf; f++) {
        var c = band[f] ? strong : base;
        for (var k = 0; k < 3; k++) {
          var v = idx[3 * f + k];
          P[9 * f + 3 * k] = pos[3 * v]; P[9 * f + 3 * k + 1] = pos[3 * v + 1]; P[9 * f + 3 * k + 2] = pos[3 * v + 2];
          C[9 * f + 3 * k] = c.r; C[9 * f + 3 * k + 1] = c.g; C[9 * f + 3 * k + 2] = c.b;
        }
      }
      geo.setAttribute("position", new THREE.BufferAttribute(P, 3));
      geo.setAttribute("color", new THREE.BufferAttribute(C, 3));
      geo.computeVertexNormals();
      var mesh = new THREE.Mesh(geo, new THREE.MeshLambertMaterial({vertexColors: true, side: THREE.DoubleSide,
                                                                     transparent: true, opacity: 0.85}));
      scene.add(mesh);
      var group = new THREE.Group();
      p.approach.forEach(function (a, k) {
        if (a[0] === 0 && a[1] === 0 && a[2] === 0) return;
        var c = g.contacts[k];
        group.add(new THREE.ArrowHelper(new THREE.Vector3(a[0], a[1], a[2]), new THREE.Vector3(c[0], c[1], c[2]),
                                        size * 0.06, new THREE.Color(p.colour).getHex()));
      });
      scene.add(group);
      var label = document.createElement("label");
      var cb = document.createElement("input");
      cb.type = "checkbox"; cb.checked = true;
      cb.onchange = function () { mesh.visible = group.visible = cb.checked; draw(); };
      label.appendChild(cb);
      label.appendChild(document.createTextNode(" " + p.name + " "));
      label.style.color = p.colour;
      toggles.appendChild(label);
    });
    g.contacts.forEach(function (c, k) {
      var col = new THREE.Color(DATA.clamp_colours[k % DATA.clamp_colours.length]);
      var ball = new THREE.Mesh(new THREE.SphereGeometry(size * 0.012, 16, 12), new THREE.MeshLambertMaterial({color: col}));
      ball.position.set(c[0], c[1], c[2]);
      scene.add(ball);
      var a = g.axes[k];
      scene.add(new THREE.ArrowHelper(new THREE.Vector3(a[0], a[1], a[2]), ball.position.clone(), size * 0.08,
                                      col.getHex()));
    });
    function draw() {
      var s = Math.sin(phi);
      camera.position.set(target.x + dist * s * Math.cos(theta), target.y + dist * s * Math.sin(theta),
                          target.z + dist * Math.cos(phi));
      camera.up.set(0, 0, 1);
      camera.lookAt(target);
      renderer.render(scene, camera);
      frames += 1;
    }
    var drag = null;
    renderer.domElement.addEventListener("mousedown", function (e) {
      drag = {x: e.clientX, y: e.clientY, pan: e.button === 2 || e.shiftKey}; e.preventDefault(); });
    renderer.domElement.addEventListener("contextmenu", function (e) { e.preventDefault(); });
    window.addEventListener("mouseup", function () { drag = null; });
    window.addEventListener("mousemove", function (e) {
      if (!drag) return;
      var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX; drag.y = e.clientY;
      if (drag.pan) {
        var right = new THREE.Vector3().setFromMatrixColumn(camera.matrix, 0);
        var up = new THREE.Vector3().setFromMatrixColumn(camera.matrix, 1);
        target.addScaledVector(right, -dx * dist / h).addScaledVector(up, dy * dist / h);
      } else {
        theta -= dx * 0.01;
        phi = Math.min(Math.PI - 0.01, Math.max(0.01, phi - dy * 0.01));
      }
      draw();
    });
    renderer.domElement.addEventListener("wheel", function (e) {
      dist *= Math.exp(e.deltaY * 0.001); e.preventDefault(); draw(); }, {passive: false});
    draw();
    return renderer;
  }
  function check(renderers) {
    // a frame counts only when it holds pixels other than the white background
    var drawn = renderers.some(function (r) {
      var gl = r.getContext(), w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
      var px = new Uint8Array(w * h * 4);
      gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
      for (var i = 0; i < px.length; i += 4) {
        if (px[i] < 250 || px[i + 1] < 250 || px[i + 2] < 250) return true;
      }
      return false;
    });
    document.body.dataset.viewerFrames = drawn ? String(frames) : "0";
  }
  try {
    var renderers = DATA.grasps.map(function (g, gi) { return view(gi, g); });
    requestAnimationFrame(function () { check(renderers); });
  } catch (err) {
    document.body.dataset.viewerFrames = "0";
    document.body.dataset.viewerError = String(err);
    throw err;
  }
})();
"""


def section(doc, loaded, bands):
    """The report's 3D section (HTML, with the vendored three.js inlined), or "" when the
    design has no grasp."""
    if not doc["grasps"]:
        return ""
    data, decimated = scene_data(doc, loaded, bands)
    three = THREE.read_text()
    licence = (VENDOR / "three-LICENSE").read_text().replace("*/", "* /")
    boxes = "".join(f'<h3>Grasp {gi}: {", ".join(html.escape(p) for p in g["parts"])}</h3>'
                    f'<div id="viewer-toggles-{gi}" class="toggles"></div>'
                    f'<div id="viewer-{gi}" class="viewer"></div>' for gi, g in enumerate(doc["grasps"]))
    note = ("".join(f" {html.escape(n)}: {a:,} triangles shown as {b:,} (vertex clustering), without its band."
                    for n, (a, b) in decimated.items()))
    payload = json.dumps(data).replace("</", "<\\/")
    return ("<section><h2>The design in 3D (gripper frame, mm)</h2><p>Every part a grasp serves, placed in "
            "the gripper frame (its boundary band darker); each clamp a sphere at its contact and an arrow along "
            "its axis; per part an arrow in its colour for the approach direction. Drag to rotate, wheel to "
            f"zoom, right-drag or shift-drag to pan; the checkboxes show or hide a part.{note}</p>" + boxes
            + f'<script type="application/json" id="viewer-data">{payload}</script>'
            + f"<script>/* three.js 0.147.0 (npm package three), MIT licence:\n{licence}\n*/\n{three}</script>"
            + f"<script>{VIEWER_JS}</script></section>")


def outline_edges(part):
    """Boundary edges of a part: ``(e, 2)`` vertex pairs used by one triangle."""
    pairs = np.sort(part.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    uniq, count = np.unique(pairs, axis=0, return_counts=True)
    return uniq[count == 1]


def overlay_figure(doc, loaded, gi, path):
    """Every part grasp ``gi`` serves seen along the gripper's z axis: outlines in one
    colour per part, the clamps at their common positions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from .report import _save

    g = doc["grasps"][gi]
    fig, ax = plt.subplots(figsize=(7, 5.5))
    for pi, (name, pl) in enumerate(g["placements"].items()):
        part = loaded[name]
        t = np.array(pl["transform"])
        v = part.vertices @ t[:3, :3].T + t[:3, 3]
        e = outline_edges(part)
        ax.add_collection(LineCollection(v[e][:, :, :2], colors=COLOURS[pi % len(COLOURS)], linewidths=0.8,
                                         label=name))
    c = np.array(g["contacts"])
    for k in range(len(c)):
        ax.scatter(c[k, 0], c[k, 1], s=80, marker="o", color=CLAMP_COLOURS[k % len(CLAMP_COLOURS)], zorder=3,
                   edgecolors="black", label=f"clamp {k}")
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_xlabel("gripper x (mm)")
    ax.set_ylabel("gripper y (mm)")
    ax.set_title(f"grasp {gi}: every part it serves, seen along the gripper's z axis", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    # the legend right of the axes holds the part names, of any length: the saved image
    # grows to hold it (tight_layout leaves a legend outside the axes cut off)
    _save(fig, path, bbox_inches="tight")


def vendored_sha256():
    return hashlib.sha256(THREE.read_bytes()).hexdigest()

"""The report's 3D view in a real headless Chromium with WebGL (SwiftShader): it draws a
frame that holds the parts, with no console error and no network; the page stays small on
doors4; the vendored three.js is the pinned one."""
import json
import re
import subprocess

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline.output import viewer

from helpers import chromium


def _dump(browser, url, profile):
    proc = subprocess.run([browser, "--headless", "--no-sandbox", "--use-angle=swiftshader",
                           "--enable-unsafe-swiftshader", "--virtual-time-budget=8000", f"--user-data-dir={profile}",
                           "--enable-logging=stderr", "--v=0", "--dump-dom", url],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", proc.stdout)
    assert body, proc.stdout[:500]
    return dict(re.findall(r'data-([\w-]+)="([^"]*)"', body.group(1))), proc


def test_viewer_draws_the_parts_in_headless_chromium(plates_run, tmp_path):
    attrs, proc = _dump(chromium(), (plates_run / "report.html").resolve().as_uri(), tmp_path / "profile")
    assert int(attrs.get("viewer-frames", "0")) > 0, attrs
    assert attrs["errors"] == "0" and "viewer-error" not in attrs
    assert not re.search(r"CONSOLE.*(Error|Uncaught|Refused)", proc.stderr)
    assert proc.stdout.count('class="toggle-all"') == proc.stdout.count('class="toggle-none"') == 1


def test_the_view_coloured_by_sag_draws_in_headless_chromium(plates_run, tmp_path):
    url = (plates_run / "report.html").resolve().as_uri() + "#sag"
    attrs, proc = _dump(chromium(), url, tmp_path / "profile")
    assert attrs.get("viewer-sag") == "on" and int(attrs.get("viewer-frames", "0")) > 0, attrs
    assert attrs["errors"] == "0" and "viewer-error" not in attrs


def test_the_page_can_load_nothing_from_outside(plates_run):
    page = (plates_run / "report.html").read_text()
    assert "default-src 'none'" in page                  # the browser refuses any request
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//|file:)""", page)
    assert "three.js 0.147.0" in page and "MIT License" in page


def test_the_view_holds_every_part_placed_in_the_gripper_frame(plates_run):

    doc = json.loads((plates_run / "design.json").read_text())
    page = (plates_run / "report.html").read_text()
    data = json.loads(re.search(r'<script type="application/json" id="viewer-data">(.*?)</script>', page,
                                re.S).group(1).replace("<\\/", "</"))
    field = pq.read_table(plates_run / "deflection.parquet").to_pydict()
    g, shown = doc["grasps"][0], data["grasps"][0]
    assert [p["name"] for p in shown["parts"]] == list(g["placements"])
    assert shown["contacts"] == g["contacts"]
    import base64
    for p in shown["parts"]:
        v = np.frombuffer(base64.b64decode(p["vertices"]), np.float32).reshape(-1, 3)
        f = np.frombuffer(base64.b64decode(p["faces"]), np.uint32).reshape(-1, 3)
        faces = g["placements"][p["name"]]["faces"]
        centroids = v[f[faces]].mean(axis=1)
        assert np.abs(centroids - np.array(g["contacts"])).max() < 0.01      # mm (float32)
        assert np.frombuffer(base64.b64decode(p["band"]), np.uint8).sum() > 0
        # each vertex's sag is the shell's |u| at that vertex (a corner node of the deck)
        sag = np.frombuffer(base64.b64decode(p["sag"]), np.float32)
        mine = [i for i, (k, n) in enumerate(zip(field["grasp"], field["part"])) if k == 0 and n == p["name"]]
        xyz = np.array([[field[c][i] for c in "xyz"] for i in mine])
        w = np.array([abs(field["w"][i]) for i in mine])
        t = np.array(g["placements"][p["name"]]["transform"])
        part_v = (v - t[:3, 3]) @ t[:3, :3]                       # back to part coordinates
        nearest = np.concatenate([np.linalg.norm(xyz[None] - part_v[k:k + 100, None], axis=2).argmin(axis=1)
                                  for k in range(0, len(part_v), 100)])
        assert np.linalg.norm(xyz[nearest] - part_v, axis=1).max() < 0.01   # mm: a node at every vertex
        assert sag == pytest.approx(w[nearest], rel=1e-5, abs=1e-9)
        assert sag.max() <= g["placements"][p["name"]]["sag_mm"] * (1 + 1e-6)


def test_decimation_keeps_a_big_part_under_the_limit():
    x = np.linspace(0, 1000, 301)
    xx, yy = np.meshgrid(x, x, indexing="ij")
    v = np.c_[xx.ravel(), yy.ravel(), np.zeros(xx.size)]
    n = len(x)
    a = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    f = np.concatenate([np.c_[a, a + n, a + n + 1], np.c_[a, a + n + 1, a + 1]])
    dv, df = viewer.decimate(v, f, 20000)
    assert len(f) == 180000 and 5000 < len(df) <= 20000
    assert np.ptp(dv, axis=0)[:2].min() > 990                              # still the whole sheet


def test_the_vendored_three_js_is_the_pinned_release():
    assert viewer.vendored_sha256() == viewer.THREE_SHA256


def test_the_doors4_page_stays_under_10_mb(shared, tmp_path):
    from pipeline import run
    from pipeline.core import config

    # the page holds the meshes, whatever the grasp: the distance-only rule's window grasp,
    # common to all four doors, is the quickest to find
    cfg = config.load(None, ["quality.beta=20000", "matches.position_tolerance_mm=0"])
    run.run(shared / "parts" / "doors4", tmp_path / "r", cfg, log=lambda m: None)
    size = (tmp_path / "r" / "report.html").stat().st_size
    assert size < 10 * 2 ** 20, size


def test_the_view_lists_a_grasps_parts_in_natural_order_each_in_its_own_colour():
    from types import SimpleNamespace

    names = [f"plate_{i}" for i in (10, 2, 1, 33, 11)]
    tri = SimpleNamespace(vertices=np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0]]), faces=np.array([[0, 1, 2]]))
    pl = {"transform": np.eye(4).tolist(), "approach": [[0, 0, 1]] * 3}
    doc = {"grasps": [{"parts": names, "placements": {n: pl for n in names}, "contacts": [[0, 0, 0]] * 3,
                       "axes": [[0, 0, 1]] * 3}]}
    data, _ = viewer.scene_data(doc, {n: tri for n in names}, {})
    parts = data["grasps"][0]["parts"]
    assert [p["name"] for p in parts] == ["plate_1", "plate_2", "plate_10", "plate_11", "plate_33"]
    assert len({p["colour"] for p in parts}) == 5

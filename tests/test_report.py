"""The run report opens offline in a real headless browser, with every figure and part."""
import re
import subprocess

from pipeline.mesh import examples

from helpers import chromium


def test_report_is_self_contained(plates_run):
    page = (plates_run / "report.html").read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//|file:)""", page), "no external resource"
    for name in examples.SHAPES:
        assert page.count(name) >= 4         # parts table, design, Fig. 6, Fig. 7
    assert "rotary DoF needed" in page and "(Fig. 6)" in page and "(Fig. 7)" in page
    assert "Physics per part" in page and page.count("sag under its own weight") == 0   # titles are in the PNGs
    assert len(list((plates_run / "figures" / "sag").glob("*.png"))) == len(examples.SHAPES)
    assert (plates_run / "figures" / "clamps.json").exists()


def test_report_in_headless_chromium(plates_run, tmp_path):
    browser = chromium()
    url = (plates_run / "report.html").resolve().as_uri()
    proc = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000",
                           f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0",
                           "--dump-dom", url], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", proc.stdout)
    assert body, proc.stdout[:500]
    attrs = dict(re.findall(r'data-(\w+)="([^"]*)"', body.group(1)))
    # 3 boundary bands, 3 distributions, one grasp on 3 parts, its 3 sag maps and its overlay
    assert int(attrs["images"]) == 13 and attrs["loaded"] == attrs["images"], attrs
    assert attrs["errors"] == "0"
    assert not re.search(r"CONSOLE.*(Error|Uncaught)", proc.stderr)
    for name in examples.SHAPES:
        assert name in proc.stdout


def test_design_carries_approach_directions_and_rotary_dof(plates_run):
    """The design stage (not only the report) gives, per clamp and part, the approach
    direction: a unit vector in the sheet's plane at the contact (perpendicular to the
    clamp's normal there), and per clamp whether a rotary DoF is needed."""
    import json

    import numpy as np
    import pyarrow.parquet as pq

    doc = json.loads((plates_run / "design.json").read_text())
    rows = pq.read_table(plates_run / "design.parquet").to_pylist()
    for gi, g in enumerate(doc["grasps"]):
        assert len(g["approach_spread_deg"]) == 3 and len(g["rotary_dof"]) == 3
        assert g["rotary_dof"] == [s > 30.0 for s in g["approach_spread_deg"]]
        for name, pl in g["placements"].items():
            r = np.array(pl["transform"])[:3, :3]
            for k in range(3):
                a = np.array(pl["approach"][k])
                assert abs(np.linalg.norm(a) - 1) < 1e-9
                assert abs(a @ (r @ np.array(pl["normals"][k]))) < 1e-9
                row = next(x for x in rows if x["grasp"] == gi and x["part"] == name and x["clamp"] == k)
                assert np.allclose([row["approach_x"], row["approach_y"], row["approach_z"]], a)
                assert row["rotary_dof"] == g["rotary_dof"][k]

"""The run report opens offline in a real headless browser, with every figure and part."""
import json
import re
import subprocess

import pytest

from pipeline.mesh import examples
from pipeline.output import report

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


def test_the_parts_table_is_in_natural_order_with_the_thickness_the_physics_assumed(plates_run):
    assert sorted(["plate_10", "plate_2", "plate_1", "plate_11"], key=report.natural_key) == \
        ["plate_1", "plate_2", "plate_10", "plate_11"]
    page = (plates_run / "report.html").read_text()
    table = page[page.index("<h2>Parts</h2>"):]
    table = table[:table.index("</table>")]
    rows = re.findall(r"<tr><td>([^<]*)</td>", table)
    assert rows == sorted(examples.SHAPES, key=report.natural_key)
    # the example plates are open surfaces: no measured thickness, the physics' 1 mm shown as assumed
    assert "nan" not in table and table.count("assumed (physics.thickness_mm)") == len(examples.SHAPES)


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



def _pngs(out):
    return sorted(str(p.relative_to(out)) for p in (out / "figures").rglob("*.png"))


def _rerun(family, folder, out, sets):
    """``folder`` (a complete run) copied to ``out`` and run again with ``sets``."""
    import shutil

    from pipeline import run
    from pipeline.core import config

    shutil.copytree(folder, out)
    cfg = config.load(run.Path(__file__).resolve().parent.parent / "configs" / "default.toml",
                      ["quality.beta=20000", *sets])
    return run.run(family, out, cfg, log=lambda m: None)


def test_figures_off_draws_none_and_on_again_draws_all(example_family, plates_run, tmp_path):
    """report.figures = false leaves no PNG and no image in the page (tables and the 3D
    view stay); switched on again, the report draws every figure, the bands' included."""
    _rerun(example_family, plates_run, tmp_path / "off", ["report.figures=false"])
    page = (tmp_path / "off" / "report.html").read_text()
    assert _pngs(tmp_path / "off") == [] and "<img" not in page
    assert "report.figures = false" in page and "rotary DoF needed" in page and 'class="viewer"' in page
    _rerun(example_family, tmp_path / "off", tmp_path / "on", [])
    assert _pngs(tmp_path / "on") == _pngs(plates_run) and len(_pngs(plates_run)) == 13
    assert (tmp_path / "on" / "report.html").read_text().count("<img") == 13


def test_a_new_band_redraws_its_figure(example_family, plates_run, tmp_path):
    """The band figures are drawn once per band: a rerun with other boundary layers draws
    them again (the boundary stage removes those of the old band)."""
    _rerun(example_family, plates_run, tmp_path / "r", ["boundary.layers=4"])
    for name in examples.SHAPES:
        png = f"figures/boundary/{name}.png"
        assert (tmp_path / "r" / png).read_bytes() != (plates_run / png).read_bytes(), name


def test_the_page_says_which_gripper_serves_which_part(plates_run):
    page = (plates_run / "report.html").read_text()
    doc = json.loads((plates_run / "design.json").read_text())
    table = page.split("<h2>Which gripper serves which part</h2>")[1].split("</section>")[0]
    for name in doc["grasps"][0]["placements"]:
        assert f"<td>{name}</td><td>grasp 0</td>" in table


def test_the_served_table_of_40_parts_is_in_natural_order_and_names_the_uncovered():
    from pipeline.output.report import served_rows

    names = [f"plate_{i}" for i in range(1, 41)]
    pl = {"epsilon": 0.5, "sag_mm": 3.0, "safety_factor": 4.0, "position_error_mm": [1.0, 2.0, 0.5]}
    doc = {"grasps": [{"placements": {n: pl for n in names[:25]}, "quality": {n: 0.9 for n in names[:25]}},
                      {"placements": {n: pl for n in names[25:39]}, "quality": {n: 0.8 for n in names[25:39]}}]}
    rows = served_rows(doc, reversed(names))
    assert [r["part"] for r in rows] == names
    assert [r["gripper"] for r in rows] == ["grasp 0"] * 25 + ["grasp 1"] * 14 + ["none (uncovered)"]
    assert rows[30]["q"] == 0.8 and rows[0]["largest position error (mm)"] == 2.0


def test_40_parts_of_a_grasp_get_40_colours():
    from pipeline.output.figures import COLOURS, part_colour

    colours = [part_colour(i) for i in range(40)]
    assert colours[:len(COLOURS)] == COLOURS and len(set(colours)) == 40
    assert all(len(c) == 7 and c.startswith("#") for c in colours)


def test_past_five_warnings_the_rest_fold_into_one_line():
    from pipeline.output.report import _warnings

    page = _warnings([f"part plate_{i}: the linear sag passes the sheet's thickness" for i in range(40)])
    shown, folded = page.split("<details")
    assert shown.count("warning: ") == 5 and "35 more warnings</summary>" in folded and folded.count("warning: ") == 35
    assert "<details" not in _warnings(["a", "b"])


def test_the_drawer_draws_on_every_core_without_rerunning_the_callers_script(tmp_path):
    """A script with no ``if __name__ == "__main__"`` guard queues 8 jobs: they run in
    children that do not import the script (its top level ran once), and all are done."""
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    marker, made = tmp_path / "ran.txt", tmp_path / "made"
    script = tmp_path / "user_script.py"
    script.write_text(f"import os, sys\nsys.path.insert(0, {str(root)!r})\n"
                      f"open({str(marker)!r}, 'a').write('x')\n"
                      "from pipeline.output import figures\n"
                      "d = figures.Drawer(workers=2)\n"
                      f"for i in range(8): d.add(os.mkdir, os.path.join({str(made)!r} + str(i)))\n"
                      "d.wait()\n")
    subprocess.run([sys.executable, str(script)], check=True, timeout=120)
    assert marker.read_text() == "x"
    assert all(Path(f"{made}{i}").is_dir() for i in range(8))


def test_a_figure_that_fails_in_a_child_raises_here(tmp_path):
    import os

    from pipeline.output import figures

    d = figures.Drawer(workers=2)
    for i in range(8):
        d.add(os.mkdir, str(tmp_path / "missing" / str(i)))
    with pytest.raises(RuntimeError, match="a figure failed in its child process.*FileNotFoundError"):
        d.wait()

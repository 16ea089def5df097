"""Stage 8, report: one self-contained HTML page (``report.html``, opens offline) and its
PNG figures, for a tooling engineer to inspect a design.

* Fig. 6: the boundary band of every part (every figure is :mod:`pipeline.output.figures`'s);
* Fig. 7: the VBQM distribution of every part with the search window;
* Fig. 8: every chosen grasp in 3D on every part it serves: clamp positions and axes;
* the design table: contacts and axes in the gripper frame, and per part and clamp the
  distance error, the axis angle, the approach direction and whether that clamp needs a
  rotary degree of freedom (computed by the design stage, :func:`pipeline.design.gripper.approaches`).

Figures are embedded as data URIs: the page needs no network and no other file.
"""
import base64
import html
import json
import re
from pathlib import Path


from ..core import store
from ..design import gripper, physics
from ..join import descent
from . import figures, viewer
from .figures import natural_key


def clamp_table(doc):
    """Rows of the design table: one per grasp, part and clamp (approach directions and
    rotary DoF come from the design, :func:`pipeline.design.gripper.approaches`)."""
    rows = []
    for gi, g in enumerate(doc["grasps"]):
        for k in range(len(g["contacts"])):
            for name, pl in g["placements"].items():
                rows.append({
                    "grasp": gi, "clamp": k, "part": name, "window_source": pl["window_source"],
                    "level": pl.get("level", 0),
                    "contact": g["contacts"][k], "axis": g["axes"][k],
                    "distance_error": gripper.clamp_distance_error(pl["distance_error"], k, len(g["contacts"])), "axis_angle_deg": pl["axis_angle_deg"][k],
                    "approach": pl["approach"][k], "approach_spread_deg": g["approach_spread_deg"][k],
                    "rotary_dof": g["rotary_dof"][k],
                    "clamp_load_n": pl["clamp_load_n"][k] if pl.get("clamp_load_n") else None,
                    "position_error_mm": pl["position_error_mm"][k] if "position_error_mm" in pl else None,
                })
    return rows


def served_rows(doc, names):
    """One row per part (natural order): the gripper (grasp) that serves it and how well,
    or none for a part the design leaves uncovered; the table a reader of a 40-part
    family's cover looks a part up in."""
    rows = []
    for name in sorted(names, key=natural_key):
        serving = [(gi, g) for gi, g in enumerate(doc["grasps"]) if name in g["placements"]]
        if not serving:
            rows.append({"part": name, "gripper": "none (uncovered)", "q": "", "epsilon": "", "sag (mm)": "",
                         "safety factor": "", "largest position error (mm)": ""})
        for gi, g in serving:
            pl = g["placements"][name]
            sag = pl.get("sag_mm")
            rows.append({"part": name, "gripper": f"grasp {gi}", "q": g["quality"][name],
                         "epsilon": pl.get("epsilon", ""),
                         "sag (mm)": pl.get("sag_reason", "") if sag is None else sag,
                         "safety factor": pl.get("safety_factor", ""),
                         "largest position error (mm)": max(pl.get("position_error_mm") or [float("nan")])})
    return rows


def physics_rows(g):
    """Per placement of a grasp: its physics (:mod:`pipeline.design.physics`)."""
    return [{"part": name, "mass (kg)": pl["mass_kg"], "thickness (mm)": pl["thickness_mm"],
             "epsilon": pl["epsilon"] if not pl["epsilon_reason"] else f"0 ({pl['epsilon_reason']})",
             "largest clamp load (N)": max(pl["clamp_load_n"]) if pl["clamp_load_n"] else pl["load_reason"],
             "worst acceleration": pl["load_direction"], "safety factor": pl["safety_factor"],
             "sag (mm)": pl["sag_mm"] if pl["sag_mm"] is not None else pl.get("sag_reason"),
             "largest position error (mm)": max(pl["position_error_mm"]),
             "sag model": pl["sag_model"]}
            for name, pl in figures.placed_in_order(g)]


SHOWN_WARNINGS = 5    # the page's first warnings; the rest fold into one line (a 40-part family's)


def _warnings(warnings):
    """The run's warnings at the top of the page: the first :data:`SHOWN_WARNINGS`, then the
    rest folded (``<details>``), so that 40 parts' warnings do not push the design off the
    first screen."""
    items = [f'<p class="warn">warning: {html.escape(w)}</p>' for w in warnings]
    if len(items) <= SHOWN_WARNINGS:
        return "".join(items)
    return ("".join(items[:SHOWN_WARNINGS]) + f'<details class="warn"><summary>{len(items) - SHOWN_WARNINGS} '
            f'more warnings</summary>{"".join(items[SHOWN_WARNINGS:])}</details>')


def _img(path, alt):
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"
    return html.escape(str(v))


def _table(rows, columns):
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(r[c])}</td>" for c in columns) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


PHYSICS_NOTE = ("<p>Physics (pipeline/design/physics.py): epsilon is the Ferrari-Canny L1 quality of the clamps' "
                "linearised bilateral friction cones (wrench torques over the part's radius); a clamp's load is "
                "the normal force its jaws press with to hold the part's weight plus physics.acceleration_g in "
                "the worst axis direction of the gripper frame, the load distribution minimising the largest "
                "(linear program); safety factor = physics.clamp_force_n / the largest load; sag is the "
                "largest displacement under the part's own weight (the sag model column: CalculiX S6 shells on "
                "the part in 3D, whose deck is fe/grasp-&lt;g&gt;/&lt;part&gt;.inp, or the Kirchhoff plate on the "
                "part projected onto its best-fit plane), each clamp holding a pad of physics.pad_radius_mm; "
                "position error is each contact's distance after the "
                "best-fit rigid alignment of the part's contacts onto the gripper's.</p>")

CHECK = """<script>
// self-check for headless browsers: every figure decoded, no script error
window.addEventListener("error", function () {
  document.body.dataset.errors = String(Number(document.body.dataset.errors || 0) + 1); });
window.addEventListener("load", function () {
  var imgs = Array.from(document.images);
  document.body.dataset.images = String(imgs.length);
  document.body.dataset.loaded = String(imgs.filter(function (i) {
    return i.complete && i.naturalWidth > 0; }).length);
  document.body.dataset.errors = document.body.dataset.errors || "0"; });
</script>"""

# the page may load nothing: every script, style and image is inline (a data URI)
CSP = ("<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; script-src 'unsafe-inline'; "
       "style-src 'unsafe-inline'; img-src data:\">")

STYLE = """<style>
body { font: 14px/1.4 sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 12px; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
img { max-width: 100%; margin: 0.3em 0; } .warn { color: #b2182b; }
.viewer { width: 100%; max-width: 1000px; height: 520px; border: 1px solid #ccc; } .toggles label { margin-right: 1em; }
section { border-top: 1px solid #ddd; margin-top: 1.5em; }
</style>"""


def _descent_section(d):
    """How far below the window the search went (pipeline.join.descent), one row per level."""
    if not d.get("enabled"):
        return ("<section><h2>Search below the window</h2><p>Off (descent.enabled = false): the search "
                "kept the paper's single window.</p></section>")
    if not d.get("ran"):
        return ("<section><h2>Search below the window</h2><p>Not needed: the window holds a grasp "
                "common to all parts.</p></section>")
    rows = [{"level": v["level"], "leader Q from": v["q_hi"], "leader Q to": v["q_lo"], "cells": v["cells"],
             **{f"{p}: kept / compatible": f"{v['candidates'][p]:,} / {v['compatible'][p]:,}" for p in v["candidates"]},
             "seconds": v["seconds"], "join seconds": v["join_seconds"], "common": v["common"]}
            for v in d["levels"]]
    exact = ("Every compatible grasp was kept, so the statement is exact." if d["exact"] else
             "Cells held more compatible grasps than descent.per_cell keeps; the best of each "
             "were searched.")
    return (f"<section><h2>Search below the window</h2><p>Led by {html.escape(d['leader'])} (the fewest "
            f"candidates in the window): {len(d['levels'])} levels, down to Q = {d['lowest_q']:.4g}; "
            f"{html.escape(descent.verdict(d))}. {exact}</p>" + (_table(rows, list(rows[0])) if rows else "") + "</section>")


def _clamps_search_section(record):
    """What the clamps search tried (candidates.clamps = auto; pipeline.clamps_search), one row per n."""
    t = record["targets"]
    rows = [{"clamps": r["clamps"], "status": r["status"], "grippers": r["grippers"], "worst-part q": r["worst_q"],
             "least epsilon": r["least_epsilon"], "largest sag (mm)": r["largest_sag_mm"],
             "least safety factor": r["least_safety_factor"], "seconds": r["seconds"], "why": r["reason"]}
            for r in record["tried"]]
    rows = [{k: "" if v is None else v for k, v in r.items()} for r in rows]
    verdict = (f"the design below has {record['chosen']} clamps, the fewest that meet both targets on every part"
               if record["met"] else
               f"no n from 3 to {record['max_clamps']} met both targets: the design below is the closest, "
               f"n = {record['chosen']}")
    return ("<section><h2>Number of clamps (candidates.clamps = auto)</h2>"
            f"<p>Targets on every placement: sag at most {t['max_sag_mm']:g} mm (physics.max_sag_mm), safety factor "
            f"at least {t['min_safety_factor']:g} (physics.min_safety_factor). Each n's run is in "
            f"<code>clamps-&lt;n&gt;/</code>; {html.escape(verdict)}.</p>" + _table(rows, list(rows[0])) + "</section>")


def write(out, loaded, result, doc, draw=True, reuse=False, drawer=None):
    """Write ``out/report.html`` and (``draw``) the Fig. 7 and Fig. 8 PNGs; return the report path.

    Parameters
    ----------
    out : Path
        The run folder (its Parquet tables and boundary figures are read).
    loaded : list of pipeline.mesh.parts.Part
    result : dict
        The run summary.
    doc : dict
        The design document.
    draw : bool
        ``report.figures``: draw the PNGs (the band figures, Fig. 6, are drawn before);
        without, the page says so at its top and holds the tables and the 3D view.
    reuse : bool
        Keep a figure already in ``out`` rather than draw it again (the clamps search's
        report of a run whose figures are drawn).
    drawer : pipeline.output.figures.Drawer, optional
        Draws the figures (with any it was given before: the band figures), all at once on
        every core before the page is put together; a new one by default.
    """
    import pyarrow.parquet as pq

    out = Path(out)
    by_name = {p.name: p for p in loaded}
    table = pq.read_table(out / "quality" / "histogram.parquet")
    hist = {c: table[c].to_numpy(zero_copy_only=False) for c in table.column_names}
    windows = {r["part"]: r for r in pq.read_table(out / "quality" / "windows.parquet").to_pylist()}
    parts_rows = sorted(pq.read_table(out / "parts.parquet").to_pylist(), key=lambda r: natural_key(r["part"]))
    for r in parts_rows:        # an open surface has no measured thickness: the physics assumes one
        part = by_name[r["part"]]
        r["thickness_mm"] = physics.thickness_mm(part, doc["config"])
        r["thickness"] = ("measured (2V/A)" if r["thickness_mm"] == part.thickness_mm
                          else "assumed (physics.thickness_mm)")
    deflection = None
    if (out / "deflection.parquet").exists():
        t = pq.read_table(out / "deflection.parquet")
        deflection = {c: t[c].to_numpy(zero_copy_only=False) for c in t.column_names}
    sections = []
    drawer = drawer or figures.Drawer()
    shown = []      # (path, alt) of each figure on the page, in the order of its token

    def figure(path, alt, draw_it, *args):
        """A token for the figure at ``path`` (queued to be drawn by ``draw_it(*args, path)``),
        which becomes the image once every figure is drawn, or ''."""
        if not draw:
            return ""
        if draw_it is not None and not (reuse and Path(path).exists()):
            drawer.add(draw_it, *args, path)
        shown.append((path, alt))
        return f"\0{len(shown) - 1}\0"

    title = ("common grasp for all parts" if result["common"] else
             f"minimum cover: {result['grasps']} grasps" if result["grasps"] else "no design")
    warn = _warnings(result.get("warnings", []))
    sections.append(f"<h1>smcog run: {html.escape(title)}</h1>{warn}"
                    f"<p>{len(loaded)} parts; window Q_min = {result['window']['q_min']:.4g}, "
                    f"Q_max = {result['window']['q_max']:.4g}; {result['verified_placements']} placements "
                    f"verified; {result['seconds']['total']:.1f} s.</p>"
                    + ("" if draw else "<p>Figures off (report.figures = false): the tables and the 3D view "
                                       "only.</p>"))
    if result.get("clamps_search"):
        sections.append(_clamps_search_section(result["clamps_search"]))
    served = served_rows(doc, by_name)
    sections.append(f"<section><h2>Which gripper serves which part</h2><p>{len(doc['grasps'])} "
                    f"gripper{'s' if len(doc['grasps']) != 1 else ''} for {len(by_name)} parts.</p>"
                    + _table(served, list(served[0])) + "</section>")
    if doc["grasps"]:
        bands = {}
        for p in loaded:
            f = out / "boundary" / store.part_dir(p.name) / "data.parquet"
            if f.exists():
                bands[p.name] = pq.read_table(f, columns=["face"])["face"].to_numpy()
        overlays = []
        for gi in range(len(doc["grasps"])):
            overlays.append(figure(out / "figures" / "overlay" / f"grasp-{gi}.png", f"overlay of grasp {gi}",
                                   figures.overlay_figure, doc, by_name, gi))
        sections.append(viewer.section(doc, by_name, bands, deflection) + ("" if not draw else
                        "<section><h2>Overlay (the parts seen along the gripper's z axis)</h2>"
                        + "".join(overlays) + "</section>"))
    sections.append("<section><h2>Parts</h2>" + _table(parts_rows, [
        "part", "sheet", "triangles", "source_triangles", "thickness_mm", "thickness", "boundary_loops",
        "t_junction_edges", "components", "units"]) + "</section>")
    rows = clamp_table(doc) if doc["grasps"] else []
    if doc["grasps"]:
        html_g = []
        for gi, g in enumerate(doc["grasps"]):
            mine = [r for r in rows if r["grasp"] == gi]
            contacts = [{"clamp": k, "contact (mm)": g["contacts"][k], "axis": g["axes"][k],
                         "approach spread (deg)": next(r["approach_spread_deg"] for r in mine if r["clamp"] == k),
                         "rotary DoF needed": next(r["rotary_dof"] for r in mine if r["clamp"] == k)}
                        for k in range(len(g["contacts"]))]
            html_g.append(f"<h3>Grasp {gi}: serves {', '.join(html.escape(p) for p in sorted(g['parts'], key=natural_key))}</h3>"
                          + _table(contacts, list(contacts[0])) + _table(mine, [
                              "part", "window_source", "level", "clamp", "distance_error", "axis_angle_deg", "approach",
                              "approach_spread_deg", "rotary_dof", "clamp_load_n", "position_error_mm"]))
            if "epsilon" in next(iter(g["placements"].values())):
                phys = physics_rows(g)
                html_g.append("<h4>Physics per part</h4>" + _table(phys, list(phys[0])))
            for name, pl in figures.placed_in_order(g):
                html_g.append(f"<h4>grasp {gi} on {html.escape(name)}</h4>" + figure(
                    out / "figures" / "grasps" / f"{gi}-{store.part_name(name)}.png", f"grasp {gi} on {name}",
                    figures.grasp_figure, by_name[name], pl, gi))
                if deflection is not None:
                    mine = (deflection["grasp"] == gi) & (deflection["part"] == name)
                    if mine.any() and pl["sag_mm"] is not None:
                        html_g.append(figure(out / "figures" / "sag" / f"{gi}-{store.part_name(name)}.png",
                                             f"sag of grasp {gi} on {name}", figures.deflection_figure, by_name[name],
                                             pl, {c: v[mine] for c, v in deflection.items()}, gi))
        sections.append("<section><h2>Design (gripper frame, mm)</h2>"
                        "<p>Approach: the direction, in the gripper frame, from which each clamp slides "
                        f"onto the sheet edge on that part. A clamp whose approach directions spread by more "
                        f"than {gripper.ROTARY_DEG:.0f} deg over the parts needs a rotary degree of freedom.</p>"
                        + PHYSICS_NOTE
                        + "".join(html_g) + "</section>")
    fig6, fig7 = [], []
    for p in loaded:
        b = figures.boundary_path(out, p.name)
        if draw and (b.exists() or drawer.will_write(b)):
            fig6.append(f"<h4>{html.escape(p.name)}</h4>" + figure(b, f"boundary band of {p.name}", None))
        if draw and p.name in windows:
            mine = hist["part"] == p.name
            fig7.append(f"<h4>{html.escape(p.name)}</h4>" + figure(
                out / "figures" / "quality" / f"{store.part_name(p.name)}.png", f"VBQM distribution of {p.name}",
                figures.quality_figure, p.name, {c: v[mine] for c, v in hist.items()}, windows[p.name]))
    if draw:
        sections.append("<section><h2>Boundary bands (Fig. 6)</h2>" + "".join(fig6) + "</section>")
        sections.append("<section><h2>VBQM distributions and the window (Fig. 7)</h2>" + "".join(fig7)
                        + "</section>")
    sections.append("<section><h2>Window per part</h2>" + _table(list(windows.values()), [
        "part", "boundary_triangles", "q_max_part", "q_min_part", "window_source", "candidates"]) + "</section>")
    sections.append(_descent_section(result.get("descent") or {}))
    page = ("<!doctype html><html><head><meta charset=\"utf-8\">" + CSP + "<title>smcog report</title>" + STYLE
            + "</head><body>" + "".join(sections) + CHECK + "</body></html>")
    drawer.wait()
    page = re.sub("\0(\\d+)\0", lambda m: _img(*shown[int(m.group(1))]), page)
    store.write_text(page, out / "report.html")
    store.write_text(json.dumps(rows, indent=1), out / "figures" / "clamps.json")
    return out / "report.html"


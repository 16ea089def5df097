"""Every figure (PNG) a person checks a run by, one function each, written atomically:

* :func:`boundary_band`: the boundary band of each part (the paper's Fig. 6), in two views
  along its principal axes (largest extent across; the second view shows the bends and
  flanges edge-on): every triangle of the sheet in light grey, the band coloured by layer
  (layer 1, the boundary triangles, darkest);
* :func:`quality_figure`: a part's VBQM distribution with the window (Fig. 7);
* :func:`grasp_figure`: a grasp on one part in 3D, clamp positions and axes (Fig. 8);
* :func:`overlay_figure`: every part a grasp serves seen along the gripper's z axis, their
  outlines (boundary edges) in one colour per part and the clamps at their common positions;
* :func:`deflection_figure`: the sag of one placement over the part's best-fit plane.

matplotlib draws off screen (the Agg backend, :func:`pyplot`); the colours of the parts and
of the clamps (:func:`part_colour`, :data:`CLAMP_COLOURS`) are the 3D view's too. A run's
figures are drawn on every core by a :class:`Drawer`.
"""
import io
import os
import pickle
import re
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from ..core import progress, store
from ..core.geometry import boundary_edges
from ..design.physics import best_fit_plane

COLOURS = ["#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#b07aa1", "#76b7b2", "#edc948", "#9c755f"]   # parts
CLAMP_COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]                     # clamp k


def natural_key(name):
    """Sort key of a part name in natural order: its digit runs compare as numbers
    (plate_2 before plate_10)."""
    return [(0, int(t), t) if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", name)]


def placed_in_order(grasp):
    """The ``(name, placement)`` pairs of a design grasp in natural order of the names: the
    order (and the colours, :func:`part_colour`) of the parts in every view of it."""
    return sorted(grasp["placements"].items(), key=lambda item: natural_key(item[0]))


def part_colour(i):
    """The colour of the ``i``-th part of a grasp (hex): :data:`COLOURS`, then hues a golden
    angle apart, so a grasp of 40 parts has 40 colours, none repeated."""
    import colorsys

    if i < len(COLOURS):
        return COLOURS[i]
    r, g, b = colorsys.hls_to_rgb((i - len(COLOURS)) * 0.6180339887498949 % 1.0, 0.42, 0.7)
    return "#" + "".join(f"{round(c * 255):02x}" for c in (r, g, b))


def pyplot():
    """``matplotlib.pyplot`` on the off-screen Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path, dpi=80, bbox_inches=None):
    """Write figure ``fig`` as a PNG at ``path`` (atomically) and close it."""
    plt = pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png", bbox_inches=bbox_inches)
    plt.close(fig)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    store.write_bytes(buf.getvalue(), path)


POOL_FIGURES = 8    # from this many figures on, a Drawer draws them in worker processes


class Drawer:
    """Draws queued figures, each ``fn(*args)`` with ``fn`` a figure function of this module
    (it writes its own PNG), on every core.

    matplotlib holds the GIL while it lays a figure out, so threads would draw one at a
    time: :meth:`wait` draws in child processes, one per core, each
    ``python -m pipeline.output.figures <jobs>`` (as the CAD mesher runs), with every
    ``workers``-th figure. A child is a fresh interpreter: no thread of the run is forked
    (nor DuckDB's nor numba's state), and unlike multiprocessing's ``spawn`` it does not
    import the caller's main script, whatever that script does at its top level. Starting
    them costs about a second, so fewer than :data:`POOL_FIGURES` figures are drawn here,
    one after another. A figure that fails raises here, with the child's last error line.
    """

    def __init__(self, workers=None, log=None):
        self.workers = workers or len(os.sched_getaffinity(0))
        self.log = log          # the run's log: progress as figures are written
        self.jobs = []

    def add(self, fn, *args):
        """Queue ``fn(*args)``; its last argument is the path of the PNG it writes."""
        self.jobs.append((fn, args))

    def will_write(self, path):
        """Whether a queued figure writes ``path``."""
        return any(Path(args[-1]) == Path(path) for _, args in self.jobs)

    def wait(self):
        """Draw every queued figure; return when all are written."""
        jobs, self.jobs = self.jobs, []
        if not jobs:
            return
        done = [0]
        lock = threading.Lock()

        def drawn():
            with lock:
                done[0] += 1
                if self.log is not None:
                    progress.report(self.log, "report: figures", done[0], len(jobs), "figures")
        if self.log is not None:
            progress.report(self.log, "report: figures", 0, len(jobs), "figures")
        if len(jobs) < POOL_FIGURES or self.workers < 2:
            for fn, args in jobs:
                fn(*args)
                drawn()
            return
        workers = min(self.workers, len(jobs))
        env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
        with tempfile.TemporaryDirectory(prefix="smcog-figures-") as tmp:
            children = []
            for w in range(workers):
                todo, errors = Path(tmp) / f"jobs-{w}.pickle", Path(tmp) / f"errors-{w}.txt"
                todo.write_bytes(pickle.dumps(jobs[w::workers]))
                with open(errors, "w") as err:
                    children.append((subprocess.Popen([sys.executable, "-m", __name__, str(todo)], env=env, text=True,
                                                      stdout=subprocess.PIPE, stderr=err), errors))
            readers = [threading.Thread(target=lambda out: [drawn() for _ in out], args=(child.stdout,))
                       for child, _ in children]
            for r in readers:
                r.start()
            for (child, _), r in zip(children, readers):     # every child ends before any error is raised
                r.join()
                child.wait()
            for child, errors in children:
                if child.returncode != 0:
                    lines = [ln for ln in errors.read_text().splitlines() if ln.strip()]
                    raise RuntimeError(f"a figure failed in its child process (exit {child.returncode}): "
                                       + (lines[-1] if lines else "no message"))


def _principal_frame(vertices):
    c = vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(vertices - c, full_matrices=False)
    return (vertices - c) @ vt.T


def boundary_band(part, band, path):
    """Write the PNG of one part's boundary band.

    Parameters
    ----------
    part : pipeline.mesh.parts.Part
    band : dict
        The part's boundary table columns (``face``, ``layer``).
    path : Path
    """
    plt = pyplot()
    from matplotlib.collections import PolyCollection

    uv = _principal_frame(part.vertices)
    tri = uv[part.faces]
    draw = np.argsort(-np.asarray(band["layer"]), kind="stable")   # layer 1 drawn last, on top
    face = np.asarray(band["face"])[draw]
    layer = np.asarray(band["layer"])[draw]
    m = int(layer.max()) if len(layer) else 1
    cmap = plt.get_cmap("inferno")
    colours = cmap(0.15 + 0.6 * (layer - 1) / max(m - 1, 1))
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2), gridspec_kw={"width_ratios": [3, 2]})
    for ax, (a, b), title in ((axes[0], (0, 1), "principal axes 1-2"), (axes[1], (0, 2), "principal axes 1-3")):
        ax.add_collection(PolyCollection(tri[:, :, [a, b]], facecolors="#dddddd", edgecolors="none", antialiased=False))
        ax.add_collection(PolyCollection(tri[face][:, :, [a, b]], facecolors=colours, edgecolors="none", antialiased=False))
        ax.autoscale_view()
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("mm")
    fig.suptitle(f"{part.name}: {len(face)} band triangles of {len(part.faces)} "
                 f"({int((layer == 1).sum())} on the boundary, {m} layers; {part.sheet})", fontsize=10)
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(0.15 + 0.6 * (k - 1) / max(m - 1, 1)))
               for k in range(1, m + 1)]
    axes[1].legend(handles, [f"layer {k}" for k in range(1, m + 1)], fontsize=7, loc="upper right")
    fig.subplots_adjust(left=0.05, right=0.98, bottom=0.1, top=0.9, wspace=0.15)   # fixed: tight_layout is slow
    save(fig, path, dpi=90)
    return Path(path)


def boundary_path(out, name):
    """``out/figures/boundary/<part>.png``, the part name quoted as in the partitions."""
    return Path(out) / "figures" / "boundary" / (store.part_name(name) + ".png")


DESIGN_FOLDERS = ("quality", "grasps", "overlay", "sag")   # drawn by every report
FOLDERS = ("boundary",) + DESIGN_FOLDERS                    # out/figures/<folder>/*.png


def clear(out, folders):
    """Remove the PNGs of ``out/figures/<folder>`` for each of ``folders`` (a subset of
    :data:`FOLDERS`), so that no figure of an earlier band or design stays behind."""
    for folder in folders:
        for png in (Path(out) / "figures" / folder).glob("*.png"):
            png.unlink()


def deflection_figure(part, pl, field, gi, path):
    """The sag of one placement: the deflection at the sag model's nodes over the part's
    best-fit plane, the pads, and where the sag is largest."""
    plt = pyplot()
    o, axes, _ = best_fit_plane(part)
    uv = (np.c_[field["x"], field["y"], field["z"]] - o) @ axes.T
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    sc = ax.scatter(uv[:, 0], uv[:, 1], c=np.abs(field["w"]), s=3, cmap="viridis", linewidths=0)
    fig.colorbar(sc, ax=ax, label="|deflection| (mm)")
    pads = (np.array(pl["points"]) - o) @ axes.T
    ax.scatter(pads[:, 0], pads[:, 1], marker="s", s=40, facecolors="none", edgecolors="#d62728", label="clamp pads")
    at = (np.array(pl["sag_at"]) - o) @ axes.T
    ax.scatter([at[0]], [at[1]], marker="x", s=60, color="#d62728", label=f"largest sag {pl['sag_mm']:.3g} mm")
    ax.set_aspect("equal")
    ax.set_title(f"grasp {gi} on {part.name}: sag under its own weight", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.1, top=0.93)   # fixed: tight_layout costs 0.1 s a figure
    save(fig, path)


def quality_figure(name, hist, window, path):
    """Fig. 7 for one part: sampled distribution, exact counts on the top, the window."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    exact = hist["exact"].astype(bool)
    s = {c: v[~exact] for c, v in hist.items()}
    e = {c: v[exact] for c, v in hist.items()}
    # densities (grasps per unit Q): the sampled and the exact bins differ in width
    if len(s["count"]):
        # the sampled bins tile [0, 1]: one filled step patch, not a bar (a patch) per bin
        o = np.argsort(s["q_lo"], kind="stable")
        lo, hi, n = s["q_lo"][o], s["q_hi"][o], s["count"][o]
        ax.stairs(np.where(n > 0, n / (hi - lo), np.nan), np.r_[lo, hi[-1:]], fill=True, color="#9db4cf",
                  label="all valid grasps (sampled)")
    if len(e["count"]):
        w = e["q_hi"] - e["q_lo"]
        ax.step(e["q_lo"], np.where(e["count"] > 0, e["count"] / w, np.nan), where="post", color="#b2182b",
                lw=0.8, label="counted exactly (top range)")
    ax.axvspan(window["window_q_min"], window["window_q_max"], color="#f4a582", alpha=0.5,
               label=f"window [{window['window_q_min']:.4g}, {window['window_q_max']:.4g}]")
    ax.set_yscale("log")
    ax.set_xlabel("Q = V / V_max")
    ax.set_ylabel("grasps per unit Q")
    ax.set_title(f"{name}: VBQM distribution ({window['candidates']:,} candidates in the window)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.14, top=0.91)
    save(fig, path)


def grasp_figure(part, pl, gi, path):
    """Fig. 8 for one grasp on one part: the sheet in 3D, clamp positions and axes."""
    plt = pyplot()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(6.5, 5))
    ax = fig.add_subplot(projection="3d")
    tri = part.vertices[part.faces]
    step = max(1, len(tri) // 6000)                 # keep the drawing light on big sheets
    ax.add_collection3d(Poly3DCollection(tri[::step], facecolors="#cccccc", edgecolors="none", alpha=0.35))
    pts, nrm = np.array(pl["points"]), np.array(pl["normals"])
    size = float(np.ptp(part.vertices, axis=0).max())
    for k in range(len(pts)):
        ax.scatter(*pts[k], color=CLAMP_COLOURS[k], s=40, depthshade=False, label=f"clamp {k}")
        a, b = pts[k] - 0.08 * size * nrm[k], pts[k] + 0.08 * size * nrm[k]
        ax.plot(*zip(a, b), color=CLAMP_COLOURS[k], lw=2)
    lo, hi = part.vertices.min(0), part.vertices.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_title(f"grasp {gi} on {part.name}", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.04, top=0.95)
    save(fig, path)


def overlay_figure(doc, loaded, gi, path):
    """Every part grasp ``gi`` serves seen along the gripper's z axis: outlines in one
    colour per part, the clamps at their common positions."""
    plt = pyplot()
    from matplotlib.collections import LineCollection

    g = doc["grasps"][gi]
    fig, ax = plt.subplots(figsize=(7, 5.5))
    for pi, (name, pl) in enumerate(placed_in_order(g)):
        part = loaded[name]
        t = np.array(pl["transform"])
        v = part.vertices @ t[:3, :3].T + t[:3, 3]
        e = boundary_edges(part.faces)
        ax.add_collection(LineCollection(v[e][:, :, :2], colors=part_colour(pi), linewidths=0.8, label=name))
    c = np.array(g["contacts"])
    for k in range(len(c)):
        ax.scatter(c[k, 0], c[k, 1], s=80, marker="o", color=CLAMP_COLOURS[k % len(CLAMP_COLOURS)], zorder=3,
                   edgecolors="black", label=f"clamp {k}")
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_xlabel("gripper x (mm)")
    ax.set_ylabel("gripper y (mm)")
    ax.set_title(f"grasp {gi}: every part it serves, seen along the gripper's z axis", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), ncol=1 + len(g["placements"]) // 25)
    # the legend right of the axes holds the part names, of any length: the saved image
    # grows to hold it (tight_layout leaves a legend outside the axes cut off)
    save(fig, path, bbox_inches="tight")


if __name__ == "__main__":      # a Drawer's child: draw the pickled jobs, a line per figure
    for _fn, _args in pickle.loads(Path(sys.argv[1]).read_bytes()):
        _fn(*_args)
        print("drawn", flush=True)

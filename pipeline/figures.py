"""Figures a person checks the run by: the boundary band of each part (the paper's Fig. 6).

Each part is drawn in two views along its principal axes (largest extent across; the
second view shows the bends and flanges edge-on): every triangle of the sheet in light
grey, the band coloured by layer (layer 1, the boundary triangles, darkest). Files are
written atomically, like every other output.
"""
from pathlib import Path

import numpy as np

from . import store


def _principal_frame(vertices):
    c = vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(vertices - c, full_matrices=False)
    return (vertices - c) @ vt.T


def boundary_band(part, band, path):
    """Write the PNG of one part's boundary band.

    Parameters
    ----------
    part : pipeline.parts.Part
    band : dict
        The part's boundary table columns (``face``, ``layer``).
    path : Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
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
    try:
        with store.atomic(path) as tmp:
            fig.savefig(tmp, dpi=90, format="png")
    finally:
        plt.close(fig)
    return Path(path)


def boundary_path(out, name):
    """``out/figures/boundary/<part>.png``, the part name quoted as in the partitions."""
    return Path(out) / "figures" / "boundary" / (store.part_name(name) + ".png")

"""Stage 4, candidates: every grasp in the window with its contacts, Q and feature vector.

Rows (one Parquet file per part): ``part, candidate`` (0 = highest Q), ``level`` (0: the
window; a descent level adds its own files, :mod:`pipeline.join.descent`), ``face_0..n-1``
(contact face ids in canonical order, n = ``candidates.clamps``), ``q``, ``v``, the
feature vector ``side_0..2``, ``polar_0..2``, ``azimuth_0..2`` (the reference triangle,
contacts 0-2) and its binned columns ``bin_0..2``; for n >= 4 also the list columns
``further_dist``, ``further_chirality``, ``further_polar``, ``further_azimuth``,
``further_height`` (contacts 3..n-1, see :mod:`pipeline.search.features`).

The features table holds every view of every candidate (see :mod:`pipeline.search.features`)
with the same columns, ``view`` added; the similarity join reads it.
"""
import numpy as np
import pyarrow as pa

from ..core import rule
from . import features, quality

VIEW_CHUNK = 1 << 18   # candidates whose feature views are built at once, at most
VIEW_ROWS = 1 << 21    # feature views built at once, about (a 6-clamp view is about 300 bytes, twice:
                       # the kernel's arrays and the table; step3's plate_b has 43 views per candidate)
VIEW_FIRST = 1 << 12   # n >= 4: candidates of the first chunk, before their views per candidate are known


def _lists(values):
    """A list column of the rows of ``values (c, m)``."""
    c, m = values.shape
    return pa.ListArray.from_arrays(pa.array(np.arange(c + 1, dtype=np.int32) * m),
                                    pa.array(np.ascontiguousarray(values).reshape(-1)))


def _name_column(name, rows):
    """The column ``part``: ``name`` ``rows`` times (one string array, built in C, not
    from a Python list of ``rows`` strings)."""
    return pa.repeat(pa.scalar(name, pa.string()), rows)


def feature_columns(sides, angles, h, dist=None, chirality=None, height=None):
    """The feature columns of grasps or views: ``side_k``, ``polar_k``, ``azimuth_k``, the
    side bins ``bin_k`` (bin width ``h``, :func:`pipeline.core.rule.side_bin`) and, given the
    further contacts' features, their list columns."""
    cols = {"side_0": sides[:, 0], "side_1": sides[:, 1], "side_2": sides[:, 2]}
    for k in range(3):
        cols[f"polar_{k}"] = angles[:, 2 * k]
        cols[f"azimuth_{k}"] = angles[:, 2 * k + 1]
    for k in range(3):
        cols[f"bin_{k}"] = rule.side_bin(sides[:, k], h)
    if dist is not None:
        cols["further_dist"] = _lists(dist)
        cols["further_chirality"] = _lists(chirality)
        cols["further_polar"] = _lists(angles[:, 6::2])
        cols["further_azimuth"] = _lists(angles[:, 7::2])
        cols["further_height"] = _lists(height)
    return cols


def build(w, band, window, cfg):
    """Candidates and feature views of one part: its grasps in the window (level 0).

    Parameters
    ----------
    w : pipeline.search.quality.PartQuality
        The part's filled triples (sorted positions) and values.
    band : dict
        The part's boundary table columns.

    Returns
    -------
    candidates, views : pyarrow.Table
    """
    keep = quality.in_window(w.values, window, w.name)
    return tables(w.name, w.order[w.subsets[keep]].astype(np.int64), w.values[keep], band, window, cfg)


def write_part(w, band, window, cfg, put_candidates, put_features, log):
    """Build part ``w``'s candidates and feature views (:func:`build`) and put them into
    their stage folders (:class:`pipeline.core.store.Partitions`), the two side by side (pyarrow
    releases the GIL); the part's grasps are freed. Returns its candidate count."""
    from concurrent.futures import ThreadPoolExecutor

    cand, view = build(w, band, window, cfg)
    w.subsets = w.values = w.hist = None
    with ThreadPoolExecutor(2) as pool:
        for job in [pool.submit(put_candidates, w.name, cand), pool.submit(put_features, w.name, view)]:
            job.result()
    log(f"candidates: part {w.name}: {cand.num_rows:,} in the window")
    return cand.num_rows


def tables(name, grasps, values, band, window, cfg, first=0, level=0):
    """Candidates and feature views of one part's grasps, ids ``first, first + 1, ...``
    in descending measure (ties: the given order).

    Parameters
    ----------
    grasps : (c, n) int64
        Band rows of each grasp's contacts.
    values : (c,) float64
        Their measure V.
    level : int
        The descent level that found them (0: the window, see :mod:`pipeline.join.descent`).

    Returns
    -------
    candidates : pyarrow.Table
    views : iterator of pyarrow.Table
        The feature views, a chunk of candidates at a time (a part's views can outnumber
        its candidates many times; they are built as they are written): :func:`view_chunk`.
    """
    rank = np.lexsort((np.arange(len(values)), -values))
    values = values[rank]
    grasps = np.ascontiguousarray(grasps[rank])
    pts = np.column_stack([band["x"], band["y"], band["z"]])
    nrm = np.column_stack([band["nx"], band["ny"], band["nz"]])
    face = np.asarray(band["face"], dtype=np.int64)
    tol = cfg["matches"]["distance_tolerance"]
    ratio = rule.view_ratio(tol)
    nc = grasps.shape[1]
    further = ()
    if nc == 3:
        order, sides, angles = features.canonical(pts, nrm, face, grasps)
    else:
        order, sides, dist, chir, angles, height = features.canonical_n(pts, nrm, face, grasps, tol)
        further = (dist, chir, height)
    h = rule.bin_width(cfg)
    q = values / window.v_max
    n = len(values)
    ids = np.arange(first, first + n, dtype=np.int64)
    cand = {"part": _name_column(name, n), "candidate": ids,
            "level": np.full(n, level, dtype=np.int32)}
    for k in range(nc):
        cand[f"face_{k}"] = face[order[:, k]]
    cand["q"] = q
    cand["v"] = values
    cand.update(feature_columns(sides, angles, h, *further))

    def views():
        a, built = 0, 0
        while True:
            b = min(n, a + view_chunk(nc, a, built))
            part_order = order[a:b]
            if nc == 3:
                vc, vv, vs, va = features.views(pts, nrm, part_order, sides[a:b], ratio)
                vfurther = ()
            else:
                vc, vv, vs, vd, vch, va, vh = features.views_n(pts, nrm, part_order, ratio, tol)
                vfurther = (vd, vch, vh)
            built += len(vc)
            vc = vc + a
            view = {"part": _name_column(name, len(vc)), "candidate": ids[vc], "view": vv,
                    "level": np.full(len(vc), level, dtype=np.int32), "q": q[vc]}
            view.update(feature_columns(vs, va, h, *vfurther))
            yield pa.table(view)
            if b >= n:          # (one empty chunk when there are no candidates)
                return
            a = b

    return pa.table(cand), views()


def view_chunk(nc, done, views):
    """How many candidates the next chunk of feature views takes, after ``done`` candidates
    that had ``views`` views: :data:`VIEW_CHUNK` for 3 clamps (at most 6 views each); for
    n >= 4 :data:`VIEW_FIRST` first, then about :data:`VIEW_ROWS` views at the views per
    candidate so far, between :data:`VIEW_FIRST` and :data:`VIEW_CHUNK` candidates."""
    if nc == 3:
        return VIEW_CHUNK
    if done == 0:
        return VIEW_FIRST
    return int(min(VIEW_CHUNK, max(VIEW_FIRST, VIEW_ROWS * done // max(views, 1))))

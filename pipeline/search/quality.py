"""Stage 3, quality: the VBQM of every part and the search window (eqs. 2-8), counted exactly.

For every part: its largest measure (exact, :func:`pipeline.search.triples.max_pass`), then

* ``V_max`` (3) = the largest over all parts; ``Q = V / V_max`` (4);
* ``Q_max`` (6) = the smallest part maximum / ``V_max``;
* ``Q_min^i`` (8) = the smallest value such that part i has at most ``beta`` valid
  grasps with ``Q_min^i <= Q <= Q_max``, found from exact per-row bin counts and then
  the exact sorted values of the boundary bin; ``Q_min`` (7) = the largest of them.

Only the top of the distribution is counted exactly (that is all the window needs);
the whole distribution (the paper's Fig. 7) comes from a uniform random sample of
n-subsets and is marked ``exact = false`` in the histogram table.
"""
from dataclasses import asdict, dataclass, field
from math import comb

import numpy as np

from ..core import config, progress
from ..core.errors import InputError
from ..core.spread import Serial
from . import subsets, triples

BYTES_PER_CANDIDATE = 400  # fill + candidates + features + join state, measured on doors4
FLAT = 0.01                # a part is flat when its third principal extent is at most this
                           # of its first: the n >= 4 trace passes then walk its principal
                           # frame (blanks: 0; curved doors, 0.054-0.069, walk slower there)
TIE = 1e-10                # values within this fraction of Q_max are equal (float noise of
                           # a rigid motion is ~1e-13; regular meshes have exact ties)


def tie_key(values, v_hi):
    """Integer key of each value: equal keys are ties for the window and its threshold."""
    return np.round(np.asarray(values) / (v_hi * TIE)).astype(np.int64)


@dataclass
class PartQuality:
    """One part's points (sorted along the longest extent) and what the passes found."""

    name: str
    points: np.ndarray          # (n, 3) float64, band centroids sorted along column 0,
                                # the longest extent (columns permuted)
    order: np.ndarray           # (n,) int64, sorted position -> band row
    v_max: float = -1.0
    v_lo: float = 0.0           # lower edge of the counted range
    hist: np.ndarray = None     # (n, nbins) uint32 exact counts on [v_lo, v_hi]
    bin_lo: int = 0
    v_min_part: float = 0.0     # the part's own threshold (Q_min^i * V_max)
    subsets: np.ndarray = None  # (c, n) int32 sorted positions of each grasp's n contacts
    values: np.ndarray = None   # (c,) float64
    sample: np.ndarray = field(default=None, repr=False)
    valid_fraction: float = 1.0  # share of random n-subsets that are valid grasps
    v_hi_used: float = 0.0       # upper edge of the counted range
    key_min_part: int = 0        # tie key of v_min_part
    beta_exceeded: int = 0       # > beta grasps kept: the part's top values tie (0: no)
    cols: tuple = (0, 1, 2)      # band coordinate of each column of ``points``
    frame: np.ndarray = field(default=None, repr=False)  # (n, 3) ``points`` in their principal
                                 # axes, rows ``frame_order`` (subsets.principal_frame)
    frame_order: np.ndarray = field(default=None, repr=False)
    source: str = ""             # the part's file, for the messages ("" where unknown)


def _params(cfg):
    c = cfg["candidates"]
    return (float(c["min_clamp_spacing"]), float(c["min_height_ratio"]),
            config.MEASURES[cfg["quality"]["measure"]])


def clamps(cfg):
    """The number of clamps n of a grasp (``candidates.clamps``)."""
    return int(cfg["candidates"]["clamps"])


# The passes per n: n = 3 runs the tuned triple loops of :mod:`pipeline.search.triples`, n >= 4
# the branch and bound of :mod:`pipeline.search.subsets` (same arguments after ``n``); for
# the trace measure the n >= 4 maximum and top pass walk a flat part's principal frame.
def _turned(w, cfg):
    return (w.frame is not None and clamps(cfg) >= 4
            and config.MEASURES[cfg["quality"]["measure"]] == config.MEASURES["trace"])


def _max_pass(w, cfg, seed):
    spacing, height, measure = _params(cfg)
    if clamps(cfg) == 3:
        return triples.max_pass(w.points, spacing, height, measure, seed)
    if _turned(w, cfg):
        return subsets.frame_max(w.points, w.frame, w.frame_order, clamps(cfg), spacing, height, measure, seed)
    return subsets.max_pass(w.points, clamps(cfg), spacing, height, measure, seed)


def _top_ties(w, cfg, k, v_hi, margin, cut, progress):
    spacing, height, measure = _params(cfg)
    if _turned(w, cfg):
        return subsets.frame_ties(w.points, w.frame, w.frame_order, clamps(cfg), spacing, height, measure, k, v_hi,
                                  margin, cut=cut, progress=progress)
    return subsets.top_ties(w.points, clamps(cfg), spacing, height, measure, k, v_hi, margin, cut=cut,
                            progress=progress)


def _three_clamps(cfg, what):
    if clamps(cfg) != 3:
        raise ValueError(f"{what}: candidates.clamps = {clamps(cfg)}: the counted window is for 3 clamps; "
                         f"n >= 4 takes top_window")


def _histogram_pass(points, cfg, v_lo, v_hi, progress):
    spacing, height, measure = _params(cfg)
    _three_clamps(cfg, "count_window")
    return triples.histogram_pass(points, spacing, height, measure, v_lo, v_hi, cfg["quality"]["histogram_bins"],
                                  progress=progress)


def _fill_pass(points, cfg, v_lo, v_hi, bin_lo, offsets):
    spacing, height, measure = _params(cfg)
    _three_clamps(cfg, "fill")
    return triples.fill_pass(points, spacing, height, measure, v_lo, v_hi, cfg["quality"]["histogram_bins"], bin_lo,
                             offsets)


@dataclass
class Bounds:
    """A window's bounds: its top value ``v_top`` (tie keys are relative to it), the tie
    key of its lowest kept value ``key_min``, and its Q range ``q_min``..``q_max``."""

    v_top: float
    key_min: int
    q_min: float
    q_max: float


@dataclass
class Window(Bounds):
    """The family's window (eqs. 3, 6-8) and the parts that needed their own.

    ``v_max`` (3) is the largest measure of any part, ``v_hi`` the upper edge counted (a
    hair above ``v_top``, ties), ``v_min`` the family threshold (``Q_min * V_max``);
    ``own`` maps a part with no grasp in the family window to its own :class:`Bounds`;
    ``beta_exceeded`` maps a part whose top grasps tie in a set larger than beta to how
    many it kept.
    """

    v_max: float = 0.0
    v_hi: float = 0.0
    v_min: float = 0.0
    own: dict = field(default_factory=dict)
    beta_exceeded: dict = field(default_factory=dict)

    def to_dict(self):
        """A JSON-ready dict (the manifest keeps it)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        d["own"] = {k: Bounds(**v) for k, v in d.get("own", {}).items()}
        return cls(**d)


def sample_subsets(points, cfg, size, rng):
    """``size`` uniform random n-subsets of ``points`` (rows of (size, n) int64), drawn from
    ``rng``; None when there are fewer than n points (nothing is drawn)."""
    n = clamps(cfg)
    if len(points) < n:
        return None
    return rng.integers(0, len(points), size=(size, n))


def sample_values(points, cfg, idx):
    """Measures of the valid ones among the n-subsets ``idx`` (:func:`sample_subsets`),
    and their share.

    Returns
    -------
    values : (m,) float64
    valid_fraction : float
    """
    spacing, height, measure = _params(cfg)
    if idx is None:
        return np.empty(0), 0.0
    sample = triples.sample_pass if clamps(cfg) == 3 else subsets.sample_pass
    v = sample(points, idx, spacing, height, measure)
    ok = v >= 0.0
    return v[ok], float(ok.mean())


def check_memory(qualities, cfg):
    """Refuse, before any enumeration, a beta whose candidates cannot fit in memory."""
    beta = cfg["quality"]["beta"]
    est = sum(min(beta, comb(len(w.points), clamps(cfg))) for w in qualities)
    need = est * BYTES_PER_CANDIDATE / 2**30
    limit = cfg["candidates"]["max_memory_gib"]
    if need > limit:
        raise InputError(
            f"config quality.beta = {beta}: up to {est:,} candidates over {len(qualities)} parts "
            f"need about {need:.1f} GiB, more than candidates.max_memory_gib = {limit} GiB; "
            "lower beta or raise the limit"
        )
    return est, need


def prepare(bands, sources=None):
    """Sort each band along its longest extent, made column 0 (tightens the kernels' bounds),
    and, for a flat part, turn it into its principal frame
    (:func:`pipeline.search.subsets.principal_frame`); ``sources``: part name -> its file."""
    qualities = []
    for name, b in bands.items():
        pts = np.column_stack([b["x"], b["y"], b["z"]]).astype(np.float64)
        axis = int(np.argmax(np.ptp(pts, axis=0)))
        order = np.argsort(pts[:, axis], kind="stable")
        # the sorted axis becomes column 0 (both measures are symmetric in the axes),
        # where the kernels stop their loops at contacts too far apart for the window
        cols = [axis] + [c for c in range(3) if c != axis]
        w = PartQuality(name, np.ascontiguousarray(pts[order][:, cols]), order, cols=tuple(cols),
                        source=str((sources or {}).get(name, "")))
        frame, frame_order, thickness = subsets.principal_frame(w.points)
        if thickness <= FLAT:
            w.frame, w.frame_order = frame, frame_order
        qualities.append(w)
    return qualities


def part_maximum(w, idx, cfg):
    """Exact largest measure of part ``w`` (branch and bound seeded by the sample of the
    n-subsets ``idx``); returns ``w``."""
    spacing, height, _ = _params(cfg)
    n = clamps(cfg)
    w.sample, w.valid_fraction = sample_values(w.points, cfg, idx)
    seed = float(w.sample.max()) if len(w.sample) else -1.0
    w.v_max = float(_max_pass(w, cfg, seed)) if len(w.points) >= n else -1.0
    if w.v_max <= 0:
        raise InputError(
            f"{w.source or 'part ' + w.name}: no valid {n}-clamp grasp among its {len(w.points)} boundary triangles "
            f"(every {n} of them have two closer than candidates.min_clamp_spacing = {spacing} mm, "
            f"or no three far enough from a line for candidates.min_height_ratio = {height}); "
            "lower those, or candidates.clamps"
        )
    return w


def part_maxima(qualities, cfg, rng, spread):
    """Every part's :func:`part_maximum` (``spread``: where, :mod:`pipeline.core.spread`); the
    samples are drawn here from ``rng``, part after part, wherever the passes run."""
    size = int(cfg["quality"]["sample_size"])
    idx = [sample_subsets(w.points, cfg, size, rng) for w in qualities]
    return spread.map(part_maximum, [(w, i, cfg) for w, i in zip(qualities, idx)], "quality: part maxima")


def _sampled_cut(w, cfg, v_hi, want):
    """The value of part ``w``'s sample (up to ``v_hi``) expected to have ``want`` grasps
    at or above it; 0.0 when that is more than the sample places."""
    total = comb(len(w.points), clamps(cfg))
    below = np.sort(w.sample[w.sample <= v_hi])[::-1]
    rank = int(want / total * len(w.sample)) if total else 0
    return float(below[rank]) if rank < len(below) else 0.0


def count_window(w, cfg, v_hi, progress=None):
    """Exact per-row counts of part ``w`` (3 clamps) on a range ``[v_lo, v_hi]`` holding > beta
    grasps (all of them when the part has no more): the range starts at the sampled quantile
    expected to hold 4 beta grasps and widens until it holds more."""
    beta = cfg["quality"]["beta"]
    factor = 4.0
    while True:
        lo = min(_sampled_cut(w, cfg, v_hi, factor * beta), v_hi * 0.999999)
        hist = _histogram_pass(w.points, cfg, lo, v_hi, progress)
        counted = int(hist.sum(dtype=np.int64))
        if counted > beta or lo == 0.0:
            break
        factor *= 8.0
    w.v_lo, w.hist = lo, hist
    w.bin_lo = _boundary_bin(hist.sum(axis=0, dtype=np.int64), beta)


def _boundary_bin(counts, beta):
    """The highest bin of ``counts (nbins,)`` from which up more than ``beta`` are counted
    (0 when none is): the fill starts there."""
    over = np.flatnonzero(np.cumsum(counts[::-1])[::-1] > beta)
    return int(over[-1]) if len(over) else 0


def fill(w, cfg, v_hi):
    """Enumerate part ``w``'s grasps from its boundary bin up to ``v_hi`` (3 clamps); set its
    threshold."""
    cap = w.hist[:, w.bin_lo:].sum(axis=1, dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(cap)]).astype(np.int64)
    grasps, values, counts = _fill_pass(w.points, cfg, w.v_lo, v_hi, w.bin_lo, offsets)
    if not np.array_equal(counts, cap):
        raise RuntimeError(f"part {w.name}: fill wrote {counts.sum()} rows, histogram counted {cap.sum()}")
    w.subsets, w.values = grasps, values
    threshold(w, cfg, v_hi)


def threshold(w, cfg, v_hi):
    """Set part ``w``'s own threshold (``v_min_part``, its tie key) from its kept values:
    the smallest with at most beta of them at or above it."""
    beta = cfg["quality"]["beta"]
    values = w.values
    keys = tie_key(values, v_hi / (1 + TIE))
    w.beta_exceeded = 0
    if len(values) > beta:
        thr = int(np.partition(keys, len(keys) - beta)[len(keys) - beta])
        if (keys >= thr).sum() > beta:
            # ties at the threshold: step above them, unless the tied set is the part's
            # top (nothing above it): then keep the whole tied set, beta exceeded
            if (keys > thr).any():
                thr = int(np.min(keys[keys > thr]))
            else:
                w.beta_exceeded = int((keys >= thr).sum())
        w.v_min_part = float(values[keys >= thr].min())
        w.key_min_part = thr
    else:
        w.v_min_part = float(values.min()) if len(values) else v_hi
        w.key_min_part = int(keys.min()) if len(keys) else 0


def _range_window(w, cfg, v_lo, v_hi, progress=None, found=None):
    """n >= 4: every grasp of part ``w`` in ``[v_lo, v_hi]``, binned as
    :func:`count_window` bins them and kept from the boundary bin up as :func:`fill` keeps
    them, in its order; its threshold. ``found``: ``(values, grasps)`` known to hold every
    one of them, else one walk (:func:`pipeline.search.subsets.range_pass`; a flat part in
    its principal frame, :func:`pipeline.search.subsets.frame_range`: the same grasps),
    which keeps twice beta at first (the range holds more than beta)."""
    spacing, height, measure = _params(cfg)
    beta, nbins = cfg["quality"]["beta"], cfg["quality"]["histogram_bins"]
    if found is not None:
        values, grasps = found
        inside = values >= v_lo
        values, grasps = values[inside], grasps[inside]
        order = subsets.lexicographic(grasps)
        values, grasps = values[order], grasps[order]
    elif _turned(w, cfg):
        values, grasps = subsets.frame_range(w.points, w.frame, w.frame_order, clamps(cfg), spacing, height, measure,
                                             v_lo, v_hi, guess=2 * (beta + 1), progress=progress)
    else:
        values, grasps = subsets.range_pass(w.points, clamps(cfg), spacing, height, measure, v_lo, v_hi,
                                            guess=2 * (beta + 1), progress=progress)
    bins = np.minimum(((values - v_lo) * (nbins / (v_hi - v_lo))).astype(np.int64), nbins - 1)
    hist = np.bincount(bins, minlength=nbins)
    w.v_lo, w.hist, w.bin_lo = v_lo, hist.astype(np.uint32)[None, :], _boundary_bin(hist, beta)
    keep = bins >= w.bin_lo
    w.subsets, w.values = grasps[keep], values[keep]
    threshold(w, cfg, v_hi)


def top_window(w, cfg, v_hi, progress=None, range_progress=None):
    """n >= 4: part ``w``'s beta + 1 largest grasps up to ``v_hi`` in one pass
    (:func:`pipeline.search.subsets.top_ties`; for the trace measure
    :func:`pipeline.search.subsets.frame_ties`, the same grasps), its threshold, and the
    exact histogram of what it kept.

    A sample cannot place the quantile that holds beta grasps (beta / C(700, 6) = 1e-9 of
    them), so :func:`count_window`'s sampled start would count some 800 beta; this pass
    keeps beta + 1 and only starts its cut at the sample's guess (a guess that finds fewer
    than beta + 1 is lowered and the pass rerun, so the guess cannot lose a grasp).
    Where the beta-th and (beta + 1)-th largest tie (tie keys), every grasp of the range
    from that value down by two tie widths decides, binned and kept as
    :func:`count_window` and :func:`fill` would (:func:`_range_window`). The pass keeps
    every grasp within three tie widths of its (beta + 1)-th
    (:func:`pipeline.search.subsets.top_ties`), so it holds that range, unless one row
    alone held beta + 1 grasps above it (its floor says so): then the range is walked
    once more. The top pass reports its rows to ``progress``, that walk to
    ``range_progress``.
    """
    beta = cfg["quality"]["beta"]
    nbins = cfg["quality"]["histogram_bins"]
    factor = 4.0
    while True:
        # start at the sampled quantile expected to hold 4 (beta + 1) grasps (the sample's
        # top when it cannot place it); when fewer are found there it was too high:
        # start lower, at 0 in the end
        cut = _sampled_cut(w, cfg, v_hi, factor * (beta + 1)) if factor < 4.0 * 8 ** 3 else 0.0
        values, grasps, floor = _top_ties(w, cfg, beta + 1, v_hi, 3 * TIE * v_hi, cut, progress)
        if len(values) > beta or cut == 0.0:
            break
        factor *= 8.0
    if len(values) > beta:
        top = subsets.largest(values, beta + 1)
        keys = np.sort(tie_key(values[top], v_hi / (1 + TIE)))
        if keys[1] == keys[0]:
            v_lo = max(0.0, float(values[top].min()) - 2 * TIE * v_hi)
            _range_window(w, cfg, v_lo, v_hi, range_progress, (values, grasps) if floor <= v_lo else None)
            return
        values, grasps = values[top], grasps[top]
    # the fill pass's order (first contact, then the walk's: lexicographic), whatever
    # order the heaps and the merges left
    order = subsets.lexicographic(grasps)
    w.subsets, w.values = grasps[order], values[order]
    w.v_lo = float(values.min()) if len(values) else 0.0
    scale = nbins / max(v_hi - w.v_lo, v_hi * TIE)
    w.hist = np.bincount(np.minimum(((values - w.v_lo) * scale).astype(np.int64), nbins - 1),
                         minlength=nbins).astype(np.uint32)[None, :]
    w.bin_lo = 0
    threshold(w, cfg, v_hi)


def histogram_table(qualities, cfg, v_max, sample_bins=100):
    """Rows of the quality histogram: exact counts on the counted range, sampled elsewhere."""
    nbins = cfg["quality"]["histogram_bins"]
    rows = {"part": [], "exact": [], "q_lo": [], "q_hi": [], "count": []}
    for w in qualities:
        counts = w.hist.sum(axis=0, dtype=np.int64)
        edges = np.linspace(w.v_lo, w.v_hi_used, nbins + 1) / v_max
        keep = counts > 0
        n = int(keep.sum())
        rows["part"] += [w.name] * n
        rows["exact"] += [True] * n
        rows["q_lo"] += edges[:-1][keep].tolist()
        rows["q_hi"] += edges[1:][keep].tolist()
        rows["count"] += counts[keep].tolist()
        total = comb(len(w.points), clamps(cfg)) * w.valid_fraction
        h, e = np.histogram(w.sample / v_max, bins=sample_bins, range=(0.0, 1.0))
        scale = total / max(len(w.sample), 1)
        rows["part"] += [w.name] * sample_bins
        rows["exact"] += [False] * sample_bins
        rows["q_lo"] += e[:-1].tolist()
        rows["q_hi"] += e[1:].tolist()
        rows["count"] += np.round(h * scale).astype(np.int64).tolist()
    return rows


class Progress:
    """Rows done of one pass, reported through :func:`pipeline.core.progress.report` (a bar on
    a terminal, else a line with the rate and ETA at most every ``every`` seconds)."""

    def __init__(self, log, what, every=2.0):
        self.log, self.what, self.plain = log, what, progress.Every(every)

    def __call__(self, done, total):
        progress.report(self.log, self.what, done, total, "rows", plain=self.plain)


def count_and_fill(w, cfg, v_hi, log, what="counting"):
    """:func:`count_window` and :func:`fill` of part ``w`` up to ``v_hi`` (``what``: the
    progress line's name for the pass); returns ``w``."""
    progress = Progress(log, f"quality: part {w.name}: {what}")
    if clamps(cfg) >= 4:
        top_window(w, cfg, v_hi, progress, Progress(log, f"quality: part {w.name}: the tied range"))
    else:
        count_window(w, cfg, v_hi, progress)
        fill(w, cfg, v_hi)
    w.v_hi_used = v_hi
    return w


def find_window(bands, cfg, rng, log=print, spread=None, sources=None):
    """Run the passes; return every part's :class:`PartQuality` and the family's :class:`Window`.

    A part with no grasp in the family window (a part far smaller or coarser than the
    rest: no triple of its band reaches the family's V range) gets its own window, its
    own top ``beta`` grasps below its own maximum, recorded in ``Window.own``; such
    grasps can only serve that part, but the part is not left without any.

    ``spread`` (:mod:`pipeline.core.spread`): where each part's passes run (default: here,
    one part after another). ``sources``: part name -> its file, named in the messages.
    """
    spread = spread or Serial(log)
    qualities = prepare(bands, sources)
    check_memory(qualities, cfg)
    qualities = part_maxima(qualities, cfg, rng, spread)
    v_max = max(w.v_max for w in qualities)
    v_top = min(w.v_max for w in qualities)
    v_hi = v_top * (1 + TIE)      # a part maximum a hair below another's is the same grasp
    for w in qualities:
        log(f"quality: part {w.name}: {len(w.points)} boundary triangles, V max {w.v_max:.6g}")
    qualities = spread.map(count_and_fill, [(w, cfg, v_hi, spread.log) for w in qualities], "quality: parts counted")
    key_min = max(w.key_min_part for w in qualities)
    v_min = max(w.v_min_part for w in qualities)
    window = Window(v_top=v_top, key_min=key_min, q_min=v_min / v_max, q_max=v_top / v_max,
                     v_max=v_max, v_hi=v_hi, v_min=v_min)
    starved = [i for i, w in enumerate(qualities) if not in_window(w.values, window).any()]
    own = spread.map(count_and_fill, [(qualities[i], cfg, qualities[i].v_max * (1 + TIE), spread.log,
                                       "counting its own window") for i in starved], "quality: own windows")
    for i, w in zip(starved, own):
        qualities[i] = w
        window.own[w.name] = Bounds(v_top=w.v_max, key_min=w.key_min_part,
                                     q_min=w.v_min_part / v_max, q_max=w.v_max / v_max)
        if w.beta_exceeded:
            window.beta_exceeded[w.name] = w.beta_exceeded
        log(f"quality: WARNING part {w.name}: no grasp in the family window "
            f"[{window.q_min:.4g}, {window.q_max:.4g}]; it gets its own window "
            f"[{w.v_min_part / v_max:.4g}, {w.v_max / v_max:.4g}] and only grasps of its own can serve it")
    for w in qualities:
        if w.beta_exceeded and w.name not in window.own:
            window.beta_exceeded[w.name] = w.beta_exceeded
    return qualities, window


def part_window(window, part):
    """The window that applies to ``part``: its own (see :func:`find_window`), else the family's.

    Both are :class:`Bounds`: ``v_top``, ``key_min``, ``q_min`` and ``q_max``.
    """
    return window.own.get(part, window)


def in_window(values, window, part=None):
    """Mask of the values inside the window [Q_min, Q_max] (tie keys, see :data:`TIE`):
    the family's, or ``part``'s own when it has one."""
    win = part_window(window, part)
    keys = tie_key(values, win.v_top)
    return (keys >= win.key_min) & (keys <= tie_key(win.v_top, win.v_top))


def windows_table(qualities, window):
    """``quality/windows.parquet``: one row per part, the window that applies to it (the
    family's or its own), its maximum, own threshold and candidate count."""
    v_max = window.v_max
    return {
        "part": [w.name for w in qualities],
        "boundary_triangles": [len(w.points) for w in qualities],
        "v_max_part": [w.v_max for w in qualities],
        "q_max_part": [w.v_max / v_max for w in qualities],
        "q_min_part": [w.v_min_part / v_max for w in qualities],
        "q_min": [window.q_min] * len(qualities),
        "q_max": [window.q_max] * len(qualities),
        "v_max": [v_max] * len(qualities),
        "window_source": ["own" if w.name in window.own else "family" for w in qualities],
        "window_q_min": [part_window(window, w.name).q_min for w in qualities],
        "window_q_max": [part_window(window, w.name).q_max for w in qualities],
        "candidates": [int(in_window(w.values, window, w.name).sum()) for w in qualities],
    }

"""The descent: when the window holds no grasp common to all parts, search on down.

The paper's window (eqs. 6-8) is set by two parts: the one with the smallest maximum
(the top) and the one densest near that top (the bottom). In a family of mixed sizes
the smallest part then keeps one or two candidates, so only one or two of its grasps
are ever tried. The descent is led by that part, the *leader* (the fewest candidates in
the window; ties by name):

* level ``k`` takes the leader's next grasps in descending Q (at most ``descent.beta``,
  never below ``descent.q_floor * Q_max``), counted and enumerated exactly with the
  window's own passes (:func:`pipeline.search.quality.count_window`,
  :func:`pipeline.search.quality.fill`);
* every other part gets, as candidates, grasps *compatible* with those, whatever their
  Q: valid, no higher than Q_max (the paper's rule with a lower Q_min), with sorted sides
  in a cell (a box of sorted-side bins of the join's width) that the match range of a
  leader grasp reaches. Any grasp that matches a leader grasp under some labelling has
  its sorted sides in that range (matching intervals are monotone). A dense part has
  far more of them than any join needs (neighbouring band triangles make near-identical
  grasps: on openamr the Center bracket has 3.0e8 for the Motor bracket's first 200,000), so
  each cell keeps the ``descent.per_cell`` best by Q of each class of sorted polar
  angles (every clamp axis against the grasp plane, 30-degree classes), found in one pass
  (:func:`pipeline.search.cells.compatible_best`). A cell is searched once, at the
  first level that reaches it, so its candidates do not depend on how the levels split;
* the leader's new grasps are joined against every candidate kept, the window's and
  every level's (:func:`pipeline.join.matches.join_levels`, in ``matches.mode``:
  ``bounded`` stops once no grasp left can beat the best common one); the other parts'
  new candidates are members of the join, not references (they were chosen as the
  leader's possible matches). Nothing is joined twice: the window's join and the earlier
  levels' stand. The leader's earlier grasps need no join against the new candidates:
  those lie in cells first reached at this level, and an earlier grasp's matches lie in
  the cells it reached, all taken at its own level or before, so none of them can match
  (``tests/test_descent.py`` checks the join would find nothing). So a level costs its
  own grasps, not every earlier level's again. The searched grasps (those the cover
  chooses from) are the window's and the leader's.

The search stops at the first level after which some grasp serves every part, at the
floor, or at a budget (``descent.seconds``, ``descent.candidates``).
So "no common grasp" means: no grasp of the leader with Q at or above the lowest level
searched is matched, within the join's tolerances, on every other part by one of the
grasps kept in its cells; where no cell held more than it keeps (``thinned`` = 0 in
``descent.parquet``) that is every compatible grasp, and the statement is exact.

Its inputs are the window's join (table ``matches``) and candidates (view ``candidates``),
the bands, the window and the config section ``[descent]`` (:func:`run`). Its outputs are
the matches stage's: the new candidates go to
``descent/candidates/part=<name>/level-<k>.parquet`` and
``descent/features/part=<name>/level-<k>.parquet`` (column ``level``; readers take them
with the candidates stage's files, :func:`pipeline.core.store.stage_files`), the levels'
figures to ``descent.parquet``.
"""
import shutil
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import pyarrow as pa

from ..core import config, rule, sql, store
from ..core.spread import Serial
from ..search import candidates, cells, quality
from . import matches

CHUNKS = 4           # parallel items of the compatible pass (fixed: results do not depend on threads)
CELLS_PER_PASS = 65536   # cells one compatible pass keeps its best for (memory: about 3 kB each)
TABLE_LIMIT = 1 << 25    # entries of a pass's dense cell lookup (int32: 128 MiB)


@dataclass
class Level:
    """One level's figures: the leader's Q range, per part its compatible grasps found
    and the candidates kept, the cells searched, seconds."""

    level: int
    leader: str
    q_hi: float
    q_lo: float
    candidates: dict = field(default_factory=dict)
    compatible: dict = field(default_factory=dict)
    thinned: dict = field(default_factory=dict)   # compatible grasps a full cell left out
    cells: int = 0
    seconds: float = 0.0
    join_seconds: float = 0.0
    searched: str = "all"   # the leader's new grasps searched: all, or (bounded mode) the contenders
    common: bool = False


def _sorted_sides(points, triples):
    """(c, 3) ascending side lengths of each triple of ``points``."""
    p = points[triples]
    s = np.stack([np.linalg.norm(p[:, 1] - p[:, 2], axis=1), np.linalg.norm(p[:, 0] - p[:, 2], axis=1),
                  np.linalg.norm(p[:, 0] - p[:, 1], axis=1)], axis=1)
    return np.sort(s, axis=1)


class Descent:
    """The state of one descent: the parts' sorted points, the leader, the cells taken,
    the next candidate id per part, and the levels done."""

    def __init__(self, bands, window, cfg, con, names):
        self.cfg, self.window = cfg, window
        q, d = cfg["quality"], cfg["descent"]
        self.beta = int(d["beta"])
        self.v_floor = float(d["q_floor"]) * window.v_top
        self.parts = {w.name: w for w in quality.prepare(bands)}
        self.normals = {}
        for name, w in self.parts.items():
            b = bands[name]
            nrm = np.column_stack([b["nx"], b["ny"], b["nz"]]).astype(np.float64)[w.order]
            self.normals[name] = np.ascontiguousarray(nrm[:, list(w.cols)])
        self.bands = bands
        counts = dict(con.execute("select part, count(*) from candidates group by part").fetchall())
        self.next_id = dict(con.execute("select part, max(candidate) + 1 from candidates group by part").fetchall())
        self.leader = min(names, key=lambda n: (counts.get(n, 0), n))
        lowest = con.execute("select min(v) from candidates where part = $1", [self.leader]).fetchall()[0][0]
        self.v_below = np.nextafter(lowest, 0.0) if lowest is not None else window.v_hi
        w = self.parts[self.leader]
        rng = np.random.default_rng(q["seed"])
        w.sample, w.valid_fraction = quality.sample_values(
            w.points, cfg, quality.sample_subsets(w.points, cfg, int(q["sample_size"]), rng))
        self.taken = np.empty(0, np.int64)
        self.levels = []
        self.added = 0
        tol = float(cfg["matches"]["distance_tolerance"])
        self.tol, self.u = tol, rule.bin_width(cfg)
        c = cfg["candidates"]
        self.spacing, self.height = float(c["min_clamp_spacing"]), float(c["min_height_ratio"])
        self.measure = config.MEASURES[q["measure"]]

    # --- one level ---------------------------------------------------------------------

    def _leader_grasps(self):
        """The leader's next grasps below the last level, at most ``descent.beta``, none
        below the floor, descending (ties kept whole): triples (sorted positions), values."""
        w = self.parts[self.leader]
        if self.v_below < self.v_floor:
            return None, None
        cfg = {**self.cfg, "quality": {**self.cfg["quality"], "beta": self.beta}}
        quality.count_window(w, cfg, self.v_below)
        quality.fill(w, cfg, self.v_below)
        keep = w.values >= max(w.v_min_part, self.v_floor)     # fill keeps v <= v_below
        triples, values = w.subsets[keep], w.values[keep]
        w.subsets = w.values = w.hist = None
        order = np.lexsort((np.arange(len(values)), -values))
        return triples[order], values[order]

    def _compatible(self, name, keys):
        """Part ``name``'s new candidates: the best ``descent.per_cell`` compatible grasps
        per cell and polar class, less those already in its window. Returns band-row
        triples (c, 3) int64, values (c,), how many compatible grasps it found and how
        many of them the cells kept."""
        w = self.parts[name]
        m = int(self.cfg["descent"]["per_cell"])
        all_values, all_triples, found = [], [], 0
        lo = 0
        while lo < len(keys):
            size = CELLS_PER_PASS
            while True:   # a batch of cells whose dense lookup stays small
                part_keys = keys[lo:lo + size]
                table, origin = cells.cell_table(part_keys)
                if table.size <= TABLE_LIMIT or size == 1:
                    break
                size //= 2
            lo += len(part_keys)
            values, triples, n = cells.compatible_best(
                w.points, self.normals[name], self.spacing, self.height, self.measure, self.window.v_hi,
                *cells.side_range(part_keys, self.u), self.u, table, origin, cells.POLAR_CODE, m, CHUNKS,
                *cells.pair_ranges(part_keys, self.u))
            found += int(n.sum())
            # the best m of each slot over the chunks (ties: the earlier chunk, then rank)
            values = values.transpose(1, 0, 2).reshape(values.shape[1], -1)
            triples = triples.transpose(1, 0, 2, 3).reshape(triples.shape[1], -1, 3)
            best = np.argsort(-values, axis=1, kind="stable")[:, :m]
            all_values.append(np.take_along_axis(values, best, axis=1).ravel())
            all_triples.append(np.take_along_axis(triples, best[:, :, None], axis=1).reshape(-1, 3))
        values = np.concatenate(all_values) if all_values else np.empty(0)
        triples = np.concatenate(all_triples) if all_triples else np.empty((0, 3), np.int32)
        kept = np.isfinite(values)
        values, triples = values[kept], triples[kept]
        keep = ~quality.in_window(values, self.window, name)
        return w.order[triples[keep]].astype(np.int64), values[keep], found, int(kept.sum())

    def level(self, k, out, log=print):
        """Find level ``k``'s candidates and write them, reporting the parts searched
        (:class:`pipeline.core.spread.Serial`); returns its :class:`Level`, or why the
        search stops: ``"floor"`` (the leader has no grasp left above the floor) or
        ``"size budget"``."""
        if self.added >= int(self.cfg["descent"]["candidates"]):
            return "size budget"
        t = time.perf_counter()
        triples, values = self._leader_grasps()
        if triples is None or len(values) == 0:
            return "floor"
        v_max = self.window.v_max
        lvl = Level(k, self.leader, q_hi=float(values[0] / v_max), q_lo=float(values[-1] / v_max))
        w = self.parts[self.leader]
        sides = _sorted_sides(w.points, triples)
        keys = cells.reached(sides, self.tol, self.u)
        keys = keys[~np.isin(keys, self.taken, assume_unique=True)]
        self.taken = np.union1d(self.taken, keys)
        lvl.cells = len(keys)
        new = {self.leader: (w.order[triples].astype(np.int64), values)}
        lvl.compatible[self.leader] = len(values)
        lvl.thinned[self.leader] = 0
        others = [name for name in self.parts if name != self.leader]
        found = Serial(log).map(self._compatible, [(name, keys) for name in others],
                                f"matches: descent level {k}: compatible grasps")
        for name, (tri, val, n_found, kept) in zip(others, found):
            new[name] = (tri, val)
            lvl.compatible[name] = n_found
            lvl.thinned[name] = n_found - kept
        self.v_below = np.nextafter(values[-1], 0.0)
        for name, (tri, val) in new.items():
            cand, view = candidates.tables(name, tri, val, self.bands[name], self.window, self.cfg,
                                           first=int(self.next_id[name]), level=k)
            self.next_id[name] += len(val)
            lvl.candidates[name] = len(val)
            self.added += len(val)
            sub = store.part_dir(name)
            store.write_table(cand, out / store.DESCENT / "candidates" / sub / f"level-{k}.parquet")
            store.write_table(view, out / store.DESCENT / "features" / sub / f"level-{k}.parquet")
        lvl.seconds = time.perf_counter() - t
        return lvl


def clear(out):
    """Remove every descent level's files from the run folder (a rerun starts clean)."""
    shutil.rmtree(out / store.DESCENT, ignore_errors=True)


def _merge(con):
    """Add a join's matches to those kept."""
    con.execute("insert into kept_matches select * from matches").fetchall()
    con.execute("drop table matches").fetchall()


def run(con, out, bands, window, cfg, names, log=print):
    """Descend from the window, level by level.

    Parameters
    ----------
    con : duckdb.DuckDBPyConnection
        Holds table ``matches`` (the window's join) and view ``candidates``.
    out : Path
        The run folder: the levels' files go to ``out/descent/`` (module docstring).
    bands : dict of part name -> its boundary table columns
    window : pipeline.search.quality.Window
    names : list of str
        The family's parts.

    Returns
    -------
    dict
        The descent's record (``run.json["descent"]``); table ``matches`` then holds the
        merged best matches. :func:`warning` says what a user should hear of it.
    """
    d_cfg = cfg["descent"]
    t0 = time.perf_counter()
    con.execute("create or replace temp table kept_matches as select * from matches").fetchall()
    con.execute("drop table matches").fetchall()
    d = Descent(bands, window, cfg, con, names)
    floor_q = float(d_cfg["q_floor"]) * window.q_max
    log(f"matches: descent: no grasp of the window serves every part; led by {d.leader} (the fewest "
        f"candidates), down to Q = {floor_q:.6g} (descent.q_floor = {d_cfg['q_floor']} of Q_max)")
    stopped, k = None, 0
    while stopped is None:
        if time.perf_counter() - t0 > float(d_cfg["seconds"]):
            stopped = "time budget"
            break
        k += 1
        lvl = d.level(k, out, log)
        if isinstance(lvl, str):
            stopped = lvl
            break
        sql.view_features(con, store.stage_files(out, "features"))
        tj = time.perf_counter()
        # the leader's new grasps against every candidate kept (the others' new candidates
        # are members only: they were chosen as the leader's possible matches); its earlier
        # grasps cannot match the new candidates, which lie in cells no earlier level reached
        stats = matches.join_levels(con, cfg, d.leader, refs=(k, k), members=(0, k), mode=cfg["matches"]["mode"],
                                    log=log)
        lvl.searched = stats["searched"]
        _merge(con)
        matches.drop_work_tables(con)
        lvl.join_seconds = time.perf_counter() - tj
        lvl.common = matches.serves_all(con, "kept_matches", len(names))
        d.levels.append(lvl)
        store.kill_point(f"matches:descent level {k}")
        log(f"matches: descent level {k}: {d.leader} Q {lvl.q_hi:.6g} .. {lvl.q_lo:.6g}; new candidates "
            + ", ".join(f"{n} {c:,}" for n, c in lvl.candidates.items())
            + f"; {lvl.cells:,} cells; {lvl.seconds:.1f} s + join {lvl.join_seconds:.1f} s"
            + ("; a grasp serves every part" if lvl.common else ""))
        if lvl.common:
            stopped = "common"
    con.execute("alter table kept_matches rename to matches").fetchall()
    lowest = d.levels[-1].q_lo if d.levels else float(d.v_below / window.v_max)
    exact = all(not any(v.thinned.values()) for v in d.levels)
    return {"enabled": True, "ran": True, "leader": d.leader, "levels": [asdict(v) for v in d.levels],
            "stopped": stopped, "floor_q": floor_q, "lowest_q": lowest, "exact": exact,
            "candidates_added": d.added, "seconds": time.perf_counter() - t0}


def warning(record, cfg):
    """The warning of a descent that found no common grasp (None when it found one or did
    not run): how deep it looked and what stopped it."""
    if not record.get("ran") or record["stopped"] == "common":
        return None
    d = cfg["descent"]
    stopped, lowest, floor_q = record["stopped"], record["lowest_q"], record["floor_q"]
    budget = {"time budget": f"descent.seconds = {d['seconds']} s",
              "size budget": f"descent.candidates = {d['candidates']:,}"}.get(stopped)
    return (f"descent: no grasp common to all parts down to Q = {lowest:.6g} "
            + (f"(the floor, {floor_q:.6g})" if stopped == "floor"
               else f"only: the {stopped} ran out ({budget}); raise it to look further")
            + f"; {len(record['levels'])} levels led by {record['leader']}"
            + ("" if record["exact"] else f", searching the best descent.per_cell = {d['per_cell']} "
               "compatible grasps per cell of each other part"))


def verdict(record):
    """What a descent that ran found, in a few words (the CLI and the report say it)."""
    return {"common": "a grasp common to all parts found",
            "floor": f"none common down to the floor (Q = {record['floor_q']:.4g})",
            "time budget": "stopped by descent.seconds before the floor",
            "size budget": "stopped by descent.candidates before the floor"}[record["stopped"]]


def table(record):
    """``descent.parquet``: one row per level and part (no rows when the search did not
    descend)."""
    rows = {"level": [], "leader": [], "part": [], "candidates": [], "compatible": [], "thinned": [], "leader_q_hi": [],
            "leader_q_lo": [], "cells": [], "seconds": [], "join_seconds": [], "common": []}
    for lvl in record.get("levels", []):
        for part, n in lvl["candidates"].items():
            rows["level"].append(lvl["level"])
            rows["leader"].append(lvl["leader"])
            rows["part"].append(part)
            rows["candidates"].append(n)
            rows["compatible"].append(lvl["compatible"][part])
            rows["thinned"].append(lvl["thinned"][part])
            rows["leader_q_hi"].append(lvl["q_hi"])
            rows["leader_q_lo"].append(lvl["q_lo"])
            rows["cells"].append(lvl["cells"])
            rows["seconds"].append(lvl["seconds"])
            rows["join_seconds"].append(lvl["join_seconds"])
            rows["common"].append(lvl["common"])
    return pa.table(rows, schema=pa.schema([
        ("level", pa.int32()), ("leader", pa.string()), ("part", pa.string()), ("candidates", pa.int64()),
        ("compatible", pa.int64()), ("thinned", pa.int64()),
        ("leader_q_hi", pa.float64()), ("leader_q_lo", pa.float64()), ("cells", pa.int64()),
        ("seconds", pa.float64()), ("join_seconds", pa.float64()), ("common", pa.bool_())]))

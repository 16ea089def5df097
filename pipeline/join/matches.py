"""Stage 5, matches: the similarity join of the candidate grasp sets (JoinCGS), in DuckDB.

Two grasps match when, under one admissible labelling, every side of the other is
within ``+-tol`` of the reference's and every clamp axis lies within the friction
cone (half-angle ``atan(mu)``) of the reference's, in the grasp frame; for n >= 4 clamps
the same holds for every further contact's distances and axis, and no further contact
lies on the other side of the reference plane (``further_match``). For a reference
grasp and another part the join gives its best match: the matching member with the
highest q (ties: the smaller candidate id), or none.

The SQL is ``sql/match/<nn>_<table>.sql``, one file per table it creates, in the order
they run (``00_macros.sql``: the expressions they share, the exact test ``exact_match``
among them):

1. ``members``: every feature view in its sub-cell (side bins of log-width
   ``u = ln((1 + tol) / (1 - tol)) / matches.bins_per_range``, :mod:`pipeline.core.rule`);
2. ``sub_cells``: per occupied sub-cell its member count, best member and axis ranges;
3. ``refs``: every reference grasp with the bins its range reaches, and its group (the
   grasps of one part that reach the same bins);
4. ``groups``: per group the union of its grasps' match boxes;
5. ``group_cells``: every sub-cell a group reaches, and whether it is in its core (inside
   every grasp's range);
6. ``reach``: per group and other part the best member in reach (``union_top``), the
   best in the core (``core_top``), and the axis ranges in reach;
7. ``bounds``, 8. ``worst``, 9. ``todo`` (bounded mode): what those summaries prove
   per grasp, and the next grasps to search;
10. ``probes``: the grasps to search and the parts they reach (axis ranges can rule a
    part out);
11. ``lists``: per group and other part the members in its union box no worse than
    ``core_top``, ranked; 12. ``open``, 13. ``hits``, 14. ``still_open``: each probe tests
    its group's list in doubling rank windows and closes at its first match, which is its
    best (every better member of its range is earlier in the list);
15. ``pending``: the probes for which the core's best members failed the axis test; they
    search a second-level list (steps 11-14 again) of the members past ``core_top``;
16. ``common`` (bounded mode): every searched grasp that serves every part, with its
    exact worst-part q;
17. ``matches``: the best match with its side error and axis angle.

For n >= 4 clamps two more steps cut the work to the candidates near a match:

* ``sql/match/distance_key/`` (before step 10, :func:`rule_out`): a grasp's C(n, 2)
  contact distances sorted, largest first, are the same under every labelling, and a match
  keeps them within ``+-tol`` term by term. A cascade over each part's occupied key
  prefixes (:func:`index_keys`; one distance at a time, bins one tolerance range wide)
  refutes the (grasp, part) pairs no candidate can match; table ``ruled_out`` keeps them
  out of step 10;
* ``sql/match/n_clamps/`` (in place of steps 11-15 for all but small searches,
  :func:`_probe`, :func:`_cell_rounds`): each member in
  its *contact cell* (the side bins of contacts 0-2, the bins of contact 3's three
  distances, the polar-angle bins of contacts 0-2); a probe reaches the occupied cells its
  ranges reach, tests first the best member of its best cell, then every cell it still
  needs in doubling rank windows, and closes a cell once its next member is worse than the
  best match found: the best match, exactly, with the work following the cells near it.

In the threshold loop of bounded mode (below), which looks for grasps common to all
parts, while no common grasp is known an n >= 4 grasp is first searched in one part,
where it is likeliest to have no match (``sql/match/refute/``); only if it matches there
is it searched in the others. A grasp with no match in some part cannot be common, so
its other probes wait (the cover search may need them).

``sql/match/descent/`` holds the descent's inputs to these steps and ``sql/match/split/``
the split join's ranges.

The work follows the groups and the lists, not the matching pairs: on a flat family,
where every axis test passes and one grasp matches thousands of near-identical
neighbours, a grasp's search ends within the first ranks of its group's list.

Two modes (``matches.mode``):

* ``bounded`` (default): the threshold algorithm. A grasp's worst-part q is at most its own
  q and every ``q_max`` (step 6), and at least the core matches' q when the core's best
  member matches in every other part. Grasps are searched in descending upper bound
  until no unsearched grasp can beat the best common grasp found, so ``matches`` holds
  the grasps the cover could choose. When no grasp is common to all parts, the cover
  search (:mod:`pipeline.join.cover_search`) searches the grasps the minimum cover could
  need; with the descent to follow, nothing more until the descent has found no common
  grasp either (:func:`search_the_rest`: then the cover search, knowing every grasp
  searched before, or with a physics rank every grasp, as in ``full``).
* ``full``: every grasp is searched; ``matches`` holds every candidate's best match in
  every other part, for ad-hoc SQL.

Both give the same design (``tests/test_matches.py``).

On a Ray cluster (``--ray``, :mod:`pipeline.join.split`) the join is split into disjoint
ranges of the references' first side bin, each prepared in its own DuckDB
(:func:`prepare_range`); :func:`join` runs the same searches through :class:`Searches` or
its split counterpart, with the same matches.
"""
import math
import time

import numpy as np

from ..core import config, progress, rule, sql, store
from ..core.errors import MemoryLimitError
from ..core.geometry import position_errors
from ..search import features
from . import cover_search


def _list_matrix(arr, rows):
    """A list column as a (rows, length) float matrix, NaN rows where it is null; None when
    every row is null (a 3-clamp grasp has no further contacts)."""
    arr = arr.combine_chunks() if hasattr(arr, "combine_chunks") else arr
    valid = arr.is_valid().to_numpy(zero_copy_only=False)
    if not valid.any():
        return None
    flat = arr.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
    out = np.full((rows, len(flat) // int(valid.sum())), np.nan)
    out[valid] = flat.reshape(valid.sum(), -1)
    return out


def position_error(r_side_0, r_side_1, r_side_2, r_dist, r_height, m_side_0, m_side_1, m_side_2, m_dist, m_height):
    """SQL function ``position_error`` (vectorised over Arrow arrays): per pair of labelled
    grasps (reference ``r``, member ``m``, their features), the largest distance between
    corresponding contacts after the best rigid alignment of the member's contacts onto
    the reference's (:func:`pipeline.core.geometry.position_errors`), in mm; null where an input
    is null."""
    import pyarrow as pa

    rows = len(r_side_0)
    col = lambda a: np.asarray(a.to_numpy(zero_copy_only=False), dtype=np.float64)
    rs = np.column_stack([col(r_side_0), col(r_side_1), col(r_side_2)])
    ms = np.column_stack([col(m_side_0), col(m_side_1), col(m_side_2)])
    rd, rh, md, mh = (_list_matrix(a, rows) for a in (r_dist, r_height, m_dist, m_height))
    ok = np.isfinite(rs).all(axis=1) & np.isfinite(ms).all(axis=1)
    if rd is not None or md is not None:
        if rd is None or md is None:
            return pa.nulls(rows, pa.float64())
        ok &= np.isfinite(rd).all(axis=1) & np.isfinite(md).all(axis=1)
    out = np.full(rows, np.nan)
    if ok.any():
        pr = features.contacts_from_features(rs[ok], None if rd is None else rd[ok], None if rh is None else rh[ok])
        pm = features.contacts_from_features(ms[ok], None if md is None else md[ok], None if mh is None else mh[ok])
        out[ok] = position_errors(pr, pm).max(axis=1)
    return pa.array(out, mask=~ok)


def register_functions(con):
    """Register the join's Python functions (``position_error``) on ``con``, once."""
    import duckdb

    have = con.execute("select count(*) from duckdb_functions() where function_name = 'position_error'").fetchall()
    if have[0][0]:
        return
    d = duckdb.sqltypes.DOUBLE
    lst = duckdb.list_type(d)
    con.create_function("position_error", position_error, [d, d, d, lst, lst, d, d, d, lst, lst], d,
                        type="arrow", null_handling="special", side_effects=False)


def params(cfg):
    m = cfg["matches"]
    return {"tol": rule.tolerance(cfg),
            "pos_tol": float(m["position_tolerance_mm"]),
            "cos_cone": rule.cos_cone(cfg),
            # the axis-range prune, widened so that rounding only keeps a sub-cell
            "cone_deg": rule.cone_deg(cfg) + 1e-6,
            "u": rule.bin_width(cfg),
            "span": int(m["bins_per_range"]) + 3,
            # the contact cells' and distance keys' bins (n >= 4): one tolerance range wide
            "key_u": math.log(rule.view_ratio(rule.tolerance(cfg))),
            "cell_u": math.log(rule.view_ratio(rule.tolerance(cfg))),
            # the contact cells' polar-angle bins (n >= 4): a cone wide, so a probe reaches 2-3
            "tilt_deg": rule.cone_deg(cfg),
            "clamps": int(cfg["candidates"]["clamps"]),
            "dims": math.comb(int(cfg["candidates"]["clamps"]), 2),
            "memory_gib": float(m["memory_gib"])}


def _count(con, table):
    return con.execute(f'select count(*) from "{table}"').fetchall()[0][0]


LIST_FAR = 4.0    # lists estimated past this many times matches.memory_gib: the join stops before building them


def list_row_bytes(clamps):
    """The bytes of one row of step 11's lists in DuckDB: 166 of scalars (group id, the
    part's name, member order, list rank, 15 doubles, a null one of them 10 bytes as
    well), 16 per list column (5) and the n >= 4 further contacts' values (C(n, 2) - 3
    distances, n - 3 chiralities, 3 (n - 3) angles and heights)."""
    return 246 + 8 * (math.comb(clamps, 2) - 3) + 25 * (clamps - 3)


def list_estimate(con, p, level):
    """The members step 11 will put in the lists of this level, estimated from the groups
    and the sub-cells they reach (``sql/match/size/list_estimate.sql``) before it runs.

    An estimate past :data:`LIST_FAR` times ``matches.memory_gib`` (times
    :func:`list_row_bytes`) is checked by counting step 11's rows, streamed, without
    building them; a count past it too stops the join at once (:class:`MemoryLimitError`,
    :func:`check_list_size`), before minutes of spilling. The estimate errs high where the
    members' own axis tests cut (small lists: up to 160x on step3), so it alone never
    stops a run."""
    sql.materialise(con, "match/size/list_estimate", {"level": level, "cone_deg": p["cone_deg"], "u": p["u"]})
    return con.execute("select members from list_estimate").fetchall()[0][0]


def check_list_size(con, p, level, members):
    """Stop the join (:class:`MemoryLimitError`) before step 11 builds lists far past its
    memory budget, when the estimate ``members`` (:func:`list_estimate`) and then the
    count are past it."""
    row, budget = list_row_bytes(p["clamps"]), LIST_FAR * p["memory_gib"]
    if members * row / 2**30 > budget:
        counted = con.execute("select count(*) from (\n" + sql.text("match/11_lists") + "\n)",
                              {"level": level, "cone_deg": p["cone_deg"]}).fetchall()[0][0]
        if counted * row / 2**30 > budget:
            raise MemoryLimitError(
                f"matches: the level {level} lists would hold {counted:,} members ({counted * row / 2**30:.3g} GiB, "
                f"counted before the join builds them), more than {LIST_FAR:g}x its memory budget, "
                f"matches.memory_gib = {p['memory_gib']:g} GiB; raise it with --set matches.memory_gib=N or lower "
                "quality.beta; the stages already complete are kept and a rerun continues from them")


def list_sizes(stats):
    """Every list step 11 built in a join (:func:`join`'s statistics): ``members``,
    ``estimate`` (:func:`list_estimate`) and ``bytes_estimate`` (the estimate times
    :func:`list_row_bytes`), for run.json."""
    return [{"members": lv["list_members"], "estimate": lv["list_estimate"],
             "bytes_estimate": lv["list_bytes_estimate"]}
            for search in stats.get("searches", ()) for lv in search.get("levels", ()) if "list_estimate" in lv]


def _rounds(con, p, log, level, estimate):
    """Open the probes of table ``asked`` on their lists of this level (``estimate``: their
    members, :func:`list_estimate`) and test ranks in doubling windows (1, 2-3, 4-7, ...);
    every first hit goes to table ``found``."""
    t = time.perf_counter()
    check_list_size(con, p, level, estimate)
    n_list = sql.materialise(con, "match/11_lists", {"level": level, "cone_deg": p["cone_deg"]})
    open_probes = sql.materialise(con, "match/12_open")
    asked = _count(con, "asked")
    log(f"matches: level {level}: {asked:,} probes, lists of {n_list:,} members (estimated {estimate:,.0f}) "
        f"({time.perf_counter() - t:.1f} s)")
    lo, width, rounds, hits_total = 1, 1, 0, 0
    while open_probes:
        hi = lo + width - 1
        tr = time.perf_counter()
        hits = sql.materialise(con, "match/13_hits",
                               {"lo": lo, "hi": hi, "tol": p["tol"], "cos_cone": p["cos_cone"],
                                "pos_tol": p["pos_tol"]})
        con.execute("insert into found select * from hits").fetchall()
        store.kill_point(f"matches:level {level} round {rounds + 1}")
        still = sql.materialise(con, "match/14_still_open", {"hi": hi})
        con.execute("drop table open").fetchall()
        con.execute("alter table still_open rename to open").fetchall()
        dt = time.perf_counter() - tr
        log(f"matches: level {level} ranks {lo}-{hi}: {open_probes:,} open probes, {hits:,} matched "
            f"({dt:.1f} s, {open_probes / max(dt, 1e-9):,.0f} probes/s)")
        progress.report(log, f"matches: level {level} probes closed", asked - still, asked, "probes")
        open_probes = still
        hits_total += hits
        rounds += 1
        lo, width = hi + 1, width * 2
    return {"probes": asked, "list_members": n_list, "list_estimate": estimate,
            "list_bytes_estimate": estimate * list_row_bytes(p["clamps"]), "rounds": rounds, "matched": hits_total}


def index_cells(con, p, log):
    """Tables ``contact_cells`` and ``cell_members`` (n >= 4 clamps): each part's occupied
    contact cells (the reference triangle's side bins and contact 3's three distances' bins)
    and every member in its cell, ranked, which :func:`_cell_rounds` searches."""
    t = time.perf_counter()
    cells = sql.materialise(con, "match/n_clamps/contact_cells", {"u": p["cell_u"], "w": p["tilt_deg"]})
    n = sql.materialise(con, "match/n_clamps/cell_members", {"u": p["cell_u"], "w": p["tilt_deg"]})
    log(f"matches: {n:,} members in {cells:,} contact cells ({time.perf_counter() - t:.1f} s)")


CELL_ROUND_ROWS = 1 << 22
CELL_PROBES = 2000     # n >= 4: a search of this many probes or more searches the contact cells,
                       # indexed once (about 1 s per million members) and then used by every later
                       # search; fewer probes walk the group lists (steps 11-15), which a few probes
                       # do at once (brackets3 at 4 clamps: 0.4-0.7 ms a probe in the lists, 0.05 ms
                       # in the cells, whose index took 2 s; the planted plates' 6 probes take 0.1 s)
LISTS_PAST = 1.0       # n >= 4: a level whose lists would hold this many times the members (all
                       # parts' views, the rows the cells index) or more searches the cells instead


def _exists(con, table):
    return bool(con.execute("select count(*) from information_schema.tables where table_name = $1",
                            [table]).fetchall()[0][0])


def _cells(con, p, log):
    """:func:`_cell_rounds`, indexing the contact cells first if they are not."""
    if not _exists(con, "contact_cells"):
        index_cells(con, p, log)
    return _cell_rounds(con, p, log)


def _cell_rounds(con, p, log):
    """n >= 4 clamps: every probe of view ``asked`` tests the members of the contact cells
    its grasp reaches (``probe_cells``) in doubling rank windows; a cell stays open while
    its next member is better than the probe's best match so far, so the best match is
    exact (every match lies in a reached cell: each of its distances is within +-tol of
    the grasp's). Each probe's best match goes to table ``found``."""
    t = time.perf_counter()
    asked = _count(con, "asked")
    reached = sql.materialise(con, "match/n_clamps/probe_cells",
                              {"tol": p["tol"], "u": p["cell_u"], "w": p["tilt_deg"], "cone_deg": p["cone_deg"]})
    con.execute("alter table probe_cells rename to cell_open").fetchall()
    con.execute("create or replace temp table cell_best "
                "(part varchar, candidate bigint, match_part varchar, member_order bigint)").fetchall()
    log(f"matches: {asked:,} probes reach {reached:,} contact cells ({time.perf_counter() - t:.1f} s)")
    # first each probe's cell of the best top member: its match, if any, closes every
    # cell whose top is worse; then every open cell in doubling rank windows
    lo, width, rounds, open_cells, first = 1, 1, 0, reached, True
    while open_cells:
        # a round tests at most CELL_ROUND_ROWS (cell, rank) pairs: a deep round of many
        # cells would spill, and a shorter one lets the best matches found close cells sooner
        hi = lo + max(1, min(width, CELL_ROUND_ROWS // open_cells)) - 1
        tr = time.perf_counter()
        hits = sql.materialise(con, "match/n_clamps/cell_hits",
                               {"lo": lo, "hi": hi, "first": first, "tol": p["tol"], "cos_cone": p["cos_cone"],
                                "pos_tol": p["pos_tol"]})
        con.execute("alter table cell_best rename to cell_best_before").fetchall()
        sql.materialise(con, "match/n_clamps/cell_best")
        con.execute("drop table cell_best_before").fetchall()
        store.kill_point(f"matches:cells round {rounds + 1}")
        still = sql.materialise(con, "match/n_clamps/cell_still_open", {"hi": hi, "first": first})
        con.execute("drop table cell_open").fetchall()
        con.execute("alter table cell_still_open rename to cell_open").fetchall()
        what = "each probe's best cell, rank 1" if first else f"ranks {lo}-{hi}"
        log(f"matches: cells {what}: {open_cells:,} open probe cells, {hits:,} probes matched "
            f"({time.perf_counter() - tr:.1f} s)")
        open_cells = still
        rounds += 1
        if not first:
            lo, width = hi + 1, (hi - lo + 1) * 2
        first = False
    matched = con.execute("insert into found select * from cell_best").fetchall()[0][0]
    con.execute("drop table cell_best").fetchall()
    con.execute("drop table cell_open").fetchall()
    return {"probes": asked, "list_members": reached, "rounds": rounds, "matched": matched}


def _probe(con, p, log):
    """Find the best match of every probe of view ``asked``; rows go to ``found``. Returns
    the levels' statistics.

    For n >= 4 clamps the probes search the contact cells (:func:`_cell_rounds`) once they
    are indexed, or when there are :data:`CELL_PROBES` or more, or when a level's lists
    would hold :data:`LISTS_PAST` times the rows of the index (``members``) or more: the
    lists of a few probes that match nothing can be longer than every member together,
    4.7 million of 2.0 million on step3 at 4 clamps. Otherwise they walk the group lists,
    level 1 and then level 2 (steps 11-15)."""
    cells = p["clamps"] >= 4
    if cells and (_exists(con, "contact_cells") or _count(con, "asked") >= CELL_PROBES):
        return [_cells(con, p, log)]
    levels = []
    for level in (1, 2):
        if level == 2:
            if not sql.materialise(con, "match/15_pending"):
                break
            con.execute("create or replace temp view asked as select * from pending").fetchall()
        estimate = list_estimate(con, p, level)
        if cells and estimate >= LISTS_PAST * _count(con, "members"):
            levels.append(_cells(con, p, log))
            break
        levels.append(_rounds(con, p, log, level, estimate))
    return levels


def search(con, p, log, what, refute=False):
    """Find the best match of every grasp in table ``todo`` (part, candidate) in every
    other part; append rows (part, candidate, match_part, member_order) to ``found``.

    With ``refute`` (n >= 4 clamps; the threshold loop, which looks for grasps common to
    all parts): a grasp is first searched in one part only (``sql/match/refute/``, where
    it is likeliest to have no match), and only if it matches there in the others. A
    grasp with no match there, or one the distance key rules out in some part, is not
    common: its pair goes to ``ruled_out``, and the grasp is left unsearched (the cover
    search may search it later). Table ``todo`` then holds the grasps searched.

    Returns
    -------
    dict : grasps, per level its probes, list members, rounds and matches; grasps refuted; seconds
    """
    t = time.perf_counter()
    if p["clamps"] >= 4:
        rule_out(con, p, log)
    sql.materialise(con, "match/10_probes", {"cone_deg": p["cone_deg"]})
    grasps = _count(con, "todo")
    log(f"matches: {what}: {grasps:,} grasps")
    refuted = 0
    if refute and p["clamps"] >= 4:
        sql.materialise(con, "match/refute/first_probes", {"others": _parts(con) - 1})
        con.execute("create or replace temp view asked as select * from first_probes").fetchall()
        levels = _probe(con, p, log)
        no_match = sql.materialise(con, "match/refute/refuted_here")
        con.execute("insert into ruled_out select * from refuted_here").fetchall()
        survivors = sql.materialise(con, "match/refute/survivors")
        log(f"matches: {grasps - survivors:,} of {grasps:,} grasps serve not every part "
            f"({no_match:,} without a match in their first part)")
        con.execute("create or replace temp table todo as select * from survivors").fetchall()
        sql.materialise(con, "match/10_probes", {"cone_deg": p["cone_deg"]})
        sql.materialise(con, "match/refute/second_probes")
        con.execute("create or replace temp view asked as select * from second_probes").fetchall()
        levels += _probe(con, p, log)
        refuted = grasps - survivors
    else:
        con.execute("create or replace temp view asked as select * from probes").fetchall()
        levels = _probe(con, p, log)
    con.execute("insert into searched select part, candidate from todo").fetchall()
    return {"grasps": _count(con, "todo"), "refuted": refuted, "levels": levels,
            "seconds": time.perf_counter() - t}


def serves_all(con, table, parts):
    """Whether some grasp of a matches table (``matches``, or the descent's
    ``kept_matches``) has a match in every other of the ``parts`` parts."""
    assert table in ("matches", "kept_matches")
    return con.execute(f'select count(*) from (select part, candidate from "{table}" group by all '
                       "having count(distinct match_part) = $1)", [parts - 1]).fetchall()[0][0] > 0


def _best_common(con, others, keep=1):
    """The ``keep``-th highest exact worst-part q among the searched grasps that serve
    every part (None when fewer do); ``keep`` is 1 when the cover ranks by q, more when it
    ranks the top grasps by their physics (:func:`keep_common`)."""
    sql.materialise(con, "match/16_common", {"others": others})
    rows = con.execute("select worst_q from common order by worst_q desc limit 1 offset $1", [keep - 1]).fetchall()
    return rows[0][0] if rows else None


def keep_common(cfg, parts):
    """How many common grasps (rows of ``refs``, one per part and candidate) bounded mode
    must find: 1 when the cover ranks by q; the rank's top (:func:`pipeline.core.config.rank_top`)
    per part when it ranks the top grasps by their physics (:mod:`pipeline.design.rank`)."""
    return 1 if cfg["cover"]["rank"] == "q" else config.rank_top(cfg) * parts


ALL_BINS = (-2**31, 2**31 - 1)   # every first-side bin: the join in one piece


def _prepare(con, p, log, refs_are_members=False, ref_bins=ALL_BINS, key_members="member_features"):
    """Steps 1-6 on ``member_features`` and ``ref_features`` (with ``refs_are_members``: a
    view of table ``members``, made here), and for n >= 4 clamps the distance keys
    (:func:`index_keys`, over the canonical views of view ``key_members``; the contact
    cells, :func:`index_cells`, wait for the first large search); tables ``ruled_out``,
    ``found`` and ``searched`` start
    empty. ``ref_bins`` (lo, hi): only the references whose first
    side's range starts in those bins (a range of the split join, :func:`prepare_range`)."""
    t0 = time.perf_counter()
    register_functions(con)
    sql.script(con, "match/00_macros")
    n_members = sql.materialise(con, "match/01_members", {"pos_tol": p["pos_tol"]})
    if refs_are_members:
        con.execute("create or replace temp view ref_features as select * from members").fetchall()
    sql.materialise(con, "match/02_sub_cells")
    n_refs = sql.materialise(con, "match/03_refs", {"tol": p["tol"], "u": p["u"], "pos_tol": p["pos_tol"],
                                                            "from_lo": ref_bins[0], "from_hi": ref_bins[1]})
    n_groups = sql.materialise(con, "match/04_groups", {"tol": p["tol"], "pos_tol": p["pos_tol"]})
    sql.materialise(con, "match/05_group_cells", {"span": p["span"]})
    n_reach = sql.materialise(con, "match/06_reach")
    log(f"matches: {n_members:,} members, {n_refs:,} grasps in {n_groups:,} groups, "
        f"{n_reach:,} group-part summaries ({time.perf_counter() - t0:.1f} s)")
    con.execute("create or replace temp table ruled_out "
                "(part varchar, candidate bigint, match_part varchar)").fetchall()
    for name in ("contact_cells", "cell_members"):
        con.execute(f"drop table if exists {name}").fetchall()
    if p["clamps"] >= 4:
        index_keys(con, p, log, key_members)
    reset_found(con)
    con.execute("create or replace temp table searched (part varchar, candidate bigint)").fetchall()


def index_keys(con, p, log, key_members="member_features"):
    """Table ``key_nodes`` (n >= 4 clamps): the occupied prefixes of every part's distance
    keys (``sql/match/distance_key/``) over the canonical views of view ``key_members``
    (every candidate a reference may match; a superset is exact), which :func:`rule_out`
    walks."""
    t = time.perf_counter()
    con.execute(f'create or replace temp view key_members as select * from "{key_members}" '
                "where view = 0").fetchall()
    nodes = sql.materialise(con, "match/distance_key/key_nodes", {"u": p["key_u"], "dims": p["dims"]})
    con.execute("drop view key_members").fetchall()
    log(f"matches: distance keys: {nodes:,} occupied prefixes ({time.perf_counter() - t:.1f} s)")


def rule_out(con, p, log):
    """Add to table ``ruled_out`` (part, candidate, match_part) the grasps of table ``todo``
    and other parts that no member can match because no candidate's distance key fits the
    grasp's (n >= 4 clamps; for n = 3 the key is the three sides, binned already, and
    ``ruled_out`` stays empty). The cascade extends, one distance at a time, largest
    first, the occupied key prefixes of each part that the grasp's ranges reach; a pair
    with none left at some depth is refuted, and step 10 does not probe it."""
    t = time.perf_counter()
    sql.materialise(con, "match/distance_key/ref_keys", {"tol": p["tol"], "u": p["key_u"]})
    pairs = sql.materialise(con, "match/distance_key/key_start")
    con.execute("create or replace temp table key_prefixes as select * from key_start").fetchall()
    for depth in range(1, p["dims"] + 1):
        reached = sql.materialise(con, "match/distance_key/key_reached", {"depth": depth})
        con.execute("drop table key_prefixes").fetchall()
        con.execute("alter table key_reached rename to key_prefixes").fetchall()
        if not reached:
            break
    out = sql.materialise(con, "match/distance_key/refuted")
    con.execute("insert into ruled_out select * from refuted").fetchall()
    log(f"matches: distance keys rule out {out:,} of {pairs:,} grasp-part pairs ({time.perf_counter() - t:.1f} s)")
    for name in ("key_prefixes", "key_start", "ref_keys", "refuted"):
        con.execute(f"drop table if exists {name}").fetchall()


def reset_found(con):
    """An empty table ``found`` (part, candidate, match_part, member_order): the best matches
    the searches find."""
    con.execute("create or replace temp table found "
                "(part varchar, candidate bigint, match_part varchar, member_order bigint)").fetchall()


def prepare_range(con, feature_files, cfg, ref_bins, log=print):
    """Steps 1-6 of one range of the split join (:mod:`pipeline.cluster`): the references
    whose first side's range starts in bins ``ref_bins`` (lo, hi), against the members
    whose first side lies in a bin they can reach (lo .. hi + span - 1: a range covers at
    most ``span`` bins, step 5). A grasp's group and its best matches are those of the
    whole join (a group is the grasps of one part that reach the same bins, so never split)."""
    p = params(cfg)
    import duckdb

    rel = sql.view_features(con, feature_files)
    reach = duckdb.ColumnExpression("bin_0").between(duckdb.ConstantExpression(int(ref_bins[0])),
                                                     duckdb.ConstantExpression(int(ref_bins[1]) + p["span"] - 1))
    rel.filter(reach).create_view("range_features", replace=True)
    con.execute("create or replace temp view member_features as "
                "select *, candidate as member_rank from range_features").fetchall()
    # the keys of every candidate, not only the range's: a superset of the members is exact
    con.execute("create or replace temp view key_features as select * from features").fetchall()
    _prepare(con, p, log, refs_are_members=True, ref_bins=ref_bins, key_members="key_features")
    return p


def sets_of(con, p, parts, range_id):
    """Tables ``reach_sets`` and ``group_tops`` (``sql/match/cover_search``) of the
    references in ``con`` (those of range ``range_id`` of a split join; 0 in one process),
    over the bits of ``parts``."""
    params = {"parts": list(parts), "range_id": int(range_id)}
    sql.materialise(con, "match/cover_search/reach_sets", {**params, "cone_deg": p["cone_deg"]})
    sql.materialise(con, "match/cover_search/group_tops", params)


class Searches:
    """The join's searches where its tables are: one DuckDB connection (the whole join in
    one process). :class:`pipeline.cluster.RangeSearches` has the same methods for a join
    split over a Ray cluster's ranges.

    ``parts`` is the number of parts in the family."""

    def __init__(self, con, p, log, parts):
        self.con, self.p, self.log, self.parts = con, p, log, parts

    def bounds(self, q_lo=-math.inf, every_grasp=True):
        """Steps 7-8 of the grasps of q at least ``q_lo``: table ``worst``; returns its row
        count. ``every_grasp = False``: step 7 only for the grasps whose group reaches
        every other part (table ``reach``), the only ones that can be in ``worst``, so
        ``worst`` is the same."""
        self._step_7(q_lo, every_grasp)
        return sql.materialise(self.con, "match/08_worst", {"others": self.parts - 1})

    def _step_7(self, q_lo, every_grasp):
        """Table ``bounds`` (step 7) of the grasps of q at least ``q_lo`` (``every_grasp``
        false: only those whose group reaches every other part)."""
        p = self.p
        sql.materialise(self.con, "match/07_bounds",
                        {"tol": p["tol"], "cos_cone": p["cos_cone"], "cone_deg": p["cone_deg"], "pos_tol": p["pos_tol"],
                         "q_lo": q_lo, "every_grasp": every_grasp, "others": self.parts - 1})

    def q_at(self, k):
        """The ``k``-th highest q of the reference grasps (ties counted), or None when there
        are fewer."""
        rows = self.con.execute("select q from refs order by q desc limit 1 offset $1", [k - 1]).fetchall()
        return rows[0][0] if rows else None

    def reach_sets(self, parts):
        """Tables ``reach_sets`` and ``group_tops`` of every grasp, what the cover search
        knows of a grasp not searched (``parts``: the family's part names, in the order of
        the bits): one row per grasp, not step 7's row per grasp and part (40 mixed-size
        plates: 108 million such rows took 124 s and passed the memory limit)."""
        sets_of(self.con, self.p, parts, 0)

    def search(self, what, refute=False):
        """Search the grasps of table ``todo`` (see :func:`search`)."""
        return search(self.con, self.p, self.log, what, refute)

    def matches(self):
        """Step 17: table ``matches``."""
        sql.materialise(self.con, "match/17_matches")


def join(con, feature_files, cfg, log=print, cluster=None, no_common=None):
    """Run the join; leave table ``matches`` in ``con`` and return its statistics.

    Parameters
    ----------
    con : duckdb.DuckDBPyConnection
    feature_files : list of str
        The features table's Parquet files (all parts, :func:`pipeline.core.store.stage_files`).
    cfg : dict
    cluster : pipeline.cluster.Cluster, optional
        Split the join over disjoint ranges of the references' first side bin, each a
        DuckDB on a Ray worker over the same Parquet files (the same matches).
    no_common : str, optional
        Bounded mode with no grasp common to all parts: what the join searches then
        (:func:`bounded`; default :func:`no_common_search` without a descent).

    Returns
    -------
    dict
        ``mode``, ``searched`` (the grasps ``matches`` covers: "all"; "contenders", those
        that could beat the best common grasp; "cover", those the minimum cover could
        need, with ``singletons``), per-search statistics, seconds.
    """
    p = params(cfg)
    mode = cfg["matches"]["mode"]
    no_common = no_common or no_common_search(cfg, descent_follows=False)
    t0 = time.perf_counter()
    searches = _searches(con, feature_files, cfg, p, log, cluster)
    stats = {"mode": mode, "searches": []}
    if mode == "full":
        con.execute("create or replace temp table todo as select part, candidate from refs").fetchall()
        stats["searches"].append(searches.search("every grasp"))
        stats["searched"] = "all"
    else:
        stats.update(bounded(con, log, keep_common(cfg, searches.parts), searches, no_common))
    searches.matches()
    stats["seconds"] = time.perf_counter() - t0
    return stats


def _searches(con, feature_files, cfg, p, log, cluster):
    """Steps 1-6 of the join of ``feature_files`` (view ``features``), in ``con`` or split
    over ``cluster``; returns the :class:`Searches` (or its split counterpart)."""
    sql.view_features(con, feature_files)
    if cluster is not None:
        return cluster.range_searches(con, feature_files, cfg, p, log)
    # one level: the candidate ids already run in descending q, and every grasp is a reference
    con.execute("create or replace temp view member_features as "
                "select *, candidate as member_rank from features").fetchall()
    _prepare(con, p, log, refs_are_members=True)
    return Searches(con, p, log, _parts(con))


def no_common_search(cfg, descent_follows):
    """What the bounded join does when no grasp serves every part (``no_common`` of
    :func:`bounded`): ``"later"`` when the descent follows; ``"cover"`` (only the grasps
    the minimum cover could need) when the cover ranks by q; ``"all"`` when it ranks by
    physics (each part set's top grasps by q must be known)."""
    if descent_follows:
        return "later"
    return "cover" if cfg["cover"]["rank"] == "q" else "all"


def search_the_rest(con, feature_files, cfg, log=print, cluster=None):
    """After a descent that found no common grasp either (``no_common = "later"``): over
    the window's join (``feature_files``), what a join with no descent to follow does
    (:func:`no_common_search`), and append the best matches it finds to table
    ``kept_matches``:

    * ``"cover"`` (the cover ranked by q): the cover search (:mod:`pipeline.join.cover_search`),
      which knows exactly every grasp ``kept_matches`` has rows for (the window's grasps
      searched before the descent and the descent's own: table ``known_grasps``) and
      searches only the window's grasps that could still change the minimum cover;
    * ``"all"``: every window grasp ``kept_matches`` has no row for, so that it holds every
      window grasp's.

    Returns
    -------
    dict
        What the join's record takes from it: ``searches`` (the searches' statistics),
        ``searched`` (``"cover"`` or ``"all"``), and for the cover search ``singletons``,
        ``cover`` and ``best_worst_q``.
    """
    searches = _searches(con, feature_files, cfg, params(cfg), log, cluster)
    if no_common_search(cfg, descent_follows=False) == "cover":
        sql.materialise(con, "match/cover_search/known_grasps")
        con.execute("insert into searched select k.part, k.candidate from known_grasps as k "
                    "semi join refs as r on r.part = k.part and r.candidate = k.candidate").fetchall()
        record = cover_search.run(con, log, searches, [])
    else:
        con.execute("create or replace temp table todo as select r.part, r.candidate from refs as r "
                    "anti join kept_matches as k on k.part = r.part and k.candidate = r.candidate").fetchall()
        record = {"searches": [searches.search("the window's grasps the descent left")], "searched": "all"}
    searches.matches()
    con.execute("insert into kept_matches select * from matches").fetchall()
    con.execute("drop table matches").fetchall()
    return record


def join_levels(con, cfg, part, refs, members, mode, log=print):
    """The candidates of ``part`` in levels ``refs`` (lo, hi) against the members of
    levels ``members`` (lo, hi) of view ``features``: each grasp's best match among those
    members in every other part, in table ``matches`` (see :mod:`pipeline.join.descent`).
    ``mode`` as ``matches.mode``: ``bounded`` searches the grasps that can beat the best
    common grasp (all of them when none is common), ``full`` every grasp.

    Returns
    -------
    dict : ``searched`` ("all" or "contenders") and the searches' statistics
    """
    p = params(cfg)
    sql.materialise(con, "match/descent/member_features", {"lo": members[0], "hi": members[1]})
    sql.materialise(con, "match/descent/ref_features", {"part": part, "lo": refs[0], "hi": refs[1]})
    _prepare(con, p, log)
    searches = Searches(con, p, log, _parts(con))
    if mode == "bounded":
        stats = bounded(con, log, keep_common(cfg, searches.parts), searches)
    else:
        con.execute("create or replace temp table todo as select part, candidate from refs").fetchall()
        stats = {"searches": [searches.search(f"{part}, levels {refs[0]}-{refs[1]}, against levels "
                                              f"{members[0]}-{members[1]}")], "searched": "all"}
    searches.matches()
    return stats


WORK_TABLES = ("member_features", "ref_features", "range_features", "members", "sub_cells", "refs", "range_refs",
               "groups", "group_cells", "reach", "bounds", "worst", "todo", "probes", "pending", "lists", "open", "hits",
               "still_open", "found", "searched", "common", "ranges", "ruled_out", "key_features",
               "cell_members", "contact_cells",
               "key_nodes", "seeds", "seen_sets", "open_sets", "needed", "cover_todo", "singletons",
               "first_probes", "refuted_here", "survivors", "second_probes")


def drop_work_tables(con):
    """Free the join's intermediate tables and views (``matches`` stays)."""
    con.execute("drop view if exists asked").fetchall()
    kinds = dict(con.execute("select table_name, table_type from information_schema.tables "
                             "where table_name in (select unnest($1::varchar[]))", [list(WORK_TABLES)]).fetchall())
    for name in WORK_TABLES:
        if name in kinds:
            con.execute(f'drop {"view" if kinds[name] == "VIEW" else "table"} "{name}"').fetchall()


def _parts(con):
    return con.execute("select count(distinct part) from members").fetchall()[0][0]


FIRST_BOUNDS = 65536    # the grasps whose bounds bounded mode computes first (highest q)


def _proven(con, keep):
    """The ``keep``-th largest proven lower bound of a worst-part q in table ``worst`` (a
    lower bound on the ``keep``-th best common grasp's), or None."""
    rows = con.execute("select worst_q_min from worst where worst_q_min is not null "
                       "order by worst_q_min desc limit 1 offset $1", [keep - 1]).fetchall()
    return rows[0][0] if rows else None


def bounded(con, log, keep, searches, no_common="all"):
    """Search grasps in descending upper bound of their worst-part q until no unsearched
    grasp can beat the ``keep``-th best common grasp found. With none common,
    ``no_common`` says what follows: ``"all"``, search every grasp; ``"cover"``, only those
    the minimum cover could need (:mod:`pipeline.join.cover_search`); ``"later"``, nothing
    yet (the descent follows, and :func:`search_the_rest` once it finds none either).
    ``searches`` (:class:`Searches`) runs the steps; tables ``worst``, ``todo``,
    ``searched``, ``found`` and ``refs`` are in ``con``."""
    t = time.perf_counter()
    parts = searches.parts
    # the bounds of the FIRST_BOUNDS best grasps by q first: when they prove a common grasp
    # at least as good as all the rest's own q, none of the rest can beat it (a grasp's
    # worst-part q is at most its own), so their bounds are never needed
    q_lo = searches.q_at(FIRST_BOUNDS)
    n_worst = searches.bounds(q_lo if q_lo is not None else -math.inf)
    best = _proven(con, keep)
    if q_lo is not None and (best is None or best < q_lo):
        q_lo = None
        n_worst = searches.bounds(every_grasp=False)
        best = _proven(con, keep)
    log(f"matches: bounds: {n_worst:,} grasps "
        + (f"of q >= {q_lo:.6g} (the {FIRST_BOUNDS:,} best; the others cannot beat the common grasp they prove) "
           if q_lo is not None else "")
        + f"reach every other part; the best common grasp has a worst-part q of at least "
        f"{best if best is not None else 'nothing known'} ({time.perf_counter() - t:.1f} s)")
    search_stats, batch = [], 4096
    while True:
        threshold = best if best is not None else -math.inf
        if not sql.materialise(con, "match/09_todo", {"threshold": threshold, "batch": batch}):
            break
        # while no common grasp is known, refute first: most grasps then serve not every part
        search_stats.append(searches.search(f"grasps whose worst-part q can reach {threshold:.6g}",
                                            refute=best is None))
        found = _best_common(con, parts - 1, keep)
        if found is not None and (best is None or found > best):
            best = found
        batch *= 4
    common = _best_common(con, parts - 1)
    if common is not None:
        return {"searches": search_stats, "searched": "contenders", "best_worst_q": common}
    if no_common == "cover":
        log("matches: no grasp serves every part; the grasps the minimum cover could need are searched")
        return cover_search.run(con, log, searches, search_stats)
    if no_common == "later":
        log("matches: no grasp serves every part; the descent follows")
        return {"searches": search_stats, "searched": "contenders", "best_worst_q": None, "rest": "later"}
    log("matches: no grasp serves every part; every grasp is searched for the minimum cover")
    con.execute("create or replace temp table todo as select r.part, r.candidate from refs as r "
                "anti join searched as s on s.part = r.part and s.candidate = r.candidate").fetchall()
    search_stats.append(searches.search("every other grasp"))
    return {"searches": search_stats, "searched": "all", "best_worst_q": None}

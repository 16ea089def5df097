"""Stage 5, matches: the similarity join of the candidate grasp sets (JoinCGS), in DuckDB.

Two grasps match when, under one admissible labelling, every side of the other is
within ``+-tol`` of the reference's and every clamp axis lies within the friction
cone (half-angle ``atan(mu)``) of the reference's, in the grasp frame. For a reference
grasp and another part the join gives its best match: the matching member with the
highest q (ties: the smaller candidate id), or none.

The SQL is ``sql/match/<n>_<table>.sql``, one file per table, run in order:

1. ``members``: every feature view in its sub-cell (side bins of log-width
   ``u = ln((1 + tol) / (1 - tol)) / matches.bins_per_range``);
2. ``sub_cells``: per occupied sub-cell its member count and best member;
3. ``refs``: every reference grasp with the bins its range reaches, and its group (the
   grasps of one part that reach the same bins);
4. ``groups``: per group the union of its grasps' match boxes;
5. ``reach``: per group and other part the best member in reach (``union_top``) and
   in the core, the sub-cells inside every grasp's range (``core_top``);
6. ``bounds`` and 7. ``worst`` (cover mode): what those summaries prove per grasp;
8. ``lists``: per group and other part the members in its union box no worse than
   ``core_top``, ranked; 9. ``probes``, 10. ``hits``, 11. ``open``: each grasp tests its
   group's list in doubling rank windows and closes at its first match, which is its best
   (every better member of its range is earlier in the list); 12. ``beyond``: the few
   grasps for which the core's best member failed the axis test search past it;
13. ``matches``: the best match with its side error and axis angle.

The work follows the groups and the lists, not the matching pairs: on a flat family,
where every axis test passes and one grasp matches thousands of near-identical
neighbours, a grasp's search ends within the first ranks of its group's list.

Two modes (``matches.mode``):

* ``cover`` (default): the threshold algorithm. A grasp's worst-part q is at most its own
  q and every ``q_max`` (step 6), and at least the core matches' q when the core's best
  member matches in every other part. Grasps are searched in descending upper bound
  until no unsearched grasp can beat the best common grasp found, so ``matches`` holds
  the grasps the cover could choose; when no grasp is common to all parts, every grasp
  is searched (as in ``full``) for the minimum cover.
* ``full``: every grasp is searched; ``matches`` holds every candidate's best match in
  every other part, for ad-hoc SQL.

Both give the same design (``tests/test_matches.py``).
"""
import math
import time

from . import sql
from .candidates import bin_width

MODES = ("cover", "full")


def _params(cfg):
    m = cfg["matches"]
    return {"tol": float(m["distance_tolerance"]),
            "cos_cone": math.cos(math.atan(float(m["friction"]))),
            "u": bin_width(cfg),
            "span": int(m["bins_per_range"]) + 3}


def _count(con, table):
    return con.execute(f'select count(*) from "{table}"').fetchall()[0][0]


def search(con, p, log, what):
    """Find the best match of every grasp in table ``todo`` (part, candidate); append
    rows (part, candidate, match_part, member_order) to table ``found``.

    Returns
    -------
    dict : probes, rounds, list rows, beyond probes, seconds
    """
    t = time.perf_counter()
    n_list = sql.materialise(con, "lists", "match/8_lists", {"span": p["span"]})
    n_probes = sql.materialise(con, "probes", "match/9_probes")
    con.execute("create or replace temp table open as select * from probes").fetchall()
    log(f"matches: {what}: {_count(con, 'todo'):,} grasps, {n_probes:,} probes, "
        f"lists of {n_list:,} members ({time.perf_counter() - t:.1f} s)")
    lo, width, rounds = 1, 1, 0
    open_probes = n_probes
    while open_probes:
        hi = lo + width - 1
        tr = time.perf_counter()
        hits = sql.materialise(con, "hits", "match/10_hits",
                               {"lo": lo, "hi": hi, "tol": p["tol"], "cos_cone": p["cos_cone"]})
        con.execute("insert into found select * from hits").fetchall()
        now_open = sql.materialise(con, "open_next", "match/11_open", {"hi": hi})
        con.execute("drop table open").fetchall()
        con.execute("alter table open_next rename to open").fetchall()
        dt = time.perf_counter() - tr
        log(f"matches: ranks {lo}-{hi}: {open_probes:,} open probes, {hits:,} matched "
            f"({dt:.1f} s, {open_probes / max(dt, 1e-9):,.0f} probes/s)")
        open_probes = now_open
        rounds += 1
        lo, width = hi + 1, width * 2
    tb = time.perf_counter()
    beyond = sql.materialise(con, "beyond", "match/12_beyond",
                             {"span": p["span"], "tol": p["tol"], "cos_cone": p["cos_cone"]})
    con.execute("insert into found select * from beyond").fetchall()
    if beyond:
        log(f"matches: {beyond:,} probes matched past their core's best member "
            f"({time.perf_counter() - tb:.1f} s)")
    con.execute("insert into searched select part, candidate from todo").fetchall()
    return {"grasps": _count(con, "todo"), "probes": n_probes, "rounds": rounds, "list_members": n_list,
            "beyond": beyond, "seconds": time.perf_counter() - t}


def _best_common(con, others):
    """The highest exact worst-part q among the searched grasps that serve every part."""
    row = con.execute(
        "select max(least(r.q, w.worst)) from refs as r join ("
        "  select f.part, f.candidate, min(m.q) as worst from found as f"
        "  join members as m on m.part = f.match_part and m.member_order = f.member_order"
        "  group by all having count(*) = $others) as w using (part, candidate)",
        {"others": others}).fetchall()
    return row[0][0]


def join(con, features_glob, cfg, log=print):
    """Run the join; leave table ``matches`` in ``con`` and return its statistics.

    Parameters
    ----------
    con : duckdb.DuckDBPyConnection
    features_glob : str
        Parquet glob of the features table (all parts).
    cfg : dict

    Returns
    -------
    dict
        ``mode``, ``searched`` ("all" or "contenders": the grasps ``matches`` covers),
        per-search statistics, seconds.
    """
    p = _params(cfg)
    mode = cfg["matches"]["mode"]
    t0 = time.perf_counter()
    sql.script(con, "match/0_macros")
    sql.view_parquet(con, "features", features_glob)
    n_members = sql.materialise(con, "members", "match/1_members")
    sql.materialise(con, "sub_cells", "match/2_sub_cells")
    n_refs = sql.materialise(con, "refs", "match/3_refs", {"tol": p["tol"], "u": p["u"]})
    n_groups = sql.materialise(con, "groups", "match/4_groups", {"tol": p["tol"]})
    n_reach = sql.materialise(con, "reach", "match/5_reach", {"span": p["span"]})
    log(f"matches: {n_members:,} members, {n_refs:,} grasps in {n_groups:,} groups, "
        f"{n_reach:,} group-part summaries ({time.perf_counter() - t0:.1f} s)")
    con.execute("create or replace temp table found "
                "(part varchar, candidate bigint, match_part varchar, member_order bigint)").fetchall()
    con.execute("create or replace temp table searched (part varchar, candidate bigint)").fetchall()
    stats = {"mode": mode, "searches": []}
    if mode == "full":
        con.execute("create or replace temp table todo as select part, candidate from refs").fetchall()
        stats["searches"].append(search(con, p, log, "every grasp"))
        stats["searched"] = "all"
    else:
        stats.update(_cover_mode(con, p, log))
    sql.materialise(con, "matches", "match/13_matches")
    stats["seconds"] = time.perf_counter() - t0
    return stats


WORK_TABLES = ("members", "sub_cells", "refs", "groups", "reach", "bounds", "worst", "todo", "lists",
               "probes", "open", "hits", "beyond", "found", "searched")


def drop_work_tables(con):
    """Free the join's intermediate tables (``matches`` stays)."""
    for table in WORK_TABLES:
        con.execute(f'drop table if exists "{table}"').fetchall()


def _cover_mode(con, p, log):
    """Search grasps in descending upper bound of their worst-part q until no unsearched
    grasp can beat the best common grasp found; with none common, search every grasp."""
    t = time.perf_counter()
    parts = con.execute("select count(distinct part) from refs").fetchall()[0][0]
    sql.materialise(con, "bounds", "match/6_bounds", {"tol": p["tol"], "cos_cone": p["cos_cone"]})
    n_worst = sql.materialise(con, "worst", "match/7_worst", {"others": parts - 1})
    best = con.execute("select max(worst_q_min) from worst").fetchall()[0][0]
    log(f"matches: bounds: {n_worst:,} grasps reach every other part; the best common grasp "
        f"has a worst-part q of at least {best if best is not None else 'nothing known'} "
        f"({time.perf_counter() - t:.1f} s)")
    searches, batch = [], 4096
    while True:
        threshold = best if best is not None else -math.inf
        con.execute(
            "create or replace temp table todo as select w.part, w.candidate from worst as w "
            "anti join searched as s on s.part = w.part and s.candidate = w.candidate "
            "where w.worst_q_max >= $threshold order by w.worst_q_max desc, w.part, w.candidate limit $batch",
            {"threshold": threshold, "batch": batch}).fetchall()
        n = _count(con, "todo")
        if n == 0:
            break
        searches.append(search(con, p, log, f"grasps whose worst-part q can reach {threshold:.6g}"))
        found = _best_common(con, parts - 1)
        if found is not None and (best is None or found > best):
            best = found
        batch *= 4
    common = _best_common(con, parts - 1)
    if common is not None:
        return {"searches": searches, "searched": "contenders", "best_worst_q": common}
    log("matches: no grasp serves every part; every grasp is searched for the minimum cover")
    con.execute("create or replace temp table todo as select r.part, r.candidate from refs as r "
                "anti join searched as s on s.part = r.part and s.candidate = r.candidate").fetchall()
    searches.append(search(con, p, log, "every other grasp"))
    return {"searches": searches, "searched": "all", "best_worst_q": None}

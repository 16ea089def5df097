"""Stage 5, matches: the similarity join of the candidate grasp sets (JoinCGS), in DuckDB.

Two grasps match when, under one admissible labelling, every side of the other is
within ``+-tol`` of the reference's and every clamp axis lies within the friction
cone (half-angle ``atan(mu)``) of the reference's, in the grasp frame.

The join is output-sensitive. Members of a cell are ranked by q; each probe
(reference grasp x reachable cell of another part) tests ranks in doubling windows
(1, 2-3, 4-7, ...) and closes at its cell's first match, at the end of its cell, or
once no member left can beat the best match already found for that grasp and part.
On gently curved sheets, where one grasp matches thousands of near-identical
neighbours, a probe typically closes after one round and no pair list is built.
"""
import math
import time

from . import sql
from .candidates import bin_width


# the members as the rounds read them: ranked in their cell (sub = 0), or in their sub-cell
CELL_VIEW = ("create or replace temp view members as select * exclude (sub, cell_rank, sub_rank), "
             "0 as sub, cell_rank as rank from member_table")
SUB_VIEW = ("create or replace temp view members as select * exclude (cell_rank, sub_rank), "
            "sub_rank as rank from member_table")


def join(con, features_glob, cfg, log=print):
    """Run the join; leave table ``matches`` in ``con`` and return round statistics.

    Parameters
    ----------
    con : duckdb.DuckDBPyConnection
    features_glob : str
        Parquet glob of the features table (all parts).
    cfg : dict
    """
    tol = float(cfg["matches"]["distance_tolerance"])
    cos_cone = math.cos(math.atan(float(cfg["matches"]["friction"])))
    h = bin_width(cfg)
    k = int(cfg["matches"]["sub_bins"])
    cell_rounds = int(cfg["matches"]["cell_rounds"])
    sql.view_parquet(con, "features", features_glob)
    t = time.perf_counter()
    con.execute("create or replace temp table ref as select * from features where view = 0")
    sql.materialise(con, "member_table", "match_members", {"h": h, "k": k})
    sql.materialise(con, "sub_cells", "match_cells")
    con.execute(CELL_VIEW)
    span = int(cfg["matches"]["cells_per_range"]) + 2
    sql.materialise(con, "probe", "match_probes", {"tol": tol, "h": h, "k": k, "span": span})
    log(f"matches: {con.execute('select count(*) from member_table').fetchone()[0]:,} members, "
        f"{con.execute('select count(*) from probe').fetchone()[0]:,} probes "
        f"({time.perf_counter() - t:.1f} s)")
    con.execute("create or replace temp table found as select * from (" + sql.text("match_round")
                + ") limit 0", {"lo": 1, "hi": 0, "tol": tol, "cos_cone": cos_cone})
    stats = []
    lo, width, level = 1, 1, "cell"
    while True:
        if level == "cell" and len(stats) == cell_rounds:
            # the probes still open go on in the sub-cells of their cell, ranks from 1
            t = time.perf_counter()
            con.execute(SUB_VIEW)
            sql.materialise(con, "probe_next", "match_expand", {"tol": tol, "h": h, "k": k})
            con.execute("drop table probe")
            con.execute("alter table probe_next rename to probe")
            lo, width, level = 1, 1, "sub-cell"
            log(f"matches: open probes go on in sub-cells: "
                f"{con.execute('select count(*) from probe').fetchone()[0]:,} ({time.perf_counter() - t:.1f} s)")
        open_probes = con.execute("select count(*) from probe").fetchone()[0]
        if open_probes == 0:
            break
        hi = lo + width - 1
        t = time.perf_counter()
        sql.materialise(con, "hits", "match_round", {"lo": lo, "hi": hi, "tol": tol, "cos_cone": cos_cone})
        con.execute("insert into found select * from hits")
        sql.materialise(con, "probe_next", "match_open", {"hi": hi})
        con.execute("drop table probe")
        con.execute("alter table probe_next rename to probe")
        hits = con.execute("select count(*) from hits").fetchone()[0]
        stats.append({"level": level, "ranks": (lo, hi), "open": open_probes, "hits": hits,
                      "seconds": time.perf_counter() - t})
        dt = stats[-1]["seconds"]
        log(f"matches: {level} ranks {lo}-{hi}: {open_probes:,} open probes, {hits:,} matched "
            f"({dt:.1f} s, {open_probes / max(dt, 1e-9):,.0f} probes/s)")
        lo, width = hi + 1, width * 2
    sql.materialise(con, "matches", "matches")
    return stats

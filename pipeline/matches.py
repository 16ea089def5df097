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
    sql.view_parquet(con, "features", features_glob)
    con.execute("create or replace temp table ref as select * from features where view = 0")
    k = int(cfg["matches"]["sub_bins"])
    t = time.perf_counter()
    sql.materialise(con, "members", "match_members", {"h": h, "k": k})
    sql.materialise(con, "probe", "match_probes", {"tol": tol, "h": h, "k": k})
    log(f"matches: {con.execute('select count(*) from members').fetchone()[0]:,} members, "
        f"{con.execute('select count(*) from probe').fetchone()[0]:,} probes "
        f"({time.perf_counter() - t:.1f} s)")
    con.execute("create or replace temp table found as select * from (" + sql.text("match_round")
                + ") limit 0", {"lo": 1, "hi": 0, "tol": tol, "cos_cone": cos_cone})
    stats = []
    lo, width = 1, 1
    while True:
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
        stats.append({"ranks": (lo, hi), "open": open_probes, "hits": hits,
                      "seconds": time.perf_counter() - t})
        log(f"matches: ranks {lo}-{hi}: {open_probes:,} open probes, {hits:,} matched cells")
        lo, width = hi + 1, width * 2
    sql.materialise(con, "matches", "matches")
    return stats

"""Stage 6, cover: one grasp for all parts, or the fewest grasps that together serve all.

Reads the joined table (every candidate with the parts it serves and its worst-part q:
``sql/cover/``, a table per step).
A grasp common to all parts wins by the highest worst-part q. Otherwise the exact
minimum number of grasps covering every part is found by an integer program over the
distinct part sets (for each set, the grasp with the highest worst-part q stands for it;
HiGHS through ``scipy.optimize.milp``); among covers of that size the one whose worst
grasp is best wins (:func:`minimum_cover`).
"""
from ..core import sql
from ..core.set_cover import minimum_cover


def served(con, searched, leader=None, singletons=()):
    """Table ``cover``: every candidate the cover may choose (table ``cover_candidates``: the
    grasps the join searched, ``searched`` ``all``, ``contenders`` or ``cover``, the last
    with its ``singletons``, [part, candidate] pairs; after a descent,
    :mod:`pipeline.join.descent`, the window's and its ``leader``'s), the parts it serves
    and its worst-part q. Reads views ``candidates`` and ``matches``."""
    con.execute("create or replace temp table singletons (part varchar, candidate bigint)").fetchall()
    if singletons:
        con.executemany("insert into singletons values (?, ?)", [list(s) for s in singletons])
    sql.materialise(con, "cover/01_cover_candidates", {"searched": searched, "leader": leader})
    sql.materialise(con, "cover/02_cover")
    return con.table("cover")


def part_sets(con):
    """Per distinct part set: the best grasp serving exactly that set (reads ``cover``).

    Returns
    -------
    list of dict
        ``parts`` (tuple of names), ``part``, ``candidate``, ``worst_q``; the largest sets
        first, then the best.
    """
    sql.materialise(con, "cover/03_part_sets")
    rows = con.execute("select parts, part, candidate, worst_q from part_sets order by set_order").fetchall()
    return [{"parts": tuple(r[0]), "part": r[1], "candidate": r[2], "worst_q": r[3]} for r in rows]


def choose(con, all_parts):
    """The cover: ``{"common": bool, "grasps": [set rows], "uncovered": [names],
    "n_common": int}``; ``n_common`` counts the distinct grasps common to all parts: the
    candidates of the design's reference part that serve every part (each physical
    grasp is one candidate of each part it serves, so it is counted once).

    Reads table ``cover`` (see :func:`served`).
    """
    sets = part_sets(con)
    all_parts = sorted(all_parts)
    common = [s for s in sets if len(s["parts"]) == len(all_parts)]
    if common:
        # distinct grasps: each physical grasp is a candidate of every part it serves,
        # so the candidates of one part (the design's reference part) count each once
        n_common = con.execute("select count(*) from cover where n_parts = $1 and part = $2",
                               [len(all_parts), common[0]["part"]]).fetchone()[0]
        return {"common": True, "grasps": [common[0]], "uncovered": [], "n_common": n_common}
    chosen = minimum_cover(sets, all_parts)
    if chosen is None:
        served = {p for s in sets for p in s["parts"]}
        return {"common": False, "grasps": [], "uncovered": [p for p in all_parts if p not in served],
                "n_common": 0}
    return {"common": False, "grasps": chosen, "uncovered": [], "n_common": 0}

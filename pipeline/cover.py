"""Stage 6, cover: one grasp for all parts, or the fewest grasps that together serve all.

Reads the joined table (every candidate with the parts it serves and its worst-part q).
A grasp common to all parts wins by the highest worst-part q. Otherwise the exact
minimum number of grasps covering every part is found by search over the distinct part
sets (for each set, the grasp with the highest worst-part q stands for it); among
covers of that size the one whose worst grasp is best wins.
"""
from itertools import combinations

from . import sql


def searched_view(con, searched):
    """View ``searched``: the candidates whose matches the join searched (``all``, or in
    the join's cover mode the ``contenders``: the grasps that appear in ``matches``)."""
    if searched == "all":
        con.execute("create or replace temp view searched as select part, candidate, q from candidates").fetchall()
    else:
        con.execute("create or replace temp view searched as select part, candidate, q from candidates "
                    "semi join matches using (part, candidate)").fetchall()


def served(con):
    """Materialise ``sql/cover.sql`` as table ``cover`` (one row per candidate)."""
    sql.materialise(con, "cover", "cover")
    return con.table("cover")


def part_sets(con):
    """Per distinct part set: the best grasp serving exactly that set (reads ``cover``).

    Returns
    -------
    list of dict
        ``parts`` (tuple of names), ``part``, ``candidate``, ``worst_q``; best first.
    """
    rows = con.execute(
        "select parts, part, candidate, worst_q from cover "
        "qualify row_number() over (partition by parts order by worst_q desc, part, candidate) = 1 "
        "order by len(parts) desc, worst_q desc"
    ).fetchall()
    return [{"parts": tuple(r[0]), "part": r[1], "candidate": r[2], "worst_q": r[3]} for r in rows]


def minimum_cover(sets, all_parts):
    """Exact minimum cover of ``all_parts`` by ``sets``; ties by the best worst grasp.

    Returns
    -------
    list of dict or None
        The chosen sets, or None when some part is served by no grasp.
    """
    index = {p: i for i, p in enumerate(sorted(all_parts))}
    full = (1 << len(index)) - 1
    masks = []
    for s in sets:
        m = 0
        for p in s["parts"]:
            m |= 1 << index[p]
        masks.append(m)
    union = 0
    for m in masks:
        union |= m
    if union != full:
        return None
    # drop a set when another covers a superset with a worst q at least as good
    keep = [i for i, m in enumerate(masks)
            if not any(j != i and (masks[j] | m) == masks[j] and masks[j] != m
                       and sets[j]["worst_q"] >= sets[i]["worst_q"] for j in range(len(masks)))]
    for k in range(1, len(index) + 1):
        best = None
        for combo in combinations(keep, k):
            u = 0
            for i in combo:
                u |= masks[i]
            if u != full:
                continue
            score = min(sets[i]["worst_q"] for i in combo)
            if best is None or score > best[0]:
                best = (score, combo)
        if best is not None:
            return [sets[i] for i in best[1]]
    return None


def choose(con, all_parts):
    """The cover: ``{"common": bool, "grasps": [set rows], "uncovered": [names]}``.

    Reads table ``cover`` (see :func:`served`).
    """
    sets = part_sets(con)
    all_parts = sorted(all_parts)
    common = [s for s in sets if len(s["parts"]) == len(all_parts)]
    if common:
        n_common = con.execute("select count(*) from cover where n_parts = $1",
                               [len(all_parts)]).fetchone()[0]
        return {"common": True, "grasps": [common[0]], "uncovered": [], "n_common": n_common}
    chosen = minimum_cover(sets, all_parts)
    if chosen is None:
        served = {p for s in sets for p in s["parts"]}
        return {"common": False, "grasps": [], "uncovered": [p for p in all_parts if p not in served],
                "n_common": 0}
    return {"common": False, "grasps": chosen, "uncovered": [], "n_common": 0}

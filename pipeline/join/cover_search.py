"""The cover search (``matches.mode = bounded``, no grasp common to all parts): search
only the grasps that could change the minimum cover, not every grasp.

The threshold loop of :func:`pipeline.join.matches.bounded` has searched every grasp that
reaches every other part and none serves them all, so the design is a cover of several
grasps. The loop here keeps the best cover of the grasps searched so far, ``k`` grasps
whose worst is worth ``t`` (:func:`pipeline.core.set_cover.incumbent`), and knows each
grasp not yet searched from above: it serves at most the parts its group reaches
(``sql/match/cover_search/reach_sets``, one bitstring of parts per grasp) and is worth at
most its own q (``sql/match/cover_search/open_sets``).
:func:`pipeline.core.set_cover.still_needed` says which of those could still give a
cover of fewer grasps or a better worst grasp; they are searched, highest q first, in
growing batches, until none is left. The cover of the grasps searched is then the
minimum cover of all of them, with the same worst grasp (``tests/test_cover_search.py``
checks it against a search of everything).

The cover stage reads ``matches`` (the searched grasps that match somewhere) and, per
part, the best searched grasp that matches nowhere (``singletons``): that grasp serves
its part alone and has no row in ``matches``.
"""
import time

import pyarrow as pa

from ..core import set_cover, sql


def _sets(rows):
    return [(frozenset(r[0]), r[1]) for r in rows]


def decode(bits, parts):
    """The parts of a bitstring of ``reach_sets`` (text, bit ``i``: ``parts[i]``)."""
    return frozenset(p for p, b in zip(parts, bits) if b == "1")


def encode(names, parts):
    """The bitstring (text) of the set ``names`` over ``parts``: :func:`decode`'s inverse."""
    return "".join("1" if p in names else "0" for p in parts)


def run(con, log, searches, search_stats):
    """Search the grasps of table ``refs`` the minimum cover could need (module docstring),
    knowing those of table ``known_grasps`` exactly when it is there (after a descent,
    :func:`pipeline.join.matches.search_the_rest`: grasps searched before, with their parts
    and worst-part q);
    tables ``refs``, ``searched``, ``found``, ``ruled_out`` and ``members`` are in ``con``,
    and ``reach_sets`` and ``group_tops`` once ``searches.reach_sets(parts)`` has run.

    Returns
    -------
    dict
        ``searches`` (``search_stats`` and this search's), ``searched`` = ``"cover"``,
        ``singletons`` ([part, candidate] pairs), ``cover`` (its grasps and worst q).
    """
    t0 = time.perf_counter()
    con.execute("create temp table if not exists known_grasps "
                "(part varchar, candidate bigint, parts varchar[], worst_q double)").fetchall()
    parts = [r[0] for r in con.execute("select distinct part from refs order by part").fetchall()]
    searches.reach_sets(parts)
    if sql.materialise(con, "match/cover_search/seeds"):
        con.execute("create or replace temp table todo as select * from seeds").fetchall()
        search_stats.append(searches.search("each part's best grasp"))
    batch, rounds = 4096, 0
    while True:
        sql.materialise(con, "match/cover_search/seen_sets")
        exact = _sets(con.execute("select parts, worst_q from seen_sets union all "
                                  "select parts, worst_q from known_grasps").fetchall())
        k, t = set_cover.incumbent(exact, parts)
        sql.materialise(con, "match/cover_search/open_sets", {"threshold": t, "parts": parts})
        kinds = {kind: [decode(r[0], parts) for r in con.execute(
            "select distinct parts::varchar from open_sets where kind = $1", [kind]).fetchall()]
                 for kind in ("any", "top")}
        any_needed, top_needed = set_cover.still_needed(exact, kinds["any"], kinds["top"], parts, k, t)
        needed = [("any", sorted(d), -float("inf")) for d in any_needed]
        needed += [("top", sorted(d), above) for d, above in top_needed.items()]
        con.register("needed_rows", pa.table({"kind": [n[0] for n in needed],
                                              "parts": pa.array([encode(n[1], parts) for n in needed], pa.string()),
                                              "above": pa.array([n[2] for n in needed], pa.float64())}))
        con.execute("create or replace temp table needed as "
                    "select kind, parts::bit as parts, above from needed_rows").fetchall()
        con.unregister("needed_rows")
        todo = sql.materialise(con, "match/cover_search/cover_todo", {"batch": batch})
        con.execute("create or replace temp table todo as select part, candidate from cover_todo").fetchall()
        open_grasps = con.execute("select count(distinct (part, candidate)) from open_sets").fetchall()[0][0]
        log(f"matches: cover search: the best cover of the grasps searched has {k} grasps, worst q {t:.6g}; "
            f"{todo:,} of {open_grasps:,} grasps not searched could still change it"
            + (f" (this batch: at most {batch:,})" if todo == batch else ""))
        if not todo:
            break
        search_stats.append(searches.search(f"grasps that could change the cover of {k}"))
        batch *= 4
        rounds += 1
    sql.materialise(con, "match/cover_search/singletons")
    singletons = [list(r) for r in con.execute("select part, candidate from singletons order by part").fetchall()]
    for name in ("seeds", "seen_sets", "known_grasps", "reach_sets", "group_tops", "open_sets", "needed", "cover_todo",
                 "singletons"):
        con.execute(f"drop table if exists {name}").fetchall()
    return {"searches": search_stats, "searched": "cover", "best_worst_q": None, "singletons": singletons,
            "cover": {"grasps": k, "worst_q": t, "rounds": rounds, "seconds": time.perf_counter() - t0}}

"""Stage 6 (with ``cover.rank`` other than ``q``): rank the grasps the cover may choose by
their physics (:mod:`pipeline.design.physics`).

The cover first minimises the number of grasps, as with ``q``. Then:

* when grasps are common to all parts, the top ``cover.physics_top`` of them by worst-part
  q get their physics on every part, and the one with the best worst-part value of the
  rank wins (ties: the higher worst-part q);
* otherwise each distinct part set gets an equal share of ``cover.physics_top``
  evaluations, its best grasps by worst-part q first; the set's grasp with the best value
  stands for it, and the minimum cover is chosen with the rank's worst-part value in
  place of q (a set left unevaluated ranks below every evaluated one, with its best
  grasp by q).

The values: ``epsilon`` (the least over the parts), ``sag`` (the largest sag), ``load``
(the least safety factor), ``targets`` (whether the grasp meets ``physics.max_sag_mm`` and
``physics.min_safety_factor`` on every part, and how far short it falls:
:func:`pipeline.design.physics.targets`). With ``targets`` every grasp that meets them ties,
so the best by q among them wins: the grasps are evaluated best by q first, and the first
that meets both ends the pass (per part set, without a common grasp); at most
``cover.targets_top`` are evaluated (a shell solve per part costs seconds).

Physics is computed on those few grasps, not on the millions of candidates, and only the
values the rank compares: ``ranking.parquet`` lists every grasp evaluated with them (the
other value columns null).
"""
import math

import pyarrow as pa

from ..core import config, progress, sql
from . import cover, gripper, physics


def _grasp(row, con, loaded, cfg, clamps, own, evaluator):
    """The design grasp of one cover row (a grasp and the parts it serves), with physics."""
    chosen = {"common": True, "grasps": [row], "uncovered": []}
    cand_rows, match_rows = gripper.lookups(con, chosen, clamps)
    return gripper.build(chosen, cand_rows, match_rows, loaded, cfg, own_windows=own,
                        evaluator=evaluator)["grasps"][0]


def _identity(grasp):
    return frozenset((name, tuple(sorted(pl["faces"]))) for name, pl in grasp["placements"].items())


def _evaluate(rows, con, loaded, cfg, clamps, own, evaluator, limit, share=None, log=lambda m: None):
    """Physics of the grasps of ``rows`` (cover rows, best first), each physical grasp once,
    at most ``limit`` in all and ``share`` per part set; returns (row, grasp document,
    rank value) triples."""
    rank = cfg["cover"]["rank"]
    seen, out, per_set, met = set(), [], {}, set()
    for row in rows:
        if (share is not None and per_set.get(row["parts"], 0) >= share) or row["parts"] in met:
            continue
        g = _grasp(row, con, loaded, cfg, clamps, own, evaluator)
        key = _identity(g)
        if key in seen:
            continue
        seen.add(key)
        per_set[row["parts"]] = per_set.get(row["parts"], 0) + 1
        value = physics.rank_value(list(g["placements"].values()), rank, cfg)
        out.append((row, g, value))
        progress.report(log, f"cover: grasps ranked by {rank}", len(out), limit, "grasps")
        if len(out) >= limit or (rank == "targets" and value == 0.0 and share is None):
            break
        if rank == "targets" and value == 0.0:      # the set's best by q that meets them: none can beat it
            met.add(row["parts"])
    if len(out) < limit:          # fewer grasps than the limit: the pass is over
        progress.report(log, f"cover: grasps ranked by {rank}", limit, limit, "grasps")
    return out


def _candidates(con, common, parts, per_set):
    """The cover rows a rank evaluates, in order (``sql/cover/rank_candidates.sql``)."""
    sql.materialise(con, "cover/rank_candidates", {"common": common, "parts": parts, "per_set": per_set})
    return con.execute("select part, candidate, parts, worst_q from rank_candidates order by rank_order").fetchall()


def choose(con, chosen, loaded, cfg, clamps, own=(), log=lambda m: None):
    """Re-choose the cover of :func:`pipeline.design.cover.choose` by ``cover.rank``.

    Parameters
    ----------
    chosen : dict
        The cover by q (its number of grasps is kept).
    loaded : dict of name -> pipeline.mesh.parts.Part
    clamps : int

    Returns
    -------
    chosen : dict
        The cover, each grasp with ``rank_value``; ``rank`` says how it was chosen.
    evaluated : pyarrow.Table
        ``ranking.parquet``: every grasp evaluated, its parts and values.
    """
    rank, top = cfg["cover"]["rank"], config.rank_top(cfg)
    evaluator = physics.Evaluator(cfg, only=physics.RANK_NEEDS[rank])      # the values the rank compares, alone
    names = sorted(loaded)
    row = lambda r: {"parts": tuple(r[2]), "part": r[0], "candidate": r[1], "worst_q": r[3]}
    if chosen["common"]:
        rows = [row(r) for r in _candidates(con, True, len(names), top * len(names))]
        done = _evaluate(rows, con, loaded, cfg, clamps, own, evaluator, top, log=log)
        best = max(done, key=lambda d: (d[2], d[0]["worst_q"]))
        grasps = [dict(best[0], rank_value=best[2])]
    else:
        # every part set gets its share of the evaluations, its best grasps by q first
        n_sets = len(cover.part_sets(con))
        share = max(1, top // max(n_sets, 1))
        rows = [row(r) for r in _candidates(con, False, len(names), share * len(names))]
        done = _evaluate(rows, con, loaded, cfg, clamps, own, evaluator, top, share, log=log)
        best = {}
        for d in done:          # per part set: its grasp with the best value (ties: higher q)
            k = d[0]["parts"]
            if k not in best or (d[2], d[0]["worst_q"]) > (best[k][2], best[k][0]["worst_q"]):
                best[k] = d
        floor = min(d[2] for d in done) - 1.0
        sets = [dict(best[s["parts"]][0], rank_value=best[s["parts"]][2]) if s["parts"] in best
                else dict(s, rank_value=floor) for s in cover.part_sets(con)]
        grasps = cover.minimum_cover(sets, names, value="rank_value")
    out = dict(chosen, grasps=grasps, rank={"by": rank, "top": top, "evaluated": len(done),
                                      "met": sum(1 for d in done if d[2] == 0.0) if rank == "targets" else None})
    return out, _table(done, rank)


def empty():
    """``ranking.parquet`` when the cover ranks by q (no grasp evaluated)."""
    return _table([], "q")


def _table(done, rank):
    cols = {k: [] for k in ("part", "candidate", "parts", "worst_q", "rank_value", "worst_epsilon",
                            "largest_sag_mm", "least_safety_factor")}
    for row, g, value in done:
        pls = list(g["placements"].values())
        cols["part"].append(row["part"])
        cols["candidate"].append(int(row["candidate"]))
        cols["parts"].append(list(row["parts"]))
        cols["worst_q"].append(float(row["worst_q"]))
        cols["rank_value"].append(float(value))
        cols["worst_epsilon"].append(min(p["epsilon"] for p in pls) if "epsilon" in pls[0] else None)
        cols["largest_sag_mm"].append(max(math.inf if p["sag_mm"] is None else p["sag_mm"] for p in pls)
                                      if "sag_mm" in pls[0] else None)
        cols["least_safety_factor"].append(min(p["safety_factor"] for p in pls) if "safety_factor" in pls[0]
                                           else None)
    types = {"part": pa.string(), "candidate": pa.int64(), "parts": pa.list_(pa.string())}
    return pa.table({k: pa.array(v, types.get(k, pa.float64())) for k, v in cols.items()})

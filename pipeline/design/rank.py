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
so the best by q among them wins, and a shell solve per part costs seconds, so the rank
works in two passes per part set (:func:`_targets`):

1. the screen: the top grasps by q (the same ``cover.physics_top`` or share) get the
   physics that needs no solver, epsilon and the safety factor; a grasp below
   ``physics.min_safety_factor`` misses the targets whatever its sag, and gets no shell
   (a part set none of whose grasps passes gets one, of its best by safety factor, when
   the cover needs its value);
2. the shells, at most ``cover.targets_top`` per grasp of the cover, of grasps the screen
   kept. Within a part set: the best by q first (it settles the set when it meets them),
   then alternately the best by epsilon and the next by q not yet solved (a spread grasp
   sags least, while q prefers clustered contacts at n >= 4), never one below the best by
   q that met them; a set is settled when nothing is left that could beat what it has.
   Without a common grasp each solve goes to a set of the minimum cover that the sets'
   potentials give (an unsettled set may still meet the targets: 0, its best otherwise),
   until that cover's sets are all settled, so the solves go where the cover needs them.

Physics is computed on those few grasps, not on the millions of candidates, and only the
values the rank compares: ``ranking.parquet`` lists every grasp evaluated with them (the
other value columns null; with ``targets`` the screened grasps too, ``shell_order`` the
order of the shell solves, null for a grasp screened only).
"""
import math

import pyarrow as pa

from ..core import config, progress, sql
from . import cover, gripper, physics


def _grasp(row, tables, loaded, cfg, own, evaluator):
    """The design grasp of one cover row (a grasp and the parts it serves), with physics;
    ``tables`` are :func:`pipeline.design.gripper.lookups` of every row the rank may evaluate."""
    chosen = {"common": True, "grasps": [row], "uncovered": []}
    return gripper.build(chosen, *tables, loaded, cfg, own_windows=own, evaluator=evaluator)["grasps"][0]


def _identity(grasp):
    return frozenset((name, tuple(sorted(pl["faces"]))) for name, pl in grasp["placements"].items())


def _evaluate(rows, tables, loaded, cfg, own, evaluator, limit, share=None, log=lambda m: None):
    """Physics of the grasps of ``rows`` (cover rows, best first), each physical grasp once,
    at most ``limit`` in all and ``share`` per part set; returns (row, grasp document,
    rank value) triples."""
    rank = cfg["cover"]["rank"]
    seen, out, per_set = set(), [], {}
    for row in rows:
        if share is not None and per_set.get(row["parts"], 0) >= share:
            continue
        g = _grasp(row, tables, loaded, cfg, own, evaluator)
        key = _identity(g)
        if key in seen:
            continue
        seen.add(key)
        per_set[row["parts"]] = per_set.get(row["parts"], 0) + 1
        out.append((row, g, physics.rank_value(list(g["placements"].values()), rank, cfg)))
        progress.report(log, f"cover: grasps ranked by {rank}", len(out), limit, "grasps")
        if len(out) >= limit:
            break
    if len(out) < limit:          # fewer grasps than the limit: the pass is over
        progress.report(log, f"cover: grasps ranked by {rank}", limit, limit, "grasps")
    return out


def _safe(grasp, cfg):
    """Whether every placement's safety factor reaches ``physics.min_safety_factor``."""
    return _least_safety(grasp) >= float(cfg["physics"]["min_safety_factor"])


def _least_safety(grasp):
    return min(p["safety_factor"] for p in grasp["placements"].values())


def _least_epsilon(grasp):
    return min(-math.inf if p["epsilon"] is None else p["epsilon"] for p in grasp["placements"].values())


class _TargetSet:
    """One part set's grasps under ``cover.rank = targets``, best by q first (``rows``, at
    most ``limit`` screened): the screen, and which grasp gets the next shell solve
    (the module docstring says in which order). ``upcoming`` is that grasp's index in
    ``screened`` (None once the set is settled: nothing left that could beat what it has);
    :meth:`record` takes its solve."""

    def __init__(self, rows, limit, tables, loaded, cfg, own, screen):
        self.rows, self.limit, self.cfg = iter(rows), limit, cfg
        self.build = lambda row, evaluator: _grasp(row, tables, loaded, cfg, own, evaluator)
        self.screen = screen
        self.screened, self.seen, self.solved, self.met = [], set(), {}, None
        self.queues, self.turn, self._next, self.fallback = None, 0, False, False

    def _screen_one(self):
        for row in self.rows:
            g = self.build(row, self.screen)
            if _identity(g) not in self.seen:
                self.seen.add(_identity(g))
                self.screened.append((row, g))
                return True
        return False

    def screen_first(self):
        """Screen up to the best by q that passes the screen (the set's first solve)."""
        return self.upcoming

    @property
    def upcoming(self):
        if self._next is False:
            self._next = self._find()
        return self._next

    def _find(self):
        if not self.solved:        # the best by q the screen keeps: when it meets them, nothing beats it
            while len(self.screened) < self.limit and self._screen_one():
                if _safe(self.screened[-1][1], self.cfg):
                    return len(self.screened) - 1
            if not self.screened:
                return None
            # none passes the screen: one solve, of its best by safety factor, gives its value
            self.fallback = True
            return max(range(len(self.screened)), key=lambda i: (_least_safety(self.screened[i][1]), -i))
        if self.queues is None:
            if self.met is not None:
                return None
            while len(self.screened) < self.limit and self._screen_one():
                pass
            by_q = [i for i, (_, g) in enumerate(self.screened) if _safe(g, self.cfg) and i not in self.solved]
            self.queues = [sorted(by_q, key=lambda i: (-_least_epsilon(self.screened[i][1]), i)), by_q]
        open_ = lambda i: i not in self.solved and (self.met is None or i < self.met)
        self.queues = [[i for i in q if open_(i)] for q in self.queues]
        return self.queues[self.turn % 2][0] if self.queues[1] else None

    def record(self, i, grasp, value, order):
        self.solved[i] = (self.screened[i][0], grasp, value, order)
        if value == 0.0 and (self.met is None or i < self.met):
            self.met = i
        if self.queues is not None:
            self.turn += 1
        self._next = False

    def best(self):
        """(row, grasp, value) of the set's best solved grasp (ties: higher q); with none
        solved, its first screened, valued as a missing sag (what a cover of it is known to
        be worth); None when nothing is screened."""
        if self.solved:
            row, g, value, _ = max(self.solved.values(), key=lambda d: (d[2], d[0]["worst_q"]))
            return row, g, value
        if not self.screened:
            return None
        row, g = self.screened[0]          # unsolved: its sag unknown, it ranks as a missing one
        return row, g, -(physics.SHORTFALL_CAP - 1.0)

    def missed(self):
        """How many of the set's solves missed the targets."""
        return sum(1 for d in self.solved.values() if d[2] != 0.0)

    def potential(self):
        """The best value the set could still reach: 0 (met) while it is not settled."""
        if not self.screened:
            return 0.0
        if self.upcoming is None:
            return self.best()[2]
        if self.fallback and not self.solved:     # no grasp passes the screen: at best its safety factor's
            return max(v for _, _, v, _ in self.listed())
        return 0.0

    def listed(self):
        """Every grasp screened, in order of q: (row, grasp, value or None, shell order or None)."""
        out = []
        for i, (row, g) in enumerate(self.screened):
            if i in self.solved:
                out.append(self.solved[i])
            else:          # a grasp below the safety factor misses the targets whatever its sag
                sf = physics.safety_shortfall(list(g["placements"].values()), self.cfg)
                out.append((row, g, None if sf <= 1.0 else -(min(sf, physics.SHORTFALL_CAP) - 1.0), None))
        return out


TIE = 1e-6     # a potential's tie-break per solve that missed the targets (far below any shortfall's step)


def _targets(con, rows, chosen, tables, loaded, cfg, own, share, log=lambda m: None):
    """``cover.rank = targets``: each part set's rows screened (at most ``share``), then at
    most ``cover.targets_top`` shell solves per grasp of the cover. With a common grasp
    they go to its set until it is settled. Without, each round solves the sets of the
    minimum cover the sets' potentials give (an upper bound: an unsettled set may still
    meet the targets) that are not settled, until the minimum cover of the values known
    (a cover the run can take) is as good as that bound.

    Returns
    -------
    best : dict of part set -> (row, grasp document, rank value)
    listed : list of (row, grasp document, rank value or None, shell order or None)
    """
    screen = physics.Evaluator(cfg, only=("epsilon", "load"))
    solver = physics.Evaluator(cfg, only=physics.RANK_NEEDS["targets"])
    by_set = {}
    for r in rows:
        by_set.setdefault(r["parts"], []).append(r)
    sets = {k: _TargetSet(v, share, tables, loaded, cfg, own, screen) for k, v in by_set.items()}
    names = sorted(loaded)
    budget = int(cfg["cover"]["targets_top"]) * max(1, len(chosen["grasps"]))
    for t in sets.values():
        t.screen_first()
    part_sets = [] if chosen["common"] else cover.part_sets(con)
    done = 0
    while done < budget:
        if chosen["common"]:
            todo = [t for t in sets.values() if t.upcoming is not None]
        else:
            known = [s for s in part_sets if s["parts"] in sets and sets[s["parts"]].best() is not None]
            # the cover the potentials allow (an upper bound) against the one the values known give
            bound = cover.minimum_cover([dict(s, rank_value=sets[s["parts"]].potential()) for s in known], names,
                                        value="rank_value") or []
            lower = cover.minimum_cover([dict(s, rank_value=sets[s["parts"]].best()[2]) for s in known], names,
                                        value="rank_value") or []
            if bound and lower and min(c["rank_value"] for c in lower) >= min(c["rank_value"] for c in bound):
                # no cover can beat the one known: settle its sets (each its best by q that meets them)
                todo = [sets[c["parts"]] for c in lower if sets[c["parts"]].upcoming is not None]
            else:
                # the sets to solve: such a cover, where among equal potentials the sets solved least
                # in vain come first (so that the solves spread over the sets that could still meet them)
                upper = cover.minimum_cover([dict(s, rank_value=sets[s["parts"]].potential()
                                                  - TIE * sets[s["parts"]].missed()) for s in known], names,
                                            value="rank_value") or []
                todo = [sets[c["parts"]] for c in upper if sets[c["parts"]].upcoming is not None] or [
                    sets[c["parts"]] for c in bound if sets[c["parts"]].upcoming is not None]
        if not todo:
            break
        for t in todo[:budget - done]:
            i = t.upcoming
            g = t.build(t.screened[i][0], solver)
            t.record(i, g, physics.rank_value(list(g["placements"].values()), "targets", cfg), done)
            done += 1
            progress.report(log, "cover: grasps ranked by targets (shells)", done, budget, "grasps")
    progress.report(log, "cover: grasps ranked by targets (shells)", budget, budget, "grasps")
    best = {k: t.best() for k, t in sets.items() if t.best() is not None}
    return best, [d for t in sets.values() for d in t.listed()]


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
    names = sorted(loaded)
    row = lambda r: {"parts": tuple(r[2]), "part": r[0], "candidate": r[1], "worst_q": r[3]}
    n_sets = 1 if chosen["common"] else len(cover.part_sets(con))
    share = max(1, top // max(n_sets, 1))          # each part set's share of the evaluations
    rows = [row(r) for r in _candidates(con, chosen["common"], len(names), share * len(names))]
    tables = gripper.lookups(con, {"grasps": rows}, clamps)          # every row's, in two queries
    if rank == "targets":
        best, listed = _targets(con, rows, chosen, tables, loaded, cfg, own, share, log=log)
    else:
        evaluator = physics.Evaluator(cfg, only=physics.RANK_NEEDS[rank])      # the values the rank compares, alone
        done = _evaluate(rows, tables, loaded, cfg, own, evaluator, top, None if chosen["common"] else share,
                         log=log)
        listed = [(r, g, value, None) for r, g, value in done]
        best = {}
        for d in done:          # per part set: its grasp with the best value (ties: higher q)
            k = d[0]["parts"]
            if k not in best or (d[2], d[0]["worst_q"]) > (best[k][2], best[k][0]["worst_q"]):
                best[k] = d
    if chosen["common"]:
        row_, _, value = max(best.values(), key=lambda d: (d[2], d[0]["worst_q"]))
        grasps = [dict(row_, rank_value=value)]
    else:
        floor = min(d[2] for d in best.values()) - 1.0
        sets = [dict(best[s["parts"]][0], rank_value=best[s["parts"]][2]) if s["parts"] in best
                else dict(s, rank_value=floor) for s in cover.part_sets(con)]
        grasps = cover.minimum_cover(sets, names, value="rank_value")
    info = {"by": rank, "top": top, "evaluated": len(listed)}
    if rank == "targets":
        info.update(solved=sum(1 for d in listed if d[3] is not None),
                    met=sum(1 for d in listed if d[3] is not None and d[2] == 0.0))
    out = dict(chosen, grasps=grasps, rank=info)
    return out, _table(listed, rank)


def empty():
    """``ranking.parquet`` when the cover ranks by q (no grasp evaluated)."""
    return _table([], "q")


def _table(listed, rank):
    cols = {k: [] for k in ("part", "candidate", "parts", "worst_q", "rank_value", "worst_epsilon",
                            "largest_sag_mm", "least_safety_factor", "shell_order")}
    for row, g, value, order in listed:
        pls = list(g["placements"].values())
        cols["part"].append(row["part"])
        cols["candidate"].append(int(row["candidate"]))
        cols["parts"].append(list(row["parts"]))
        cols["worst_q"].append(float(row["worst_q"]))
        cols["rank_value"].append(None if value is None else float(value))
        cols["worst_epsilon"].append(min(p["epsilon"] for p in pls) if "epsilon" in pls[0] else None)
        cols["largest_sag_mm"].append(max(math.inf if p["sag_mm"] is None else p["sag_mm"] for p in pls)
                                      if "sag_mm" in pls[0] else None)
        cols["least_safety_factor"].append(min(p["safety_factor"] for p in pls) if "safety_factor" in pls[0]
                                           else None)
        cols["shell_order"].append(order)
    types = {"part": pa.string(), "candidate": pa.int64(), "parts": pa.list_(pa.string()), "shell_order": pa.int64()}
    return pa.table({k: pa.array(v, types.get(k, pa.float64())) for k, v in cols.items()})

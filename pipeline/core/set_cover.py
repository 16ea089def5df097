"""The exact minimum set cover, on HiGHS (``scipy.optimize.milp``): the fewest sets covering
every part, then among covers of that size the one whose worst set is best
(:func:`minimum_cover`; the cover stage, :mod:`pipeline.design.cover`), and what a search
that has not yet seen every set must still look at to know it has that cover
(:func:`still_needed`; the join's cover search, :mod:`pipeline.join.cover_search`).

A set is a frozenset (or tuple) of part names; its value (a worst-part q) is larger for a
better set, and a cover is worth its worst set's value.
"""
import math

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp


def _undominated(incidence, worst):
    """Mask of the sets no other set makes redundant: set ``j`` drops when another set
    serves every part it serves with a worst q at least as good (ties: the earlier one
    stays). Dropping them changes neither the fewest sets nor the best worst grasp."""
    n = len(worst)
    keep = np.ones(n, dtype=bool)
    inc = incidence.astype(bool)
    for lo in range(0, n, 512):
        rows = np.arange(lo, min(n, lo + 512))
        # covers[a, b]: set b serves every part of set rows[a]
        covers = ~(inc[:, rows, None] & ~inc[:, None, :]).any(axis=0)
        same = (inc[:, rows, None] == inc[:, None, :]).all(axis=0)
        better = worst[None, :] > worst[rows, None]
        equal = worst[None, :] == worst[rows, None]
        earlier = np.arange(n)[None, :] < rows[:, None]
        beats = covers & (better | (equal & (~same | earlier)))
        beats[np.arange(len(rows)), rows] = False
        keep[rows] = ~beats.any(axis=1)
    return keep


def _solve(incidence, worst, k=None):
    """One integer program on HiGHS. Without ``k``: the fewest sets covering every part.
    With ``k``: ``k`` sets covering every part whose worst grasp is best (maximise t with
    t <= worst_j + (1 - x_j) M for every chosen set j).

    Returns
    -------
    (s,) bool or None
    """
    s = incidence.shape[1]
    if not (incidence.sum(axis=1) > 0).all():
        return None
    big = float(worst.max() - worst.min()) + 1.0
    if k is None:
        c = np.ones(s)
        cons = [LinearConstraint(incidence, lb=1, ub=np.inf)]
        integrality, bounds = np.ones(s), Bounds(0, 1)
    else:
        c = np.zeros(s + 1)
        c[-1] = -1.0
        cover_rows = np.hstack([incidence, np.zeros((incidence.shape[0], 1))])
        count_row = np.hstack([np.ones(s), [0.0]])[None, :]
        # t + M x_j <= worst_j + M
        t_rows = np.hstack([big * np.eye(s), np.ones((s, 1))])
        cons = [LinearConstraint(cover_rows, lb=1, ub=np.inf),
                LinearConstraint(count_row, lb=k, ub=k),
                LinearConstraint(t_rows, lb=-np.inf, ub=worst + big)]
        integrality = np.r_[np.ones(s), 0]
        bounds = Bounds(np.r_[np.zeros(s), worst.min() - 1.0], np.r_[np.ones(s), worst.max() + 1.0])
    res = milp(c, integrality=integrality, bounds=bounds, constraints=cons, options={"mip_rel_gap": 0.0})
    if not res.success:
        return None
    return res.x[:s] > 0.5


def minimum_cover(sets, all_parts, value="worst_q"):
    """Exact minimum cover of ``all_parts`` by ``sets``; ties by the best worst grasp
    (each set's ``value``, larger is better: its worst-part q, or a physics rank's value).

    Lexicographic, as two integer programs on HiGHS (``scipy.optimize.milp``): the
    fewest sets ``k`` covering every part; then, among covers of ``k`` sets, one whose
    worst grasp (the lowest worst-part q of its sets) is highest. Sets that another set
    dominates (serves a superset of parts, worst q at least as good) are dropped first.

    Returns
    -------
    list of dict or None
        The chosen sets, or None when some part is served by no grasp.
    """
    index = {p: i for i, p in enumerate(sorted(all_parts))}
    incidence = np.zeros((len(index), len(sets)))
    for j, s in enumerate(sets):
        for p in s["parts"]:
            incidence[index[p], j] = 1.0
    if not (incidence.sum(axis=1) > 0).all():
        return None
    worst = np.array([s[value] for s in sets], dtype=np.float64)
    keep = np.flatnonzero(_undominated(incidence, worst))
    incidence, worst = incidence[:, keep], worst[keep]
    fewest = _solve(incidence, worst)
    k = int(fewest.sum())
    # no cover's worst grasp can beat the worst of the parts' best servers
    top = min(worst[incidence[i] > 0].max() for i in range(incidence.shape[0]))
    best = fewest
    if worst[fewest].min() < top:
        allowed = np.flatnonzero(worst >= top)
        at_top = _solve(incidence[:, allowed], worst[allowed])
        if at_top is not None and at_top.sum() == k:     # k sets at that bound: optimal
            best = np.zeros(len(worst), dtype=bool)
            best[allowed[at_top]] = True
        else:
            trial = _solve(incidence, worst, k)
            if trial is not None and worst[trial].min() > worst[fewest].min():
                best = trial
    while True:   # exact despite the solver's tolerances: no k-cover of strictly better sets
        better = np.flatnonzero(worst > worst[best].min())
        trial = _solve(incidence[:, better], worst[better]) if len(better) else None
        if trial is None or trial.sum() > k:     # _solve is None when they cannot cover
            break
        best = np.zeros(len(worst), dtype=bool)
        best[better[trial]] = True
    return [sets[j] for j in keep[best]]


def within(residual, elements, limit, cache=None):
    """Whether at most ``limit`` of ``elements`` (frozensets) together hold every part of
    ``residual`` (a frozenset); exact (an integer program where the quick bounds do not
    decide). ``cache`` (a dict) keeps answers between calls on the same elements."""
    if not residual:
        return True
    if limit <= 0:
        return False
    key = (residual, limit)
    if cache is not None and key in cache:
        return cache[key]
    cut = list({e & residual for e in elements} - {frozenset()})
    if not cut or frozenset().union(*cut) != residual:
        ok = False
    elif residual in cut:
        ok = True
    elif limit == 1 or math.ceil(len(residual) / max(len(e) for e in cut)) > limit:
        ok = False
    else:
        names = sorted(residual)
        incidence = np.array([[p in e for e in cut] for p in names], dtype=np.float64)
        fewest = _solve(incidence, np.zeros(len(cut)))
        ok = fewest is not None and int(fewest.sum()) <= limit
    if cache is not None:
        cache[key] = ok
    return ok


def incumbent(exact, all_parts):
    """The best cover of ``all_parts`` by the sets ``exact`` ((frozenset, value) pairs): its
    number of sets and its worst set's value; (inf, -inf) when they cannot cover."""
    best = {}
    for s, v in exact:
        best[s] = max(v, best.get(s, -math.inf))
    sets = [{"parts": tuple(sorted(s)), "worst_q": v} for s, v in best.items()]
    chosen = minimum_cover(sets, all_parts) if sets else None
    if chosen is None:
        return math.inf, -math.inf
    return len(chosen), min(s["worst_q"] for s in chosen)


def still_needed(exact, open_any, open_top, all_parts, k, t):
    """What a search that has seen the sets ``exact`` must still look at before the best
    cover of ``exact``, ``k`` sets worth ``t`` (:func:`incumbent`), is the best cover of all.

    Each set not yet seen is known only from above: a grasp not searched serves at most
    the parts it reaches (``open_any``: the distinct such sets), and at most those it
    reaches with a q of at least ``t`` when its own q is at least ``t`` (``open_top``),
    and it is worth at most its own q. A grasp can change the cover only if

    * (fewer sets) its ``open_any`` set D lies in no seen set and the parts outside D are
      held by at most ``k - 2`` seen or unseen sets; or
    * (a better worst set) its ``open_top`` set D and at most ``k - 1`` sets worth ``t``
      or more (seen, or unseen ``open_top`` sets) cover every part, and its q is above
      the value of every seen set that holds D (such a set serves all it could serve
      and is worth at least as much, so it can stand in for it).

    When nothing is needed, the best cover of ``exact`` has the fewest sets and the best
    worst set of any cover, and no grasp, searched or not, serves a set of it (or more)
    at a higher value: such a grasp would be worth more than ``t`` and pass the second
    test with the cover's other sets.

    Parameters
    ----------
    exact : list of (frozenset, float)
        The sets seen and their values.
    open_any, open_top : iterable of frozenset
    all_parts : iterable of str
    k, t : the incumbent

    Returns
    -------
    any_needed : set of frozenset
        The ``open_any`` sets whose grasps must be searched.
    top_needed : dict of frozenset -> float
        The ``open_top`` sets whose grasps must be searched where their q is above the
        value given.
    """
    universe = frozenset(all_parts)
    seen = {}
    for s, v in exact:
        seen[s] = max(v, seen.get(s, -math.inf))
    open_any, open_top = set(open_any), set(open_top)
    any_needed, top_needed = set(), {}
    if k == math.inf:               # no cover yet: every set that can help is needed
        return open_any, {}
    elements = list(seen) + list(open_any)
    cache = {}
    for d in open_any:
        if k >= 2 and not any(d <= s for s in seen) and within(universe - d, elements, k - 2, cache):
            any_needed.add(d)
    good = [s for s, v in seen.items() if v >= t] + list(open_top)
    cache = {}
    for d in open_top:
        if within(universe - d, good, k - 1, cache):
            top_needed[d] = max((v for s, v in seen.items() if d <= s), default=-math.inf)
    return any_needed, top_needed

"""Stage 6, cover: one grasp for all parts, or the fewest grasps that together serve all.

Reads the joined table (every candidate with the parts it serves and its worst-part q:
``sql/cover/``, a table per step).
A grasp common to all parts wins by the highest worst-part q. Otherwise the exact
minimum number of grasps covering every part is found by an integer program over the
distinct part sets (for each set, the grasp with the highest worst-part q stands for it;
HiGHS through ``scipy.optimize.milp``); among covers of that size the one whose worst
grasp is best wins (:func:`minimum_cover`).
"""
import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp

from ..core import sql


def served(con, searched, leader=None):
    """Table ``cover``: every candidate the cover may choose (table ``cover_candidates``: the
    grasps the join searched, ``searched`` ``all`` or ``contenders``; after a descent,
    :mod:`pipeline.join.descent`, the window's and its ``leader``'s), the parts it serves
    and its worst-part q. Reads views ``candidates`` and ``matches``."""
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

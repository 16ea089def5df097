"""The cover search (no grasp common to all parts): searching only the grasps that could
change the minimum cover gives the minimum cover of every grasp, against a search of all."""
import math

import numpy as np
import pytest

from pipeline.core import config, set_cover

from helpers import family, join_and_brute_force


def _instance(rng, n_parts, per_part):
    """Grasps with hidden part sets and values, and what a search knows of each before it
    searches it: the parts it reaches (a superset) with a q_max per part (no lower than
    the true match's q). Returns parts, grasps [(q, true set, true worst, reach dict)]."""
    parts = [f"p{i}" for i in range(n_parts)]
    grasps = []
    for own in parts:
        for q in np.sort(rng.uniform(0.5, 1.0, per_part).round(2))[::-1]:
            others = [p for p in parts if p != own]
            served = [p for p in others if rng.random() < 0.3]
            match_q = {p: round(float(rng.uniform(0.5, 1.0)), 2) for p in served}
            reach = {p: max(match_q.get(p, 0.5), round(float(rng.uniform(0.5, 1.0)), 2))
                     for p in others if p in served or rng.random() < 0.3}
            true = frozenset([own, *served])
            grasps.append((own, float(q), true, min([float(q), *match_q.values()]), reach))
    return parts, grasps


def _lazy(parts, grasps, batch=3):
    """The cover search's loop (pipeline.join.cover_search.run) on an instance, in Python:
    returns the incumbent at the end and how many grasps it searched."""
    searched = set()
    for own in parts:                      # the seeds: each part's best grasp
        searched.add(max((g for g in range(len(grasps)) if grasps[g][0] == own), key=lambda g: grasps[g][1]))
    while True:
        exact = [(grasps[g][2], grasps[g][3]) for g in searched]
        k, t = set_cover.incumbent(exact, parts)
        rest = [g for g in range(len(grasps)) if g not in searched]
        any_set = {g: frozenset([grasps[g][0], *grasps[g][4]]) for g in rest}
        top_set = {g: frozenset([grasps[g][0], *[p for p, m in grasps[g][4].items() if m >= t]])
                   for g in rest if grasps[g][1] >= t}
        any_needed, top_needed = set_cover.still_needed(exact, set(any_set.values()), set(top_set.values()),
                                                        parts, k, t)
        todo = [g for g in rest if any_set[g] in any_needed
                or (g in top_set and top_set[g] in top_needed and grasps[g][1] > top_needed[top_set[g]])]
        if not todo:
            return (k, t), len(searched), exact
        searched |= set(sorted(todo, key=lambda g: -grasps[g][1])[:batch])


@pytest.mark.parametrize("seed", range(40))
def test_the_cover_search_finds_the_cover_of_every_grasp(seed):
    rng = np.random.default_rng(seed)
    parts, grasps = _instance(rng, n_parts=int(rng.integers(3, 7)), per_part=int(rng.integers(3, 12)))
    everything = set_cover.incumbent([(g[2], g[3]) for g in grasps], parts)
    got, n, seen = _lazy(parts, grasps)
    assert got == everything
    assert n <= len(grasps)
    # each set of the cover it chooses is as good as any grasp makes it, and no grasp,
    # searched or not, serves a superset of its parts better
    best = {}
    for s, v in seen:
        best[s] = max(v, best.get(s, -math.inf))
    chosen = set_cover.minimum_cover([{"parts": tuple(sorted(s)), "worst_q": v} for s, v in best.items()], parts)
    for c in chosen:
        assert not any(g[2] >= frozenset(c["parts"]) and g[3] > c["worst_q"] for g in grasps), c


def test_the_cover_search_leaves_most_grasps_unsearched():
    """Many grasps, few of them reaching another part: most can be told apart from above."""
    rng = np.random.default_rng(1)
    parts, grasps = _instance(rng, n_parts=4, per_part=60)
    got, n, _ = _lazy(parts, grasps, batch=8)
    assert got == set_cover.incumbent([(g[2], g[3]) for g in grasps], parts)
    assert n < 0.6 * len(grasps)


def test_within_against_brute_force():
    import itertools

    rng = np.random.default_rng(4)
    for _ in range(200):
        parts = [f"p{i}" for i in range(int(rng.integers(1, 7)))]
        elements = [frozenset(p for p in parts if rng.random() < 0.35) for _ in range(int(rng.integers(0, 7)))]
        residual = frozenset(p for p in parts if rng.random() < 0.7)
        limit = int(rng.integers(0, 4))
        want = any(frozenset().union(*c) >= residual
                   for r in range(0, min(limit, len(elements)) + 1) for c in itertools.combinations(elements, r))
        assert set_cover.within(residual, elements, limit) == want, (residual, elements, limit)


def test_a_known_grasp_is_seen_with_its_whole_set_only():
    """After a descent (``matches.search_the_rest``) a grasp searched before is in ``searched``
    with no ``found`` rows: seen_sets must not take it for a grasp that serves its own part
    alone at its own q (that set would raise the incumbent's worst q and leave out a grasp
    the best cover needs); known_grasps gives it, whole."""
    import duckdb

    from pipeline.core import sql

    con = duckdb.connect()
    con.execute("create temp table refs as select * from (values ('a', 1, 0.9::double), ('b', 1, 0.8::double)) "
                "t(part, candidate, q)")
    con.execute("create temp table searched as select * from (values ('a', 1), ('b', 1)) t(part, candidate)")
    con.execute("create temp table found as select 'b' as part, 1::bigint as candidate, 'c' as match_part, "
                "7::bigint as member_order")
    con.execute("create temp table members as select 'c' as part, 7::bigint as member_order, 0.7::double as q")
    con.execute("create temp table known_grasps as select 'a' as part, 1::bigint as candidate, "
                "['a', 'b'] as parts, 0.3::double as worst_q")
    sql.materialise(con, "match/cover_search/seen_sets")
    assert con.execute("select part, candidate, parts, worst_q from seen_sets").fetchall() == [("b", 1, ["b", "c"], 0.7)]

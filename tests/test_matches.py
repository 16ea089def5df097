"""The DuckDB similarity join against a brute-force all-pairs check of the rule."""
import math

import numpy as np
import pytest

from pipeline.core import config
from pipeline.join import cover_search, matches

from helpers import best_common, family, join_and_brute_force, split_join


def _cfg(*overrides):
    return config.load(None, ["matches.distance_tolerance=0.05", "matches.friction=0.7", *overrides])


def _assert_equal(got, want):
    assert set(got) == set(want)
    for key, (cand, q) in want.items():
        assert got[key][0] == cand, key
        assert got[key][1] == pytest.approx(q)


@pytest.mark.parametrize("bins", [2, 4, 7])
def test_full_join_equals_brute_force(tmp_path, bins):
    rng = np.random.default_rng(7)
    got, want, con, stats, _ = join_and_brute_force(
        family(rng), rng, _cfg("matches.mode=full", f"matches.bins_per_range={bins}"), tmp_path, q_decimals=3)
    assert stats["searched"] == "all"
    assert len(want) > 200, "the family should produce many matches"
    _assert_equal(got, want)
    # the near-isosceles bases must have needed a non-canonical view somewhere
    assert con.execute("select count(*) from matches where match_view <> 0").fetchone()[0] > 0


def test_reference_groups_are_numbered_in_the_order_of_their_bins(tmp_path):
    """03_refs: the references of a part that reach the same bins share one group_id, and
    the ids are 1, 2, ... in the order of (part, from_0, to_0, from_1, to_1, from_2, to_2)."""
    rng = np.random.default_rng(7)
    *_, con, _, _ = join_and_brute_force(family(rng), rng, _cfg("matches.mode=full"), tmp_path, q_decimals=3)
    keys = ["part", "from_0", "to_0", "from_1", "to_1", "from_2", "to_2"]
    rows = con.execute(f"select {', '.join(keys)}, group_id from refs").fetchall()
    want = {k: i + 1 for i, k in enumerate(sorted({r[:-1] for r in rows}))}
    assert len(rows) > len(want) > 200, "some groups should hold several references"
    assert all(r[-1] == want[r[:-1]] for r in rows)


def test_full_join_on_a_flat_family(tmp_path):
    """Every axis is the sheet normal, so every axis test passes and each grasp's range
    holds many near-identical members: the case that made the old join explode."""
    rng = np.random.default_rng(11)
    got, want, _, _, _ = join_and_brute_force(
        family(rng, per_part=900, flat=True), rng, _cfg("matches.mode=full"), tmp_path, q_decimals=2)
    assert len(want) > 1000
    _assert_equal(got, want)


def test_full_join_with_the_cores_best_failing_the_axis_test(tmp_path):
    """A narrow friction cone: the core's best member often fails the axis test, so the
    search goes on in the second-level list, past it."""
    rng = np.random.default_rng(5)
    got, want, _, stats, _ = join_and_brute_force(
        family(rng), rng, config.load(None, ["matches.mode=full", "matches.friction=0.2"]), tmp_path, q_decimals=3)
    levels = stats["searches"][0]["levels"]
    assert len(levels) == 2 and levels[1]["matched"] > 0
    _assert_equal(got, want)


@pytest.mark.parametrize("flat", [False, True])
def test_bounded_mode_finds_the_same_best_common_grasp(tmp_path, flat):
    rng = np.random.default_rng(3)
    fam = family(rng, per_part=900, flat=flat)
    got, want, _, stats, qs = join_and_brute_force(fam, rng, _cfg(), tmp_path, q_decimals=2)
    assert stats["mode"] == "bounded" and stats["searched"] == "contenders"
    assert best_common(want, qs, list(fam)) is not None
    assert best_common(got, qs, list(fam)) == best_common(want, qs, list(fam))
    # what it did search it searched exactly, and it searched far less than everything
    assert all(want[k] == pytest.approx(v) for k, v in got.items())
    assert len(got) < len(want) / 4


def _cover_of(best, qs, grasps):
    """The minimum cover (its size, its worst grasp's q) of the grasps ``grasps`` from per
    (part, candidate, match_part) best matches ``(match_candidate, match_q)``."""
    from pipeline.core import set_cover

    sets = {g: ({g[0]}, qs[g]) for g in grasps}
    for (p, c, mp), (_, q) in best.items():
        if (p, c) in sets:
            sets[(p, c)][0].add(mp)
            sets[(p, c)] = (sets[(p, c)][0], min(sets[(p, c)][1], q))
    return set_cover.incumbent([(frozenset(s), v) for s, v in sets.values()], sorted({g[0] for g in qs}))


def test_bounded_mode_without_a_common_grasp_searches_what_the_cover_needs(tmp_path):
    rng = np.random.default_rng(2)
    fam = family(rng, n_parts=3, per_part=40)
    fam["p_far"] = (fam["p0"][0] * 7.0, fam["p0"][1])      # seven times larger: no match anywhere
    got, want, _, stats, qs = join_and_brute_force(fam, rng, _cfg(), tmp_path, q_decimals=3)
    assert best_common(want, qs, list(fam)) is None
    assert stats["searched"] == "cover"
    # what it searched it searched exactly; the cover of those (the grasps in matches and
    # each part's best grasp matching nowhere) is the cover of every grasp
    assert all(want[k] == pytest.approx(v) for k, v in got.items())
    chosen = {k[:2] for k in got} | {tuple(s) for s in stats["singletons"]}
    assert _cover_of(got, qs, chosen) == _cover_of(want, qs, qs)
    assert _cover_of(want, qs, qs)[0] == 2
    assert len(chosen) < len(qs) / 2


@pytest.mark.parametrize("first, far, partial", [(300, False, True), (64, False, False), (64, True, False)],
                         ids=["proven", "not proven", "no common"])
def test_bounded_mode_bounds_the_best_grasps_first(tmp_path, monkeypatch, first, far, partial):
    """The bounds of the ``first`` best grasps by q first: where they prove a common grasp
    no other grasp's own q can beat (the 300 best here), the others' bounds are never
    computed; where they do not (the 64 best, and a family with none common), every bound
    is. Either way the join finds what the brute force finds."""
    monkeypatch.setattr(matches, "FIRST_BOUNDS", first)
    asked, bounds = [], matches.Searches.bounds
    monkeypatch.setattr(matches.Searches, "bounds",
                        lambda self, q_lo=-math.inf, **kw: asked.append(q_lo) or bounds(self, q_lo, **kw))
    rng = np.random.default_rng(5)
    fam = family(rng, n_parts=3, per_part=300)
    if far:
        fam["p_far"] = (fam["p0"][0] * 7.0, fam["p0"][1])      # seven times larger: no match anywhere
    got, want, _, stats, qs = join_and_brute_force(fam, rng, _cfg(), tmp_path, q_decimals=3)
    assert all(want[k] == pytest.approx(v) for k, v in got.items())
    assert asked[0] == sorted(qs.values(), reverse=True)[first - 1]
    assert asked[1:] == ([] if partial else [-math.inf])
    parts = sorted(fam)
    if far:
        assert best_common(want, qs, parts) is None and stats["searched"] == "cover"
    else:
        assert best_common(got, qs, parts) == best_common(want, qs, parts) is not None


@pytest.mark.parametrize("mode", ["full", "bounded"])
def test_join_with_a_position_tolerance_equals_brute_force(tmp_path, mode):
    def run(folder, *more):
        folder.mkdir()
        rng = np.random.default_rng(11)
        return join_and_brute_force(family(rng, per_part=500), rng, _cfg(f"matches.mode={mode}", *more), folder,
                                    q_decimals=3)

    got, want, con, stats, qs = run(tmp_path / "on", "matches.position_tolerance_mm=6")
    _, loose, _, _, _ = run(tmp_path / "off", "matches.position_tolerance_mm=0")
    if mode == "full":
        _assert_equal(got, want)
        assert con.execute("select max(position_error_mm) from matches").fetchone()[0] <= 6
        assert 500 < len(want) < 0.8 * len(loose), "the tolerance should remove some matches, not all"
    else:
        parts = sorted({k[0] for k in qs})
        assert best_common(got, qs, parts) == best_common(want, qs, parts)


@pytest.mark.parametrize("flat,ranges", [(False, 3), (True, 8)])
def test_join_split_into_ranges_equals_the_whole_join(tmp_path, flat, ranges):
    """The join split as on a Ray cluster: each range of the references' first side bin
    (pipeline.join.split.JoinRange, here in this process) searches its own references against
    the members they can reach; the union of the ranges is the whole join, row for row."""
    from pipeline.core import store

    rng = np.random.default_rng(13)
    cfg = _cfg("matches.mode=full")
    got, want, con, _, _ = join_and_brute_force(family(rng, per_part=600, flat=flat), rng, cfg, tmp_path, q_decimals=2)
    _assert_equal(got, want)
    whole = con.execute("select * from matches").fetchall()
    bins, rows, searched, driver = split_join(store.glob(tmp_path / "features"), cfg, ranges, tmp_path)
    assert len(bins) == ranges
    assert all(a[2] < b[1] for a, b in zip(bins, bins[1:]))      # disjoint, in order
    assert searched == [b[3] for b in bins]
    assert sum(b[3] for b in bins) == driver.execute("select count(*) from range_refs").fetchall()[0][0]
    assert len(whole) > 1000 and sorted(rows) == sorted(whole)


def test_the_3_clamp_position_error_in_sql_equals_the_best_rigid_fit():
    """``tri_plane_e2`` (sql/match/00_macros.sql), the 3-clamp position test without a
    function call, against Kabsch on the contacts themselves: random triangles, noisy
    copies, mirrored copies (a turn in space maps a flat triangle onto its mirror image)."""
    import duckdb

    from pipeline.core import sql
    from pipeline.core.geometry import position_errors

    rng = np.random.default_rng(3)
    ref = rng.uniform(-300, 300, (3000, 3, 3))
    member = ref + rng.normal(0, rng.uniform(0.1, 30, (3000, 1, 1)), ref.shape)
    member[::3] = member[::3] * [1, 1, -1]            # mirrored
    member[1::3] = rng.uniform(-300, 300, (1000, 3, 3))     # unrelated triangles: large errors
    side = lambda p: np.stack([np.linalg.norm(p[:, 1] - p[:, 2], axis=1), np.linalg.norm(p[:, 0] - p[:, 2], axis=1),
                               np.linalg.norm(p[:, 0] - p[:, 1], axis=1)], axis=1)
    con = duckdb.connect()
    sql.script(con, "match/00_macros")
    got = np.array(con.execute(
        "select tri_plane_e2(a2, tri_x(a0, a1, a2), tri_y(a0, a1, a2), b2, tri_x(b0, b1, b2), tri_y(b0, b1, b2)) "
        "from (select unnest($1) as a0, unnest($2) as a1, "
        "unnest($3) as a2, unnest($4) as b0, unnest($5) as b1, unnest($6) as b2)",
        [*side(ref).T.tolist(), *side(member).T.tolist()]).fetchall())[:, 0]
    want = position_errors(ref, member).max(axis=1)
    assert np.sqrt(np.maximum(got, 0)) == pytest.approx(want, rel=1e-6, abs=1e-6)


def test_lists_counted_past_4x_the_memory_budget_stop_the_join_before_it_builds_them(tmp_path):
    """The lists' size before step 11 builds them: at a budget 8x below the largest list
    (times the bytes of a row) the join stops with the count in its message; at a budget
    the lists are within 4x of, it runs to the brute force's matches."""
    from pipeline.core.errors import MemoryLimitError

    fam = family(np.random.default_rng(3))
    for sub in "abc":
        (tmp_path / sub).mkdir()
    _, _, _, stats, _ = join_and_brute_force(fam, np.random.default_rng(4), _cfg("matches.mode=full"),
                                             tmp_path / "a", 3)
    lists = matches.list_sizes(stats)
    assert lists and all(x["estimate"] > 0 for x in lists if x["members"])
    largest = max(x["members"] for x in lists)
    gib = largest * matches.list_row_bytes(3) / 2**30
    with pytest.raises(MemoryLimitError, match="counted before the join builds them") as e:
        join_and_brute_force(fam, np.random.default_rng(4), _cfg("matches.mode=full", f"matches.memory_gib={gib / 8}"), tmp_path / "b", 3)
    assert f"matches.memory_gib = {gib / 8:g} GiB" in str(e.value) and " members (" in str(e.value)
    got, want, _, _, _ = join_and_brute_force(fam, np.random.default_rng(4), _cfg("matches.mode=full", f"matches.memory_gib={gib / 2}"),
                                              tmp_path / "c", 3)
    _assert_equal(got, want)


@pytest.mark.parametrize("far", [False, True], ids=["common", "none common"])
def test_bounds_of_the_grasps_that_reach_every_part_give_the_same_worst_table(tmp_path, far):
    """Step 7 for only the grasps whose group reaches every other part (``every_grasp =
    False``) gives step 8 the same ``worst`` rows as every grasp's bounds; and the reach
    sets the cover search reads (one bitstring per grasp, ``reach_sets``, and ``group_tops``)
    hold every grasp's bounds: its own part and the parts of its rows, each at its q_max."""
    rng = np.random.default_rng(5)
    fam = family(rng, n_parts=3, per_part=300)
    if far:
        fam["p_far"] = (fam["p0"][0] * 7.0, fam["p0"][1])
    _, _, con, _, _ = join_and_brute_force(fam, rng, _cfg(), tmp_path, q_decimals=3)
    searches = matches.Searches(con, matches.params(_cfg()), lambda m: None, len(fam))
    rows = "select * from {} order by all"
    n_all = searches.bounds()
    every = con.execute("select part, candidate, match_part, q_max from bounds").fetchall()
    worst = con.execute(rows.format("worst")).fetchall()
    assert searches.bounds(every_grasp=False) == n_all
    assert con.execute(rows.format("worst")).fetchall() == worst
    some = con.execute("select count(*) from bounds").fetchone()[0]
    assert some < len(every) if far else some <= len(every)
    parts = sorted(fam)
    searches.reach_sets(parts)
    want = {(p, c): {p} for p, c in con.execute("select part, candidate from refs").fetchall()}
    for p, c, m, _ in every:
        want[(p, c)].add(m)
    got = {(p, c): cover_search.decode(b, parts)
           for p, c, b in con.execute("select part, candidate, parts::varchar from reach_sets").fetchall()}
    assert got == want and any(len(v) > 1 for v in got.values())
    tops = dict(((p, c, parts[b]), q) for p, c, b, q in con.execute(
        "select s.part, s.candidate, t.bit, t.q_max from reach_sets as s join group_tops as t "
        "on t.range_id = s.range_id and t.group_id = s.group_id").fetchall())
    assert all(tops[(p, c, m)] == q for p, c, m, q in every)

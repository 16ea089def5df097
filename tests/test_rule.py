"""The similarity rule's numbers have one definition per language: the side bins of
pipeline.core.rule equal the SQL macros bin_of, bin_from and bin_to, and the cell
kernel's squared-side bin; the cone is atan(mu)."""
import math

import numpy as np
import pyarrow as pa

from pipeline.core import config, rule, sql
from pipeline.search import cells


def test_side_bins_equal_the_sql_macros():
    rng = np.random.default_rng(1)
    sides = np.concatenate([rng.uniform(1, 2000, 5000), np.exp(np.arange(-3, 40) * 0.0125)])
    cfg = config.load(None)
    tol, u = rule.tolerance(cfg), rule.bin_width(cfg)
    con = sql.connect()
    sql.script(con, "match/00_macros")
    con.register("lengths", {"side": sides})
    got = con.execute("select bin_of(side, $u), bin_from(side, $tol, $u), bin_to(side, $tol, $u) from lengths",
                      {"u": u, "tol": tol}).fetchall()
    first, last = rule.bin_range(sides, tol, u)
    want = list(zip(rule.side_bin(sides, u).tolist(), first.tolist(), last.tolist()))
    assert [tuple(r) for r in got] == want


def test_the_cell_kernel_bins_squared_sides_as_side_bin():
    rng = np.random.default_rng(2)
    u = rule.bin_width(config.load(None))
    for _ in range(2000):
        s = np.sort(rng.uniform(5, 1500, 3))
        b = rule.side_bin(s, u).astype(np.int64)
        keys = np.array([cells.cell_key(b[0], b[1], b[2])], dtype=np.int64)
        table, origin = cells.cell_table(keys)
        a2, b2, c2 = (s ** 2)[rng.permutation(3)]
        assert cells.cell_of(a2, b2, c2, u, table, origin) == 0, s


def test_the_cone_is_atan_mu():
    cfg = config.load(None, ["matches.friction=0.7"])
    assert rule.cone_deg(cfg) == math.degrees(math.atan(0.7))
    assert abs(rule.cos_cone(cfg) - 1 / math.sqrt(1 + 0.7 ** 2)) < 1e-15
    assert abs(rule.cone_deg(cfg) - 34.992) < 1e-3


def test_a_match_range_spans_bins_per_range_bins():
    cfg = config.load(None, ["matches.bins_per_range=4"])
    u = rule.bin_width(cfg)
    assert abs(math.log(rule.view_ratio(rule.tolerance(cfg))) - 4 * u) < 1e-15


def test_further_near_holds_wherever_further_match_holds():
    """The hits' cheap filter (the first three further distances, scalars) never drops a
    pair the exact test passes: on random 4- and 5-clamp distance lists, many within
    tolerance and some on its edge, further_match implies further_near."""
    rng = np.random.default_rng(3)
    tol = rule.tolerance(config.load(None))
    rows = {"r": [], "m": []}
    for size in (3, 7):
        ref = rng.uniform(50, 900, (4000, size))
        scale = rng.choice([1 - tol, 1 + tol, 1.0], (4000, size)) * rng.uniform(1 - 1.2 * tol, 1 + 1.2 * tol, (4000, size))
        rows["r"] += ref.tolist()
        rows["m"] += (ref * np.where(rng.random((4000, size)) < 0.5, scale, 1.0)).tolist()
    con = sql.connect()
    sql.script(con, "match/00_macros")
    con.register("pairs", pa.table({k: pa.array(v, pa.list_(pa.float64())) for k, v in rows.items()}))
    got = con.execute(
        "select further_match(r, list_transform(r, lambda d: 1), list_transform(r, lambda d: 0.0),"
        " list_transform(r, lambda d: 0.0), m, list_transform(m, lambda d: 1), list_transform(m, lambda d: 0.0),"
        " list_transform(m, lambda d: 0.0), $tol, 0.5),"
        " further_near(r[1], r[2], r[3], m[1], m[2], m[3], $tol) from pairs", {"tol": tol}).fetchall()
    exact = np.array([g[0] for g in got])
    near = np.array([g[1] for g in got])
    assert exact.sum() > 1000 and (~near).sum() > 1000   # both outcomes are exercised
    assert not (exact & ~near).any()
    assert con.execute("select further_near(null, null, null, 1.0, 2.0, 3.0, 0.05)").fetchall()[0][0]

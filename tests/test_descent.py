"""The descent below the window (pipeline.join.descent): the paper's window starves the small
part of a mixed family; the descent finds the planted grasp, ends at its floor or budget
when there is none, and does not depend on how its levels split."""
import itertools
import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh

from pipeline import open_run, run
from pipeline.core import config, generations, sql, store
from pipeline.join import matches
from pipeline.mesh import examples
from pipeline.search import cells, triples

ROOT = run.Path(__file__).resolve().parent.parent
# the figures are test_report's, the shell's sag test_shell's and test_physics' (nothing
# here reads a sag: the plate keeps the design stage short)
BASE = ["quality.beta=20000", "report.figures=false", "physics.sag_model=plate"]


def _run(folder, out, overrides=(), log=lambda m: None):
    cfg = config.load(ROOT / "configs" / "default.toml", BASE + list(overrides))
    return run.run(folder, out, cfg, log=log)


@pytest.fixture(scope="module")
def flange_family(tmp_path_factory):
    folder = tmp_path_factory.mktemp("flange")
    examples.write_flange_family(folder)
    return folder


@pytest.fixture(scope="module")
def descended(flange_family, tmp_path_factory):
    out = tmp_path_factory.mktemp("descended") / "r"
    lines = []      # what a user reads in the log
    return out, _run(flange_family, out, log=lines.append), lines


def test_the_paper_window_has_no_common_grasp(flange_family, tmp_path):
    result = _run(flange_family, tmp_path / "r", ["descent.enabled=false"])
    assert not result["common"] and result["grasps"] >= 2
    # the small part keeps a handful of candidates, all with a clamp on the flange
    assert result["candidates"]["small_flange"] < 10
    assert result["descent"] == {"enabled": False, "ran": False}
    assert pq.read_table(tmp_path / "r" / "descent.parquet").num_rows == 0


def test_a_descent_level_reports_the_parts_it_has_searched(descended):
    _, _, lines = descended
    # the leader's two other parts, one after another, then the level's line
    said = [m for m in lines if m.startswith("matches: descent level 1")]
    assert said[-2].startswith("matches: descent level 1: compatible grasps: parts 2/2"), said
    assert said[-1].startswith("matches: descent level 1: small_flange Q"), said


def test_the_descent_finds_the_planted_grasp(descended):
    out, result, _ = descended
    assert result["common"] and result["grasps"] == 1 and result["verified_placements"] == 3
    d = result["descent"]
    assert d["ran"] and d["leader"] == "small_flange" and d["stopped"] == "common"
    assert d["lowest_q"] < result["window"]["q_min"]
    g = json.loads((out / "design.json").read_text())["grasps"][0]
    small = g["placements"]["small_flange"]
    pts = np.array(small["points"])
    # on the small part the clamps sit in the three shared flat corners, not on the flange
    c = examples.CORNER
    corners = [(0, 0), (examples.SMALL_W, 0), (0, examples.SMALL_H)]
    for x, y in corners:
        assert (np.abs(pts[:, :2] - [x, y]).max(axis=1) < c).any(), f"no clamp in the corner at {(x, y)}"
    assert np.allclose(pts[:, 2], 0.0)
    assert small["window_source"] == "descent" and small["level"] >= 1
    assert all(max(pl["axis_angle_deg"]) <= 35.0 for pl in g["placements"].values())


def test_the_descent_is_recorded(descended):
    out, result, _ = descended
    table = pq.read_table(out / "descent.parquet").to_pydict()
    levels = result["descent"]["levels"]
    assert sorted(set(table["level"])) == [lvl["level"] for lvl in levels]
    assert set(table["part"]) == set(result["parts"])
    # each level's candidates are in the candidates table, under their level
    got = open_run(out).candidates.select("part", "level").collect().to_dict(as_series=False)
    for lvl in levels:
        for part, n in lvl["candidates"].items():
            assert sum(1 for p, l in zip(got["part"], got["level"]) if p == part and l == lvl["level"]) == n
    assert result["candidates"]["small_flange"] > 1000
    report = (out / "report.html").read_text()
    assert "Search below the window" in report and "small_flange" in report


SPLIT = ["descent.beta=40000", "matches.mode=full"]


@pytest.fixture(scope="module")
def split_run(flange_family, tmp_path_factory):
    """The flange family descended in small levels (several of them), every grasp searched."""
    out = tmp_path_factory.mktemp("split") / "split"
    return out, _run(flange_family, out, SPLIT)


def test_levels_split_or_whole_give_the_same_design(flange_family, split_run, tmp_path):
    """Small levels (several) and one level over the same Q range of the leader: the same
    candidates, so the same best common grasp."""
    shutil.copytree(split_run[0], tmp_path / "split")
    split = split_run[1]
    assert len(split["descent"]["levels"]) >= 3
    floor = float(np.nextafter(split["descent"]["lowest_q"] / split["window"]["q_max"], 0.0))
    whole = ["descent.beta=2000000", f"descent.q_floor={floor!r}"]
    one = _run(flange_family, tmp_path / "one", whole + ["matches.mode=full"])
    assert len(one["descent"]["levels"]) == 1
    assert one["descent"]["lowest_q"] == split["descent"]["lowest_q"]
    assert one["candidates"] == split["candidates"]
    assert split["grasps_common_to_all"] == one["grasps_common_to_all"] > 0
    # and the join's bounded mode (the threshold algorithm) gives the same best grasp
    _run(flange_family, tmp_path / "bounded", whole)
    worst = [json.loads((tmp_path / r / "design.json").read_text())["grasps"][0]["worst_q"]
             for r in ("split", "one", "bounded")]
    assert worst[0] == worst[1] == worst[2]


def _corner(path, side=100.0, pitch=20.0):
    """Three mutually perpendicular square plates meeting at a corner: every grasp spread
    over two or three of them has clamp axes 90 degrees apart."""
    n = int(side / pitch)
    g = np.arange(n + 1) * pitch
    a, b = (x.ravel() for x in np.meshgrid(g, g, indexing="ij"))
    zero = np.zeros_like(a)
    meshes = []
    for v in (np.column_stack([a, b, zero]), np.column_stack([zero, a, b]), np.column_stack([b, zero, a])):
        i, j = (x.ravel() for x in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))
        meshes.append(trimesh.Trimesh(v, examples.cell_faces(i, j, n + 1), process=False))
    mesh = trimesh.util.concatenate(meshes)
    mesh.merge_vertices()
    mesh.export(path)


def test_a_leaders_earlier_grasps_cannot_match_a_later_levels_candidates(split_run):
    """Why a level joins only its own grasps: the leader's grasps of levels 1..k-1 joined
    against every part's level-k candidates find nothing, because those lie in cells first
    reached at level k and an earlier grasp's matches lie in the cells it reached."""
    out, result = split_run
    levels, leader = len(result["descent"]["levels"]), result["descent"]["leader"]
    cfg = config.load(ROOT / "configs" / "default.toml", BASE + SPLIT)
    con = sql.connect()
    sql.view_features(con, store.stage_files(out, "features"))
    joined = 0
    for k in range(2, levels + 1):
        matches.join_levels(con, cfg, leader, refs=(1, k - 1), members=(k, k), mode="full", log=lambda m: None)
        assert con.execute("select count(*) from matches").fetchall()[0][0] == 0, f"level {k}"
        joined += con.execute("select count(*) from refs").fetchall()[0][0]
        matches.drop_work_tables(con)
        con.execute("drop table matches").fetchall()
    assert joined > 0           # the earlier levels had grasps to join


def _unrelated(folder):
    folder.mkdir()
    _corner(folder / "corner.stl")
    v, f = examples.plate(examples.SHAPES["plate_hole"])
    trimesh.Trimesh(v, f, process=False).export(folder / "plate.stl")
    return folder


def _floor_run(folder, out, *sets):
    # one face of the corner holds grasps of up to 4/6 of its best: above 0.75 of Q_max
    # every grasp spans two or three faces, which no flat plate matches
    return subprocess.run([sys.executable, "-m", "pipeline", "run", str(folder), "--out", str(out),
                           "--set", "descent.q_floor=0.75", "--set", "candidates.min_clamp_spacing=20",
                           "--set", "report.figures=false", "--set", "physics.sag_model=plate",
                           *[a for kv in sets for a in ("--set", kv)]],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_no_common_grasp_ends_at_the_floor_with_exit_3(tmp_path):
    folder = _unrelated(tmp_path / "unrelated")
    proc = _floor_run(folder, tmp_path / "r")
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert "none common down to the floor" in proc.stdout
    assert "no grasp common to all parts down to Q =" in proc.stderr and "(the floor," in proc.stderr
    result = json.loads((tmp_path / "r" / "run.json").read_text())
    assert result["descent"]["stopped"] == "floor" and result["descent"]["leader"] == "corner"
    assert result["descent"]["lowest_q"] >= 0.75 * result["window"]["q_max"]
    # none common below the window either: the cover search chose the window's grasps the
    # minimum cover could need, knowing those searched before and the leader's, so the
    # cover chose from fewer than every window grasp and the leader's, and it is the
    # cover of a search of every grasp (matches.mode = full)
    d = result["descent"]
    assert result["matches_searched"] == "cover"
    below = {p: sum(lvl["candidates"][p] for lvl in d["levels"]) for p in result["candidates"]}
    every = sum(result["candidates"].values()) - sum(below.values()) + below[d["leader"]]
    assert pq.read_table(tmp_path / "r" / "cover.parquet").num_rows < every
    full = _floor_run(folder, tmp_path / "full", "matches.mode=full")
    assert full.returncode == 3, full.stderr[-2000:]
    designs = [json.loads((tmp_path / r / "design.json").read_text()) for r in ("r", "full")]
    assert [len(doc["grasps"]) for doc in designs] == [len(designs[1]["grasps"])] * 2
    assert min(g["worst_q"] for g in designs[0]["grasps"]) == min(g["worst_q"] for g in designs[1]["grasps"])


def test_a_spent_time_budget_says_so(flange_family, tmp_path):
    result = _run(flange_family, tmp_path / "r", ["descent.seconds=0"])
    assert result["descent"]["stopped"] == "time budget" and not result["common"]
    assert any("descent.seconds = 0" in w and "raise it to look further" in w for w in result["warnings"])


# --- the compatible pass -------------------------------------------------------------

def _brute_best(points, normals, keys, u, v_hi, per_slot, spacing, height):
    """Every valid triple with measure <= v_hi whose sorted sides fall in a cell of keys,
    the per_slot highest per cell and polar class, straight from numpy (all triples at once)."""
    ijk = np.array(list(itertools.combinations(range(len(points)), 3)), dtype=np.int64)
    v = triples.sample_pass(points, ijk, spacing, height, 1)
    ijk, v = ijk[(v >= 0) & (v <= v_hi)], v[(v >= 0) & (v <= v_hi)]
    p = points[ijk]                                                        # (m, 3, 3)
    s = np.sort(np.stack([np.linalg.norm(p[:, 1] - p[:, 2], axis=1), np.linalg.norm(p[:, 0] - p[:, 2], axis=1),
                          np.linalg.norm(p[:, 0] - p[:, 1], axis=1)], axis=1), axis=1)
    b = np.floor(np.log(s) / u).astype(np.int64)
    key = cells.cell_key(b[:, 0], b[:, 1], b[:, 2])
    at = np.minimum(np.searchsorted(keys, key), len(keys) - 1)
    inside = keys[at] == key
    e = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    cosine = np.abs(np.einsum("mkc,mc->mk", normals[ijk], e))
    polar = np.degrees(np.arccos(np.minimum(cosine, 1.0)))
    cls = np.sort(np.minimum((polar // cells.POLAR_BIN).astype(int), 2), axis=1)
    code = cells.POLAR_CODE[cls[:, 0] * 9 + cls[:, 1] * 3 + cls[:, 2]]
    slots = {}
    for a, c, x in zip(at[inside].tolist(), code[inside].tolist(), v[inside].tolist()):
        slots.setdefault((a, c), []).append(x)
    return {s: sorted(x, reverse=True)[:per_slot] for s, x in slots.items()}, int(inside.sum())


def test_compatible_best_equals_brute_force():
    rng = np.random.default_rng(3)
    points = rng.uniform(0, 200, size=(60, 3))
    points = points[np.argsort(points[:, 0])]
    normals = rng.normal(size=(60, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    u = math.log(1.05 / 0.95) / 4
    leader = points[np.stack([rng.choice(60, size=3, replace=False) for _ in range(30)])]
    sides = np.sort(np.stack([np.linalg.norm(leader[:, 1] - leader[:, 2], axis=1),
                              np.linalg.norm(leader[:, 0] - leader[:, 2], axis=1),
                              np.linalg.norm(leader[:, 0] - leader[:, 1], axis=1)], axis=1), axis=1)
    keys = cells.reached(sides, 0.05, u)
    lo, hi = cells.side_range(keys, u)
    for per_slot in (1, 3):
        values, kept, found = cells.compatible_best(points, normals, 5.0, 0.05, 1, 1e9, lo, hi, u,
                                                    *cells.cell_table(keys), cells.POLAR_CODE, per_slot, 4,
                                                    *cells.pair_ranges(keys, u))
        got = {}
        v = values.transpose(1, 0, 2).reshape(values.shape[1], -1)
        for slot in range(v.shape[0]):
            best = sorted(v[slot][np.isfinite(v[slot])], reverse=True)[:per_slot]
            if best:
                got[(slot // cells.POLAR_CODES, slot % cells.POLAR_CODES)] = best
        want, in_cells = _brute_best(points, normals, keys, u, 1e9, per_slot, 5.0, 0.05)
        assert got.keys() == want.keys()
        for s in want:
            assert np.allclose(got[s], want[s], rtol=1e-12)
        # every triple in a cell was seen: the pairs' side ranges pruned none of them
        assert found.sum() == in_cells


def test_the_side_ranges_hold_every_cell_with_its_sides():
    """pair_ranges: for a side of a cell, the cell's other two sides lie in the range of
    that side's bin; for two sides, the third lies in the range of their two bins (so the
    compatible pass prunes no triple of a cell)."""
    rng = np.random.default_rng(11)
    u = math.log(1.05 / 0.95) / 4
    keys = cells.reached(np.sort(rng.uniform(20, 600, size=(200, 3)), axis=1), 0.05, u)
    first, lo1, hi1, lo2, hi2 = cells.pair_ranges(keys, u)
    assert lo2.shape == (len(lo1), len(lo1))
    bins = cells.cell_bins(keys)
    for _ in range(3000):
        b = bins[rng.integers(len(bins))]
        s2 = np.exp(2 * (b + rng.uniform(0.001, 0.999, 3)) * u)      # squared sides inside the cell's bins
        t = [int(cells.side_bin2(x, u)) - first for x in s2]
        assert [x + first for x in t] == b.tolist()
        for a in range(3):
            assert all(lo1[t[a]] <= s2[o] <= hi1[t[a]] for o in range(3) if o != a)
            for o in range(3):
                if o != a:
                    third = 3 - a - o
                    assert lo2[t[a], t[o]] <= s2[third] <= hi2[t[a], t[o]]
    # two bins no cell holds together have an empty range
    empty = [(x, y) for x in range(len(lo1)) for y in range(len(lo1)) if lo2[x, y] > hi2[x, y]]
    assert empty
    for x, y in empty[:: max(1, len(empty) // 300)]:
        both = [(bins[:, p] == x + first) & (bins[:, q] == y + first) for p in range(3) for q in range(3) if p != q]
        assert not np.logical_or.reduce(both).any(), (x, y)


def test_a_match_lies_in_the_cells_of_its_reference():
    """Whatever the labelling, a grasp whose sides are within tol of a reference's has its
    sorted sides in a cell the reference's match range reaches (so the descent loses no
    match to the cells)."""
    rng = np.random.default_rng(5)
    tol, u = 0.05, math.log(1.05 / 0.95) / 4
    for _ in range(2000):
        ref = np.sort(rng.uniform(20, 500, 3))
        other = ref * (1 + rng.uniform(-tol, tol, 3) * (1 - 1e-12))
        other = other[rng.permutation(3)]      # any labelling
        keys = cells.reached(ref[None, :], tol, u)
        s = np.sort(other)
        b = np.floor(np.log(s) / u).astype(np.int64)
        assert cells.cell_key(b[0], b[1], b[2]) in set(keys.tolist())


def test_a_descent_killed_mid_level_is_picked_up(descended, flange_family, tmp_path):
    """A run killed after a descent level wrote its candidates reruns the matches stage
    without the stale level files and ends with the same design."""
    _, want, _ = descended
    out = tmp_path / "r"
    env = {**__import__("os").environ, "SMCOG_DIE_AT": "matches:descent level 1"}
    args = [sys.executable, "-m", "pipeline", "run", str(flange_family), "--out", str(out), "--quiet",
            "--config", str(ROOT / "configs" / "default.toml")] + [a for b in BASE for a in ("--set", b)]
    killed = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert killed.returncode == -9
    # the killed run's level files are in the generation it was building
    assert list(generations.building(out).glob("descent/candidates/*/level-1.parquet"))
    again = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    got = json.loads((out / "run.json").read_text())
    assert got["candidates"] == want["candidates"] and got["descent"]["levels"][0]["candidates"] == \
        want["descent"]["levels"][0]["candidates"]
    a = json.loads((out / "design.json").read_text())["grasps"]
    b = json.loads((descended[0] / "design.json").read_text())["grasps"]
    assert a == b

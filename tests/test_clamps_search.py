"""The number of clamps chosen by physics (candidates.clamps = auto): the targets, the
targets rank against a brute force over the grasps it compared, the search's stop at the
first n that meets them, the exit line when none does, and a stopped n resumed."""
import copy
import json
import math
import shutil

import pyarrow.parquet as pq
import pytest

from pipeline import cli, clamps_search, run
from pipeline.core import config, generations
from pipeline.core.errors import InputError
from pipeline.design import physics

# the plate keeps these runs fast (the shell's sag is test_shell's); the top 12 grasps by q
# of the example family differ in their sag, and all 12 are screened and solved
BASE = ["quality.beta=5000", "report.figures=false", "physics.sag_model=plate", "cover.physics_top=12",
        "cover.targets_top=12"]


def _placement(sag, sf, reason=None):
    return {"sag_mm": sag, "safety_factor": sf, "sag_reason": reason}


def _cfg(max_sag=10.0, min_sf=2.0):
    return config.load(None, [f"physics.max_sag_mm={max_sag}", f"physics.min_safety_factor={min_sf}"])


def test_targets_met_when_every_placement_is_within_both():
    t = physics.targets({"a": _placement(9.9, 2.5), "b": _placement(4.0, 2.0)}, _cfg())
    assert t["met"] and t["reason"] is None
    assert t["shortfall"] == pytest.approx(max(9.9 / 10, 4 / 10, 2 / 2.5, 2 / 2.0))
    assert (t["sag_part"], t["safety_part"]) == ("a", "b")


def test_targets_name_the_part_the_value_and_the_key():
    t = physics.targets({"door_1": _placement(3.0, 8.0), "door_2": _placement(22.9, 1.5)}, _cfg())
    assert not t["met"] and t["shortfall"] == pytest.approx(2.29)
    assert "door_2 sags 22.9 mm, more than physics.max_sag_mm = 10" in t["reason"]
    assert "door_2's safety factor is 1.5, less than physics.min_safety_factor = 2" in t["reason"]


def test_a_missing_sag_or_an_unheld_part_never_meets_the_targets():
    t = physics.targets({"p": _placement(None, 5.0, "the solver timed out")}, _cfg())
    assert not t["met"] and math.isinf(t["shortfall"]) and "the solver timed out" in t["reason"]
    t = physics.targets({"p": _placement(1.0, 0.0)}, _cfg())
    assert not t["met"] and math.isinf(t["shortfall"])
    # it ranks below every finite shortfall, at a value the cover's integer program can compare
    assert physics.rank_value([_placement(1.0, 0.0)], "targets", _cfg()) == -(physics.SHORTFALL_CAP - 1)


@pytest.fixture(scope="module")
def compared(example_family, tmp_path_factory):
    """The top 12 grasps by q of the example family with every value the targets rank
    compares: a target none meets, so that every grasp is screened and solved (the
    ranking's rows, in order of q)."""
    out = tmp_path_factory.mktemp("compared") / "r"
    run.run(example_family, out, config.load(None, BASE + ["cover.rank=targets", "physics.max_sag_mm=0.001"]),
            log=lambda m: None)
    rows = pq.read_table(out / "ranking.parquet").to_pylist()
    assert len(rows) == 12 and all(r["shell_order"] is not None for r in rows)
    return rows


def _rank(example_family, out, sets):
    run.run(example_family, out, config.load(None, BASE + ["cover.rank=targets"] + sets), log=lambda m: None)
    grasp = json.loads((out / "design.json").read_text())["grasps"][0]
    return pq.read_table(out / "ranking.parquet").to_pylist(), grasp


def test_the_targets_rank_picks_the_best_q_that_meets_them(compared, example_family, tmp_path):
    """Brute force over the 12: a sag target the best by q misses and a later one meets;
    the rank chooses the first by q that meets it, and every grasp it solved has the value
    the brute force gives."""
    sags = [r["largest_sag_mm"] for r in compared]
    target = (sags[0] + min(sags)) / 2
    assert min(sags) < target < sags[0], "the best grasp by q must miss the target for this test to mean much"
    first = next(i for i, r in enumerate(compared) if r["largest_sag_mm"] <= target)
    ranked, grasp = _rank(example_family, tmp_path / "r", [f"physics.max_sag_mm={target}"])
    assert grasp["reference"] == {"part": compared[first]["part"], "candidate": compared[first]["candidate"]}
    assert all(pl["sag_mm"] <= target for pl in grasp["placements"].values())
    solved = [i for i, r in enumerate(ranked) if r["shell_order"] is not None]
    assert set(range(first + 1)) <= set(solved), "a grasp above the chosen one by q was not solved"
    for i in solved:
        want = 0.0 if sags[i] <= target else -(sags[i] / target - 1)
        assert ranked[i]["rank_value"] == pytest.approx(want)


def test_the_first_solve_is_the_best_by_q_and_ends_the_rank_when_it_meets(compared, example_family, tmp_path):
    """Nothing can beat the best by q when it meets the targets: nothing else is screened."""
    ranked, grasp = _rank(example_family, tmp_path / "r", [f"physics.max_sag_mm={compared[0]['largest_sag_mm']}"])
    assert [r["shell_order"] for r in ranked] == [0] and ranked[0]["rank_value"] == 0.0
    assert grasp["reference"] == {"part": compared[0]["part"], "candidate": compared[0]["candidate"]}


def test_the_shells_go_to_the_best_by_epsilon_and_by_q_in_turn(compared, example_family, tmp_path):
    """With three solves and a target none meets: the best by q, the best by epsilon of the
    rest, the next by q not yet solved."""
    ranked, _ = _rank(example_family, tmp_path / "r", ["physics.max_sag_mm=0.001", "cover.targets_top=3"])
    by_epsilon = max(range(1, 12), key=lambda i: (compared[i]["worst_epsilon"], -i))
    by_q = next(i for i in range(1, 12) if i != by_epsilon)
    assert {i: r["shell_order"] for i, r in enumerate(ranked) if r["shell_order"] is not None} == {
        0: 0, by_epsilon: 1, by_q: 2}


def test_a_grasp_below_the_safety_factor_gets_no_shell(compared, example_family, tmp_path):
    """The screen: with physics.min_safety_factor between the grasps' least safety factors,
    the grasps below it are listed with their shortfall and no sag, the rest solved."""
    factors = sorted({r["least_safety_factor"] for r in compared})
    assert len(factors) > 1
    floor = (factors[0] + factors[-1]) / 2
    ranked, grasp = _rank(example_family, tmp_path / "r", ["physics.max_sag_mm=0.001",
                                                          f"physics.min_safety_factor={floor}"])
    for r, c in zip(ranked, compared):
        assert (r["candidate"], r["least_safety_factor"]) == (c["candidate"], pytest.approx(c["least_safety_factor"]))
        if c["least_safety_factor"] < floor:
            assert r["shell_order"] is None and r["largest_sag_mm"] is None
            assert r["rank_value"] == pytest.approx(-(floor / c["least_safety_factor"] - 1))
        else:
            assert r["shell_order"] is not None and r["largest_sag_mm"] == pytest.approx(c["largest_sag_mm"])
    assert min(pl["safety_factor"] for pl in grasp["placements"].values()) >= floor


def test_a_set_none_of_whose_grasps_passes_the_screen_gets_one_solve_of_its_safest(compared, example_family,
                                                                                     tmp_path):
    """No grasp reaches physics.min_safety_factor: the set's value is known from one solve,
    of its grasp with the highest least safety factor, and that grasp is the choice."""
    top = max(r["least_safety_factor"] for r in compared)
    ranked, grasp = _rank(example_family, tmp_path / "r", [f"physics.min_safety_factor={2 * top}"])
    solved = [r for r in ranked if r["shell_order"] is not None]
    assert len(ranked) == 12 and len(solved) == 1 and solved[0]["least_safety_factor"] == pytest.approx(top)
    assert grasp["reference"] == {"part": solved[0]["part"], "candidate": solved[0]["candidate"]}


@pytest.fixture(scope="module")
def searched(example_family, tmp_path_factory):
    """The search on the example family with a sag target between n = 3's best and n = 4's
    (both measured here first, from the fixed-n runs with a target none meets)."""
    base = tmp_path_factory.mktemp("search")
    probe = {}
    for n in (3, 4):
        out = base / f"probe-{n}"
        run.run(example_family, out, config.load(None, BASE + [f"candidates.clamps={n}", "cover.rank=targets",
                                                               "physics.max_sag_mm=0.001"]), log=lambda m: None)
        probe[n] = min(r["largest_sag_mm"] for r in pq.read_table(out / "ranking.parquet").to_pylist()
                       if r["largest_sag_mm"] is not None)
    assert probe[4] < probe[3], "n = 4 must sag less than n = 3 on the example family for this test"
    target = (probe[3] + probe[4]) / 2
    out = base / "auto"
    lines = []
    cfg = config.load(None, BASE + ["candidates.clamps=auto", "candidates.max_clamps=5",
                                    f"physics.max_sag_mm={target}"])
    result = run.run(example_family, out, cfg, log=lines.append)
    return {"out": out, "result": result, "target": target, "lines": lines, "cfg": cfg}


def test_the_search_stops_at_the_first_n_that_meets_the_targets(searched):
    s = searched["result"]["clamps_search"]
    assert [(r["clamps"], r["status"]) for r in s["tried"]] == [(3, "rejected"), (4, "met")]
    assert s["met"] and s["chosen"] == 4 and searched["result"]["clamps"] == 4
    assert "more than physics.max_sag_mm" in s["tried"][0]["reason"]
    assert not (searched["out"] / "clamps-5").exists(), "n = 5 ran after n = 4 met the targets"


def test_the_search_design_meets_the_targets_on_every_placement(searched):
    """The re-check, from the run folder's own files: every placement of the design it
    shows is within both targets, and it is n = 4's design."""
    out = searched["out"]
    doc = json.loads((out / "design.json").read_text())
    assert doc == json.loads((out / "clamps-4" / "design.json").read_text())
    for g in doc["grasps"]:
        assert len(g["contacts"]) == 4
        for pl in g["placements"].values():
            assert pl["sag_mm"] <= searched["target"] and pl["safety_factor"] >= 2.0


def test_the_run_folder_reads_as_the_chosen_run(searched):
    out = searched["out"]
    assert json.loads((out / "run.json").read_text())["clamps_search"]["chosen"] == 4
    assert (pq.read_table(out / "matches.parquet").equals(pq.read_table(out / "clamps-4" / "matches.parquet")))
    page = (out / "report.html").read_text()
    assert "Number of clamps (candidates.clamps = auto)" in page and "more than physics.max_sag_mm" in page
    assert "<td>rejected</td>" in page and "<td>met</td>" in page


def test_a_looser_target_reads_every_n_back(searched, example_family, tmp_path):
    """The same search again is unchanged; a looser target reruns n = 3's cover and stops there."""
    out = tmp_path / "copy"
    shutil.copytree(searched["out"], out, symlinks=True)
    again = run.run(example_family, out, searched["cfg"], log=lambda m: None)
    assert again["unchanged"] and again["clamps_search"]["chosen"] == 4
    loose = copy.deepcopy(searched["cfg"])
    loose["physics"]["max_sag_mm"] = 1000.0
    lines = []
    result = run.run(example_family, out, loose, log=lines.append)
    assert result["clamps_search"]["chosen"] == 3 and [r["status"] for r in result["clamps_search"]["tried"]] == ["met"]
    assert any("clamps 3: matches: complete in the run folder, read back" in m for m in lines)
    assert not any("clamps 3: cover: complete" in m for m in lines), "the cover reads the targets: it must rerun"
    assert len(json.loads((out / "design.json").read_text())["grasps"][0]["contacts"]) == 3


def test_no_n_meeting_the_targets_exits_3_naming_the_part_and_the_best_n(example_family, tmp_path, capsys):
    out = tmp_path / "none"
    args = ["run", str(example_family), "--out", str(out), "--quiet"] + [
        x for kv in BASE + ["candidates.clamps=auto", "candidates.max_clamps=3", "physics.max_sag_mm=0.001"]
        for x in ("--set", kv)]
    assert cli.main(args) == 3
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("clamps search: no n from 3 to 3 meets the targets; the best is n = 3 (largest sag ")
    assert "sags" in err and "physics.max_sag_mm = 0.001" in err
    assert json.loads((out / "run.json").read_text())["clamps_search"]["met"] is False


def test_an_n_past_its_time_is_stopped_and_resumed(example_family, tmp_path, monkeypatch):
    """n = 3 done (rejected); n = 4 hangs in its quality stage past candidates.clamps_seconds,
    is stopped, and the rerun resumes it from the stages it had finished."""
    out = tmp_path / "stop"
    keys = BASE + ["candidates.clamps=auto", "physics.max_sag_mm=0.001"]
    run.run(example_family, out, config.load(None, keys + ["candidates.max_clamps=3"]), log=lambda m: None)
    monkeypatch.setenv("SMCOG_STALL_AT", "quality:before")
    lines = []
    result = run.run(example_family, out, config.load(None, keys + ["candidates.max_clamps=4",
                                                                    "candidates.clamps_seconds=10"]), log=lines.append)
    tried = result["clamps_search"]["tried"]
    assert [(r["clamps"], r["status"]) for r in tried] == [(3, "rejected"), (4, "stopped")]
    assert "candidates.clamps_seconds = 10" in tried[1]["reason"] and result["clamps_search"]["chosen"] == 3
    left = generations.building(out / "clamps-4")
    assert left is not None and json.loads((left / "manifest.json").read_text())["stages"].keys() >= {"parts",
                                                                                                        "boundary"}
    monkeypatch.delenv("SMCOG_STALL_AT")
    lines = []
    result = run.run(example_family, out, config.load(None, keys + ["candidates.max_clamps=4"]), log=lines.append)
    assert [r["status"] for r in result["clamps_search"]["tried"]] == ["rejected", "rejected"]
    assert generations.building(out / "clamps-4") is None and generations.current(out / "clamps-4") == left
    assert not any("clamps 4: boundary: bands" in m for m in lines), "the resumed run computed its bands again"
    chosen = clamps_search.folder(out, result["clamps_search"]["chosen"])
    assert json.loads((out / "design.json").read_text()) == json.loads((chosen / "design.json").read_text())


def test_auto_refuses_a_physics_rank_other_than_targets(example_family, tmp_path):
    with pytest.raises(InputError, match="cover.rank = 'epsilon': candidates.clamps = auto chooses"):
        run.run(example_family, tmp_path / "r", config.load(None, ["candidates.clamps=auto", "cover.rank=epsilon"]),
                log=lambda m: None)


def test_without_a_common_grasp_each_part_set_gets_its_best_q_that_meets_them(tmp_path):
    """Brute force per part set of the minimum cover. With a target none meets, the sets of
    the cover chosen are solved through (every grasp the screen kept); then with a target
    between a set's sags, every set of the cover that was solved through gets its first
    grasp by q that meets it (or, if none does, its least sag)."""
    from pipeline.mesh import examples

    examples.write_flange_family(tmp_path / "parts")
    sets = ["descent.enabled=false", "quality.beta=20000", "report.figures=false", "physics.sag_model=plate",
            "cover.rank=targets", "cover.physics_top=20", "cover.targets_top=20"]
    out = tmp_path / "r"
    run.run(tmp_path / "parts", out, config.load(None, sets + ["physics.max_sag_mm=0.001"]), log=lambda m: None)
    rows = pq.read_table(out / "ranking.parquet").to_pylist()
    by_set = {}
    for r in rows:
        by_set.setdefault(tuple(r["parts"]), []).append(r)
    through = {k: v for k, v in by_set.items() if all(r["shell_order"] is not None for r in v)}
    chosen = [tuple(g["parts"]) for g in json.loads((out / "design.json").read_text())["grasps"]]
    assert len(chosen) == 2 and set(chosen) <= set(through), "the cover's sets must be solved through"
    # a target the best grasp by q of one set misses and a later one of that set meets
    key = max(chosen, key=lambda k: by_set[k][0]["largest_sag_mm"] - min(r["largest_sag_mm"] for r in by_set[k]))
    sags = [r["largest_sag_mm"] for r in by_set[key]]
    target = (sags[0] + min(sags)) / 2
    assert min(sags) < target < sags[0]
    result = run.run(tmp_path / "parts", out, config.load(None, sets + [f"physics.max_sag_mm={target}"]),
                     log=lambda m: None)
    assert not result["common"] and result["grasps"] == 2
    checked = 0
    for g in json.loads((out / "design.json").read_text())["grasps"]:
        mine = through.get(tuple(g["parts"]))
        if mine is None:
            continue
        ok = [r for r in mine if r["largest_sag_mm"] <= target and r["least_safety_factor"] >= 2.0]
        want = ok[0] if ok else min(mine, key=lambda r: r["largest_sag_mm"])
        assert g["reference"] == {"part": want["part"], "candidate": want["candidate"]}, tuple(g["parts"])
        checked += 1
    assert checked >= 1


def test_a_search_into_a_run_folder_from_before_generations_keeps_its_runs(searched, example_family, tmp_path):
    """A run folder written before generations (its files at the top) gets the search's
    generation, and the n runs beside it stay."""
    legacy = tmp_path / "legacy"
    shutil.copytree(searched["out"] / "clamps-3", legacy)        # follows the links: every file at the top
    shutil.rmtree(legacy / generations.CURRENT)
    shutil.rmtree(legacy / generations.GENERATIONS)
    cfg = copy.deepcopy(searched["cfg"])
    cfg["candidates"]["max_clamps"] = 3
    result = run.run(example_family, legacy, cfg, log=lambda m: None)
    assert result["clamps_search"]["chosen"] == 3 and (legacy / "clamps-3" / "design.json").exists()
    assert (legacy / "design.json").is_symlink()
    assert json.loads((legacy / "run.json").read_text())["clamps_search"]["chosen"] == 3

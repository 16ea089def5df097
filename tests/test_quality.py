"""The exact window (eqs. 6-8) against a numpy count over every triple."""
import time

import numpy as np
import pytest

from pipeline.core import config
from pipeline.search import quality

from helpers import every_triple


@pytest.mark.parametrize("measure", ["paper", "trace"])
def test_window_is_exact(measure):
    rng = np.random.default_rng(3)
    bands = {}
    for name, n in (("a", 90), ("b", 110), ("c", 70)):
        pts = rng.uniform(0, 500, size=(n, 3)) * [1, 0.8, 0.1]
        bands[name] = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    beta = 3000
    cfg = config.load(None, [f"quality.measure={measure}", f"quality.beta={beta}",
                             "candidates.min_clamp_spacing=20", "candidates.min_height_ratio=0.05",
                             "quality.sample_size=20000"])
    windows, window = quality.find_window(bands, cfg, np.random.default_rng(0), log=lambda m: None)
    values = {w.name: every_triple(w.points, 20, 0.05, measure)[1] for w in windows}
    v_max = max(v.max() for v in values.values())
    v_hi = min(v.max() for v in values.values())
    assert window.v_max == pytest.approx(v_max, rel=1e-12)
    assert window.q_max == pytest.approx(v_hi / v_max, rel=1e-12)
    thresholds = []
    for w in windows:
        v = np.sort(values[w.name][values[w.name] <= v_hi])[::-1]
        # the smallest threshold with at most beta grasps in [threshold, v_hi]
        thr = v[beta - 1] if len(v) > beta else v[-1]
        while (v >= thr).sum() > beta:
            thr = v[v > thr].min()
        assert w.v_min_part == pytest.approx(thr, rel=1e-12)
        assert (v >= w.v_min_part).sum() <= beta
        thresholds.append(thr)
    assert window.q_min == pytest.approx(max(thresholds) / v_max, rel=1e-12)
    table = quality.windows_table(windows, window)
    for name, count in zip(table["part"], table["candidates"]):
        v = values[name]
        assert count == ((v >= max(thresholds)) & (v <= v_hi)).sum()


def test_histogram_in_chunks_reports_progress_and_counts_the_same():
    from pipeline.search import quality, triples

    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 300, size=(120, 3))
    pts = pts[np.argsort(pts[:, 0])]
    whole = triples.histogram_pass(pts, 10.0, 0.05, 1, 1000.0, 20000.0, 64, chunks=1)
    calls, lines = [], []
    chunked = triples.histogram_pass(pts, 10.0, 0.05, 1, 1000.0, 20000.0, 64,
                                     progress=lambda d, n: calls.append((d, n)), chunks=7)
    assert np.array_equal(whole, chunked) and whole.sum() > 0
    assert len(calls) == 8 and calls[0] == (0, 120) and calls[-1] == (120, 120)   # the start, then 7 chunks
    assert all(a[0] < b[0] for a, b in zip(calls, calls[1:]))
    p = quality.Progress(lines.append, "quality: part x: counting", every=0.0)
    for d, n in calls:
        time.sleep(0.003)                  # a pass that takes time (an instant one logs no rate)
        p(d, n)
    assert "rows 120/120" in lines[-1] and "rows/s, ETA" in lines[-1]


def test_exact_kernels_are_not_compiled_to_assume_away_inf_or_nan():
    """The kernels use np.inf as "no value" and claim exact counts, so no kernel may be
    compiled with fastmath's nnan / ninf (``fastmath=True`` turns both on)."""
    from numba.core.registry import CPUDispatcher

    from pipeline.search import cells, measure, subsets, triples

    checked = 0
    for module in (measure, triples, subsets, cells):
        for name, f in vars(module).items():
            if isinstance(f, CPUDispatcher):
                flags = f.targetoptions.get("fastmath", False)
                where = f"{module.__name__}.{name}"
                assert flags is not True, f"{where}: fastmath=True implies nnan and ninf"
                assert not {"nnan", "ninf", "fast"} & set(flags or ()), f"{where}: {sorted(flags)}"
                checked += 1
    assert checked >= 10


def _fan(path, radius, sides=12):
    """A flat fan: a centre vertex and a regular polygon; every triangle is on the boundary."""
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    verts = [(0.0, 0.0, 0.0)] + [(float(radius * np.cos(t)), float(radius * np.sin(t)), 0.0) for t in a]
    faces = [(0, 1 + i, 1 + (i + 1) % sides) for i in range(sides)]
    path.write_text("OFF\n" + f"{len(verts)} {len(faces)} 0\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in verts)
                    + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces))


def test_ties_larger_than_beta_keep_the_tied_set(tmp_path):
    """Two regular 12-gon fans 0.1 % apart, beta 3: each fan's best grasps are its 4
    equilateral triangles, tied. The tied set is kept (beta exceeded, with a warning), no
    part is left with no candidate, run.json is strict JSON, and the congruent parts
    get their common grasp."""
    import json

    from pipeline import run
    from pipeline.core import config

    family = tmp_path / "fans"
    family.mkdir()
    _fan(family / "fan_a.off", 100.0)
    _fan(family / "fan_b.off", 100.1)
    out = tmp_path / "r"
    cfg = config.load(None, ["quality.measure=trace", "quality.beta=3"])
    result = run.run(family, out, cfg, log=lambda m: None)

    def strict(x):
        raise ValueError(f"not JSON: {x}")

    doc = json.loads((out / "run.json").read_text(), parse_constant=strict)
    assert all(n >= 4 for n in doc["candidates"].values()), doc["candidates"]
    assert any("more than quality.beta = 3" in w for w in doc["warnings"])
    assert result["common"] and result["grasps"] == 1

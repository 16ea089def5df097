"""The cover is minimum and correct, against brute force on random part sets."""
import numpy as np

from pipeline.design import cover

from helpers import check_cover


def _random_sets(rng, parts, count, share, worst):
    """``count`` part sets, each part in with probability ``share`` (one part when none
    is), with ``worst()`` as the worst q."""
    sets = []
    for _ in range(count):
        members = tuple(sorted(p for p in parts if rng.random() < share)) or (parts[rng.integers(len(parts))],)
        sets.append({"parts": members, "worst_q": worst()})
    return sets


def test_minimum_cover_random():
    rng = np.random.default_rng(11)
    parts = [f"p{i}" for i in range(6)]
    for trial in range(200):
        check_cover(_random_sets(rng, parts, rng.integers(1, 9), 0.35, lambda: float(rng.random())), parts)


def test_minimum_cover_near_ties():
    """Worst q values 1e-12 apart: the cover's worst grasp is still exactly the best."""
    rng = np.random.default_rng(5)
    parts = [f"p{i}" for i in range(7)]
    for trial in range(150):
        check_cover(_random_sets(rng, parts, rng.integers(2, 11), 0.3,
                                 lambda: 0.5 + 1e-12 * int(rng.integers(0, 4))), parts)


def test_minimum_cover_of_40_parts_with_a_known_answer():
    """40 parts on a ring, every window of 5 consecutive parts a set, plus 400 sets of at
    most 4 parts: 8 sets are needed (no set serves more than 5 parts), and 8 suffice only
    as 8 disjoint windows, one of the 5 tilings. So the answer is the tiling whose worst
    window is best. A search over combinations of 440 sets would not finish."""
    rng = np.random.default_rng(1)
    parts = [f"p{i:02d}" for i in range(40)]
    windows = [{"parts": tuple(sorted(parts[(s + d) % 40] for d in range(5))), "worst_q": float(rng.random()),
                "start": s} for s in range(40)]
    small = [{"parts": tuple(sorted(rng.choice(parts, size=int(rng.integers(1, 5)), replace=False))),
              "worst_q": float(rng.random())} for _ in range(400)]
    got = cover.minimum_cover(windows + small, parts)
    best = max(range(5), key=lambda o: min(w["worst_q"] for w in windows[o::5]))
    assert len(got) == 8
    assert set().union(*(s["parts"] for s in got)) == set(parts)
    assert min(s["worst_q"] for s in got) == min(w["worst_q"] for w in windows[best::5])

"""The cover is minimum and correct, against brute force on random part sets."""
from itertools import combinations

import numpy as np

from pipeline import cover


def test_minimum_cover_random():
    rng = np.random.default_rng(11)
    parts = [f"p{i}" for i in range(6)]
    for trial in range(200):
        sets = []
        for _ in range(rng.integers(1, 9)):
            members = tuple(sorted(p for p in parts if rng.random() < 0.35)) or (parts[rng.integers(6)],)
            sets.append({"parts": members, "worst_q": float(rng.random())})
        check_cover(sets, parts)


def check_cover(sets, parts):
    """``cover.minimum_cover`` against brute force over every combination of ``sets``:
    the fewest sets covering ``parts``, and among those the best worst grasp."""
    got = cover.minimum_cover(sets, parts)
    best = None
    for k in range(1, len(sets) + 1):
        for combo in combinations(sets, k):
            if set().union(*(s["parts"] for s in combo)) == set(parts):
                score = min(s["worst_q"] for s in combo)
                if best is None or score > best[1]:
                    best = (k, score)
        if best:
            break
    if best is None:
        assert got is None
    else:
        assert got is not None and len(got) == best[0]
        assert set().union(*(s["parts"] for s in got)) == set(parts)
        assert min(s["worst_q"] for s in got) == best[1]

"""Property-based tests (hypothesis): the feature map, the join and the cover."""
import numpy as np
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from pipeline.core import config
from pipeline.search import features

from helpers import check_cover, family, join_and_brute_force

finite = st.floats(-500, 500, allow_nan=False, allow_infinity=False)


def _rotation(v):
    q, _ = np.linalg.qr(np.asarray(v, dtype=np.float64).reshape(3, 3) + 3 * np.eye(3))
    return q * np.sign(np.linalg.det(q))


def _well_shaped(p):
    a, b, c = (np.linalg.norm(p[1] - p[2]), np.linalg.norm(p[0] - p[2]), np.linalg.norm(p[0] - p[1]))
    s = sorted([a, b, c])
    area = np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0])) / 2
    # a real grasp: sides of at least 1 mm, not near-collinear, no two sides within 1e-6
    return s[0] > 1.0 and area > 0.05 * s[2] ** 2 and s[1] - s[0] > 1e-6 * s[2] and s[2] - s[1] > 1e-6 * s[2]


@settings(max_examples=200, deadline=None)
@given(pts=st.lists(finite, min_size=9, max_size=9), nrm=st.lists(st.floats(-1, 1), min_size=9, max_size=9),
       rot=st.lists(st.floats(-1, 1), min_size=9, max_size=9), shift=st.lists(finite, min_size=3, max_size=3),
       perm=st.permutations([0, 1, 2]), flips=st.lists(st.sampled_from([-1.0, 1.0]), min_size=3, max_size=3))
# found by hypothesis: an axis exactly in the grasp plane, whose sign rotation noise decides
@example(pts=[0.0, 0.0, 0.0, 0.0, 0.0, 23.0, 90.0, 0.0, 111.0], nrm=[1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0],
         rot=[0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0], shift=[0.0, 0.0, 15.0], perm=[2, 0, 1],
         flips=[1.0, 1.0, 1.0])
def test_features_invariant_under_rigid_motion_relabelling_and_axis_sign(pts, nrm, rot, shift, perm, flips):
    p = np.array(pts, dtype=np.float64).reshape(3, 3)
    n = np.array(nrm, dtype=np.float64).reshape(3, 3)
    assume(_well_shaped(p) and (np.linalg.norm(n, axis=1) >= 0.1).all())
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    r, t = _rotation(rot), np.array(shift)
    faces = np.array([5, 9, 2], dtype=np.int64)
    tri = np.array([[0, 1, 2]], dtype=np.int64)
    _, s0, a0 = features.canonical(p, n, faces, tri)
    q = (p @ r.T + t)[perm]
    m = (n @ r.T)[perm] * np.array(flips)[:, None]
    _, s1, a1 = features.canonical(q, m, faces[perm], tri)
    assert np.allclose(s0, s1, rtol=1e-9, atol=1e-9)
    # angles: compare the axis directions they encode (azimuth is undefined at the pole)
    def axes(a):
        pol, az = np.radians(a[0, 0::2]), np.radians(a[0, 1::2])
        return np.stack([np.sin(pol) * np.cos(az), np.sin(pol) * np.sin(az), np.cos(pol)], axis=1)
    # an axis is a line (its sign is meaningless): exactly in the grasp plane (polar 90)
    # either direction may come out, and the join's cone test uses |cos| for that reason
    dots = np.abs(np.einsum("ij,ij->i", axes(a0), axes(a1)))
    assert (dots > 1 - 1e-9).all()
    inside = np.abs(a0[0, 0::2] - 90.0) > 1e-6
    assert np.allclose(axes(a0)[inside], axes(a1)[inside], atol=1e-7)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), per_part=st.integers(5, 60), n_parts=st.integers(2, 3),
       bins=st.sampled_from([2, 3, 4, 8]), flat=st.booleans())
def test_join_equals_brute_force_on_random_sets(tmp_path_factory, seed, per_part, n_parts, bins, flat):
    rng = np.random.default_rng(seed)
    cfg = config.load(None, ["matches.mode=full", f"matches.bins_per_range={bins}"])
    got, want, _, _, _ = join_and_brute_force(family(rng, n_parts=n_parts, per_part=per_part, flat=flat), rng, cfg,
                                              tmp_path_factory.mktemp("features"), q_decimals=2)
    assert set(got) == set(want)
    for key, (cand, q) in want.items():
        assert got[key][0] == cand and abs(got[key][1] - q) < 1e-12


@settings(max_examples=300, deadline=None)
@given(n_parts=st.integers(1, 6), data=st.data())
def test_cover_is_minimum_and_correct(n_parts, data):
    parts = [f"p{i}" for i in range(n_parts)]
    sets = data.draw(st.lists(st.fixed_dictionaries({
        "parts": st.sets(st.sampled_from(parts), min_size=1).map(lambda s: tuple(sorted(s))),
        "worst_q": st.floats(0, 1)}), min_size=1, max_size=8))
    check_cover(sets, parts)

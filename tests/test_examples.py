"""The generated families of the benchmarks (``pipeline.mesh.examples``): what each
promises about its plates."""
import numpy as np
import trimesh

from pipeline.core import config
from pipeline.mesh import examples


def _plate_frame(path):
    """The plate's vertices in its own plane (2D), and how far they leave it."""
    mesh = trimesh.load(path, process=False)
    pts = mesh.vertices - mesh.vertices.mean(axis=0)
    _, s, vt = np.linalg.svd(pts, full_matrices=False)
    return pts @ vt[:2].T, s[2] / s[0]


def test_the_many_family_is_flat_plates_each_moved_its_own_way(tmp_path):
    paths = examples.write_many_family(tmp_path, 3)
    for p in paths:
        _, off_plane = _plate_frame(p)
        assert off_plane < 1e-6, p.name                 # STL: float32 coordinates
    centres = {tuple(np.round(trimesh.load(p, process=False).vertices.mean(axis=0), 3)) for p in paths}
    assert len(centres) == 3


def test_the_family_with_no_common_grasp_cycles_through_four_sizes(tmp_path):
    paths = examples.write_many_family(tmp_path, 8, common=False)
    for i, p in enumerate(paths):
        flat, _ = _plate_frame(p)
        # the rectangle's corners are kept, so its oriented box is the plate's size (whole
        # 7 mm grid cells; STL's float32)
        extents = sorted(trimesh.bounds.oriented_bounds_2D(flat)[1])
        want = sorted(7.0 * (s // 7.0) for s in examples.NO_COMMON_SIZES[i % 4])
        assert np.allclose(extents, want, atol=1e-3), (p.name, extents)
    # a corner grasp's sides (width, height, diagonal) differ between any two sizes in
    # some side by more than the join's match range: no corner grasp of one size matches
    # another size's
    tol = config.load(None)["matches"]["distance_tolerance"]
    sides = [np.sort([w, h, np.hypot(w, h)]) for w, h in examples.NO_COMMON_SIZES]
    for a in range(4):
        for b in range(a + 1, 4):
            ratio = np.maximum(sides[a] / sides[b], sides[b] / sides[a])
            assert ratio.max() > (1 + tol) / (1 - tol), (a, b)

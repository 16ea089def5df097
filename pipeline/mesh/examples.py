"""The project's own example family: gently bent sheet plates with different outlines
that share three corner regions, so a common 3-clamp grasp is planted by construction.

Every plate is cut from one grid (``pitch`` mm cells, two triangles each) bent by one
function, so the triangles of the shared corners are identical in every plate; the
outlines differ elsewhere (a hole, a notch, a missing fourth corner).
"""
from pathlib import Path

import numpy as np

WIDTH, HEIGHT, PITCH = 400.0, 300.0, 10.0
CORNER = 70.0  # side of the shared corner squares


def _shared(x, y):
    c = CORNER
    return ((x < c) & (y < c)) | ((x > WIDTH - c) & (y < c)) | ((x < c) & (y > HEIGHT - c))


SHAPES = {
    # full plate with a round hole
    "plate_hole": lambda x, y: (x - 200) ** 2 + (y - 150) ** 2 > 60 ** 2,
    # triangle-like: the fourth corner cut off along the diagonal, plus a slot
    "plate_diagonal": lambda x, y: (x / WIDTH + y / HEIGHT < 1.25) & ~((abs(y - 120) < 15) & (x > 120) & (x < 260)),
    # a frame: a rectangular window in the middle and a notch in the top edge
    "plate_frame": lambda x, y: ~((x > 110) & (x < 300) & (y > 100) & (y < 210))
                               & ~((y > 250) & (x > 180) & (x < 260)),
}


def bend(x, y):
    """The common shape of the sheet: a gentle cylindrical bend (mm)."""
    return 4e-4 * (x - WIDTH / 2) ** 2 + 1e-4 * (y - HEIGHT / 2) ** 2


def flat(x, y):
    """A flat sheet: ``z = 0``."""
    return np.zeros_like(x)


def cell_faces(i, j, stride):
    """The two triangles of each grid cell ``(i, j)`` of a vertex grid numbered
    ``a * stride + b`` (``stride`` vertices per column).

    Returns
    -------
    (2 c, 3) int64
    """
    v00, v10, v01, v11 = i * stride + j, (i + 1) * stride + j, i * stride + j + 1, (i + 1) * stride + j + 1
    return np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])


def sheet(inside, width, height, pitch, lift):
    """Mesh of the grid cells (``pitch`` mm) of a ``width`` x ``height`` rectangle whose
    centre is inside the outline, lifted to ``z = lift(x, y)``.

    Returns
    -------
    vertices : (v, 3) float64
    faces : (f, 3) int64
    """
    nx, ny = int(width / pitch), int(height / pitch)
    ci, cj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    keep = inside((ci + 0.5) * pitch, (cj + 0.5) * pitch)
    faces = cell_faces(ci[keep], cj[keep], ny + 1)
    gx, gy = np.meshgrid(np.arange(nx + 1) * pitch, np.arange(ny + 1) * pitch, indexing="ij")
    vertices = np.column_stack([gx.ravel(), gy.ravel(), lift(gx.ravel(), gy.ravel())])
    used, faces = np.unique(faces, return_inverse=True)
    return vertices[used], faces.reshape(-1, 3)


def plate(inside, pitch=PITCH):
    """Mesh of the bent grid cells whose centre is inside the outline or a shared corner.

    Returns
    -------
    vertices : (v, 3) float64
    faces : (f, 3) int64
    """
    return sheet(lambda x, y: inside(x, y) | _shared(x, y), WIDTH, HEIGHT, pitch, bend)


def write_family(folder, names=None):
    """Write the example plates as STL files; return their paths."""
    import trimesh

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in names or SHAPES:
        v, f = plate(SHAPES[name])
        path = folder / f"{name}.stl"
        trimesh.Trimesh(v, f, process=False).export(path)
        paths.append(path)
    return paths


def many_outline(rng):
    """A random outline of the example plate: two to four round holes and a notch in the
    top or bottom edge, all between the shared corners (``rng``: numpy Generator)."""
    holes = [(rng.uniform(110, 290), rng.uniform(95, 205), rng.uniform(12, 35)) for _ in range(rng.integers(2, 5))]
    x0 = rng.uniform(100, 260)
    w, d, top = rng.uniform(20, 60), rng.uniform(15, 50), bool(rng.integers(2))

    def inside(x, y):
        keep = np.ones(np.shape(x), bool)
        for cx, cy, r in holes:
            keep &= (x - cx) ** 2 + (y - cy) ** 2 > r ** 2
        edge = (y > HEIGHT - d) if top else (y < d)
        return keep & ~(edge & (x > x0) & (x < x0 + w))
    return inside


# the mixed-size family: four sizes of plate (the same area within 2 %, aspect 1.33 to
# 3.37), plate i of size i % 4; the plates of one size share their corner squares
NO_COMMON_SIZES = ((400.0, 300.0), (480.0, 250.0), (560.0, 215.0), (640.0, 190.0))


def write_many_family(folder, count, pitch=7.0, seed=0, common=True):
    """``count`` flat plates sharing the example's corner squares, each with its own
    outline (:func:`many_outline`) and moved rigidly (a random rotation and translation),
    as STL files ``plate_<i>.stl``; the families of issue 25's size bench.

    With ``common = False`` plate ``i`` is the example plate stretched to size
    ``NO_COMMON_SIZES[(i - 1) % 4]`` (its outline with it, the corner squares kept square):
    the plates of one size share their corners, no corner grasp of one size matches
    another's, and the paper's window holds no grasp common to every size (the descent
    below it finds one). Returns the paths."""
    import trimesh

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        rng = np.random.default_rng([seed, i])
        outline = many_outline(rng)
        width, height = (WIDTH, HEIGHT) if common else NO_COMMON_SIZES[i % len(NO_COMMON_SIZES)]
        sx, sy, c = WIDTH / width, HEIGHT / height, CORNER

        def inside(x, y, outline=outline):
            if common:
                return outline(x, y) | _shared(x, y)
            return outline(x * sx, y * sy) | (((x < c) | (x > width - c)) & ((y < c) | (y > height - c)))
        v, f = sheet(inside, width, height, pitch, flat)
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        v = v @ q.T + rng.uniform(-500, 500, 3)
        path = folder / f"plate_{i + 1}.stl"
        trimesh.Trimesh(v, f, process=False).export(path)
        paths.append(path)
    return paths


# --- the descent's test family (pipeline.join.descent) ---------------------------------------
# Three flat sheets share three corner squares (the planted grasp). The smallest also has
# a deep flange folded down along part of its right edge: its highest-Q grasps all put a
# clamp on the flange, whose axis is horizontal, so none of them is matched on the flat
# sheets; the two larger sheets extend further (their maximum is above the small one's),
# so the small sheet sets Q_max and the paper's window holds no common grasp.
SMALL_W, SMALL_H, FLANGE_DEPTH, FLANGE_FROM = 300.0, 200.0, 150.0, 100.0
FLANGE_SHAPES = {
    "small_flange": lambda x, y: (x < SMALL_W) & (y < SMALL_H),
    # the small sheet's rectangle plus a wing beyond it, off the shared corners
    "large_wing": lambda x, y: ((x < SMALL_W) & (y < SMALL_H)) | ((x > 100) & (y > 100) & (x < 560) & (y < 420)),
    "large_frame": lambda x, y: (((x < SMALL_W) & (y < SMALL_H)) | ((x > 100) & (y > 100) & (x < 500) & (y < 480)))
                                & ~((x > 220) & (x < 380) & (y > 240) & (y < 380)),
}


def flange_part(name, pitch=PITCH):
    """Mesh of one part of :data:`FLANGE_SHAPES` (the small one with its flange).

    Returns
    -------
    vertices : (v, 3) float64
    faces : (f, 3) int64
    """
    import trimesh

    v, f = sheet(FLANGE_SHAPES[name], 600.0, 500.0, pitch, flat)
    mesh = trimesh.Trimesh(v, f, process=False)
    if name == "small_flange":
        # the flange: the strip x = SMALL_W, FLANGE_FROM <= y <= SMALL_H folded down to z = -depth
        ys = np.arange(FLANGE_FROM, SMALL_H + pitch / 2, pitch)
        zs = -np.arange(0.0, FLANGE_DEPTH + pitch / 2, pitch)
        gy, gz = np.meshgrid(ys, zs, indexing="ij")
        fv = np.column_stack([np.full(gy.size, SMALL_W), gy.ravel(), gz.ravel()])
        a, b = (g.ravel() for g in np.meshgrid(np.arange(len(ys) - 1), np.arange(len(zs) - 1), indexing="ij"))
        mesh = trimesh.util.concatenate([mesh, trimesh.Trimesh(fv, cell_faces(a, b, len(zs)), process=False)])
        mesh.merge_vertices()
    mesh.remove_unreferenced_vertices()
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def write_flange_family(folder):
    """Write the descent's test family as STL files; return their paths."""
    import trimesh

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in FLANGE_SHAPES:
        v, f = flange_part(name)
        path = folder / f"{name}.stl"
        trimesh.Trimesh(v, f, process=False).export(path)
        paths.append(path)
    return paths


# --- the n-clamp test family (candidates.clamps = 4) ------------------------------------
# Three bent plates share all four corner squares (the planted 4-clamp grasp: one clamp
# per corner); their outlines differ in between: a hole, a window with a notch, and slots
# cut into the middle of every edge.
CORNER4_SHAPES = {
    "corners_hole": lambda x, y: (x - 200) ** 2 + (y - 150) ** 2 > 70 ** 2,
    "corners_window": lambda x, y: ~((x > 110) & (x < 290) & (y > 90) & (y < 210))
                                   & ~((y > 250) & (x > 170) & (x < 250)),
    "corners_slots": lambda x, y: ~((abs(x - 200) < 40) & ((y < 60) | (y > HEIGHT - 60)))
                                  & ~((abs(y - 150) < 30) & ((x < 80) | (x > WIDTH - 80))),
}


def _all_corners(x, y):
    c = CORNER
    return ((x < c) | (x > WIDTH - c)) & ((y < c) | (y > HEIGHT - c))


def corner_plate(name, pitch=PITCH):
    """Mesh of one part of :data:`CORNER4_SHAPES` (its outline plus the four corners).

    Returns
    -------
    vertices : (v, 3) float64
    faces : (f, 3) int64
    """
    inside = CORNER4_SHAPES[name]
    return sheet(lambda x, y: inside(x, y) | _all_corners(x, y), WIDTH, HEIGHT, pitch, bend)


def write_corner_family(folder, rotate=None):
    """Write the n-clamp test family as STL files; ``rotate`` maps a part name to a 4 x 4
    rigid transform applied to its mesh. Returns the paths."""
    import trimesh

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in CORNER4_SHAPES:
        v, f = corner_plate(name)
        mesh = trimesh.Trimesh(v, f, process=False)
        if rotate and name in rotate:
            mesh.apply_transform(rotate[name])
        path = folder / f"{name}.stl"
        mesh.export(path)
        paths.append(path)
    return paths


# --- the 5-clamp test family (candidates.clamps = 5) ------------------------------------
# Three flat plates of one house-shaped outline (a 500 x 240 mm rectangle under a gable
# to y = 400: five corners) share the five corner squares (the planted 5-clamp grasp: one
# clamp per corner, or two in one corner square, which the measure prefers); they differ
# in between: a hole, a window, and slots cut into three edges.
HOUSE_W, HOUSE_H, HOUSE_EAVE = 500.0, 400.0, 240.0
HOUSE_CORNERS = ((0.0, 0.0), (HOUSE_W, 0.0), (HOUSE_W, HOUSE_EAVE), (HOUSE_W / 2, HOUSE_H), (0.0, HOUSE_EAVE))


def _house(x, y):
    return y < HOUSE_EAVE + (HOUSE_H - HOUSE_EAVE) * (1 - np.abs(x - HOUSE_W / 2) / (HOUSE_W / 2))


CORNER5_SHAPES = {
    "house_hole": lambda x, y: (x - 250) ** 2 + (y - 180) ** 2 > 80 ** 2,
    "house_window": lambda x, y: ~((x > 130) & (x < 370) & (y > 90) & (y < 230)),
    "house_slots": lambda x, y: ~((np.abs(x - 250) < 40) & (y < 70))
                                & ~((np.abs(y - 120) < 30) & ((x < 90) | (x > HOUSE_W - 90))),
}


def _house_corners(x, y):
    near = np.zeros(np.shape(x), dtype=bool)
    for cx, cy in HOUSE_CORNERS:
        near |= (np.abs(x - cx) < CORNER) & (np.abs(y - cy) < CORNER)
    return near


def house_plate(name, pitch=PITCH):
    """Mesh of one flat part of :data:`CORNER5_SHAPES` (inside the house outline: its own
    cut-outs, plus the five corner squares).

    Returns
    -------
    vertices : (v, 3) float64
    faces : (f, 3) int64
    """
    inside = CORNER5_SHAPES[name]
    return sheet(lambda x, y: _house(x, y) & (inside(x, y) | _house_corners(x, y)), HOUSE_W, HOUSE_H, pitch,
                 flat)


def write_house_family(folder, pitch=PITCH):
    """Write the 5-clamp test family as STL files; return their paths."""
    import trimesh

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in CORNER5_SHAPES:
        v, f = house_plate(name, pitch)
        path = folder / f"{name}.stl"
        trimesh.Trimesh(v, f, process=False).export(path)
        paths.append(path)
    return paths

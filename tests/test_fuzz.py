"""Fuzzed input, end to end (issue 25 part 3): hypothesis draws a family folder (sheets
with holes, slivers, T-junctions, duplicate and flipped faces, disconnected pieces,
near-collinear strips, coordinates near 1e-6 and 1e9, mixed units, empty and truncated
files, random bytes, names with every class of character) and the whole pipeline runs on
it in a child process, as a user runs it. Every example ends in exactly one of:

- exit 0 or 3 with a design that the independent re-check (:func:`gripper.verify`, from
  the part files) accepts, serving every part it does not list as uncovered;
- exit 2 with one line on stderr naming a file of the family (or the folder) and the problem.

Never a traceback, never a run past its time limit, never a half-written run folder: the
``current`` generation is a complete run or absent.

CI draws the same examples every time (``derandomize``); ``SMCOG_FUZZ_EXAMPLES=N`` draws
``N`` new ones (a search for new faults; every one found is kept below as an ``@example``
or a test of its own).
"""
import functools
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from pipeline.core import generations
from pipeline.core.config import UNITS
from pipeline.core.errors import one_line
from pipeline.design import gripper
from pipeline.mesh import examples, parts

from helpers import off

ROOT = Path(__file__).resolve().parent.parent
TIME_LIMIT_S = 180
FORMATS = ("stl", "stl-ascii", "ply", "ply-ascii", "off", "obj")
FAULTS = ("duplicate", "flipped", "sliver", "t-junction", "piece", "collinear", "unmerged")
SETTINGS = ["quality.beta=20000", "report.figures=false"]
EXAMPLES = int(os.environ.get("SMCOG_FUZZ_EXAMPLES", "0"))


# --- drawing a family -----------------------------------------------------------------------

def _lift(kind):
    return {"flat": examples.flat, "bend": examples.bend,
            "saddle": lambda x, y: 2e-4 * (x - 200) * (y - 150),
            "fold": lambda x, y: np.where(x > 300, (x - 300) * 0.8, 0.0),
            "wall": lambda x, y: np.where(y > 120, (y - 120) * 6.0, 0.0)}[kind]


def _faults(v, f, faults, rng):
    """``(v, f)`` with the named faults added; ``rng`` picks where."""
    v, f = v.copy(), f.copy()
    size = float(np.ptp(v, axis=0).max())
    if "t-junction" in faults or "sliver" in faults:
        k = int(rng.integers(len(f)))
        a, b, c = f[k]
        v = np.vstack([v, (v[a] + v[b]) / 2])
        m = len(v) - 1
        f = np.vstack([np.delete(f, k, 0), [[a, m, c], [m, b, c]]])
        if "sliver" in faults:              # the zero-area triangle that closes the T-vertex
            f = np.vstack([f, [[a, b, m]]])
    if "duplicate" in faults:
        pick = rng.choice(len(f), size=min(len(f), 5), replace=False)
        f = np.vstack([f, f[pick][:, [1, 2, 0]]])
    if "flipped" in faults:
        flip = rng.random(len(f)) < 0.5
        f[flip] = f[flip][:, ::-1]
    if "piece" in faults:                   # a small square sheet beside the part
        sq = np.array([[0, 0, 0], [30, 0, 0], [30, 30, 0], [0, 30, 0]], float) + [size * 1.5, 0, 0]
        f = np.vstack([f, [[0, 1, 2], [0, 2, 3]] + np.int64(len(v))])
        v = np.vstack([v, sq])
    if "collinear" in faults:               # a long strip 1e-4 mm wide, 20 near-collinear triangles
        x = np.linspace(0, 0.8 * size, 11)
        strip = np.concatenate([np.column_stack([x, np.full(11, -20.0), np.zeros(11)]),
                                np.column_stack([x, np.full(11, -20.0 + 1e-4), np.zeros(11)])])
        i = np.arange(10) + len(v)
        f = np.vstack([f, np.column_stack([i, i + 1, i + 12]), np.column_stack([i, i + 12, i + 11])])
        v = np.vstack([v, strip])
    if "unmerged" in faults:                # every triangle its own three vertices
        v, f = v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3)
    return v, f


def _encode(v, f, fmt):
    if fmt == "off":
        return off(v, f)
    mesh = trimesh.Trimesh(v, f, process=False)
    if fmt == "stl-ascii":
        data = trimesh.exchange.stl.export_stl_ascii(mesh)
    elif fmt == "ply-ascii":
        data = trimesh.exchange.ply.export_ply(mesh, encoding="ascii")
    else:
        data = mesh.export(file_type=fmt.split("-")[0])
    return data.encode() if isinstance(data, str) else data


class File:
    """One drawn part file: its name and bytes (shown short in hypothesis' reports)."""

    def __init__(self, name, data):
        self.name, self.data = name, data

    def __repr__(self):
        return f"File({self.name!r}, {len(self.data)} bytes: {self.data[:24]!r}...)"


names = st.text(st.characters(exclude_characters="/\x00", exclude_categories=("Cs",)), min_size=1, max_size=24)


@st.composite
def sheet_part(draw, base, index, units):
    """One sheet (:class:`File`) of the family's ``base`` outline with its own holes,
    faults, rigid motion, units and format; ``index``: its place in the family, ``units``:
    the run's (:data:`pipeline.core.config.UNITS`)."""
    width, height, pitch, lift = base
    holes = draw(st.lists(st.tuples(st.floats(0.2, 0.8), st.floats(0.2, 0.8), st.floats(5, 60)), max_size=2))

    def inside(x, y):
        keep = np.ones(np.shape(x), bool)
        for hx, hy, r in holes:
            keep &= (x - hx * width) ** 2 + (y - hy * height) ** 2 > r ** 2
        return keep
    v, f = examples.sheet(inside, width, height, pitch, _lift(lift))
    if len(f) == 0:
        v, f = examples.sheet(lambda x, y: np.ones(np.shape(x), bool), width, height, pitch, _lift(lift))
    rng = np.random.default_rng([draw(st.integers(0, 2**32 - 1)), index])
    v, f = _faults(v, f, draw(st.sets(st.sampled_from(FAULTS), max_size=3)), rng)
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    q[:, 0] *= np.sign(np.linalg.det(q))
    v = v @ q.T
    # mostly in the run's units; sometimes in metres or millimetres against them (mixed
    # units), or scaled to coordinates near 1e-6
    scale = draw(st.sampled_from([1.0] * 24 + [1e-3 if units == "mm" else 1e3, 1e-6])) / UNITS[units]
    offset = draw(st.sampled_from([0.0, 0.0, 1e3, 1e9]))      # mm
    v = (v + offset) * scale
    fmt = draw(st.sampled_from(FORMATS))
    return File(draw(names) + "." + fmt.split("-")[0], _encode(v, f, fmt))


_STEP_CODE = """
import sys, gmsh
gmsh.initialize(); gmsh.option.setNumber("General.Terminal", 0)
occ = gmsh.model.occ
occ.cut([(2, occ.addRectangle(0, 0, 0, 300, 200))], [(2, occ.addDisk(150, 100, 0, 40, 40))])
occ.synchronize(); gmsh.write(sys.argv[1]); gmsh.clear()
occ.cut([(3, occ.addBox(0, 0, 0, 320, 180, 1.5))], [(3, occ.addCylinder(90, 90, -1, 0, 0, 4, 30))])
occ.synchronize(); gmsh.write(sys.argv[2]); gmsh.finalize()
"""


@functools.cache
def step_files():
    """Two STEP files made by gmsh (OpenCASCADE), as bytes: a 300 x 200 mm sheet with a
    hole and a 1.5 mm thin solid with a hole (a sheet-metal export)."""
    with tempfile.TemporaryDirectory() as tmp:
        paths = [str(Path(tmp) / f"{k}.step") for k in ("sheet", "solid")]
        subprocess.run([sys.executable, "-c", _STEP_CODE, *paths], check=True, capture_output=True, timeout=120)
        return tuple(Path(p).read_bytes() for p in paths)


@st.composite
def step_part(draw):
    """A STEP file: one of :func:`step_files`, whole or (sometimes) cut short."""
    data = draw(st.sampled_from(step_files()))
    if draw(st.integers(0, 2)) == 0:
        data = data[: draw(st.integers(1, len(data) - 1))]
    return File(draw(names) + draw(st.sampled_from([".step", ".stp", ".STEP"])), data)


@st.composite
def broken_part(draw):
    """(file name, bytes) of a file no reader can take whole: empty, truncated, random bytes."""
    suffix = draw(st.sampled_from(["stl", "ply", "off", "obj", "step", "stp", "igs", "STL"]))
    kind = draw(st.sampled_from(["empty", "truncated", "random", "header"]))
    if kind == "empty":
        data = b""
    elif kind == "random":
        data = draw(st.binary(min_size=1, max_size=400))
    elif kind == "header":
        head = {"stl": b"solid x\n", "STL": b"\0" * 80 + b"\x10\0\0\0", "ply": b"ply\nformat ascii 1.0\n",
                "off": b"OFF\n", "obj": b"v 0 0 0\n", "step": b"ISO-10303-21;\nHEADER;\n",
                "stp": b"ISO-10303-21;\n", "igs": b" " * 72 + b"S      1\n"}[suffix]
        data = head + draw(st.binary(max_size=300))
    else:
        v, f = examples.sheet(lambda x, y: np.ones(np.shape(x), bool), 200, 150, 25, examples.flat)
        whole = _encode(v, f, "stl" if suffix.lower() == "stl" else suffix if suffix in ("ply", "off", "obj") else "off")
        data = whole[: draw(st.integers(1, len(whole) - 1))]
    return File(draw(names) + "." + suffix, data)


@st.composite
def family(draw):
    """A family: 2 or 3 files, each a sheet of one base outline or (sometimes) a broken file,
    and the units the run is given."""
    base = (draw(st.floats(150, 450)), draw(st.floats(150, 350)), draw(st.sampled_from([20.0, 25.0, 30.0])),
            draw(st.sampled_from(["flat", "bend", "saddle", "fold", "wall"])))
    units = draw(st.sampled_from(["mm", "mm", "m"]))
    kinds = {0: broken_part(), 1: step_part()}
    files = [draw(kinds.get(draw(st.integers(0, 9)), sheet_part(base, i, units))) for i in range(draw(st.integers(2, 3)))]
    for i, f in enumerate(files):        # one file per name (two stems alike are still drawn: a.stl, a.ply)
        if any(f.name == g.name for g in files[:i]):
            f.name = f"{i}{f.name}"
    return files, units


# --- running one and judging the outcome -----------------------------------------------------

def run_family(folder, out, units):
    """The CLI on ``folder`` in a child process: (exit status, stderr), or a failure past the limit."""
    cmd = [sys.executable, "-m", "pipeline", "run", str(folder), "--out", str(out), "--quiet"]
    for kv in SETTINGS + [f"mesh.units={units}"]:
        cmd += ["--set", kv]
    try:
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=TIME_LIMIT_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{folder}: the run took more than {TIME_LIMIT_S} s")
    return r.returncode, r.stderr


def check_outcome(folder, out, code, err):
    """The issue's contract for one example (see the module docstring)."""
    assert "Traceback" not in err, err
    assert code in (0, 2, 3), f"exit {code}: {err}"
    gen = generations.current(out) if out.exists() else None
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), err
        files = [one_line(str(p)) for p in Path(folder).iterdir()] + [str(folder)]
        assert any(p in lines[0] for p in files), f"the error names no file of the family: {err}"
        assert gen is None, "a failed first run left a current generation"
        return
    assert gen is not None and (gen / "run.json").is_file() and (gen / "design.json").is_file()
    design = json.loads((out / "design.json").read_text())
    sources = {p.stem: p for p in parts.discover(folder)}
    checked = gripper.verify(design, sources, design["config"])
    served = {name for g in design["grasps"] for name in g["placements"]}
    assert served | set(design["uncovered"]) == set(sources), (served, design["uncovered"])
    assert checked == sum(len(g["placements"]) for g in design["grasps"])
    assert (code == 0) == bool(design["common"])


def _write(folder, files):
    folder.mkdir()
    for file in files:
        (folder / file.name).write_bytes(file.data)


def _plate(name, scale=1.0, fmt="stl", shape=lambda x, y: np.ones(np.shape(x), bool)):
    v, f = examples.sheet(shape, 300, 200, 25, examples.bend)
    return File(name, _encode(v * scale, f, fmt))


# found by this test (kept): a part in metres in a millimetre run, named with a newline and
# a terminal escape. Its error named the part, not the file, and printed the name raw (three
# lines on stderr, one of them clearing the screen).
FOUND_NAME = ([_plate("plate.stl"), _plate("tiny\n\x1b[2J\u202e.off", 1e-3, "off")], "mm")
# ... the same error, with no control character: it named "part P)l...", not the file
FOUND_FILE = ([_plate("P)l\u00f3.y=.ply", 1e-3, "ply"), _plate("\u2c3a.stl")], "mm")


@example(drawn=FOUND_NAME)
@example(drawn=FOUND_FILE)
@settings(max_examples=EXAMPLES or 10, derandomize=not EXAMPLES, deadline=None, print_blob=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.data_too_large])
@given(drawn=family())
def test_any_family_ends_in_a_design_or_one_line(tmp_path_factory, drawn):
    files, units = drawn
    tmp = tmp_path_factory.mktemp("fuzz")
    folder = tmp / "family"
    _write(folder, files)
    out = tmp / "run"
    code, err = run_family(folder, out, units)
    event(f"exit {code}" + (": " + re.sub(r"\d+", "N", err.split(": ", 2)[-1])[:45] if code == 2 else ""))
    check_outcome(folder, out, code, err)

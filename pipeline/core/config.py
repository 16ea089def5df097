"""Run configuration: TOML files plus ``--set section.key=value`` overrides, validated.

:data:`SCHEMA` is the one description of every key: its default, type, range, meaning and
the stages whose cache key holds it (:data:`pipeline.run.STAGES` derives each stage's keys
from it, and ``docs/config.md`` is generated from it by :func:`markdown`). A config file
or an override may change any key; an unknown key, a value of the wrong type or out of its
range is an :class:`~pipeline.core.errors.InputError` naming the key, the value and the
limit. Keys and values renamed in a release (:data:`RENAMED`) are refused with their new
name.

    python -m pipeline.core.config > docs/config.md     # regenerate the reference
"""
import copy
import hashlib
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

from .errors import InputError

UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}   # mesh units -> mm
MEASURES = {"paper": 0, "trace": 1}                         # quality.measure -> the kernels' code
MAX_CLAMPS = 6
AUTO = "auto"                                               # candidates.clamps: the clamps search


@dataclass(frozen=True)
class Key:
    """One config key. ``kind``: ``float``, ``int``, ``bool``, ``choice`` (one of
    ``choices``, a value -> meaning map) or ``zones`` (a list of tables); numbers lie in
    ``lo`` .. ``hi`` (``lo_open``: strictly above ``lo``). ``stages``: the stages whose cache
    key holds it (later stages follow through their inputs)."""

    name: str
    default: object
    kind: str
    meaning: str
    stages: tuple
    lo: float = None
    lo_open: bool = False
    hi: float = None
    choices: dict = None

    @property
    def section(self):
        return self.name.split(".")[0]

    @property
    def key(self):
        return self.name.split(".", 1)[1]


def _k(name, default, kind, meaning, stages, **limits):
    return Key(name, default, kind, meaning, tuple(stages.split()), **limits)


SCHEMA = (
    _k("mesh.units", "mm", "choice", "units of the mesh files; CAD files carry their own", "parts",
       choices={"mm": "millimetres", "cm": "centimetres", "m": "metres", "in": "inches"}),
    _k("mesh.edge_length", 10.0, "float", "target triangle edge length (mm) when meshing CAD files", "parts",
       lo=0, lo_open=True),
    _k("mesh.thin_ratio", 0.05, "float", "a closed solid is a sheet when 2V/A <= this x its median extent", "parts",
       lo=0, lo_open=True, hi=1.0),
    _k("mesh.cad_timeout_s", 300.0, "float", "seconds the CAD kernel may take on one file", "parts",
       lo=0, lo_open=True),
    _k("boundary.layers", 5, "int", "m, adjacency layers kept from the boundary", "boundary", lo=1),
    _k("boundary.forbidden", [], "zones", "zones clamps may not touch (`[[boundary.forbidden]]` tables: "
       "`part` and a `box` or a `sphere`, mm, part coordinates)", "boundary"),
    _k("quality.measure", "trace", "choice", "the VBQM", "quality",
       choices={"paper": "eq. 2, changes when a part is rotated",
                "trace": "var x + var y + var z, rotation invariant"}),
    _k("quality.beta", 200000, "int", "at most this many grasps per part in [Q_min^i, Q_max]", "quality", lo=1),
    _k("quality.histogram_bins", 8192, "int", "bins of the exact counts", "quality", lo=16, hi=1 << 16),
    _k("quality.sample_size", 1000000, "int", "random n-subsets for the sampled histogram and the pruning seeds",
       "quality", lo=1000),
    _k("quality.seed", 0, "int", "random seed of the sample (results do not depend on it)", "quality"),
    _k("candidates.clamps", 3, "int", "clamps per grasp, n (see clamps.md); `auto`: the least n from 3 to "
       "candidates.max_clamps whose design meets physics.max_sag_mm and physics.min_safety_factor on every part "
       "(the clamps search, clamps.md)", "quality", lo=3, hi=MAX_CLAMPS),
    _k("candidates.max_clamps", MAX_CLAMPS, "int", "with candidates.clamps = auto: the largest n the clamps search "
       "tries", "search", lo=3, hi=MAX_CLAMPS),
    _k("candidates.clamps_seconds", 1800.0, "float", "with candidates.clamps = auto: the time one n's run may take "
       "(s); past it that run is stopped where it is (a rerun resumes it) and the search ends with the best design "
       "so far", "search", lo=0, lo_open=True),
    _k("candidates.min_clamp_spacing", 50.0, "float", "mm between any two clamps (paper: 0)", "quality", lo=0),
    _k("candidates.min_height_ratio", 0.05, "float", "reject near-collinear grasps: height over the longest side "
       "(n >= 4: the best-conditioned triple of the grasp decides)", "quality", lo=0, hi=0.86),
    _k("candidates.max_memory_gib", 6.0, "float", "refuse a beta whose candidates would not fit, before enumerating",
       "quality", lo=0, lo_open=True),
    _k("matches.distance_tolerance", 0.05, "float", "each contact distance within +- this fraction",
       "candidates matches", lo=0, lo_open=True, hi=0.5),
    _k("matches.friction", 0.7, "float", "mu; the clamp axis cone's half-angle is atan(mu) (35.0 deg)", "matches",
       lo=0, lo_open=True),
    _k("matches.mode", "bounded", "choice", "which grasps the join searches", "matches",
       choices={"bounded": "the grasps the cover can choose (a threshold search)",
                "full": "every candidate's best match, for ad-hoc SQL"}),
    _k("matches.bins_per_range", 4, "int", "side bins per tolerance range: finer groups, more sub-cells per group",
       "candidates matches", lo=2, hi=16),
    _k("matches.memory_gib", 4.0, "float", "the join's memory budget: DuckDB may use what the process does not "
       "already hold, less a tenth of the budget for what DuckDB allocates past its limit (at least a quarter of "
       "it); past it the join spills to `<run>/.spill`, and when that is not enough the run stops with exit 6",
       "matches", lo=0, lo_open=True),
    _k("matches.position_tolerance_mm", 15.0, "float", "every contact within this of its partner after the best "
       "rigid alignment (Kabsch), enforced exactly by the join: the pad radius, so each pad still covers its contact "
       "(0: off, the paper's distance-only rule, `paper.toml`)", "matches", lo=0),
    _k("descent.enabled", True, "bool", "search below the window when it holds no common grasp "
       "(`paper.toml`: false, the paper's single window)", "matches"),
    _k("descent.q_floor", 0.5, "float", "the descent's floor, as a fraction of Q_max", "matches",
       lo=0, lo_open=True, hi=1.0),
    _k("descent.beta", 200000, "int", "leader grasps per descent level", "matches", lo=1),
    _k("descent.per_cell", 4, "int", "compatible grasps kept per cell and polar class of each other part",
       "matches", lo=1, hi=64),
    _k("descent.seconds", 600.0, "float", "time budget of the descent, checked before each level", "matches", lo=0),
    _k("descent.candidates", 4000000, "int", "size budget: candidates the descent may add", "matches", lo=1),
    _k("cover.rank", "q", "choice", "how the cover compares the grasps it may choose", "matches cover",
       choices={"q": "the paper: the best worst-part VBQM",
                "epsilon": "the best worst-part epsilon (physics.md)",
                "sag": "the least largest sag", "load": "the best least safety factor",
                "targets": "the grasps that meet physics.max_sag_mm and physics.min_safety_factor on every part "
                           "first, by worst-part q (the best by q of those it solves that meet both wins)"}),
    _k("cover.physics_top", 200, "int", "with a rank other than q: the physics is computed for this many grasps, "
       "the top by worst-part q (with targets: epsilon and the safety factor, the screen)", "matches cover",
       lo=1, hi=100000),
    _k("cover.targets_top", 10, "int", "with cover.rank = targets: at most this many of the screened grasps per "
       "grasp of the cover get their sag (a shell solve per part costs seconds): per part set the best by q, then "
       "the best by epsilon and the next by q in turn, until none above the best that meets both targets is left",
       "matches cover", lo=1, hi=100000),
    _k("verify.surface_tolerance", 1e-6, "float", "contact-on-surface check, as a fraction of the part size",
       "design", lo=0, lo_open=True),
    _k("physics.cone_edges", 8, "int", "edges of each linearised friction cone", "cover design", lo=3, hi=64),
    _k("physics.acceleration_g", 1.0, "float", "acceleration the clamps hold on top of gravity, in the worst axis "
       "direction of the gripper frame (g)", "cover design", lo=0),
    _k("physics.clamp_force_n", 500.0, "float", "a clamp's rated grip force (N); the safety factor is this over "
       "the largest clamp load", "cover design", lo=0, lo_open=True),
    _k("physics.pad_radius_mm", 15.0, "float", "radius of the pad a clamp holds fixed (displacement and rotation) "
       "for the sag", "cover design", lo=0, lo_open=True),
    _k("physics.sag_model", "shell", "choice", "how the sag is computed", "cover design",
       choices={"shell": "CalculiX S6 shells on the part in 3D (`ccx`, Debian package calculix-ccx; physics.md)",
                "plate": "a Kirchhoff plate on the part projected onto its best-fit plane (the check on flat parts)"}),
    _k("physics.nonlinear", False, "bool", "the shell's sag with geometric nonlinearity (NLGEOM: large "
       "deflection, membrane stiffening); worth it once the linear sag passes the thickness", "cover design"),
    _k("physics.shell_mesh", "graded", "choice", "the triangulation the shell sag is solved on", "cover design",
       choices={"graded": "the part remeshed by gmsh for each placement: pad radius / 2 at the pads, "
                          "physics.shell_element_mm away from them (physics.md)",
                "part": "the part's own triangulation"}),
    _k("physics.shell_element_mm", 0.0, "float", "the graded shell mesh's element size away from the pads (mm; 0: "
       "the part's largest extent / 20)", "cover design", lo=0),
    _k("physics.shell_refine", 0, "int", "times the shell's triangulation is split into four "
       "(each halves the element size and costs about 4x; the refinement check in benchmarks.md)",
       "cover design", lo=0, hi=3),
    _k("physics.solver_timeout_s", 120.0, "float", "time limit of one shell solve (s); past it the placement's "
       "sag is null with the reason", "cover design", lo=0, lo_open=True),
    _k("physics.max_sag_mm", 10.0, "float", "the targets (cover.rank = targets, candidates.clamps = auto): the "
       "largest sag a placement may have (mm; why 10: physics.md)", "cover", lo=0, lo_open=True),
    _k("physics.min_safety_factor", 2.0, "float", "the targets: the least safety factor a placement may have "
       "(physics.clamp_force_n over its largest clamp load; why 2: physics.md)", "cover", lo=0, lo_open=True),
    _k("physics.youngs_modulus_gpa", 210.0, "float", "E of the sheet (steel)", "cover design", lo=0, lo_open=True),
    _k("physics.poisson", 0.3, "float", "Poisson's ratio", "cover design", lo=0, hi=0.49),
    _k("physics.density_kg_m3", 7850.0, "float", "density (mass = area x thickness x density)", "cover design",
       lo=0, lo_open=True),
    _k("physics.thickness_mm", 1.0, "float", "thickness of open-surface parts (thin solids: measured, 2V/A)",
       "cover design", lo=0, lo_open=True),
    _k("report.figures", True, "bool", "draw the PNG figures (Figs. 6-8, the overlays, the sag); false: "
       "`report.html` holds the tables and the 3D view only (a batch that reads the tables)", "report"),
)

KEYS = {k.name: k for k in SCHEMA}
DEFAULTS = {}
for _key in SCHEMA:
    DEFAULTS.setdefault(_key.section, {})[_key.key] = _key.default

# keys and values renamed in a release: the old name is refused with the new one
RENAMED = {
    "quality.descent": "descent.enabled",
    "quality.q_floor": "descent.q_floor",
    "quality.descent_beta": "descent.beta",
    "quality.descent_per_cell": "descent.per_cell",
    "quality.descent_seconds": "descent.seconds",
    "quality.descent_candidates": "descent.candidates",
}
RENAMED_VALUES = {("matches.mode", "cover"): "bounded"}


def stage_keys(stage):
    """The keys whose values a stage's cache key holds, in schema order."""
    return tuple(k.name for k in SCHEMA if stage in k.stages)


def _renamed(where, name):
    return InputError(f"{where}: {name} is now {RENAMED[name]} (the descent has its own section [descent]); "
                      "rename it")


def _coerce(text, key, item):
    if key.name == "candidates.clamps" and text == AUTO:
        return AUTO
    if key.kind == "bool":
        if text.lower() in ("true", "1", "yes"):
            return True
        if text.lower() in ("false", "0", "no"):
            return False
        raise InputError(f"--set {key.name}={text}: expected true or false")
    try:
        if key.kind == "int":
            return int(float(text)) if float(text).is_integer() else int(text)
        if key.kind == "float":
            return float(text)
    except ValueError:
        raise InputError(f"--set {key.name}={text}: expected a number") from None
    if key.kind == "zones":
        raise InputError(f"--set {item}: {key.name} is a list of tables; set it in a config file")
    return text


def load(path=None, overrides=()):
    """Load a config.

    Parameters
    ----------
    path : str or Path or None
        TOML file; None gives the defaults.
    overrides : sequence of str
        ``section.key=value`` strings applied after the file.

    Returns
    -------
    dict
        The validated config, every section and key present.
    """
    cfg = copy.deepcopy(DEFAULTS)
    if path is not None:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(f"{path}: config file not found") from None
        except tomllib.TOMLDecodeError as e:
            raise InputError(f"{path}: not valid TOML: {e}") from None
        for section, values in data.items():
            if section not in cfg or not isinstance(values, dict):
                raise InputError(f"{path}: unknown section [{section}]")
            for key, value in values.items():
                if f"{section}.{key}" in RENAMED:
                    raise _renamed(path, f"{section}.{key}")
                if key not in cfg[section]:
                    raise InputError(f"{path}: unknown key {section}.{key}")
                cfg[section][key] = value
    for item in overrides:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise InputError(f"--set {item}: expected section.key=value")
        name, text = item.split("=", 1)
        if name in RENAMED:
            raise _renamed(f"--set {item}", name)
        if name not in KEYS:
            raise InputError(f"--set {item}: unknown key {name}")
        key = KEYS[name]
        cfg[key.section][key.key] = _coerce(text, key, item)
    validate(cfg)
    return cfg


def _zones(zones):
    """Forbidden zones: ``{"part": name or "*", "box": [[x0,y0,z0], [x1,y1,z1]]}`` or
    ``{"part": ..., "sphere": [x, y, z, r]}``, in mm, part coordinates."""
    if not isinstance(zones, list):
        raise InputError("config boundary.forbidden: expected a list of [[boundary.forbidden]] tables")
    for i, z in enumerate(zones):
        where = f"config boundary.forbidden[{i}]"
        if not isinstance(z, dict) or not isinstance(z.get("part"), str) or not z["part"]:
            raise InputError(f"{where}: expected a table with part = \"name\" (or \"*\" for every part)")
        shapes = [k for k in ("box", "sphere") if k in z]
        extra = set(z) - {"part", "box", "sphere"}
        if len(shapes) != 1 or extra:
            raise InputError(f"{where}: expected exactly one of box = [[x0,y0,z0],[x1,y1,z1]] or "
                             f"sphere = [x,y,z,r]" + (f"; unknown keys {sorted(extra)}" if extra else ""))
        v = z[shapes[0]]
        try:
            arr = [[float(c) for c in row] for row in v] if shapes[0] == "box" else [float(c) for c in v]
        except (TypeError, ValueError):
            raise InputError(f"{where}: {shapes[0]} must hold numbers") from None
        if shapes[0] == "box":
            if len(arr) != 2 or any(len(r) != 3 for r in arr) or any(a > b for a, b in zip(*arr)):
                raise InputError(f"{where}: box must be [[x0,y0,z0],[x1,y1,z1]] with x0 <= x1, y0 <= y1, z0 <= z1")
        elif len(arr) != 4 or not arr[3] > 0:
            raise InputError(f"{where}: sphere must be [x, y, z, r] with r > 0")


def _choices_text(choices):
    """``'a' (meaning), 'b' (meaning) or 'c' (meaning)``."""
    items = [f"{v!r} ({m})" for v, m in choices.items()]
    return ", ".join(items[:-1]) + " or " + items[-1]


def _check(key, v):
    """Raise :class:`InputError` when value ``v`` of ``key`` is of the wrong type or out of range."""
    where = f"config {key.name} = {v!r}"
    if key.kind == "zones":
        _zones(v)
    elif key.kind == "bool":
        if not isinstance(v, bool):
            raise InputError(f"{where}: expected true or false")
    elif key.kind == "choice":
        if (key.name, v) in RENAMED_VALUES:
            raise InputError(f"{where}: renamed {RENAMED_VALUES[(key.name, v)]!r} (the same setting); set "
                             f"{key.name} = \"{RENAMED_VALUES[(key.name, v)]}\"")
        if v not in key.choices:
            raise InputError(f"{where}: expected {_choices_text(key.choices)}")
    elif key.name == "candidates.clamps":
        if v == AUTO:
            return
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or not key.lo <= v <= key.hi:
            raise InputError(f"{where}: expected a whole number of clamps from {key.lo} to {key.hi} (the cost "
                             "of the window grows as C(k, n) in the band's k triangles), or \"auto\" (the clamps "
                             "search)")
    else:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{where}: expected a number")
        if key.lo is not None and (v < key.lo or (key.lo_open and v == key.lo)):
            raise InputError(f"config {key.name} = {v}: must be {'>' if key.lo_open else '>='} {key.lo}")
        if key.hi is not None and v > key.hi:
            raise InputError(f"config {key.name} = {v}: must be <= {key.hi}")


def validate(cfg):
    """Raise :class:`InputError` naming the first bad value (in schema order); whole-number
    keys become ``int``."""
    for key in SCHEMA:
        _check(key, cfg[key.section][key.key])
    for key in SCHEMA:
        if key.kind == "int" and cfg[key.section][key.key] != AUTO:
            cfg[key.section][key.key] = int(cfg[key.section][key.key])


def rank_top(cfg):
    """How many grasps the cover's rank compares at most (pipeline.design.rank): none
    beyond the best by q for ``q``; ``cover.physics_top`` otherwise (with ``targets``, the
    grasps screened; ``cover.targets_top`` of them get a shell solve)."""
    return 1 if cfg["cover"]["rank"] == "q" else int(cfg["cover"]["physics_top"])


def digest(cfg):
    """A short hash of the config, for manifests and the nightly job."""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:16]


def _range_text(key):
    if key.kind == "choice":
        return ", ".join(f"`{v}`" for v in key.choices)
    if key.kind == "bool":
        return "`true`, `false`"
    if key.kind == "zones":
        return "a list of tables"
    parts = []
    if key.name == "candidates.clamps":
        return f"{key.lo:g} to {key.hi:g}, `{AUTO}`"
    if key.lo is not None:
        parts.append(f"{'>' if key.lo_open else '>='} {key.lo:g}")
    if key.hi is not None:
        parts.append(f"<= {key.hi:g}")
    return ", ".join(parts) or "any"


def _default_text(key):
    if isinstance(key.default, bool):
        return f"`{str(key.default).lower()}`"
    if isinstance(key.default, str):
        return f"`{key.default}`"
    if isinstance(key.default, list):
        return "`[]`"
    return f"{key.default:g}" if isinstance(key.default, float) else f"{key.default}"


def markdown():
    """``docs/config.md``: the reference of every key, generated from :data:`SCHEMA`."""
    lines = ["# Config keys", "",
             "<!-- generated from pipeline/core/config.py (SCHEMA) by `python -m pipeline.core.config`; "
             "tests/test_config.py checks it is current -->", "",
             "A run reads `configs/default.toml` (or `--config FILE`) and `--set section.key=value` overrides "
             "on top of the defaults below. `configs/paper.toml` reproduces the paper (eq. 2, beta = 2e6, no "
             "clamp spacing, m = 5, the single window); `configs/default.toml` is for real grippers.", "",
             "*Read by* names the stages whose cache key holds the key (`search`: the clamps search alone, "
             "`candidates.clamps = auto`, which runs every stage once per n; clamps.md): changing it recomputes "
             "those stages "
             "and every later one (see pipeline.md).", ""]
    for section in DEFAULTS:
        lines += [f"## [{section}]", "", "| key | default | type | range | read by | meaning |",
                  "|---|---|---|---|---|---|"]
        for key in (k for k in SCHEMA if k.section == section):
            meaning = key.meaning
            if key.choices:
                meaning += ": " + "; ".join(f"`{v}` {m}" for v, m in key.choices.items())
            lines.append(f"| `{key.name}` | {_default_text(key)} | {key.kind} | {_range_text(key)} | "
                         f"{', '.join(key.stages)} | {meaning} |")
        lines.append("")
    lines += ["## Renamed", "", "Refused with their new name (rename them in your config files):", "",
              "| old | new |", "|---|---|"]
    lines += [f"| `{old}` | `{new}` |" for old, new in RENAMED.items()]
    lines += [f"| `{name} = \"{old}\"` | `{name} = \"{new}\"` |" for (name, old), new in RENAMED_VALUES.items()]
    lines += ["", "## Forbidden zones", "",
              "In part coordinates (mm), one table each (`part = \"*\"` for every part):", "", "```toml",
              "[[boundary.forbidden]]", "part = \"door_1\"",
              "box = [[0, 0, -50], [120, 80, 50]]        # [[x0, y0, z0], [x1, y1, z1]]", "",
              "[[boundary.forbidden]]", "part = \"MMP.03.00.00.003_Motor_bracket\"",
              "sphere = [40, 20, 0, 15]                  # [x, y, z, radius]", "```", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown(), end="")

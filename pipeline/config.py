"""Run configuration: TOML files plus ``--set section.key=value`` overrides, validated.

Every key has a default here; a config file or an override may change any of them, and
an unknown key or a value of the wrong type is an :class:`~pipeline.errors.InputError`.
"""
import copy
import hashlib
import json
import tomllib
from pathlib import Path

from .errors import InputError

DEFAULTS = {
    "mesh": {"units": "mm", "edge_length": 10.0, "thin_ratio": 0.05, "cad_timeout_s": 300.0},
    "boundary": {"layers": 5, "forbidden": []},
    "quality": {
        "measure": "trace",
        "beta": 200000,
        "histogram_bins": 8192,
        "sample_size": 1000000,
        "seed": 0,
        "descent": True,
        "q_floor": 0.5,
        "descent_beta": 200000,
        "descent_per_cell": 4,
        "descent_seconds": 600.0,
        "descent_candidates": 4000000,
    },
    "candidates": {
        "clamps": 3,
        "min_clamp_spacing": 50.0,
        "min_height_ratio": 0.05,
        "max_memory_gib": 6.0,
    },
    "matches": {"distance_tolerance": 0.05, "friction": 0.7, "mode": "cover", "bins_per_range": 4,
                "memory_gib": 4.0, "position_tolerance_mm": 0.0},
    "cover": {"rank": "q", "physics_top": 200},
    "verify": {"surface_tolerance": 1e-6},
    "physics": {"cone_edges": 8, "acceleration_g": 1.0, "clamp_force_n": 500.0, "pad_radius_mm": 15.0,
                "youngs_modulus_gpa": 210.0, "poisson": 0.3, "density_kg_m3": 7850.0, "thickness_mm": 1.0},
}

UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
MEASURES = ("paper", "trace")
MATCH_MODES = ("cover", "full")
MAX_CLAMPS = 6
RANKS = ("q", "epsilon", "sag", "load")


def _coerce(text, like, key):
    if isinstance(like, bool):
        if text.lower() in ("true", "1", "yes"):
            return True
        if text.lower() in ("false", "0", "no"):
            return False
        raise InputError(f"--set {key}={text}: expected true or false")
    try:
        if isinstance(like, int):
            return int(float(text)) if float(text).is_integer() else int(text)
        if isinstance(like, float):
            return float(text)
    except ValueError:
        raise InputError(f"--set {key}={text}: expected a number") from None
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
                if key not in cfg[section]:
                    raise InputError(f"{path}: unknown key {section}.{key}")
                cfg[section][key] = value
    for item in overrides:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise InputError(f"--set {item}: expected section.key=value")
        key, text = item.split("=", 1)
        section, name = key.split(".", 1)
        if section not in cfg or name not in cfg[section]:
            raise InputError(f"--set {item}: unknown key {key}")
        if isinstance(DEFAULTS[section][name], list):
            raise InputError(f"--set {item}: {key} is a list of tables; set it in a config file")
        cfg[section][name] = _coerce(text, DEFAULTS[section][name], key)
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


def validate(cfg):
    """Raise :class:`InputError` naming the first bad value."""

    def number(section, key, lo=None, lo_open=False, hi=None):
        v = cfg[section][key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"config {section}.{key} = {v!r}: expected a number")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise InputError(f"config {section}.{key} = {v}: must be {'>' if lo_open else '>='} {lo}")
        if hi is not None and v > hi:
            raise InputError(f"config {section}.{key} = {v}: must be <= {hi}")

    if cfg["mesh"]["units"] not in UNITS:
        raise InputError(f"config mesh.units = {cfg['mesh']['units']!r}: expected one of {sorted(UNITS)}")
    number("mesh", "edge_length", 0, lo_open=True)
    number("mesh", "thin_ratio", 0, lo_open=True, hi=1.0)
    number("mesh", "cad_timeout_s", 0, lo_open=True)
    number("boundary", "layers", 1)
    _zones(cfg["boundary"]["forbidden"])
    if cfg["quality"]["measure"] not in MEASURES:
        raise InputError(f"config quality.measure = {cfg['quality']['measure']!r}: expected 'paper' or 'trace'")
    number("quality", "beta", 1)
    number("quality", "histogram_bins", 16, hi=1 << 16)
    number("quality", "sample_size", 1000)
    if not isinstance(cfg["quality"]["descent"], bool):
        raise InputError(f"config quality.descent = {cfg['quality']['descent']!r}: expected true or false")
    number("quality", "q_floor", 0, lo_open=True, hi=1.0)
    number("quality", "descent_beta", 1)
    number("quality", "descent_per_cell", 1, hi=64)
    number("quality", "descent_seconds", 0)
    number("quality", "descent_candidates", 1)
    c = cfg["candidates"]["clamps"]
    if isinstance(c, bool) or not isinstance(c, (int, float)) or c != int(c) or not 3 <= c <= MAX_CLAMPS:
        raise InputError(f"config candidates.clamps = {c!r}: expected a whole number of clamps from 3 to "
                         f"{MAX_CLAMPS} (the cost of the window grows as C(k, n) in the band's k triangles)")
    number("candidates", "min_clamp_spacing", 0)
    number("candidates", "min_height_ratio", 0, hi=0.86)
    number("candidates", "max_memory_gib", 0, lo_open=True)
    number("matches", "distance_tolerance", 0, lo_open=True, hi=0.5)
    number("matches", "friction", 0, lo_open=True)
    if cfg["matches"]["mode"] not in MATCH_MODES:
        raise InputError(f"config matches.mode = {cfg['matches']['mode']!r}: expected 'cover' (search the "
                         "grasps the cover can choose) or 'full' (every candidate's best match, for ad-hoc SQL)")
    number("matches", "bins_per_range", 2, hi=16)
    number("matches", "memory_gib", 0, lo_open=True)
    number("matches", "position_tolerance_mm", 0)
    number("verify", "surface_tolerance", 0, lo_open=True)
    if cfg["cover"]["rank"] not in RANKS:
        raise InputError(f"config cover.rank = {cfg['cover']['rank']!r}: expected 'q' (the paper: the best "
                         "worst-part VBQM), 'epsilon', 'sag' or 'load' (the best worst-part value of the physics, "
                         "among the grasps the cover may choose)")
    number("cover", "physics_top", 1, hi=100000)
    number("physics", "cone_edges", 3, hi=64)
    number("physics", "acceleration_g", 0)
    number("physics", "clamp_force_n", 0, lo_open=True)
    number("physics", "pad_radius_mm", 0, lo_open=True)
    number("physics", "youngs_modulus_gpa", 0, lo_open=True)
    number("physics", "poisson", 0, hi=0.49)
    number("physics", "density_kg_m3", 0, lo_open=True)
    number("physics", "thickness_mm", 0, lo_open=True)
    for section, key in (("boundary", "layers"), ("quality", "beta"), ("quality", "histogram_bins"),
                         ("quality", "sample_size"), ("quality", "seed"),
                         ("quality", "descent_beta"), ("quality", "descent_candidates"),
                         ("quality", "descent_per_cell"), ("matches", "bins_per_range"),
                         ("candidates", "clamps"), ("cover", "physics_top"), ("physics", "cone_edges")):
        cfg[section][key] = int(cfg[section][key])


def digest(cfg):
    """A short hash of the config, for manifests and the nightly job."""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:16]

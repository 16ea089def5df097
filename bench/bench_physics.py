"""Physics of a grasp: what it costs and what it says, on every shared family.

    .venv/bin/python bench/bench_physics.py design [--repeat 3]   # seconds added to a run
    .venv/bin/python bench/bench_physics.py rank                  # cover.rank by physics
    .venv/bin/python bench/bench_physics.py shell [--family ...]   # the shell sag: cost, plate, refinement

``design`` runs each family (its own config, a fresh process per repeat) and reports the
seconds the design stage spends in physics (epsilon, loads, sag, position error of every
placement) against the whole run, medians, and every placement's values. ``rank`` runs
doors4 (default config) with ``cover.rank`` = q, epsilon, sag and load and reports the
cover and join seconds and the chosen grasp's worst-part values. ``shell`` runs each
family once (default: the shell sag) and reports the design stage's physics seconds,
each placement's shell sag against the plate's on the same placement, and the
refinement check: the shell sag again with ``physics.shell_refine = 1`` (every triangle
of the shell's mesh split into four, the contact on the middle child), and the change,
and, with the graded mesh (``physics.shell_mesh``), the sag on the part's own
triangulation and its seconds. Results
go to ``bench/out/physics.json``.
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
sys.path.insert(0, str(ROOT))

FAMILIES = {
    "doors4 paper": (SHARED / "parts/doors4", "configs/paper.toml", []),
    "doors4 default": (SHARED / "parts/doors4", "configs/default.toml", []),
    "blanks4 default": (SHARED / "parts/blanks4", "configs/default.toml", []),
    "step3 default": (SHARED / "parts/step3", "configs/default.toml", []),
    "brackets3 default": (SHARED / "parts/brackets3", "configs/default.toml", []),
    "openamr default": (SHARED / "real/openamr", "configs/default.toml", []),
    "shells default": (SHARED / "real/shells", "configs/default.toml", []),
}


def _run(parts, config, sets, out):
    cmd = [str(ROOT / ".venv/bin/python"), "-m", "pipeline", "run", str(parts), "--config", str(ROOT / config),
           "--out", str(out), "--quiet"] + [a for s in sets for a in ("--set", s)]
    t = time.perf_counter()
    rc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t
    if rc.returncode != 0:
        return {"rc": rc.returncode, "error": rc.stderr.strip().splitlines()[-1:], "wall": wall}
    r = json.loads((out / "run.json").read_text())
    doc = json.loads((out / "design.json").read_text())
    return {"rc": 0, "wall": wall, "total": r["seconds"]["total"], "seconds": r["seconds"],
            "physics_design": r["physics"]["design_seconds"], "rank": r["physics"]["rank"], "doc": doc}


def _placements(doc):
    rows = []
    for gi, g in enumerate(doc["grasps"]):
        for name, pl in g["placements"].items():
            rows.append({"grasp": gi, "part": name, "mass_kg": pl["mass_kg"], "thickness_mm": pl["thickness_mm"],
                         "epsilon": pl["epsilon"], "epsilon_reason": pl["epsilon_reason"],
                         "largest_load_n": max(pl["clamp_load_n"]) if pl["clamp_load_n"] else None,
                         "load_direction": pl["load_direction"], "safety_factor": pl["safety_factor"],
                         "sag_mm": pl["sag_mm"], "flat": "flat sheet" in pl["sag_model"],
                         "sag_model": pl["sag_model"],
                         "held_area_fraction": pl["sag_held_area_fraction"],
                         "position_error_mm": max(pl["position_error_mm"])})
    return rows


def _families(only):
    """``(label, (parts, config, sets))`` of :data:`FAMILIES`, those of ``only`` when given,
    each whose parts folder is here.

    Raises
    ------
    SystemExit
        ``only`` names a label that is not one of :data:`FAMILIES` (they are listed).
    """
    unknown = sorted(set(only or ()) - set(FAMILIES))
    if unknown:
        raise SystemExit(f"--family {', '.join(unknown)}: no such family; the families are "
                         + ", ".join(repr(k) for k in FAMILIES))
    for label, family in FAMILIES.items():
        if only and label not in only:
            continue
        if not family[0].is_dir():
            print(f"{label}: {family[0]} is absent, skipped", flush=True)
            continue
        yield label, family


def design(repeat, only=None):
    out = {}
    for label, (parts, config, sets) in _families(only):
        runs = []
        with tempfile.TemporaryDirectory() as tmp:
            for i in range(repeat):
                runs.append(_run(parts, config, sets, Path(tmp) / f"r{i}"))
        if any(r["rc"] for r in runs):
            print(f"{label}: failed: {runs[0].get('error')}", flush=True)
            out[label] = {"failed": runs[0].get("error")}
            continue
        phys = statistics.median(r["physics_design"] for r in runs)
        total = statistics.median(r["total"] for r in runs)
        rows = _placements(runs[0]["doc"])
        out[label] = {"physics_seconds": phys, "total_seconds": total, "share": phys / total,
                      "design_seconds": statistics.median(r["seconds"]["design"] for r in runs),
                      "repeats": repeat, "placements": rows}
        print(f"{label}: physics {phys:.2f} s of {total:.1f} s ({100 * phys / total:.1f} %, median of {repeat}), "
              f"{len(rows)} placements", flush=True)
        for r in rows:
            eps = f"{r['epsilon']:.4f}" if not r["epsilon_reason"] else f"0 ({r['epsilon_reason']})"
            load = f"{r['largest_load_n']:.1f} N ({r['load_direction']})" if r["largest_load_n"] else "not held"
            sag = "no sag" if r["sag_mm"] is None else f"{r['sag_mm']:.2f} mm"
            print(f"    grasp {r['grasp']} {r['part']}: {r['mass_kg']:.3f} kg, t {r['thickness_mm']:.2f} mm; "
                  f"epsilon {eps}; largest load {load}, safety factor {r['safety_factor']:.1f}; sag "
                  f"{sag} ({r['sag_model'][:30]}, {100 * (r['held_area_fraction'] or 0):.0f} % "
                  f"of the area modelled); position error {r['position_error_mm']:.2f} mm", flush=True)
    return out


def rank(repeat):
    out = {}
    parts = SHARED / "parts/doors4"
    for by in ("q", "epsilon", "sag", "load"):
        runs = []
        with tempfile.TemporaryDirectory() as tmp:
            for i in range(repeat):
                runs.append(_run(parts, "configs/default.toml", [f"cover.rank={by}"], Path(tmp) / f"r{i}"))
        if any(r["rc"] for r in runs):
            print(f"doors4 default, cover.rank={by}: failed: {runs[0].get('error')}", flush=True)
            continue
        rows = _placements(runs[0]["doc"])
        m = {k: statistics.median(r["seconds"][k] for r in runs) for k in ("matches", "cover", "design", "total")}
        worst = {"epsilon": min(r["epsilon"] for r in rows), "sag_mm": max(r["sag_mm"] for r in rows),
                 "safety_factor": min(r["safety_factor"] for r in rows),
                 "worst_q": runs[0]["doc"]["grasps"][0]["worst_q"]}
        out[f"doors4 default rank={by}"] = {"seconds": m, "evaluated": runs[0]["rank"]["evaluated"],
                                             "worst": worst, "repeats": repeat}
        print(f"doors4 default, cover.rank={by}: matches {m['matches']:.1f} s, cover {m['cover']:.1f} s, "
              f"total {m['total']:.1f} s (median of {repeat}); {runs[0]['rank']['evaluated']} grasps evaluated; "
              f"chosen: worst q {worst['worst_q']:.4f}, least epsilon {worst['epsilon']:.4f}, largest sag "
              f"{worst['sag_mm']:.1f} mm, least safety factor {worst['safety_factor']:.1f}", flush=True)
    return out


def shell(only=None):
    from pipeline.core import config
    from pipeline.design import physics
    from pipeline.mesh import parts as parts_mod

    out = {}
    for label, (parts, cfg_path, sets) in _families(only):
        with tempfile.TemporaryDirectory() as tmp:
            r = _run(parts, cfg_path, sets, Path(tmp) / "r")
        if r["rc"]:
            print(f"{label}: failed: {r.get('error')}", flush=True)
            out[f"{label} shell"] = {"failed": r.get("error")}
            continue
        cfg = config.load(ROOT / cfg_path, sets)
        fine_cfg = config.load(ROOT / cfg_path, sets + ["physics.shell_refine=1"])
        own_cfg = config.load(ROOT / cfg_path, sets + ["physics.shell_mesh=part"])
        files = {p.stem: p for p in parts_mod.discover(parts)}
        rows = []
        for gi, g in enumerate(r["doc"]["grasps"]):
            for name, pl in g["placements"].items():
                part = parts_mod.load(files[name], cfg)
                thick = physics.thickness_mm(part, cfg)
                pts, faces = np.array(pl["points"]), np.array(pl["faces"])
                plate = physics.Plate(part, cfg).sag(pts, faces)["sag_mm"]
                gravity = -np.array(pl["transform"])[2, :3]
                t = time.perf_counter()
                again = _shell_sag(part, fine_cfg, thick, pts, faces, gravity)
                refined_s = time.perf_counter() - t
                t = time.perf_counter()
                own = (_shell_sag(part, own_cfg, thick, pts, faces, gravity)
                       if cfg["physics"]["shell_mesh"] != "part" else pl["sag_mm"])
                row = {"grasp": gi, "part": name, "triangles": len(part.faces), "shell_mm": pl["sag_mm"],
                       "sag_model": pl["sag_model"], "plate_mm": plate, "refined_mm": again,
                       "refined_seconds": refined_s, "part_mesh_mm": own, "part_mesh_seconds": time.perf_counter() - t,
                       "change": None if again is None or not pl["sag_mm"] else again / pl["sag_mm"] - 1}
                rows.append(row)
                ch = "-" if row["change"] is None else f"{100 * row['change']:+.1f} %"
                print(f"    grasp {gi} {name} ({len(part.faces)} triangles): shell {pl['sag_mm']} mm "
                      f"({pl['sag_model'].split(', on ')[-1]}), on the part's triangulation {own} mm "
                      f"({row['part_mesh_seconds']:.1f} s), plate {plate} mm; refined x4 {again} mm ({ch}, "
                      f"{refined_s:.1f} s)", flush=True)
        out[f"{label} shell"] = {"physics_seconds": r["physics_design"], "design_seconds": r["seconds"]["design"],
                                 "total_seconds": r["total"], "placements": rows}
        worst = max((abs(x["change"]) for x in rows if x["change"] is not None), default=None)
        print(f"{label}: design physics {r['physics_design']:.1f} s (design stage {r['seconds']['design']:.1f} s, "
              f"run {r['total']:.1f} s); {len(rows)} placements; largest refinement change "
              f"{'-' if worst is None else f'{100 * worst:.1f} %'}", flush=True)
    return out


def _shell_sag(part, cfg, thickness, points, faces, gravity):
    """The shell sag of one placement as the run computes it (``physics.shell_mesh``), or
    None when the solve fails (printed)."""
    from pipeline.design import shell as shells

    cfg = {**cfg, "physics": {**cfg["physics"], "solver_timeout_s": 600.0}}
    try:
        if cfg["physics"]["shell_mesh"] == "graded":
            return shells.graded_sag(part, cfg, thickness, points, faces, gravity)["sag_mm"]
        return shells.Shell(part, cfg, thickness).sag(points, faces, gravity)["sag_mm"]
    except shells.SolverError as e:
        print(f"    {part.name}: the solve failed: {e}", flush=True)
        return None


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("design", "rank", "shell"))
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--family", action="append", help="design: only these labels (default: all)")
    a = ap.parse_args(argv)
    if not (SHARED / "parts").is_dir():
        sys.exit(f"{SHARED}/parts is absent")
    res = (design(a.repeat, a.family) if a.what == "design" else rank(a.repeat) if a.what == "rank"
           else shell(a.family))
    path = ROOT / "bench/out/physics.json"
    path.parent.mkdir(exist_ok=True)
    old = json.loads(path.read_text()) if path.exists() else {}
    old.update(res)
    path.write_text(json.dumps(old, indent=2))


if __name__ == "__main__":
    main()

"""Physics of a grasp: what it costs and what it says, on every shared family.

    .venv/bin/python bench/bench_physics.py design [--repeat 3]   # seconds added to a run
    .venv/bin/python bench/bench_physics.py rank                  # cover.rank by physics

``design`` runs each family (its own config, a fresh process per repeat) and reports the
seconds the design stage spends in physics (epsilon, loads, sag, position error of every
placement) against the whole run, medians, and every placement's values. ``rank`` runs
doors4 (default config) with ``cover.rank`` = q, epsilon, sag and load and reports the
cover and join seconds and the chosen grasp's worst-part values. Results go to
``bench/out/physics.json``.
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"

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
                         "held_area_fraction": pl["sag_held_area_fraction"],
                         "position_error_mm": max(pl["position_error_mm"])})
    return rows


def design(repeat, only=None):
    out = {}
    for label, (parts, config, sets) in FAMILIES.items():
        if only and label not in only:
            continue
        if not parts.is_dir():
            print(f"{label}: {parts} is absent, skipped", flush=True)
            continue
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
            sag = "no plate value" if r["sag_mm"] is None else f"{r['sag_mm']:.2f} mm"
            print(f"    grasp {r['grasp']} {r['part']}: {r['mass_kg']:.3f} kg, t {r['thickness_mm']:.2f} mm; "
                  f"epsilon {eps}; largest load {load}, safety factor {r['safety_factor']:.1f}; sag "
                  f"{sag} ({'flat' if r['flat'] else 'not flat'}, {100 * r['held_area_fraction']:.0f} % "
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


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("design", "rank"))
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--family", action="append", help="design: only these labels (default: all)")
    a = ap.parse_args(argv)
    if not (SHARED / "parts").is_dir():
        sys.exit(f"{SHARED}/parts is absent")
    res = design(a.repeat, a.family) if a.what == "design" else rank(a.repeat)
    path = ROOT / "bench/out/physics.json"
    path.parent.mkdir(exist_ok=True)
    old = json.loads(path.read_text()) if path.exists() else {}
    old.update(res)
    path.write_text(json.dumps(old, indent=2))


if __name__ == "__main__":
    main()

"""Ray on one machine: what ``--ray`` costs against a local run, and the speed-up model.

    .venv/bin/python bench/bench_ray.py nightly            # 6 shared families: local vs a local Ray cluster
    .venv/bin/python bench/bench_ray.py doors4 --repeat 3  # doors4, paper config: local vs --ray (medians)

The bench starts its own cluster (``ray start --head`` on 127.0.0.1 with every CPU of
this machine, in its own temp folder) and stops only it. Every run is a fresh process
into a fresh folder; local and Ray runs alternate, after an untimed warm-up run (the
first run of a checkout compiles numba's cache). ``doors4`` also fits the README's
speed-up model to the local run's stage seconds (:func:`model`). Results go to
``bench/out/ray.json`` (merged with what is there).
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
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
PY = str(ROOT / ".venv/bin/python")
FAMILIES = {"blanks4": SHARED / "parts/blanks4", "brackets3": SHARED / "parts/brackets3",
            "doors4": SHARED / "parts/doors4", "step3": SHARED / "parts/step3",
            "openamr": SHARED / "real/openamr", "shells": SHARED / "real/shells"}
from local_cluster import LocalCluster  # noqa: E402

PER_PART = ("parts", "boundary", "quality", "candidates")     # a Ray task per part
SERIAL = ("cover", "design", "report")                        # on the driver


def _timed(cmd):
    t = time.perf_counter()
    rc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    return rc, time.perf_counter() - t


def run_family(parts, config, out, ray=None):
    cmd = [PY, "-m", "pipeline", "run", str(parts), "--config", str(ROOT / config), "--out", str(out), "--quiet"]
    rc, wall = _timed(cmd + (["--ray", ray] if ray else []))
    r = json.loads((out / "run.json").read_text())
    return {"rc": rc, "wall": wall, "seconds": r["seconds"], "parts": len(r["parts"]), "grasps": r["grasps"]}


def model(seconds, parts, nodes, overhead=0.0):
    """Expected wall seconds of one family on ``nodes`` nodes (the local run's ``seconds``
    per stage, on one machine like this one): the per-part stages split over
    min(nodes, parts) (one part's enumeration never splits), the join over ``nodes``
    ranges, the cover, design and report serial on the driver, plus Ray's ``overhead``
    (measured: the Ray run's total less the local run's, on this machine).

    ``T(N) = S + P / min(N, parts) + J / N + O``
    """
    p = sum(seconds[s] for s in PER_PART)
    j = seconds["matches"]
    s = sum(seconds[x] for x in SERIAL)
    return s + p / min(nodes, parts) + j / nodes + overhead


def doors4(args, results):
    runs = {"local": [], "ray": []}
    with LocalCluster(nodes=1) as c, tempfile.TemporaryDirectory() as tmp:
        run_family(FAMILIES["doors4"], "configs/paper.toml", Path(tmp) / "warm-up")   # numba's cache
        for i in range(args.repeat):
            for how in ("local", "ray"):
                out = Path(tmp) / f"{how}-{i}"
                runs[how].append(run_family(FAMILIES["doors4"], "configs/paper.toml", out,
                                            c.address if how == "ray" else None))
                print(how, i, f"{runs[how][-1]['wall']:.1f} s", flush=True)
    med = {how: {"wall": statistics.median(r["wall"] for r in rs),
                 "seconds": {s: statistics.median(r["seconds"][s] for r in rs) for s in rs[0]["seconds"]},
                 "rc": [r["rc"] for r in rs]} for how, rs in runs.items()}
    med["ratio_ray_to_local"] = med["ray"]["wall"] / med["local"]["wall"]
    parts = runs["local"][0]["parts"]
    med["overhead_seconds"] = med["ray"]["seconds"]["total"] - med["local"]["seconds"]["total"]
    med["model_seconds"] = {n: model(med["local"]["seconds"], parts, n, med["overhead_seconds"])
                            for n in (1, 2, 4, 8, 16)}
    med["model_speedup_vs_local"] = {n: med["local"]["seconds"]["total"] / t for n, t in med["model_seconds"].items()}
    med["repeats"] = args.repeat
    results["doors4 paper"] = med
    print(json.dumps(med, indent=1))


def nightly(args, results):
    with LocalCluster(nodes=1) as c, tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "families"
        root.mkdir()
        for name, folder in FAMILIES.items():
            (root / name).symlink_to(folder)
        walls = {"local": [], "ray": []}
        per_family = {}
        for i in range(args.repeat):
            for how in ("local", "ray"):
                out = Path(tmp) / f"{how}-{i}"
                cmd = [PY, "jobs/nightly.py", str(root), "--out", str(out), "--quiet"]
                rc, wall = _timed(cmd + (["--ray", c.address] if how == "ray" else []))
                walls[how].append(wall)
                rows = json.loads((out / "nightly.json").read_text())
                per_family[how] = {r["family"]: {"status": r["status"], "seconds": r["seconds"]} for r in rows}
                print(how, i, f"{wall:.1f} s, rc {rc}", flush=True)
    med = {how: statistics.median(w) for how, w in walls.items()}
    local_sum = sum(f["seconds"] for f in per_family["local"].values())
    longest = max(f["seconds"] for f in per_family["local"].values())
    results["nightly 6 families"] = {
        "wall_local": med["local"], "wall_ray": med["ray"], "ratio_ray_to_local": med["ray"] / med["local"],
        "families": per_family, "repeats": args.repeat,
        # families are independent: N nodes run them N at a time, never faster than the longest
        "model_seconds": {n: max(local_sum / n, longest) for n in (1, 2, 4, 8, 16)}}
    print(json.dumps(results["nightly 6 families"], indent=1))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=["nightly", "doors4"])
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    path = ROOT / "bench" / "out" / "ray.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    {"nightly": nightly, "doors4": doors4}[args.what](args, results)
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    sys.exit(main())

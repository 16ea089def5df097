"""What the report's figures cost (medians): the report stage with ``report.figures`` on and
off, on every shared family and the example family.

    .venv/bin/python bench/bench_report.py --repeat 3
    .venv/bin/python bench/bench_report.py --families plates,doors4 --repeat 5

Each family is run once with the figures off (a fresh process, its config: doors4 the
paper's, the others the default). Then, per repeat, the run folder is copied and run
again with the figures on and with them off: only the report stage recomputes (its key
holds ``report.figures``), so its seconds (``run.json``) are what the figures cost, the
band figures included (a folder without them draws them). Prints per family the parts,
the first run's total, and the report stage's median seconds on and off, with the PNGs
drawn. Results go to ``bench/out/report.json``.
"""
import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared"
FAMILIES = {   # name -> (parts folder, config)
    "plates": (ROOT / "examples" / "plates", ROOT / "configs" / "default.toml"),
    "doors4": (SHARED / "parts" / "doors4", ROOT / "configs" / "paper.toml"),
    "step3": (SHARED / "parts" / "step3", ROOT / "configs" / "default.toml"),
    "blanks4": (SHARED / "parts" / "blanks4", ROOT / "configs" / "default.toml"),
    "openamr": (SHARED / "real" / "openamr", ROOT / "configs" / "default.toml"),
}


def _run(parts, config, out, figures):
    """One run in a fresh process; its run.json."""
    cmd = [str(ROOT / ".venv/bin/python"), "-m", "pipeline", "run", str(parts), "--config", str(config),
           "--out", str(out), "--quiet", "--set", f"report.figures={'true' if figures else 'false'}"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode not in (0, 3):
        sys.exit(f"{parts}: exit {proc.returncode}: {proc.stderr[-2000:]}")
    return json.loads((out / "run.json").read_text())


def family(name, repeat, work):
    parts, config = FAMILIES[name]
    if name == "plates" and not parts.is_dir():
        subprocess.run([str(ROOT / ".venv/bin/python"), "-m", "pipeline", "example", str(parts)], cwd=ROOT, check=True)
    if not parts.is_dir():
        sys.exit(f"{parts}: not found (the shared families are beside the project, in ../shared)")
    base = work / name / "base"
    first = _run(parts, config, base, figures=False)
    seconds = {True: [], False: []}
    pngs = 0
    for i in range(repeat):
        for figures in (True, False):
            out = work / name / f"{i}-{figures}"
            shutil.copytree(base, out)
            seconds[figures].append(_run(parts, config, out, figures)["seconds"]["report"])
            if figures:
                pngs = len(list((out / "figures").rglob("*.png")))
            shutil.rmtree(out)
    return {"parts": len(first["parts"]), "total_s_without_figures": first["seconds"]["total"], "pngs": pngs,
            "report_s_figures_on": statistics.median(seconds[True]),
            "report_s_figures_off": statistics.median(seconds[False]),
            "runs": {"on": seconds[True], "off": seconds[False]}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    results = {}
    with tempfile.TemporaryDirectory(prefix="smcog-bench-report-") as tmp:
        for name in args.families.split(","):
            r = results[name] = family(name, args.repeat, Path(tmp))
            print(f"{name:8s} {r['parts']:2d} parts, run {r['total_s_without_figures']:6.1f} s without figures; "
                  f"report {r['report_s_figures_on']:5.1f} s with {r['pngs']} PNGs, "
                  f"{r['report_s_figures_off']:4.1f} s without (medians of {args.repeat})", flush=True)
    out = ROOT / "bench" / "out" / "report.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"results: {out}")


if __name__ == "__main__":
    main()

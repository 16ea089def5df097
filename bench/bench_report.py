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

``--many N`` instead times the report's figures and page on N flat plates
(``examples.write_many_family``, issue 25's family size) in this process, one core
(``Drawer(workers=1)``, one figure after another) against every core (``Drawer()``), by
turns, from one run folder:

    .venv/bin/python bench/bench_report.py --many 40 --repeat 3
"""
import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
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


def drawers(size, repeat, work):
    """Median seconds of the band figures, the report's figures and its page on ``size``
    plates, drawn on one core and on every core (see the module docstring)."""
    sys.path.insert(0, str(ROOT))
    import pyarrow.parquet as pq

    from pipeline.core import config, store
    from pipeline.mesh import examples, parts
    from pipeline.output import figures, report

    folder = work / "many"
    examples.write_many_family(folder, size)
    _run(folder, ROOT / "configs" / "default.toml", work / "run", figures=False)
    out = (work / "run" / "current").resolve()
    cfg = config.load(ROOT / "configs" / "default.toml", [])
    loaded = [parts.load(f, cfg) for f in sorted(folder.iterdir())]
    tables = {p.name: pq.read_table(out / "boundary" / store.part_dir(p.name) / "data.parquet") for p in loaded}
    bands = {n: {c: t[c].to_numpy() for c in t.column_names} for n, t in tables.items()}
    result, doc = (json.loads((out / f).read_text()) for f in ("run.json", "design.json"))
    seconds = {"one core": [], "every core": []}
    for _ in range(repeat):
        for label, workers in (("one core", 1), ("every core", None)):
            t = time.perf_counter()
            drawer = figures.Drawer(workers=workers)
            for p in loaded:
                drawer.add(figures.boundary_band, p, bands[p.name], figures.boundary_path(out, p.name))
            report.write(out, loaded, result, doc, draw=True, drawer=drawer)
            seconds[label].append(time.perf_counter() - t)
    pngs = len(list((out / "figures").rglob("*.png")))
    return {"parts": size, "pngs": pngs, "workers": figures.Drawer().workers,
            **{f"{k}_s": statistics.median(v) for k, v in seconds.items()}, "runs": seconds}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--many", type=int, default=0, help="time the figures on this many plates, one core "
                                                         "against every core")
    args = ap.parse_args(argv)
    if args.many:
        with tempfile.TemporaryDirectory(prefix="smcog-bench-report-") as tmp:
            r = drawers(args.many, args.repeat, Path(tmp))
        print(f"{r['parts']} plates, {r['pngs']} PNGs: figures and page {r['one core_s']:.1f} s on one core, "
              f"{r['every core_s']:.1f} s on {r['workers']} ({r['one core_s'] / r['every core_s']:.2f}x; "
              f"medians of {args.repeat})")
        out = ROOT / "bench" / "out" / "report_drawers.json"
        out.parent.mkdir(exist_ok=True)
        out.write_text(json.dumps(r, indent=2))
        return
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

"""Benchmark of the join's size estimate (issue 25, part 5): before step 11 builds a
level's lists, :func:`pipeline.join.matches.list_estimate` estimates their members from
the groups and the sub-cells they reach, and the join stops with exit 6 when that
estimate times :func:`pipeline.join.matches.list_row_bytes` passes
``matches.LIST_FAR`` times ``matches.memory_gib``.

One run per family, default config (the plate sag and no figures: the join is what is
measured), each in a fresh run folder. It prints per family every list the join built
(``run.json["matches_lists"]``): the members, the estimate and the estimated bytes; then
the range of the estimate over the members on the lists of at least ``--min-members``
members, and the largest ratio on the smaller ones.

    .venv/bin/python bench/bench_join_size.py [--families doors4,blanks4,step3,brackets3,openamr,shells]
        [--set KEY=VALUE ...] [--min-members 10000] [--out bench/out/join_size.json]
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from families import FAMILIES  # noqa: E402



def one(name, sets):
    from pipeline import run
    from pipeline.core import config

    cfg = config.load(ROOT / "configs" / "default.toml",
                      ["physics.sag_model=plate", "report.figures=false"] + list(sets))
    with tempfile.TemporaryDirectory(prefix=f"join-size-{name}-") as tmp:
        t = time.perf_counter()
        result = run.run(FAMILIES[name], Path(tmp) / "r", cfg, log=lambda m: None)
        return {"family": name, "seconds": time.perf_counter() - t, "matches_seconds": result["seconds"]["matches"],
                "lists": result["matches_lists"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--min-members", type=int, default=10000)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "join_size.json"))
    args = ap.parse_args()
    rows = []
    print("| family | lists | largest list (members) | its estimate (MiB) | estimate / members, lists >= min | "
          "largest estimate / members, smaller lists |")
    print("|---|---|---|---|---|---|")
    for name in args.families.split(","):
        r = one(name, args.sets)
        rows.append(r)
        big = [x for x in r["lists"] if x["members"] >= args.min_members]
        small = [x for x in r["lists"] if 0 < x["members"] < args.min_members]
        ratio = [x["estimate"] / x["members"] for x in big]
        span = lambda v: f"{min(v):.2f}-{max(v):.2f}" if v else "-"
        top = max(r["lists"], key=lambda x: x["members"], default=None)
        print(f"| {name} | {len(r['lists'])} ({len(big)} of >= {args.min_members:,}) | "
              f"{top['members'] if top else 0:,} | {top['bytes_estimate'] / 2**20 if top else 0:.1f} | {span(ratio)} | "
              f"{max((x['estimate'] / x['members'] for x in small), default=0):.1f} |", flush=True)
        for x in r["lists"]:
            print(f"    members {x['members']:,}, estimate {x['estimate']:,.0f}, "
                  f"estimated bytes {x['bytes_estimate']:,.0f}", file=sys.stderr)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()

"""Batch entry point: design a gripper for one family folder, quietly, for schedulers.

    .venv/bin/python jobs/run_family.py PARTS_DIR OUT_DIR [--config FILE] [--set k=v ...]

Same exit status as ``python -m pipeline run``; the nightly job over many families
(issue 4) will build on this.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.cli import main  # noqa: E402

if __name__ == "__main__":
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    parts, out, rest = sys.argv[1], sys.argv[2], sys.argv[3:]
    if "--config" not in rest:
        rest = ["--config", str(Path(__file__).resolve().parent.parent / "configs" / "default.toml")] + rest
    sys.exit(main(["run", parts, "--out", out, "--quiet", *rest]))

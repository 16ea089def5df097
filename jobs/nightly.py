"""Nightly batch: design a gripper for every family folder under ROOT (for schedulers; the
same as ``smcog nightly``, see ``smcog nightly --help`` and docs/cluster.md).

    .venv/bin/python jobs/nightly.py ROOT [--out OUT] [--config FILE] [--set k=v ...] [--ray ADDRESS]
    make nightly ROOT=dir [OUT=dir] [ARGS="--ray ADDRESS"]
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["nightly", *sys.argv[1:]]))

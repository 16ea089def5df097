"""A pipeline module run in a fresh interpreter (``python -m pipeline...``), so that a
library that crashes or hangs on strange input (gmsh, OpenCASCADE) costs that input an
error message, not the run: the CAD mesher (:mod:`pipeline.mesh.cad`), the STEP writer
(:mod:`pipeline.design.export`) and the shell's remesh (:mod:`pipeline.design.remesh`).
"""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_module(module, args, timeout, writes):
    """Run ``python -m module *args`` with the repository on ``PYTHONPATH``; it must exit 0
    and write the file ``writes``.

    Returns
    -------
    str or None
        None when it did, else why not: its last line on stderr, or its exit status, or
        that it wrote no ``writes``.

    Raises
    ------
    subprocess.TimeoutExpired
        It ran past ``timeout`` seconds (it is killed).
    """
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env)
    if proc.returncode == 0 and Path(writes).exists():
        return None
    lines = [ln for ln in (proc.stderr or "").splitlines() if ln.strip()]
    if lines:
        return lines[-1].strip()
    return f"exit status {proc.returncode}" if proc.returncode else f"it wrote no {Path(writes).name}"

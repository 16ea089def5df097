"""smcog: common-gripper design for a family of sheet-metal parts (SM-COG).

The data flow, one module per stage, top to bottom:

parts -> boundary -> quality -> candidates -> features -> matches -> cover (rank) ->
design (physics, export) -> report (viewer)

Every stage writes Parquet under the run folder (see :mod:`pipeline.store`);
:func:`open_run` reads a run folder's tables back as polars LazyFrames. With ``--ray``,
:mod:`pipeline.cluster` runs each part's work, the join's ranges and the nightly's
families on a Ray cluster (:mod:`pipeline.spread`: where per-part work runs).
"""
import os as _os
from pathlib import Path as _Path

# numba caches compiled kernels here; it must be writable (a clean clone, CI, a read-only site).
_os.environ.setdefault(
    "NUMBA_CACHE_DIR",
    str(_Path(__file__).resolve().parent.parent / ".cache" / "numba"),
)

__version__ = "0.1.0"


def open_run(folder):
    """The tables of a run folder as polars LazyFrames (see :mod:`pipeline.api`)."""
    from .api import open_run as _open

    return _open(folder)

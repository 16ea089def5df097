"""smcog: common-gripper design for a family of sheet-metal parts (SM-COG).

The data flow, top to bottom, one sub-package per group of stages:

    mesh/     parts -> boundary                               (stages 1-2)
    search/   quality -> candidates (features)                (stages 3-4)
    join/     matches (the DuckDB join, the descent)          (stage 5)
    design/   cover (rank) -> design (physics) -> export      (stages 6-7)
    output/   report (figures, viewer); session (SQL), api    (stage 8, reading a run)
    core/     errors, config, store, progress, geometry, rule, sql, spread

:mod:`pipeline.run` is the table of stages (:data:`pipeline.run.STAGES`), :mod:`pipeline.clamps_search`
the loop that runs it once per number of clamps (``candidates.clamps = "auto"``), :mod:`pipeline.cli`
the ``smcog`` command, :mod:`pipeline.batch` the nightly and :mod:`pipeline.cluster` Ray.
Imports flow one way: cli, batch -> run -> output -> design -> join -> search -> mesh -> core
(``tests/test_architecture.py`` checks it).

Every stage writes Parquet under the run folder (see :mod:`pipeline.core.store`);
:func:`open_run` reads a run folder's tables back as polars LazyFrames.
"""
import os as _os
from pathlib import Path as _Path

# numba caches compiled kernels here; it must be writable (a clean clone, CI, a read-only
# site): the checkout's .cache, or for an installed package the user's cache folder
_CHECKOUT = _Path(__file__).resolve().parent.parent
_os.environ.setdefault(
    "NUMBA_CACHE_DIR",
    str((_CHECKOUT / ".cache" if (_CHECKOUT / "sql").is_dir() else _Path.home() / ".cache" / "smcog") / "numba"),
)

__version__ = "0.1.0"


def open_run(folder):
    """The tables of a run folder as polars LazyFrames (see :mod:`pipeline.output.api`)."""
    from .output.api import open_run as _open

    return _open(folder)

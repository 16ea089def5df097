"""A Python API over a run folder: one polars LazyFrame per table, read-only.

    from pipeline import open_run
    r = open_run("runs/plates")
    r.candidates.filter(pl.col("part") == "plate_hole").sort("q", descending=True).head(5).collect()

Each frame is ``polars.scan_parquet`` over the table's Parquet files
(:func:`pipeline.core.store.table_files`: a file, or one per part): the same data as the SQL
session's views (:mod:`pipeline.output.session`), named as they are, read lazily,
nothing written, all of one generation of the run folder (a rerun that completes meanwhile
changes nothing it reads; ``with open_run(...) as r:`` releases it at the end).
``r.summary`` is ``run.json``. A folder that is no run, or a run that
has not written a table yet, is an :class:`~pipeline.core.errors.InputError` naming the
folder and the missing stage.
"""
import json
from pathlib import Path

from ..core import generations, store
from ..core.errors import InputError

# table -> (its path in the run folder, the stage that writes it); the SQL views too
TABLES = {
    "parts": ("parts.parquet", "parts"),
    "boundary": ("boundary", "boundary"),
    "quality": ("quality/histogram.parquet", "quality"),
    "windows": ("quality/windows.parquet", "quality"),
    "candidates": ("candidates", "candidates"),
    "features": ("features", "candidates"),
    "matches": ("matches.parquet", "matches"),
    "descent": ("descent.parquet", "matches"),
    "cover": ("cover.parquet", "cover"),
    "ranking": ("ranking.parquet", "cover"),
    "design": ("design.parquet", "design"),
    "deflection": ("deflection.parquet", "design"),
}


class Run:
    """A run folder's tables as polars LazyFrames (attributes named as :data:`TABLES`), all
    of one generation: the one current when it opened, held until :meth:`close` (or the
    end of a ``with`` block), whatever a rerun writes meanwhile
    (:mod:`pipeline.core.generations`). ``folder`` is the run folder."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self._closed = False
        self._snapshot = generations.snapshot(folder)
        try:
            self.path = store.check_run(self._snapshot.path)
        except BaseException:
            self._snapshot.close()
            raise

    def close(self):
        """Release the generation (a rerun may then remove it); frames not yet collected
        must not be read after this, and no table is given after it."""
        self._snapshot.close()
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(TABLES) | {"summary"})

    def __getattr__(self, name):
        if name.startswith("_") or name not in TABLES:
            raise AttributeError(f"{type(self).__name__} has no table {name!r}; tables: {', '.join(TABLES)}")
        import polars as pl

        if self._closed:
            raise InputError(f"{self.folder}: this open_run was closed (its generation may be gone); "
                             "open the run again")
        rel, stage = TABLES[name]
        files = store.table_files(self.path, rel)
        if not files:
            raise InputError(f"{self.folder}: the run is incomplete: stage {stage} has not written {rel}; "
                             "run `smcog run` on it again to finish")
        return pl.scan_parquet(files, hive_partitioning=False)

    @property
    def summary(self):
        """``run.json``: the run's counts, seconds and physics."""
        path = self.path / "run.json"
        if not path.exists():
            raise InputError(f"{self.folder}: the run is incomplete: stage report has not written run.json; "
                             "run `smcog run` on it again to finish")
        return json.loads(path.read_text())

    def __repr__(self):
        return f"open_run({str(self.folder)!r})"


def open_run(folder):
    """The tables of run folder ``folder`` (see :class:`Run`)."""
    return Run(folder)

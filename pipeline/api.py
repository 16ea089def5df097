"""A Python API over a run folder: one polars LazyFrame per stage, read-only.

    from pipeline import open_run
    r = open_run("runs/plates")
    r.candidates.filter(pl.col("part") == "plate_hole").sort("q", descending=True).head(5).collect()

Each frame is ``polars.scan_parquet`` over the stage's Parquet (the per-part stages with
hive partitions, ``part=<name>``): the same data as the SQL session's views
(:mod:`pipeline.session`), read lazily, nothing written. ``r.summary`` is ``run.json``.
A folder that is no run, or a run that has not written a stage yet, is an
:class:`~pipeline.errors.InputError` naming the folder and the missing stage.
"""
import json
from pathlib import Path

from .errors import InputError

# attribute -> (path in the run folder, the stage that writes it)
TABLES = {
    "parts": ("parts.parquet", "parts"),
    "boundary": ("boundary", "boundary"),
    "quality": ("quality/histogram.parquet", "quality"),
    "window": ("quality/window.parquet", "quality"),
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
    """A run folder's tables as polars LazyFrames (attributes named as :data:`TABLES`)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        if not (self.folder / "manifest.json").exists() or not (self.folder / "parts.parquet").exists():
            raise InputError(f"{self.folder}: not a run folder (no manifest.json and parts.parquet); "
                             "give the --out of a run")

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(TABLES) | {"summary"})

    def __getattr__(self, name):
        if name not in TABLES:
            raise AttributeError(f"{type(self).__name__} has no table {name!r}; tables: {', '.join(TABLES)}")
        import polars as pl

        rel, stage = TABLES[name]
        path = self.folder / rel
        if not path.exists():
            raise InputError(f"{self.folder}: the run is incomplete: stage {stage} has not written {rel}; "
                             "run `python -m pipeline run` on it again to finish")
        return pl.scan_parquet(path, hive_partitioning=path.is_dir())

    @property
    def summary(self):
        """``run.json``: the run's counts, seconds and physics."""
        path = self.folder / "run.json"
        if not path.exists():
            raise InputError(f"{self.folder}: the run is incomplete: stage report has not written run.json; "
                             "run `python -m pipeline run` on it again to finish")
        return json.loads(path.read_text())

    def __repr__(self):
        return f"open_run({str(self.folder)!r})"


def open_run(folder):
    """The tables of run folder ``folder`` (see :class:`Run`)."""
    return Run(folder)

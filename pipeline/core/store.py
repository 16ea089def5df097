"""Run-folder storage: atomic Parquet writes, per-part (hive) partitions, a stage manifest.

A stage's files are written to temporary names and renamed into place, then the stage is
recorded in ``manifest.json`` (also replaced atomically) with the key of its inputs.
A stage whose recorded key matches is complete; anything else is recomputed, so a run
killed half-way picks up at the first incomplete stage and never reads a partial file.
"""
import contextlib
import json
import os
import shutil
import tempfile
import time
import urllib.parse
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .errors import InputError


_UMASK = os.umask(0)
os.umask(_UMASK)


def part_name(name):
    """A part's name as one safe path component (URL-quoted): any characters, one folder."""
    return urllib.parse.quote(name, safe="")


def part_dir(name):
    """The hive partition folder name of a part: ``part=<part_name(name)>``."""
    return "part=" + part_name(name)


def kill_point(where):
    """A stable hook for the fault tests: with ``SMCOG_DIE_AT=<where>`` the process ends
    there by SIGKILL, as a crash would; with ``SMCOG_STALL_AT=<where>`` it waits there for
    an hour, as a hung solver would (neither is set in normal use)."""
    if os.environ.get("SMCOG_DIE_AT") == where:
        os.kill(os.getpid(), 9)
    if os.environ.get("SMCOG_STALL_AT") == where:
        time.sleep(3600)


@contextlib.contextmanager
def atomic(path):
    """Yield a temporary path beside ``path``; on success rename it into place, else remove it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name + ".", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp)
    os.chmod(tmp, 0o666 & ~_UMASK)      # mkstemp makes 0600; outputs get the usual mode
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _write(table, path, compression):
    """A pyarrow Table, a dict of columns, or an iterator of Tables of one schema (written
    as they come, one row group or more each) to the Parquet file ``path``."""
    if isinstance(table, (dict, pa.RecordBatchReader)):
        table = pa.table(table)
    if isinstance(table, pa.Table):
        pq.write_table(table, path, compression=compression)
        return
    writer = None
    try:
        for chunk in table:
            if writer is None:
                writer = pq.ParquetWriter(path, chunk.schema, compression=compression)
            writer.write_table(chunk)
    finally:
        if writer is not None:
            writer.close()


def write_table(table, path):
    """Write a pyarrow Table (a dict of columns, or an iterator of Tables of one schema) to
    Parquet at ``path`` atomically."""
    with atomic(path) as tmp:
        _write(table, tmp, "zstd")
    return Path(path)


def write_bytes(data, path):
    """Write bytes to a file atomically."""
    with atomic(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(text, path):
    """Write a text file atomically."""
    return write_bytes(text.encode(), path)


class Partitions:
    """``put(name, table)``: one part's Parquet file ``folder/part=<name>/data.parquet`` of a
    stage folder being written (:func:`partitioned`). A plain object (the staging folder and
    the codec), so a Ray task on another node can put its own part (the folder is on a
    path every node sees)."""

    def __init__(self, staging, compression):
        self.staging, self.compression = Path(staging), compression

    def __call__(self, name, table):
        sub = self.staging / part_dir(name)
        sub.mkdir(exist_ok=True)      # a retried task puts its part again
        with atomic(sub / "data.parquet") as tmp:
            _write(table, tmp, self.compression)


@contextlib.contextmanager
def partitioned(folder, compression="zstd"):
    """Yield ``put(name, table)`` (:class:`Partitions`), which writes one part's Parquet file
    ``folder/part=<name>/data.parquet`` into a temporary folder; on success the folder
    replaces ``folder`` as a whole (no stale part survives), else it is removed. A stage
    puts each part as soon as it is built, so only one part's table is held at a time.

    ``compression``: the Parquet codec (``lz4`` writes the large candidate tables about
    twice as fast as ``zstd``, for files about 25 % larger).
    """
    folder = Path(folder)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix="." + folder.name + "."))
    os.chmod(tmp, 0o777 & ~_UMASK)

    try:
        yield Partitions(tmp, compression)
        for stray in tmp.glob("*/.*.tmp"):      # a killed (and retried) task's unfinished file
            stray.unlink()
        if folder.exists():
            old = folder.with_name("." + folder.name + ".old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(folder, old)
            os.replace(tmp, folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_partitioned(tables, folder, compression="zstd"):
    """Write one Parquet file per part (``tables``: name -> pyarrow.Table, each with its
    own ``part`` column) into stage folder ``folder``, replaced as a whole (:func:`partitioned`)."""
    folder = Path(folder)
    with partitioned(folder, compression) as put:
        for name, table in tables.items():
            put(name, table)
    return folder


def glob(folder):
    """The Parquet glob of a stage folder, partitioned or not."""
    folder = Path(folder)
    if folder.is_dir():
        return str(folder / "*" / "*.parquet")
    return str(folder)


DESCENT = "descent"    # the matches stage's folder of the descent's candidates and features


def stage_files(out, table):
    """The Parquet files of table ``candidates`` or ``features`` of run folder ``out``: the
    candidates stage's (``<table>/part=<name>/data.parquet``), then the descent's levels
    (``descent/<table>/part=<name>/level-<k>.parquet``, :mod:`pipeline.join.descent`).

    Returns
    -------
    list of str
    """
    out = Path(out)
    return [str(f) for f in sorted(out.glob(f"{table}/*/*.parquet")) + sorted(out.glob(f"{DESCENT}/{table}/*/*.parquet"))]


def table_files(out, path):
    """The Parquet files of the table at ``path`` in run folder ``out``: a file, the parts
    of a stage folder (``<path>/part=<name>/*.parquet``), and for the candidates and the
    features also the descent's (:func:`stage_files`); empty when the stage has not
    written it.

    Returns
    -------
    list of str
    """
    if path in ("candidates", "features"):
        return stage_files(out, path)
    full = Path(out) / path
    if full.is_dir():
        return [str(f) for f in sorted(full.glob("*/*.parquet"))]
    return [str(full)] if full.exists() else []


def check_run(folder):
    """``folder`` as a Path when it is a run folder (``manifest.json`` and ``parts.parquet``:
    the parts stage has finished), else an :class:`~pipeline.core.errors.InputError` naming it."""
    folder = Path(folder)
    if not (folder / "manifest.json").exists() or not (folder / "parts.parquet").exists():
        if (folder / "building").is_symlink():
            raise InputError(f"{folder}: no run has completed in this run folder yet (one is being written, or was "
                             "stopped: `smcog run` on it again finishes it)")
        raise InputError(f"{folder}: not a run folder (no manifest.json and parts.parquet); give the --out of a run")
    return folder


class Manifest:
    """Which stages of a run folder are complete, and for which input key."""

    def __init__(self, out):
        self.path = Path(out) / "manifest.json"
        self.data = {"stages": {}}
        if self.path.exists():
            try:
                self.data = json.loads(self.path.read_text())
            except json.JSONDecodeError:
                self.data = {"stages": {}}

    def done(self, stage, key):
        return self.data["stages"].get(stage, {}).get("key") == key

    def record(self, stage, key, **info):
        self.data["stages"][stage] = {"key": key, **info}
        write_text(json.dumps(self.data, indent=2, sort_keys=True), self.path)

    def forget_from(self, stages):
        for s in stages:
            self.data["stages"].pop(s, None)
        write_text(json.dumps(self.data, indent=2, sort_keys=True), self.path)

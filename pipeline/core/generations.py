"""Generations of a run folder: a reader sees one whole run, never a mix of two.

A run folder holds many files, each written atomically; a reader joining ``matches``,
``cover`` and ``design`` while a rerun rewrites them could still read the new matches with
the old cover. So a run writes into a new *generation* and, once it is complete, flips
one pointer (a symlink replaced by a rename, which is atomic); a reader resolves the
pointer once and reads that generation only (as Delta and Iceberg point at a complete
set of files)::

    out/.lock                          the writer's lock (pipeline.run)
    out/current -> generations/<g>     the complete generation readers see
    out/building -> generations/<g>    the one a run is writing (gone once flipped)
    out/generations/<g>/               one run's files (the layout in pipeline.run) and
                                       .readers, the lock its readers hold (shared)
    out/<entry> -> current/<entry>     every top-level entry of the current generation,
                                       so that out/design.json, out/report.html still open

**Writer** (:func:`begin`, :func:`commit`, under the run folder's lock). A new generation
starts as hard links of the current one's files: the stages that do not change are read
back from it as before (the manifest comes with them) and cost no disk. Every write of a
stage is a rename of a new file into place (:func:`pipeline.core.store.atomic`), and a
stage folder is replaced as a whole, so a write replaces a link and never changes a file
the current generation shares. A run killed at any point leaves ``current`` as it was,
and the rerun resumes the ``building`` generation where it stopped. After the flip the
generations that are neither current nor building are removed, each once no reader holds
it: disk use stays at two generations, more only while a reader holds an old one.

**Reader** (:func:`snapshot`): resolve ``current``, take the generation's ``.readers``
lock shared, check the generation is still there (a writer removes one only under the
lock held exclusively), read, release. A reader open during a flip keeps its
generation until it closes.

A run folder written before generations (its files at the top) is read as it is; its
next run starts from those files and, when complete, moves the folder over to generations
(:func:`begin`, :func:`commit`). A reader of such a folder reads it unguarded until then.
"""
import fcntl
import os
import shutil
import time
from pathlib import Path

from . import store
from .errors import InputError

GENERATIONS = "generations"
CURRENT = "current"
BUILDING = "building"
READERS = ".readers"
LOCK = ".lock"
_OWN = {LOCK, GENERATIONS, CURRENT, BUILDING}    # the run folder's own entries, not a generation's


def _target(out, name):
    """The generation pointer ``name`` names (a Path under ``out/generations``), or None."""
    link = Path(out) / name
    if not link.is_symlink():
        return None
    gen = Path(out) / GENERATIONS / Path(os.readlink(link)).name
    return gen if gen.is_dir() else None


def current(out):
    """The complete generation of run folder ``out`` readers see, or None (no run has
    finished in it, or it predates generations)."""
    return _target(out, CURRENT)


def building(out):
    """The generation a run is writing, or a killed run left to resume, or None."""
    gen = _target(out, BUILDING)
    return gen if gen is not None and gen != current(out) else None


def _symlink(target, link):
    """Make ``link`` a symlink to ``target`` atomically: a new link renamed over the old."""
    tmp = link.with_name(f".{link.name}.{os.getpid()}.tmp")
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    os.symlink(target, tmp)
    os.replace(tmp, link)


def _point(out, name, gen):
    """Make pointer ``out/name`` name generation ``gen``."""
    _symlink(f"{GENERATIONS}/{gen.name}", Path(out) / name)


def _new_name(out):
    """A generation name not in use, ordered by creation time."""
    while True:
        name = f"g{time.time_ns():x}"
        if not (Path(out) / GENERATIONS / name).exists():
            return name


def _link_tree(src, dst, top):
    """``dst`` as hard links of every file under ``src`` (a copy where the file system has
    no hard links); of ``src``'s own entries only those ``top(name)`` accepts, and no
    temporary file."""
    for root, dirs, files in os.walk(src):
        rel = Path(root).relative_to(src)
        at_top = rel == Path(".")
        dirs[:] = [d for d in dirs if (top(d) if at_top else True) and not d.endswith(".tmp")]
        (dst / rel).mkdir(parents=True, exist_ok=True)
        for f in files:
            if (at_top and not top(f)) or f.endswith(".tmp"):
                continue
            try:
                os.link(Path(root) / f, dst / rel / f)
            except OSError:
                shutil.copy2(Path(root) / f, dst / rel / f)


def _generation_entry(name):
    """A top-level entry that is a run's own (not the folder's lock, spill or pointers)."""
    return not name.startswith(".") and name not in _OWN


def _make(out, fill):
    """A new generation, filled by ``fill(folder)`` in a temporary folder and then renamed
    into place with its readers' lock (so a named generation is always whole)."""
    gens = Path(out) / GENERATIONS
    gens.mkdir(parents=True, exist_ok=True)
    name = _new_name(out)
    tmp = gens / f".{name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    fill(tmp)
    (tmp / READERS).touch()
    gen = gens / name
    os.replace(tmp, gen)
    return gen


def _legacy(out):
    """Whether run folder ``out`` holds a run written before generations (or a copy that
    turned the links into files): ``manifest.json`` at its top is a file, not a link."""
    m = Path(out) / "manifest.json"
    return m.is_file() and not m.is_symlink() and not (Path(out) / CURRENT).is_symlink()


def begin(out):
    """The generation a run writes into (the caller holds the run folder's lock): the one
    a killed run left, or a new one holding hard links of the current one's files (of the
    folder's own files, for a run folder written before generations: :func:`commit` then
    moves it over to generations)."""
    out = Path(out)
    gen = building(out)
    if gen is not None:
        return gen
    base = current(out) or (out if _legacy(out) else None)
    if base is None:
        gen = _make(out, lambda folder: None)
    else:
        # a generation's own hidden entries (its readers' lock, the spill folder, a killed
        # stage's staging folder) stay behind
        gen = _make(out, lambda folder: _link_tree(base, folder, _generation_entry if base == out else
                                                   lambda name: not name.startswith(".")))
    store.kill_point("generations:made")
    _point(out, BUILDING, gen)
    return gen


def commit(out, gen):
    """Flip ``current`` to the complete generation ``gen``, link its top-level entries,
    drop the building pointer and remove what no reader holds."""
    out = Path(out)
    if _legacy(out):        # the files at the top are in gen (begin linked them): replace them by links
        for entry in out.iterdir():
            if entry.name in (CURRENT, BUILDING) and not entry.is_symlink():
                shutil.rmtree(entry)        # a copy that turned a pointer into a folder
            elif _generation_entry(entry.name) and not entry.is_symlink() and (gen / entry.name).exists():
                # (only what gen holds: a published generation, :func:`publish`, leaves the rest, such
                # as the clamps search's run folders, where it is)
                shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
    _point(out, CURRENT, gen)
    store.kill_point("generations:flipped")
    _link_top(out, gen)
    (out / BUILDING).unlink(missing_ok=True)
    clean(out)


def publish(out, src, write):
    """Make run folder ``out`` show generation ``src`` of another run folder (the caller holds
    ``out``'s lock): a new generation of hard links to ``src``'s files, ``write(gen)``
    writing what differs (each file replaced by a rename, so ``src``'s stay as they are),
    then flipped like any (:func:`commit`). A generation a killed run left building is
    dropped first: it is cheap to make again."""
    out = Path(out)
    if building(out) is not None:
        (out / BUILDING).unlink()
    gen = _make(out, lambda folder: _link_tree(src, folder, lambda name: not name.startswith(".")))
    _point(out, BUILDING, gen)
    write(gen)
    commit(out, gen)


def tidy(out):
    """Finish what a writer killed after its flip left undone (a no-op otherwise): the top-level
    links of the current generation, the stale building pointer, the old generations."""
    out = Path(out)
    gen = current(out)
    if gen is None:
        return
    _link_top(out, gen)
    if _target(out, BUILDING) == gen:
        (out / BUILDING).unlink()
    clean(out)


def discard(out, gen):
    """Remove generation ``gen`` of a run that failed before writing anything (it is the
    current one's copy, or empty), and its building pointer."""
    out = Path(out)
    if building(out) == gen:
        (out / BUILDING).unlink(missing_ok=True)
        shutil.rmtree(gen, ignore_errors=True)
        gens = out / GENERATIONS
        if gens.is_dir() and not any(gens.iterdir()):
            gens.rmdir()


def _link_top(out, gen):
    """``out/<entry> -> current/<entry>`` for every top-level entry of ``gen``; links
    whose entry the generation lacks are removed."""
    names = {e.name for e in gen.iterdir() if not e.name.startswith(".")}
    for entry in out.iterdir():
        if entry.is_symlink() and entry.name not in _OWN and entry.name not in names:
            entry.unlink()
    for name in names:
        if not (out / name).is_symlink():
            _symlink(f"{CURRENT}/{name}", out / name)


def clean(out):
    """Remove every generation but the current and the building one, each only when no
    reader holds it (its lock taken exclusively without waiting); returns those kept."""
    out = Path(out)
    gens = out / GENERATIONS
    keep = {current(out), building(out)}
    held = []
    for gen in sorted(gens.iterdir()) if gens.is_dir() else []:
        if gen in keep:
            continue
        if gen.name.startswith("."):            # a generation a killed run never finished making
            shutil.rmtree(gen, ignore_errors=True)
            continue
        try:
            fd = os.open(gen / READERS, os.O_RDONLY)
        except FileNotFoundError:
            shutil.rmtree(gen, ignore_errors=True)
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            held.append(gen)
            os.close(fd)
            continue
        try:
            # the lock file goes first: a reader waiting on it then finds it gone and
            # resolves again, even if this process dies half-way through the rest
            (gen / READERS).unlink()
            store.kill_point("generations:cleaning")
            shutil.rmtree(gen, ignore_errors=True)
        finally:
            os.close(fd)
    return held


class Snapshot:
    """One generation of a run folder, held for reading: ``path`` is its folder (the run
    folder itself for one written before generations). Release with :meth:`close` (or use
    it as a context manager); until then no writer removes it."""

    def __init__(self, out):
        out = Path(out)
        self.fd = None
        for _ in range(1000):
            gen = current(out)
            if gen is None:
                if (out / CURRENT).is_symlink():
                    continue                # (only a writer's flip in between could do this)
                self.path = out
                return
            try:
                fd = os.open(gen / READERS, os.O_RDONLY)
            except FileNotFoundError:       # removed since it was resolved: resolve again
                continue
            fcntl.flock(fd, fcntl.LOCK_SH)
            if (gen / READERS).exists() and os.path.samestat(os.fstat(fd), os.stat(gen / READERS)):
                self.fd, self.path = fd, gen
                return
            os.close(fd)
        raise InputError(f"{out}: its current generation keeps disappearing; is a writer looping on it?")

    def close(self):
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def __enter__(self):
        return self.path

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        self.close()


def snapshot(out):
    """The current generation of run folder ``out``, held (:class:`Snapshot`)."""
    return Snapshot(out)

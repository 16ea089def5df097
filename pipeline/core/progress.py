"""Progress a person can read: on a terminal, the log's lines plus a live bar (tqdm) for
every pass that reports its progress, with the rate and the ETA.

``log(message)`` is what every stage calls; a pass that knows how far it is calls
``report(log, what, done, total, unit)``. With the plain log (files, CI, a pipe) that
is a line every few seconds (rows done, rate, ETA); with :class:`TerminalLog` (the
CLI's log when stderr is a terminal) it is a bar, and the log's lines are printed above
the bars. ``--quiet`` prints neither.
"""
import sys
import time

from .errors import one_line


def stamp(message):
    """A log line: ``[HH:MM:SS] message`` (local time), one line whatever the part names in
    it hold (:func:`pipeline.core.errors.one_line`)."""
    return f"[{time.strftime('%H:%M:%S')}] {one_line(message)}"


class StderrLog:
    """The plain log: timestamped lines on stderr, flushed; ``quiet`` prints nothing and
    ``prefix`` starts every message (a Ray worker's log: Ray forwards its stderr to the
    driver's, prefixed with the task and its process)."""

    def __init__(self, quiet=False, prefix=""):
        self.quiet, self.prefix = quiet, prefix

    def __call__(self, message):
        if not self.quiet:
            print(stamp(self.prefix + message), file=sys.stderr, flush=True)


class TerminalLog:
    """The CLI's log on a terminal: timestamped lines and a tqdm bar per pass."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.bars = {}

    def __call__(self, message):
        from tqdm import tqdm

        tqdm.write(stamp(message), file=self.stream)

    def progress(self, what, done, total, unit):
        from tqdm import tqdm

        bar = self.bars.get(what)
        if bar is None:
            bar = self.bars[what] = tqdm(total=total, desc=what, unit=unit, unit_scale=True, file=self.stream,
                                         dynamic_ncols=True, leave=False, mininterval=0.2)
        bar.total = total
        bar.update(done - bar.n)
        if done >= total:
            bar.close()
            del self.bars[what]


def _rate(r):
    """A rate as people read it: whole numbers from 10 up, else two significant digits."""
    return f"{r:,.0f}" if r >= 10 else f"{r:.2g}"


class Every:
    """The plain log's progress: a line at most every ``seconds``, and at the end; the rate
    and ETA once the pass has run :attr:`INSTANT_S` (before, a rate would be noise)."""

    INSTANT_S = 0.001       # a millisecond: a 3-clamp count of the example plates takes 5-15 ms

    def __init__(self, seconds=2.0):
        self.seconds = seconds
        self.t0, self.last = {}, {}

    def __call__(self, log, what, done, total, unit):
        now = time.perf_counter()
        t0 = self.t0.setdefault(what, now)
        if now - self.last.get(what, t0) < self.seconds and done < total:
            return
        self.last[what] = now
        elapsed = now - t0
        if elapsed < self.INSTANT_S:       # no time to measure a rate over
            log(f"{what}: {unit} {done:,}/{total:,}")
        else:
            rate = done / elapsed
            eta = (total - done) / rate if rate > 0 else float("inf")
            log(f"{what}: {unit} {done:,}/{total:,} ({_rate(rate)} {unit}/s, ETA {eta:.0f} s)")
        if done >= total:
            self.t0.pop(what, None)
            self.last.pop(what, None)


_PLAIN = Every()


def report(log, what, done, total, unit="rows", plain=None):
    """``done`` of ``total`` of pass ``what``: a bar on a terminal, else a line now and then
    (``plain``: an :class:`Every` of the caller's, else one shared by every pass)."""
    if hasattr(log, "progress"):
        log.progress(what, done, total, unit)
    else:
        (plain or _PLAIN)(log, what, done, total, unit)

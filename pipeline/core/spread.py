"""Where a stage's per-part work runs: here, one part after another (:class:`Serial`), or
as Ray tasks on a cluster (:class:`pipeline.cluster.Cluster`, with ``--ray``).

Both have ``map(fn, items, what)``, which returns ``[fn(*args) for args in items]`` in
order (reporting ``what``'s progress as items finish), and ``log``, the log to hand to the
work itself. The work is a module-level function that writes only its own part's files,
atomically, so the same call is correct in either place and a retried one rewrites the
same bytes.
"""
from . import progress


class Serial:
    """Each item in turn, in this process; ``log`` is the run's own log."""

    def __init__(self, log):
        self.log = log

    def map(self, fn, items, what):
        out = []
        if items:
            progress.report(self.log, what, 0, len(items), "parts")     # the clock starts here
        for args in items:
            out.append(fn(*args))
            progress.report(self.log, what, len(out), len(items), "parts")
        return out

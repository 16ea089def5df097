"""Jobs for the workers of ``tests/test_child.py`` (``python -m tests.child_jobs --serve``):
each writes its file, or fails, crashes, hangs or prints on stdout, as its first argument
says (with ``CHILD_JOBS_CHATTER`` set it prints as it is imported, before it serves)."""
import os
import sys
import time
from pathlib import Path

from pipeline.core.child import SERVE, serve

if os.environ.get("CHILD_JOBS_CHATTER"):      # a library that prints as it is imported
    print("chatter at import", flush=True)


def job(what, path):
    """Do ``what`` (``write``, ``fail``, ``crash``, ``hang``, ``print``) with the file ``path``."""
    if what == "fail":
        raise ValueError(f"no job for {Path(path).name}")
    if what == "crash":
        os._exit(3)
    if what == "hang":
        time.sleep(60)
    if what == "print":                 # Python's stdout and the C side's (fd 1)
        print("a library's chatter")
        sys.stdout.flush()
        os.write(1, b"more chatter\n")
    Path(path).write_text(f"{what} by {os.getpid()}")


if __name__ == "__main__":
    if sys.argv[1:] == [SERVE]:
        serve(job)
    else:
        job(*sys.argv[1:])

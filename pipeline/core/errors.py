"""Errors the pipeline raises for bad input; the CLI turns them into one clear line and exit 2."""


class InputError(ValueError):
    """Bad user input: names the file (or setting) and what is wrong with it."""


class VerificationError(RuntimeError):
    """A design failed its re-verification against the part meshes."""


class MemoryLimitError(RuntimeError):
    """A stage ran out of the memory it is allowed (names the stage, the limit and the key)."""


class ClusterError(InputError):
    """A Ray cluster that cannot be reached (``--ray``): names the address and the fix."""


class WorkerLostError(RuntimeError):
    """A Ray task (or a join range) whose worker died on every one of its tries."""

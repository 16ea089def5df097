"""Errors the pipeline raises for bad input; the CLI turns them into one clear line and exit 2."""
import unicodedata

# characters a terminal does not show as themselves: controls (newline, escape, bidi
# overrides), separators that end a line, unassigned and private-use code points
_HIDDEN = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}


def one_line(text):
    """``text`` with every character a terminal would not print as itself escaped the way
    Python writes it (``\\n``, ``\\x1b``, ``\\u2028``, ``\\U000e0001``), so a message naming a
    file called ``"a\\nb.stl"`` stays one line and cannot move the cursor; the rest
    (accents, CJK, emoji) is kept."""
    if text.isprintable():
        return text
    return "".join(ascii(c)[1:-1] if unicodedata.category(c) in _HIDDEN else c for c in text)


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

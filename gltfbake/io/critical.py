"""Critical sections: steps that a termination signal must not cut in the middle, because what
they would leave half-made cannot be found again to clean up (a temporary file created but not
yet recorded for removal; a cluster's worker processes half-spawned).

The command line's signal handlers (:mod:`gltfbake.cli.signals`) ask :func:`holding` first: inside
a section the signal is kept, and raised again (``signal.raise_signal``) as the outermost section
ends, so that the handler then runs as usual.  Where those handlers are not installed (library
use with Python's own Ctrl-C handler), a section changes nothing.
"""
from __future__ import annotations

import contextlib
import signal

_depth = 0  # open sections (signal handlers run in the main thread only)
_kept: list = []  # the signals that arrived within them, in order, each once


def holding(signum: int) -> bool:
    """Whether a section is open; if so, ``signum`` is kept for its end."""
    if _depth:
        if signum not in _kept:
            _kept.append(signum)
        return True
    return False


@contextlib.contextmanager
def section():
    """A block a termination signal does not interrupt: it lands when the block ends."""
    global _depth
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if not _depth and _kept:
            signum = _kept.pop(0)
            _kept.clear()
            signal.raise_signal(signum)

"""Termination signals end a bake the way Ctrl-C does: as an exception, so that every temporary
output is removed on the way out (see :mod:`gltfbake.io.atomic`) and an existing output is
left untouched.

SIGTERM and SIGHUP raise :class:`Terminated` (a KeyboardInterrupt) in the main thread; the
command exits with 128 + the signal's number (SIGINT 130, SIGTERM 143, SIGHUP 129), as shells
report a process killed by it.  Once one has arrived, further ones are ignored, so that cleaning
up is not itself cut short.  A signal the process was started with ignored stays ignored: under
``nohup`` a hangup does not end the bake, nor Ctrl-C a job a script started in the background
(POSIX's convention, which Python keeps for SIGINT).  Batch workers also receive SIGTERM when their parent dies (Linux's
parent-death signal), so none goes on writing after the command is gone.
"""
from __future__ import annotations

import contextlib
import signal
import threading

from ..io import critical

SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


class Terminated(KeyboardInterrupt):
    """A termination signal arrived; ``signum`` says which."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def exit_status(exc: KeyboardInterrupt) -> int:
    return 128 + (exc.signum if isinstance(exc, Terminated) else signal.SIGINT)


_ignored_at_start: frozenset | None = None


def _handled(interrupt: bool = False) -> tuple:
    """The termination signals (and SIGINT with ``interrupt``) this process handles: those it
    was not started with ignored (read once, before any handler of this module is installed)."""
    global _ignored_at_start
    if _ignored_at_start is None:
        _ignored_at_start = frozenset(s for s in SIGNALS + (signal.SIGINT,) if signal.getsignal(s) is signal.SIG_IGN)
    return tuple(s for s in SIGNALS + ((signal.SIGINT,) if interrupt else ()) if s not in _ignored_at_start)


def _ignore_further() -> None:
    for s in SIGNALS + (signal.SIGINT,):
        signal.signal(s, signal.SIG_IGN)


def _raise(signum, frame):
    if critical.holding(signum):  # raised again as the section ends (gltfbake.io.critical)
        return
    _ignore_further()
    raise _exception(signum)


def _exception(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


@contextlib.contextmanager
def raised():
    """Within this block, SIGTERM, SIGHUP and SIGINT are exceptions (main thread only; elsewhere
    nothing changes); the handlers that were there before come back after it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handled = _handled(interrupt=True)  # (Ctrl-C too: a plain KeyboardInterrupt, see _exception)
    before = {s: signal.getsignal(s) for s in handled}
    for s in handled:
        signal.signal(s, _raise)
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)


def install() -> None:
    """In a batch worker, while it bakes: termination signals are exceptions."""
    for s in _handled():
        signal.signal(s, _raise)


def default_signals() -> None:
    """In an idle batch worker: a termination signal just ends it (it has nothing to clean up)."""
    for s in _handled():
        signal.signal(s, signal.SIG_DFL)


def die_with_parent() -> None:
    """Ask the kernel to send this process SIGTERM when its parent dies (Linux; elsewhere nothing)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass

"""The ``gltfbake`` command's entry point (the console script and ``python -m gltfbake``).

Until the command line has installed its own handlers (``gltfbake.cli.signals``), importing it
(click, and through it most of the package) takes a tenth of a second or more; a Ctrl-C or
SIGTERM then would print Python's traceback.  So the first thing here is a plain handler: one
line, and the exit status the command line gives for that signal (nothing is written before the
command's own handlers replace it).
Signals the process was started with ignored (``nohup``, a shell's background job) stay ignored."""
import signal
import sys

EARLY = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


def _early(signum, frame):
    sys.stderr.write(f"error: interrupted ({signal.Signals(signum).name})\n")
    raise SystemExit(128 + signum)


def run() -> None:
    for s in EARLY:
        if signal.getsignal(s) is not signal.SIG_IGN:
            signal.signal(s, _early)
    from .cli import main

    main(prog_name="gltfbake")


if __name__ == "__main__":
    run()

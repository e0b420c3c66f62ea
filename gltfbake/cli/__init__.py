"""The ``gltfbake`` command: a thin layer over the library, one short module per verb."""
from __future__ import annotations

import os
import sys
import warnings

import click

from .. import __version__
from ..errors import EXIT_INVALID_INPUT, GltfbakeError, GltfWarning, OutputError

EXIT_INTERNAL = 70  # a bug in gltfbake, not in the input (EX_SOFTWARE)
EXIT_PIPE = 141  # stdout's reader went away: 128 + SIGPIPE, as a shell reports a tool killed by it


class StdoutError(OutputError):
    """Standard output could not be written (a full disk: exit 3, as any output)."""


class StdoutClosed(Exception):
    """Standard output's reader went away (EPIPE, `| head`): a quiet exit, as other tools make."""


class _Stdout:
    """``sys.stdout`` while gltfbake runs: a write or flush that fails raises what it means for the
    command line (above), not an OSError taken for a bug.  Its ``buffer`` is the stream's, checked
    alike: click writes UTF-8 there when the text stream's encoding cannot hold the text (an
    ASCII locale; without it a clip named in Unicode was exit 70)."""

    def __init__(self, stream):
        self._stream = stream
        raw = getattr(stream, "buffer", None)
        self.buffer = _Stdout(raw) if raw is not None else None

    def __getattr__(self, name):
        return getattr(self._stream, name)

    def write(self, text):
        return self._checked(self._stream.write, text)

    def flush(self):
        return self._checked(self._stream.flush)

    @staticmethod
    def _checked(fn, *args):
        import errno

        try:
            return fn(*args)
        except OSError as exc:
            if exc.errno == errno.EPIPE:
                raise StdoutClosed() from None
            raise StdoutError(f"cannot write to standard output: {exc.strerror or exc}") from None


def _discard(stream) -> None:
    """Point ``stream``'s file descriptor at /dev/null, so that what it still buffers goes nowhere
    at exit (rather than fail again there, a second message); nothing where it has none."""
    try:
        fd = stream.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
    except (OSError, ValueError, AttributeError):  # (io.UnsupportedOperation is both)
        return
    os.dup2(null, fd)
    os.close(null)


class Main(click.Group):
    """Turns gltfbake's errors into one line on stderr and an exit status, never a traceback."""

    def main(self, *args, **kwargs):
        """Every command, its --help and --version: stdout's errors said as errors (see _Stdout)."""
        real = sys.stdout
        sys.stdout = _Stdout(real) if real is not None else None  # type: ignore[assignment]
        try:
            return super().main(*args, **kwargs)
        except StdoutClosed:
            _discard(real)
            sys.exit(EXIT_PIPE)
        except StdoutError as exc:  # (a command's, and click's own: --help and --version)
            _discard(real)
            click.echo(f"error: {exc}", err=True)
            sys.exit(exc.exit_code)
        finally:
            sys.stdout = real

    def invoke(self, ctx):
        from .signals import raised

        try:
            with raised(), warnings.catch_warnings():  # show_warnings' filters last for this command only
                return super().invoke(ctx)
        except (StdoutError, StdoutClosed):  # said once, for every command and click's own output: main
            raise
        except GltfbakeError as exc:
            click.echo(f"error: {message(exc)}", err=True)
            ctx.exit(exc.exit_code)
        except GltfWarning as exc:  # raised, not shown, under --strict
            click.echo(f"error: {exc}", err=True)
            ctx.exit(EXIT_INVALID_INPUT)
        except MemoryError:
            click.echo("error: out of memory; bake fewer frames (--times) or a smaller asset", err=True)
            ctx.exit(EXIT_INVALID_INPUT)
        except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: the outputs are already cleaned up
            from .signals import exit_status

            # str(), not the exception: Ctrl-C's KeyboardInterrupt() is truthy but prints as ""
            click.echo(f"error: interrupted ({str(exc) or 'SIGINT'}); unfinished outputs were removed", err=True)
            ctx.exit(exit_status(exc))
        except click.UsageError as exc:  # one line, like every other error, and click's exit status 2
            hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
            click.echo(f"error: {exc.format_message()}{hint}", err=True)
            ctx.exit(exc.exit_code)
        except (click.exceptions.Exit, click.ClickException, click.Abort):
            raise
        except Exception as exc:  # a bug: say so plainly, keep the traceback for GLTFBAKE_DEBUG=1
            if os.environ.get("GLTFBAKE_DEBUG"):
                raise
            click.echo(f"error: internal error ({type(exc).__name__}: {exc}); "
                       "rerun with GLTFBAKE_DEBUG=1 for the traceback and please report it", err=True)
            ctx.exit(EXIT_INTERNAL)


def flags() -> dict:
    """The command line's flag for each library parameter: ``fps`` -> ``--fps``, ``vat_width``
    -> ``--vat-width`` (the options of every command; a parameter the CLI spells otherwise is
    named here)."""
    table = {"format": "--format"}
    for command in main.commands.values():
        for p in command.params:
            long = [o for o in p.opts if o.startswith("--")]
            if isinstance(p, click.Option) and long and p.name not in table:
                table[p.name] = max(long, key=len)
    return table


def message(exc: Exception) -> str:
    """A library error as the command line says it: parameters named by their flags."""
    from ..errors import ParameterError

    return exc.render(flags()) if isinstance(exc, ParameterError) else str(exc)


def show_warnings(quiet: bool = False, strict: bool = False) -> None:
    """Print library warnings as `warning: ...` lines on stderr (stdout stays for the user's data);
    with ``strict``, a problem gltfbake would tolerate is an error instead."""

    def show(message, category, filename, lineno, file=None, line=None):
        if quiet:
            return
        prefix = "warning" if issubclass(category, GltfWarning) else category.__name__
        print(f"{prefix}: {message}", file=sys.stderr)

    warnings.showwarning = show  # restored, with the filters, when the command ends (Main.invoke)
    warnings.simplefilter("always", category=UserWarning)
    if strict:
        warnings.simplefilter("error", category=GltfWarning)


@click.group(cls=Main, context_settings={"help_option_names": ["-h", "--help"], "show_default": True})
@click.version_option(__version__, prog_name="gltfbake")
def main():
    """Bake glTF 2.0 skeletal, morph and node animation to per-frame geometry.

    \b
    Examples:
      gltfbake info samples/arm2d.gltf
      gltfbake bake samples/arm2d.gltf -o arm.npz --fps 30
      gltfbake bake Fox.glb -o walk.npz --animation Walk --times 0,0.5,1

    Exit status: 0 success, 1 invalid or unsupported input, 2 usage error,
    3 output (or stdout) could not be written, 4 compare: not within tolerance, 70 internal error,
    141 stdout's reader went away (a broken pipe).
    """


from . import bake, batch, compare, info, preview  # noqa: E402,F401  (importing registers the verbs)

"""The ``gltfbake`` command: a thin layer over the library, one short module per verb."""
from __future__ import annotations

import os
import sys
import warnings

import click

from .. import __version__
from ..errors import EXIT_INVALID_INPUT, GltfbakeError, GltfWarning

EXIT_INTERNAL = 70  # a bug in gltfbake, not in the input (EX_SOFTWARE)


class Main(click.Group):
    """Turns gltfbake's errors into one line on stderr and an exit status, never a traceback."""

    def invoke(self, ctx):
        from .signals import raised

        try:
            with raised(), warnings.catch_warnings():  # show_warnings' filters last for this command only
                return super().invoke(ctx)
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
    3 output could not be written, 4 compare: not within tolerance, 70 internal error.
    """


from . import bake, batch, compare, info, preview  # noqa: E402,F401  (importing registers the verbs)

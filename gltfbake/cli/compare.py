"""``gltfbake compare``: how far apart two bakes are, for people or CI."""
from __future__ import annotations

import contextlib

import click

from ..errors import EXIT_COMPARE_MISMATCH
from . import main, show_warnings
from ..defaults import COMPARE_TOLERANCE, MAX_OUTPUT_GB
from .options import Finite, named

VIEWS = ("auto", "front", "side", "top")


@main.command()
@click.argument("first", type=click.Path(dir_okay=False))
@click.argument("second", type=click.Path(dir_okay=False))
@click.option("--tolerance", type=Finite(0), default=COMPARE_TOLERANCE,
              help="Largest position error allowed, relative to each primitive's bounding-box diagonal.")
@click.option("-a", "--animation", default=None, show_default=False,
              help="The one clip to compare of a bake of several clips; the clip of a glTF/GLB SECOND to "
                   "evaluate.  [default: every clip FIRST holds, each against the same clip of SECOND]")
@click.option("--match", type=click.Choice(["index", "auto", "nearest"]), default="index",
              help="Pair vertices by index; by where they are at the first frame and how they move (nearest: "
                   "files whose vertices a compressor welded and reordered); or by index where the vertex counts "
                   "agree, else by position (auto).")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON (refused with -q).")
@click.option("--plot", type=click.Path(dir_okay=False), default=None, callback=named,
              help="Also draw diff.png (a .png): the frame with the largest error, vertices coloured by their "
                   "error, beside the largest error per frame (needs gltfbake[preview]).")
@click.option("--view", type=click.Choice(VIEWS), default="auto",
              help="--plot's view: front, side, top, or the first of them that shows the largest error (auto).")
@click.option("--max-output-gb", type=Finite(0, open_min=True), default=MAX_OUTPUT_GB,
              help="Refuse NPZ members (as their headers declare them) and bakes larger than this.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing; the exit status says it all.")
def compare(first, second, tolerance, animation, match, as_json, plot, view, max_output_gb, quiet):
    """Compare FIRST (an NPZ, of one clip or several) with SECOND (an NPZ, or a glTF/GLB
    evaluated at FIRST's times: the clip FIRST records, or a replay's animation of that name):
    per clip and primitive, the largest and RMS position error relative to the bounding-box
    diagonal, and where the worst one is.  A position that is not finite is a mismatch.

    Exit status: 0 within the tolerance, 4 not within it (or not comparable), 1 unreadable input,
    2 a clip that is not there (or a usage error), 3 the --plot picture or the report could not
    be written.

    \b
    Examples:
      gltfbake compare golden.npz new.npz --tolerance 1e-5
      gltfbake compare fox.npz fox.glb --json
      gltfbake compare all.npz fox.glb -a Walk
      gltfbake compare fox.npz fox-gltfpack.glb --match auto
      gltfbake compare golden.npz new.npz --plot diff.png
    """
    show_warnings(quiet)
    _refuse_idle(click.get_current_context(), plot)
    from ..inspect.compare import compare_files, format_report, to_json
    from ..io.atomic import transaction

    if plot is not None:
        from ..render.preview import pillow

        pillow()
    with contextlib.ExitStack() as stack:
        asset = None
        if plot is not None:  # claimed first: a picture over an input is refused before any work
            if not second.lower().endswith(".npz"):
                from ..api import load

                asset = load(second)  # (once: the comparison evaluates this asset)
            stack.enter_context(transaction(protect=_protected(first, second, asset))).claim(plot)
        rep, pairs = compare_files(first, second, animation, match, tolerance, max_output_gb, asset=asset)
        if not quiet:
            click.echo(to_json(rep, tolerance) if as_json else format_report(rep, tolerance, first, second))
        if plot is not None:
            _plot(first, second, rep, pairs, plot, view, quiet)
    if not rep.ok(tolerance):
        raise SystemExit(EXIT_COMPARE_MISMATCH)


def _refuse_idle(ctx, plot) -> None:
    """Refused before anything is read: a picture named other than .png (the error map is a PNG),
    and an option that would do nothing (``--view`` without ``--plot``, ``--json`` with ``-q``)."""
    from ..errors import ParameterError, UsageError
    from .options import given

    if plot is not None and not plot.lower().endswith(".png"):
        raise UsageError(f"{plot}: name the picture .png (an error map)")
    if "view" in given(ctx) and plot is None:
        raise ParameterError("{view} does nothing without {plot}: it is the view of {plot}'s picture", "view")
    if ctx.params["quiet"] and ctx.params["as_json"]:
        raise ParameterError("{as_json} does nothing with {quiet}: it prints nothing, the exit status says it all",
                             "as_json")


def _protected(first: str, second: str, asset) -> list:
    """What ``--plot`` must never be written over: FIRST, SECOND and the files SECOND (``asset``,
    where it is a glTF/GLB) reads."""
    import os

    protect = [os.path.realpath(first), os.path.realpath(second)]
    return protect + (asset.doc.referenced_files() if asset is not None else [])


def _plot(first: str, second: str, rep, pairs, plot: str, view: str, quiet: bool) -> None:
    """The error map of ``compare --plot``; where nothing is comparable, a warning says why and
    no picture is written (the report and the exit status are as without ``--plot``)."""
    from ..inspect.compare import difference_picture, plottable

    chosen = plottable(rep, pairs)
    if isinstance(chosen, str):
        if not quiet:
            click.echo(f"warning: no picture ({chosen})", err=True)
        return
    difference_picture(*chosen, plot, view=view, title=f"{first} vs {second}")

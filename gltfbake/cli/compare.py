"""``gltfbake compare``: how far apart two bakes are, for people or CI."""
from __future__ import annotations

import click

from ..errors import EXIT_COMPARE_MISMATCH
from . import main, show_warnings
from ..defaults import COMPARE_TOLERANCE, FIRST_CLIP
from .options import Finite


@main.command()
@click.argument("first", type=click.Path(dir_okay=False))
@click.argument("second", type=click.Path(dir_okay=False))
@click.option("--tolerance", type=Finite(0), default=COMPARE_TOLERANCE,
              help="Largest position error allowed, relative to each primitive's bounding-box diagonal.")
@click.option("-a", "--animation", default=None, show_default=False,
              help="Clip of a glTF/GLB SECOND to evaluate.  [default: its first]")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("--plot", type=click.Path(dir_okay=False), default=None,
              help="Also draw diff.png: the frame with the largest error, vertices coloured by their error, "
                   "beside the largest error per frame (needs gltfbake[preview]).")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing; the exit status says it all.")
def compare(first, second, tolerance, animation, as_json, plot, quiet):
    """Compare FIRST (an NPZ) with SECOND (an NPZ, or a glTF/GLB evaluated at FIRST's times):
    per primitive, the largest and RMS position error relative to the bounding-box diagonal,
    and where the worst one is.

    Exit status: 0 within the tolerance, 4 not within it (or not comparable), 1 unreadable input.

    \b
    Examples:
      gltfbake compare golden.npz new.npz --tolerance 1e-5
      gltfbake compare fox.npz fox.glb --json
      gltfbake compare golden.npz new.npz --plot diff.png
    """
    show_warnings(quiet)
    from ..compare import diff, format_report, load_any, load_npz, to_json

    if plot is not None:
        from ..preview import _pil

        _pil()
    ta, a = load_npz(first)
    tb, b = load_any(second, times=ta, animation=FIRST_CLIP if animation is None else animation)
    rep = diff(ta, a, tb, b)
    if plot is not None:
        _plot(first, second, (ta, a), b, plot)
    if not quiet:
        click.echo(to_json(rep, tolerance) if as_json else format_report(rep, tolerance, first, second))
    if not rep.ok(tolerance):
        raise SystemExit(EXIT_COMPARE_MISMATCH)


def _plot(first: str, second: str, loaded, other: dict, plot: str) -> None:
    """The error map of ``compare --plot``, never written over FIRST, SECOND or what SECOND reads."""
    import os

    from ..preview import Frames, error_map, errors_of
    from ..writers.atomic import transaction

    protect = [os.path.realpath(first), os.path.realpath(second)]
    if not second.lower().endswith(".npz"):
        from ..document import load_document

        protect += load_document(second).referenced_files()
    with transaction(protect=protect) as outputs:
        outputs.claim(plot)
        frames = Frames.from_npz(first, loaded)
        rel, per_frame = errors_of(frames, other)
        error_map(frames, rel, per_frame, plot, title=f"{first} vs {second}")

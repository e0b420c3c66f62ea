"""``gltfbake bake``: evaluate one clip at the requested times and write the result."""
from __future__ import annotations

import click

from . import main, show_warnings


def _times(ctx, param, value):
    if value is None:
        return None
    from ..times import parse_times

    try:
        return parse_times(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


@main.command()
@click.argument("input", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Output file (.npz).")
@click.option("-a", "--animation", default=None,
              help="Clip index or name; 'none' for the rest pose.  [default: the first clip]")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True), default=30.0,
              help="Sample at k/FPS from 0 up to the clip's end, the last sample exactly at the end.")
@click.option("--times", callback=_times, metavar="T0,T1,...",
              help="Explicit times in seconds, kept in the order given (overrides --fps).")
@click.option("--no-normals", is_flag=True, help="Do not compute or write normals.")
@click.option("--compress", is_flag=True, help="Deflate the NPZ members (smaller, slower).")
@click.option("--max-output-gb", type=click.FloatRange(min=0, min_open=True), default=16.0,
              help="Refuse bakes whose arrays would be larger than this.")
@click.option("--strict", is_flag=True,
              help="Treat what gltfbake would tolerate with a warning (weights not summing to 1, ...) as an error.")
@click.option("-q", "--quiet", is_flag=True, help="Do not print warnings.")
def bake(input, output, animation, fps, times, no_normals, compress, max_output_gb, strict, quiet):
    """Bake INPUT (.gltf or .glb) to OUTPUT: world-space positions and normals of every
    triangle primitive of every mesh instance in the default scene, per sample time.

    \b
    Examples:
      gltfbake bake samples/arm2d.gltf -o arm.npz
      gltfbake bake Fox.glb -o run.npz --animation Run --fps 60
      gltfbake bake Fox.glb -o pose.npz --animation none
    """
    show_warnings(quiet, strict)
    from ..asset import load
    from ..bake import DEFAULT
    from ..writers import infer_format, write

    fmt = infer_format(output)  # a bad name fails before the bake, not after
    asset = load(input)
    anim = DEFAULT if animation is None else animation  # a name first, then an index
    result = asset.bake(animation=anim, times=times, fps=fps, normals=not no_normals,
                        max_output_bytes=int(max_output_gb * 2**30))
    write(result, output, format=fmt, compress=compress)

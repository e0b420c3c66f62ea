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


def _size(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0


@main.command()
@click.argument("input", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(),
              help="Output: a .npz, .glb or .gltf file, or a folder for --format obj/pc2.")
@click.option("-f", "--format", "fmt", type=click.Choice(["npz", "glb", "gltf", "obj", "pc2"]), default=None,
              help="Output format.  [default: from the output's extension]")
@click.option("-a", "--animation", default=None,
              help="Clip name or index; 'none' for the rest pose.  [default: the first clip]")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True), default=30.0,
              help="Sample at k/FPS from 0 up to the clip's end, the last sample exactly at the end.")
@click.option("--times", callback=_times, metavar="T0,T1,...",
              help="Explicit times in seconds, kept in the order given (overrides --fps).")
@click.option("--space", type=click.Choice(["world", "local"]), default="world",
              help="world: scene space.  local: each primitive in the frame of the node holding its mesh.")
@click.option("--no-normals", is_flag=True, help="Do not compute or write normals.")
@click.option("--interpolation", type=click.Choice(["linear", "step"]), default="linear",
              help="glTF output: how the replay moves between baked frames.")
@click.option("--frame-start", type=int, default=0, help="OBJ/PC2 output: number of the first frame.")
@click.option("--compress", is_flag=True, help="NPZ output: deflate the members (smaller, slower).")
@click.option("--max-output-gb", type=click.FloatRange(min=0, min_open=True), default=16.0,
              help="Refuse bakes whose arrays would be larger than this.")
@click.option("--strict", is_flag=True,
              help="Treat what gltfbake would tolerate with a warning (weights not summing to 1, ...) as an error.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing on stderr but errors.")
def bake(input, output, fmt, animation, fps, times, space, no_normals, interpolation, frame_start, compress,
         max_output_gb, strict, quiet):
    """Bake INPUT (.gltf or .glb) to OUTPUT: positions and normals of every triangle primitive
    of every mesh instance in the default scene, per sample time.

    \b
    Examples:
      gltfbake bake samples/arm2d.gltf -o arm.npz
      gltfbake bake Fox.glb -o run.glb --animation Run --fps 60
      gltfbake bake Fox.glb -o frames/ --format obj --frame-start 1
      gltfbake bake Fox.glb -o cache/ --format pc2 --animation Walk
      gltfbake bake Fox.glb -o pose.npz --animation none
    """
    show_warnings(quiet, strict)
    from ..asset import load
    from ..bake import DEFAULT, Bake
    from ..writers import infer_format, write

    fmt = infer_format(output, fmt)  # a bad name fails before the bake, not after
    asset = load(input)
    anim = DEFAULT if animation is None else animation  # a name first, then an index
    job = Bake(asset, animation=anim, times=times, fps=fps, normals=not no_normals, space=space,
               max_output_bytes=int(max_output_gb * 2**30))
    options = {"npz": {"compress": compress, "normals": not no_normals},
               "glb": {"interpolation": interpolation, "normals": not no_normals},
               "obj": {"frame_start": frame_start, "normals": not no_normals},
               "pc2": {"frame_start": frame_start}}
    options["gltf"] = options["glb"]
    info = write(job, output, format=fmt, **options[fmt])
    if not quiet:
        files = info["files"]
        where = files[0] if len(files) == 1 else f"{len(files)} files in {output}"
        click.echo(f"wrote {where}: {_size(info['bytes'])}, {len(job.times)} frames, {len(job.prims)} primitive(s)",
                   err=True)

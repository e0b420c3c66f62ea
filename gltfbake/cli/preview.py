"""``gltfbake preview``: a contact sheet or an animated GIF of a bake, drawn on the CPU."""
from __future__ import annotations

import os

import click

from ..defaults import gib_bytes
from . import main, show_warnings
from .options import BAKE, Finite, given, named, refuse_with_quiet, times_option

BAKING = ("fps", "times", "start", "end", "space", "skinning", "scene")  # what an NPZ INPUT, baked already, ignores


@main.command()
@click.argument("input", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), callback=named,
              help="sheet.png: a contact sheet of --frames frames; anim.gif: an animated GIF of them.")
@click.option("-a", "--animation", default=None,
              help="Clip name or index (of a glTF/GLB INPUT, or of an NPZ of several clips); 'none' for the "
                   "rest pose.  [default: the first clip]")
@click.option("--frames", "count", type=click.IntRange(1, 400), default=None,
              help="Frames drawn, evenly spaced over the bake.  [default: 12 on a contact sheet, every baked "
                   "frame in a GIF]")
@click.option("--size", default=None, metavar="WxH",
              help="Picture size in pixels.  [default: 1024x768 for a sheet, 512x512 for a GIF]")
@click.option("--view", type=click.Choice(["front", "side", "top"]), default="front", show_default=True,
              help="Orthographic view: front looks down -Z, side down -X, top down -Y (glTF's Y up).")
@click.option("--fps", type=Finite(0, open_min=True), default=BAKE.fps, show_default=True,
              help="glTF/GLB INPUT: bake at this rate (as `gltfbake bake`).")
@click.option("--times", callback=times_option, metavar="T0,T1,...", help="glTF/GLB INPUT: bake at these times.")
@click.option("--space", type=click.Choice(["world", "local"]), default=BAKE.space, show_default=True,
              help="glTF/GLB INPUT: world (scene space) or local (each primitive in its node's frame).")
@click.option("--skinning", type=click.Choice(["lbs", "dqs"]), default=BAKE.skinning, show_default=True,
              help="glTF/GLB INPUT: linear blend (glTF's) or dual-quaternion skinning (UsdSkel's).")
@click.option("--start", type=Finite(), default=None, help="glTF/GLB INPUT: first time, seconds.")
@click.option("--end", type=Finite(), default=None, help="glTF/GLB INPUT: last time, seconds.")
@click.option("--scene", type=click.IntRange(min=0), default=None, help="glTF/GLB INPUT: the scene to bake.")
@click.option("--max-output-gb", type=Finite(0, open_min=True), default=BAKE.max_output_gb, show_default=True,
              help="Refuse pictures whose frames, baked and drawn, would be larger than this.")
@click.option("--progress/--no-progress", default=None,
              help="Progress line on stderr while a glTF/GLB INPUT is baked.  [default: on a terminal, after a second]")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing on stderr but errors.")
def preview(input, output, animation, count, size, view, fps, times, space, skinning, start, end, scene,
            max_output_gb, progress, quiet):
    """Draw INPUT (a glTF/GLB, baked first, or an NPZ bake) as a contact sheet of evenly spaced
    frames labelled with their times, or as an animated GIF of every baked frame: flat-shaded,
    one camera framing the bounding box of the frames drawn (only those are baked).  Needs gltfbake[preview] (Pillow).

    \b
    Examples:
      gltfbake preview Fox.glb -o fox.png -a Run
      gltfbake preview walk.npz -o walk.gif --size 320x240 --view side
    """
    show_warnings(quiet)
    refuse_with_quiet(click.get_current_context())
    npz = input.lower().endswith(".npz")
    if npz:
        _refuse_baking(click.get_current_context())
    from .progress import Progress
    from ..render.preview import Frames, pillow, frames_to_draw, npz_clip, parse_size, picture_kind, save
    from ..io.atomic import transaction

    pillow()  # before any baking: a missing extra costs nothing
    kind = picture_kind(output)
    picture_size = None if size is None else parse_size(size)
    limit = gib_bytes(max_output_gb)
    clip = None  # the clip drawn, named where the NPZ holds several
    baking, drawing = (Progress(enabled=False if quiet else progress, label=label) for label in ("baking", "drawing"))
    try:
        if npz:
            with transaction(protect=[os.path.realpath(input)]) as outputs:
                outputs.claim(output)  # never over the input: refused before anything is read
                times, positions, clip = npz_clip(input, animation)
                frames = Frames.from_npz(input, (times, positions))
                info = save(frames, output, count=count, size=picture_size, view=view, limit=limit, progress=drawing)
        else:
            from ..api import bake, load
            from ..defaults import FIRST_CLIP
            from ..engine.options import BakeOptions

            asset = load(input)
            opts = BakeOptions(animation=FIRST_CLIP if animation is None else animation, fps=fps,
                               times=None if times is None else tuple(times), start=start, end=end, space=space,
                               skinning=skinning, normals=False, scene=scene, max_output_gb=max_output_gb)
            with transaction(protect=asset.doc.referenced_files()) as outputs:
                outputs.claim(output)  # nor over a file the asset names (its buffers, its images)
                job = bake(asset, opts, progress=baking)  # the times, before any evaluation
                frames = frames_to_draw(job, kind, count, picture_size, limit)  # only those, within the limit
                baking.close()
                info = save(frames, output, count=count, size=picture_size, view=view, limit=limit, progress=drawing)
    finally:
        baking.close()
        drawing.close()
    if not quiet:
        what = ("GIF" if output.lower().endswith(".gif") else "contact sheet") + (f" of clip {clip!r}" if clip else "")
        click.echo(f"wrote {output}: {what}, {info['frames']} frame(s), {info['size'][0]}x{info['size'][1]}", err=True)


def _refuse_baking(ctx) -> None:
    """An NPZ INPUT is baked already: an option that would choose how to bake it does nothing."""
    from ..errors import ParameterError

    idle = [name for name in BAKING if name in given(ctx)]
    if idle:
        raise ParameterError("{%s} does nothing for an NPZ input (it is for glTF/GLB inputs: an NPZ is baked "
                             "already)" % idle[0], idle[0])

"""``gltfbake bake``: evaluate one clip (or all) at the requested times and write the result."""
from __future__ import annotations

import os

import click

from . import main, show_warnings
from .options import bake_kwargs, bake_options, named, refuse_idle, size_text


@main.command()
@click.argument("input", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(), callback=named,
              help="Output: a .npz, .glb, .gltf or .usd/.usda/.usdc file, or a folder for --format obj/pc2/mdd/vat.")
@bake_options
@click.option("--depfile", type=click.Path(dir_okay=False), default=None, callback=named,
              help="Also write a Make dependency file: OUTPUT depends on every file the bake read.")
@click.option("--progress/--no-progress", default=None,
              help="Progress line on stderr.  [default: on a terminal, for bakes over a second]")
@click.option("-v", "--verbose", is_flag=True, help="Say what was baked, per primitive, on stderr.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing on stderr but errors.")
def bake(input, output, depfile, progress, verbose, quiet, **options):
    """Bake INPUT (.gltf or .glb) to OUTPUT: positions and normals of every triangle primitive
    of every mesh instance in the default scene, per sample time.

    \b
    Examples:
      gltfbake bake samples/arm2d.gltf -o arm.npz
      gltfbake bake Fox.glb -o run.glb --animation Run --fps 60
      gltfbake bake Fox.glb -o frames/ --format obj --frame-start 1
      gltfbake bake Fox.glb -o cache/ --format pc2 --animation Walk
      gltfbake bake Fox.glb -o vat/ --format vat -a Run --vat-encoding png16
      gltfbake bake Fox.glb -o walk.npz -a Walk --keys --cycle
      gltfbake bake Fox.glb -o all.npz --all-animations --depfile all.npz.d
    """
    show_warnings(quiet, options["strict"])
    from .pipeline import bake_file
    from ..formats import infer_format
    from .progress import Progress

    kwargs = bake_kwargs(options)
    refuse_idle(click.get_current_context(), [infer_format(output, options["fmt"])], kwargs)
    bar = Progress(enabled=False if quiet else progress)
    try:
        info = bake_file(input, output, depfile=depfile, progress=bar, **kwargs)
    finally:
        bar.close()
    if verbose and not quiet:
        for line in detail_lines(info):
            click.echo(line, err=True)
    if not quiet:
        where = written(info.files, output)
        frames = info.frames  # written, which a PC2 without an off-grid end sample can make fewer
        prims = len(info.bakes[0][1].prims)
        click.echo(f"wrote {where}: {size_text(info.bytes)}, {_count(frames, 'frame')}, {prims} primitive(s)", err=True)
        replay = replay_line(info)
        if replay:
            click.echo(replay, err=True)


def detail_lines(info) -> list:
    """What was baked, per clip and primitive (``-v``), from :func:`bake_file`'s report."""
    lines = []
    for label, job in info.bakes:
        clip = job.clip
        head = f"{label}: " if label else ""
        what = "rest pose" if clip is None else f"animation {clip.index}" + (f" ({clip.name!r})" if clip.name else "")
        lines.append(f"{head}{what}, {len(job.times)} frames: {job.rule}")
        for pr in job.prims:
            i = pr.info
            kind = f"skinned, {i.influences} influences" if i.skinned else "rigid"
            morph = f", {i.morph_targets} morph targets" if i.morph_targets else ""
            lines.append(f"  {pr.key}: {i.vertex_count:,} vertices, {i.triangle_count:,} triangles, {kind}{morph}, "
                         f"normals {i.normals}")
    return lines


def _against_exact(size: int, exact, what: str) -> str:
    return (f" = {size / exact:.0%} of the {what} ({size_text(exact)})" if exact
            else " (the exact replay's size is not computed for bakes this large)")


def _normals(report) -> str:
    degrees = report.max_normal_error_degrees
    return "no normals; " if degrees is None else f"normals within {degrees:.2f} degrees; "


def replay_line(info) -> str | None:
    """The compact or skinned replay's report, if the output is one."""
    return compact_line(info) if info.compact is not None else skin_line(info)


def skin_line(info) -> str | None:
    """The skinned replay's report (skins, joints, measured errors, size, fit time), if it is one."""
    skin = info.skin
    if skin is None:
        return None
    versus, normals = _against_exact(info.bytes, skin.exact_bytes, "exact morph replay"), _normals(skin)
    bound = "" if skin.tolerance is None else f" (tolerance {skin.tolerance:g})"
    return (f"skinned replay: {skin.skins} skin(s), {max(skin.joints.values(), default=0)} joint(s) at most, "
            f"at most 4 influences per vertex; "
            f"largest error {skin.max_position_error:.3g} of the diagonal{bound}, RMS {skin.rms_position_error:.3g}; "
            f"{normals}fitted in {skin.fit_seconds:.2f} s; {size_text(info.bytes)}{versus}")


def compact_line(info) -> str | None:
    """The compact replay's report (kept frames, targets, measured errors, size), if it is one."""
    compact = info.compact
    if compact is None:
        return None
    versus, normals = _against_exact(info.bytes, compact.exact_bytes, "exact replay"), _normals(compact)
    return (f"compact replay: kept {compact.frames_kept} of {compact.frames_baked} frames, "
            f"{_count(max(compact.targets.values(), default=0), 'target')}"
            f" in {max(compact.regions.values(), default=1)} region(s) per primitive at most"
            f"{', 16-bit' if compact.quantised else ''}; largest error "
            f"{compact.max_position_error:.3g} of the diagonal (tolerance {compact.tolerance:g}), "
            f"{normals}{size_text(info.bytes)}{versus}")


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'s' * (n != 1)}"


def written(files: list, output: str) -> str:
    """What a bake wrote, as its report line names it: the file, the folder's count, or the
    files of one output that became several (a .gltf and its .bin, USD's file per clip)."""
    if os.path.isdir(output):  # (a folder of one frame too: not the one file inside it)
        return f"{_count(len(files), 'file')} in {output}"
    if len(files) == 1:
        return files[0]
    folder = os.path.dirname(output)
    return f"{len(files)} files ({', '.join(os.path.basename(f) for f in files)}{f' in {folder}' if folder else ''})"

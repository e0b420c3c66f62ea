"""Options shared by ``gltfbake bake`` and ``gltfbake batch``."""
from __future__ import annotations

import functools

import click

from ..errors import ParameterError
from ..formats import FORMATS

from ..engine.options import BakeOptions, WriteOptions

BAKE, WRITE = BakeOptions(), WriteOptions()  # the defaults shown in --help come from the library's own


def named(ctx, param, value):
    """A file name option's value, refused when empty ('--depfile ""' wrote no depfile and said nothing)."""
    if value is not None and not str(value).strip():
        raise click.BadParameter("needs a name, not an empty one")
    return value


def times_option(ctx, param, value):
    if value is None:
        return None
    from ..evaluate.times import parse_times

    try:
        return parse_times(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


class Finite(click.ParamType):
    """A finite float (``inf`` and ``nan`` are usage errors), optionally above a minimum."""

    name = "float"

    def __init__(self, minimum: float | None = None, open_min: bool = False):
        self.minimum, self.open_min = minimum, open_min

    def convert(self, value, param, ctx):
        import math

        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(x):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        if self.minimum is not None and (x < self.minimum or (self.open_min and x == self.minimum)):
            self.fail(f"{value!r} must be {'above' if self.open_min else 'at least'} {self.minimum:g}", param, ctx)
        return x


INT32 = click.IntRange(-(2**31), 2**31 - 1)

BAKE_OPTIONS = [
    click.option("-f", "--format", "fmt", type=click.Choice(list(FORMATS)), default=None,
                 help="Output format.  [default: from the output's extension]"),
    click.option("-a", "--animation", default=None,
                 help="Clip name or index; 'none' for the rest pose.  [default: the first clip]"),
    click.option("--all-animations", is_flag=True,
                 help="Bake every clip: NPZ members under {clip}/, one glTF animation per clip, a USD file "
                      "per clip (<stem>_<clip>.usd*), an OBJ/PC2/MDD/VAT subfolder per clip."),
    click.option("--fps", type=Finite(0, open_min=True), default=BAKE.fps,
                 help="Sample at start + k/FPS up to the end, the last sample exactly at the end.  With --times, "
                      "--frames or --keys: the rate PC2, USD and VAT count frames at (refused for other formats)."),
    click.option("--times", callback=times_option, metavar="T0,T1,...",
                 help="Explicit times in seconds, kept in the order given (the options below are then refused)."),
    click.option("--start", type=Finite(), default=None, help="First time, seconds (clamped to the clip).  [default: 0]"),
    click.option("--end", type=Finite(), default=None,
                 help="Last time, seconds (clamped to the clip).  [default: the clip's end]"),
    click.option("--frames", type=click.IntRange(min=1, max=10_000_000), default=None,
                 help="N evenly spaced samples from start to end (instead of --fps)."),
    click.option("--keys", is_flag=True, help="Bake on keys: the union of the clip's own key times."),
    click.option("--cycle", is_flag=True, help="Drop the last sample when it repeats the first pose (looping clips)."),
    click.option("--scene", type=click.IntRange(min=0), default=BAKE.scene,
                 help="Bake this scene (an index).  [default: the file's default scene]"),
    click.option("--no-instances", is_flag=True,
                 help="EXT_mesh_gpu_instancing: bake each instanced node once, without its instances.  "
                      "[default: one output per instance, node{N}_mesh{M}_prim{P}_inst{I}]"),
    click.option("--space", type=click.Choice(["world", "local"]), default=BAKE.space,
                 help="world: scene space.  local: each primitive in the frame of the node holding its mesh."),
    click.option("--skinning", type=click.Choice(["lbs", "dqs"]), default=BAKE.skinning,
                 help="lbs: linear blend skinning, as glTF specifies.  dqs: dual quaternions, as UsdSkel defines "
                      "them (no collapsing elbow or candy wrapper)."),
    click.option("--no-normals", is_flag=True, help="Do not compute or write normals."),
    click.option("--interpolation", type=click.Choice(["linear", "step"]), default=WRITE.interpolation,
                 help="glTF output: how the replay moves between baked frames."),
    click.option("--frame-start", type=INT32, default=WRITE.frame_start, help="OBJ/PC2 output: number of the first frame."),
    click.option("--compress", is_flag=True, help="NPZ output: deflate the members (smaller, slower)."),
    click.option("--tolerance", type=Finite(0, open_min=True), default=WRITE.tolerance,
                 help="glTF output: a compact replay within this fraction of each primitive's bounding-box "
                      "diagonal at every baked time (fewer frames, a shared basis, 16-bit targets); with "
                      "--replay skin, the largest error the skin fit may have (else refused).  "
                      "[default: the exact replay]"),
    click.option("--basis", default=WRITE.basis, metavar="auto|global|frames|K",
                 help="Compact replays: the smallest file, each region of a mesh with its own basis (auto); "
                      "one basis per primitive, the fewest targets (global); one target per kept frame (frames); "
                      "or one basis of K targets."),
    click.option("--replay", type=click.Choice(["morph", "skin"]), default=WRITE.replay,
                 help="glTF output: morph targets (exact, or compact with --tolerance), or a skin of at most 4 "
                      "influences per vertex on the source's joints, its weights fitted to every baked frame "
                      "(the error measured and reported)."),
    click.option("--bones", type=click.IntRange(1, 1024), default=WRITE.bones,
                 help="Skinned replays: fit this many new rigid bones per primitive (skinning decomposition) "
                      "instead of refitting the source's joints: for morph targets, node animation, DQS.  "
                      "[default: the source's joints]"),
    click.option("--vat-width", type=click.IntRange(1, 16384), default=WRITE.vat_width,
                 help="VAT output: texels per row.  [default: the smallest power of two that holds a frame's "
                      "vertices, at most 8192]"),
    click.option("--vat-encoding", type=click.Choice(["float16", "float32", "png16"]), default=WRITE.vat_encoding,
                 help="VAT output: 16-bit PNG remapped to the bounding box, or OpenEXR half or float positions."),
    click.option("--precision", type=click.Choice(["single", "double"]), default=BAKE.precision,
                 help="Skinning products in float32 (rounding like the float32 output's) or float64."),
    click.option("--max-output-gb", type=Finite(0, open_min=True), default=BAKE.max_output_gb,
                 help="Refuse bakes whose arrays would be larger than this."),
    click.option("--strict", is_flag=True,
                 help="Treat what gltfbake would tolerate with a warning (weights not summing to 1, ...) as an error."),
]


def bake_options(fn):
    for opt in reversed(BAKE_OPTIONS):
        fn = opt(fn)
    return functools.wraps(fn)(fn)


def _basis(text: str):
    if text in ("auto", "global", "frames"):
        return text
    if text.isascii() and text.isdigit() and len(text) < 10 and int(text) > 0:  # (isdigit alone takes "²")
        return int(text)
    raise click.BadParameter(f"{text!r:.40}: use auto, global, frames or a positive number of targets", param_hint="'--basis'")


def bake_kwargs(o: dict) -> dict:
    """The :class:`BakeOptions` and :class:`WriteOptions` of :func:`gltfbake.cli.pipeline.bake_file`
    from the parsed options."""
    animation = o["animation"]
    return dict(bake=BakeOptions(animation=BAKE.animation if animation is None else animation, fps=o["fps"],
                                 times=None if o["times"] is None else tuple(o["times"]), start=o["start"],
                                 end=o["end"], frames=o["frames"], keys=o["keys"], cycle=o["cycle"],
                                 space=o["space"], skinning=o["skinning"], normals=not o["no_normals"],
                                 precision=o["precision"], scene=o["scene"], instances=not o["no_instances"],
                                 max_output_gb=o["max_output_gb"]),
                write=WriteOptions(format=o["fmt"], all_animations=o["all_animations"],
                                   interpolation=o["interpolation"], frame_start=o["frame_start"],
                                   compress=o["compress"], tolerance=o["tolerance"], basis=_basis(o["basis"]),
                                   replay=o["replay"], bones=o["bones"],
                                   vat_width=o["vat_width"], vat_encoding=o["vat_encoding"]))


def given(ctx) -> set:
    """The parameters given on the command line (or by the environment), not left to their defaults."""
    from click.core import ParameterSource

    return {n for n in ctx.params if ctx.get_parameter_source(n) not in (ParameterSource.DEFAULT,
                                                                         ParameterSource.DEFAULT_MAP, None)}


def refuse_idle(ctx, formats, kwargs: dict) -> None:
    """Refuse, before anything is read, an option given that would do nothing: with the output
    ``formats``, with the other options given, or with ``-q``."""
    from ..formats import check_frame_rate, check_options

    names, o = given(ctx), ctx.params
    if "animation" in names and o["all_animations"]:
        raise ParameterError("{animation} does nothing with {all_animations}: every clip is baked", "animation")
    kwargs["bake"].time_spec()  # refuses what explicit or key times would ignore
    times_from = next((n for n in ("times", "frames", "keys") if n in names), None)
    for fmt in sorted(set(formats)):
        check_options(fmt, names, o["replay"])
        check_frame_rate(fmt, "fps" in names, times_from)
    refuse_with_quiet(ctx)


def refuse_with_quiet(ctx) -> None:
    """``-v`` or ``--progress`` given with ``-q``: each would print what ``-q`` keeps quiet."""
    names, o = given(ctx), ctx.params
    if o.get("quiet"):
        for name in ("verbose", "progress"):
            if name in names and o.get(name):
                raise ParameterError("{%s} does nothing with {quiet}: it prints only errors" % name, name)


def size_text(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return ""

"""Output formats.  Every writer takes a :class:`~gltfbake.engine.frames.FrameSource` (a
:class:`~gltfbake.engine.bake.Bake`, streamed, or the :class:`~gltfbake.engine.result.BakeResult`
it made: writers cannot tell them apart) and a path, and writes atomically: a failed bake leaves
nothing behind (see :mod:`.atomic`).  What a writer may read of its source is listed in
:mod:`gltfbake.engine.frames`.

| format | output | memory |
|---|---|---|
| npz  | one ``.npz`` file                      | two chunks of frames (``--compress``: the whole bake) |
| glb / gltf | one file (+ ``.bin`` for gltf) | the whole bake |
| obj  | a folder: one ``.obj`` per frame + ``.mtl`` | one chunk of frames (``Bake.chunk_frames``) |
| pc2  | a folder: one ``.pc2`` per primitive      | one chunk of frames |
| mdd  | a folder: one ``.mdd`` per primitive      | one chunk of frames |
| usd  | one ``.usd``/``.usda``/``.usdc`` file     | the whole bake (usd-core's layer) |
| vat  | a folder: textures, ``mesh.glb``, ``vat.json`` | the whole bake |
"""
from __future__ import annotations

import contextlib
import gc
import os

from dataclasses import dataclass, field

from ..errors import ParameterError, UsageError
from ..io.atomic import MARKER, atomic_folder, protecting


@dataclass(frozen=True)
class TargetAccessors:
    """How the exact glTF replay stored its position targets (one per primitive and frame).

    Attributes
    ----------
    empty : int
        Targets whose deltas are all zero: an accessor with no data.
    sparse : int
        Sparse accessors over the vertices that move.
    dense : int
        Dense accessors.
    """

    empty: int = 0
    sparse: int = 0
    dense: int = 0


@dataclass(frozen=True)
class CompactReport:
    """What a compact glTF replay (``tolerance``) kept and measured; :meth:`to_json` is the
    ``asset.extras.gltfbake.compact`` object of the file.

    Attributes
    ----------
    tolerance : float
        The tolerance asked for, a fraction of each primitive's bounding-box diagonal.
    basis : str or int
        The basis asked for: "auto", "global", "frames" or a number of targets K.
    frames_baked : int
        Baked frames over every clip.
    frames_kept : int
        Frames kept as animation keys.
    targets : dict of str to int
        Morph targets per primitive key.
    regions : dict of str to int
        Regions (each with its own basis) per primitive key.
    quantised : bool
        Whether any target is 8- or 16-bit (the file then requires KHR_mesh_quantization).
    position_targets : dict of str to int
        Position targets per encoding ("int8", "int16", "float").
    normal_targets : dict of str to int
        Normal targets per encoding ("int8", "int16", "float", "empty").
    max_position_error : float
        Largest position error measured over every baked frame and vertex, relative to the
        diagonal: within ``tolerance``, except for a fixed K that cannot reach it.
    max_normal_error_degrees : float or None
        Largest normal error measured over every baked frame and vertex, degrees; None when no
        primitive has normals.
    exact_bytes : int or None
        The exact replay's size, or None for bakes past the size up to which it is computed.
    """

    tolerance: float
    basis: str | int
    frames_baked: int
    frames_kept: int
    targets: dict
    regions: dict
    quantised: bool
    position_targets: dict
    normal_targets: dict
    max_position_error: float
    max_normal_error_degrees: float | None
    exact_bytes: int | None

    def to_json(self) -> dict:
        """The report as the file's extras hold it (a normal error of 0 without normals; not the
        fit's time, which would make every run's bytes differ)."""
        return {"tolerance": self.tolerance, "basis": self.basis, "frames_baked": self.frames_baked,
                "frames_kept": self.frames_kept, "targets": dict(self.targets), "regions": dict(self.regions),
                "quantised": self.quantised, "position_targets": dict(self.position_targets),
                "normal_targets": dict(self.normal_targets), "max_position_error": self.max_position_error,
                "max_normal_error_degrees": self.max_normal_error_degrees or 0.0, "exact_bytes": self.exact_bytes}


@dataclass(frozen=True)
class SkinReport:
    """What a skinned glTF replay (``replay="skin"``) fitted and measured; :meth:`to_json` is
    the ``asset.extras.gltfbake.skin`` object of the file.

    Attributes
    ----------
    fit : str
        "refit": the source's joints kept, each vertex's (at most four) weights solved;
        "decomposition": new rigid bones and their weights fitted to the bake.
    bones : int or None
        The bones per primitive asked for (a decomposition), or None (a refit).
    tolerance : float or None
        The bound asked for (a fraction of each primitive's bounding-box diagonal), if any.
    skins : int
        Skins written (primitives moved by the same joints share one).
    joints : dict of str to int
        Joints of each primitive's skin, per primitive key.
    max_position_error : float
        Largest position error over every baked frame and vertex, relative to the primitive's
        diagonal, as glTF's skinning plays the file's own (float32) keys, binds and weights.
    rms_position_error : float
        The root mean square of the same distances over every primitive, frame and vertex,
        relative to the diagonal (the largest primitive's ratio).
    max_normal_error_degrees : float or None
        Largest angle between the skinned normals (inverse-transpose rule) and the bake's;
        None when no primitive has normals.
    errors : dict of str to float
        Each primitive's largest position error, relative to its diagonal.
    exact_bytes : int or None
        The exact morph replay's size, or None for bakes past the size up to which it is computed.
    fit_seconds : float
        Time spent fitting and measuring (not writing).
    """

    fit: str
    bones: int | None
    tolerance: float | None
    skins: int
    joints: dict
    max_position_error: float
    rms_position_error: float
    max_normal_error_degrees: float | None
    errors: dict
    exact_bytes: int | None
    fit_seconds: float

    def to_json(self) -> dict:
        """The report as the file's extras hold it (a normal error of 0 without normals; not the
        fit's time, which would make every run's bytes differ)."""
        return {"fit": self.fit, "bones": self.bones, "tolerance": self.tolerance, "skins": self.skins, "joints": dict(self.joints),
                "max_position_error": self.max_position_error, "rms_position_error": self.rms_position_error,
                "max_normal_error_degrees": self.max_normal_error_degrees or 0.0, "errors": dict(self.errors),
                "exact_bytes": self.exact_bytes}


@dataclass
class WriteReport:
    """What a writer wrote.

    Attributes
    ----------
    files : list of str
        Every file written, sorted within a folder.
    bytes : int
        Their total size.
    frames : int
        Frames written over every clip (a PC2 without an off-grid end sample can hold fewer
        than were baked).
    compact : CompactReport or None
        A compact glTF replay's report; None for every other output.
    accessors : TargetAccessors or None
        The exact glTF replay's position targets by accessor kind; None for other outputs.
    skin : SkinReport or None
        A skinned glTF replay's report; None for every other output.
    bakes : list of (str or None, Bake)
        The (clip label, bake) pairs written, set by :func:`gltfbake.cli.pipeline.bake_file`
        (empty from the writers themselves).
    """

    files: list
    bytes: int
    frames: int
    compact: CompactReport | None = None
    accessors: TargetAccessors | None = None
    skin: SkinReport | None = None
    bakes: list = field(default_factory=list)


@dataclass(frozen=True)
class Writer:
    """A format: whether it writes a folder, the options it takes, and where its function is
    (imported on first use, so choosing a format costs nothing until it writes)."""

    folder: bool
    options: tuple
    module: str
    function: str
    frame_rate: bool = False  # counts its frames at the bake's fps (which then matters with explicit times)


WRITERS = {
    "npz": Writer(False, ("compress", "normals"), "npz", "write_npz"),
    "glb": Writer(False, ("interpolation", "normals", "tolerance", "basis", "replay", "bones"), "gltf",
                  "write_glb"),
    "gltf": Writer(False, ("interpolation", "normals", "tolerance", "basis", "replay", "bones"), "gltf",
                   "write_gltf"),
    "obj": Writer(True, ("frame_start", "normals"), "obj", "write_obj"),
    "pc2": Writer(True, ("frame_start",), "pc2", "write_pc2", frame_rate=True),
    "mdd": Writer(True, (), "mdd", "write_mdd"),
    "usd": Writer(False, ("normals",), "usd", "write_usd", frame_rate=True),  # usd-core: the [usd] extra
    "vat": Writer(True, ("vat_width", "vat_encoding", "normals"), "vat", "write_vat",
                  frame_rate=True),  # EXR: the [vat] extra
}
FORMATS = tuple(WRITERS)
FOLDER_FORMATS = tuple(f for f, w in WRITERS.items() if w.folder)  # replaced whole by each bake
# options some formats take and others do not (normals are every bake's, and skipped by those without)
FORMAT_OPTIONS = tuple(sorted({o for w in WRITERS.values() for o in w.options} - {"normals"}))


@contextlib.contextmanager
def collector_paused():
    """Python's cyclic garbage collector off for the length of a writer's loop that makes a
    container or more per primitive and frame and no cycles (the exact glTF replay, USD's time
    samples): each of its full collections walks every one of them again, about 5% of such a
    bake.  Back on after, if it was on."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def check_options(fmt: str, given, replay: str = "morph") -> None:
    """Refuse, naming it, a format option among ``given`` (the parameters a caller set) that
    ``fmt`` does not take, or that does nothing without another (or with ``replay``, the
    replay asked for): it would be ignored."""
    for name in sorted(given):
        if name in FORMAT_OPTIONS and name not in WRITERS[fmt].options:
            takers = ", ".join(f for f, w in WRITERS.items() if name in w.options)
            raise ParameterError("{%s} does nothing for {fmt} output (it is for {takers})" % name, name,
                                 fmt=fmt, takers=takers)
    if "basis" in given and "tolerance" not in given:
        raise ParameterError("{basis} does nothing without {tolerance}: it shapes compact replays", "basis")
    if "bones" in given and replay != "skin":
        raise ParameterError("{bones} does nothing without {replay} skin: it is the skin decomposition's bone count",
                             "bones")
    if "basis" in given and replay == "skin":
        raise ParameterError("{basis} does nothing with {replay} skin: it shapes compact morph replays", "basis")


def check_frame_rate(fmt: str, fps_given: bool, times_from: str | None) -> None:
    """Refuse an fps given with times that are not its grid (``times_from``: the parameter that
    chose them, ``times``, ``frames`` or ``keys``) for a format that does not count frames at it."""
    if fps_given and times_from and not WRITERS[fmt].frame_rate:
        counted = ", ".join(f for f, w in WRITERS.items() if w.frame_rate)
        raise ParameterError("{fps} does nothing with {%s} for {fmt} output (only {counted} count frames at "
                             "{fps})" % times_from, "fps", fmt=fmt, counted=counted)


def options_for(fmt: str, available: dict) -> dict:
    """The options format ``fmt`` declares, taken from ``available`` (others are not its business)."""
    return {k: available[k] for k in WRITERS[fmt].options if k in available}


EXTENSIONS = {"npz": (".npz",), "glb": (".glb",), "gltf": (".gltf",), "usd": (".usd", ".usda", ".usdc")}


def infer_format(path, format: str | None = None) -> str:
    """The format of an output ``path``: ``format`` if given, else its extension's.  A
    single-file format is written to exactly the name given, so a name with another format's
    extension is refused (``-o mine.glb --format usd``), as is a USD name that is not
    ``.usd``/``.usda``/``.usdc`` (USD readers tell a layer's format by its extension), and a
    folder format's name carrying a file format's extension (``-o new.glb --format vat``)."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    named = next((f for f, exts in EXTENSIONS.items() if ext in exts), None)
    if format:
        if format not in FORMATS:
            raise UsageError(f"unknown output format {format!r} (known: {', '.join(FORMATS)})")
        if WRITERS[format].folder and named is not None:
            raise UsageError(f"output {os.fspath(path)!r} does not fit format {format}: it is named like a "
                             f"{named} file, and {format} writes a folder (name it without {ext})")
        if (not WRITERS[format].folder and named not in (None, format)) or (format == "usd" and named != "usd"):
            raise UsageError(f"output {os.fspath(path)!r} does not fit format {format}: name it "
                             f"{', '.join(EXTENSIONS[format])}")
        return format
    if named:
        return named
    raise UsageError(f"cannot tell the output format from {os.fspath(path)!r}: name it .npz, .glb, .gltf, .usd, "
                     ".usda or .usdc, or give --format (obj, pc2, mdd and vat write a folder)")


def _files_below(tmp: str, final: str) -> list:
    out = []
    for root, _, names in os.walk(tmp):
        for n in names:
            if n != MARKER:
                out.append(os.path.join(final, os.path.relpath(os.path.join(root, n), tmp)))
    return sorted(out)


MESH_FORMATS = ("glb", "gltf", "vat")  # formats that write indexed triangle meshes


def _refuse_primitives_without_triangles(source, fmt: str) -> None:
    """A primitive left with no whole triangle (a strip of two indices) has no mesh a glTF
    can hold (an accessor of no element is invalid): an error naming it, before anything is
    written; NPZ, OBJ, point caches and USD write its vertices."""
    for pr in source.prims:
        if len(pr.geom.triangles) == 0:
            raise source.input.error(f"primitive {pr.key} has no whole triangle: {fmt} output cannot hold it "
                                     "(npz, obj, pc2, mdd and usd can)", f"/meshes/{pr.inst.mesh}/primitives/{pr.primitive}")


def guarded(source):
    """A block in which nothing is written over a file ``source`` (a frame source or an
    :class:`~gltfbake.engine.asset.Asset`) reads: the input, its buffers and images
    (:func:`~gltfbake.io.atomic.protecting`).  Every writer's call runs in one, so the library,
    the commands and the pytest plugin refuse alike (a frame source without an input, a
    hand-made :class:`~gltfbake.engine.result.BakeResult`, protects nothing)."""
    given = getattr(source, "input", None)
    return protecting(given.referenced_files() if given is not None else [])


def _write(bakes, path, fmt: str, options: dict) -> WriteReport:
    """``bakes``: one Bake (or BakeResult for npz), or [(label, Bake)] for several clips."""
    multi = isinstance(bakes, list)
    with guarded(bakes[0][1] if multi else bakes) as outputs:
        if not multi:  # refused before a frame is evaluated (USD's clips are files of their own)
            outputs.claim(path, folder=WRITERS[fmt].folder)
        return _write_guarded(bakes, path, fmt, options)


def _write_guarded(bakes, path, fmt: str, options: dict) -> WriteReport:
    import importlib

    spec = WRITERS[fmt]
    unknown = sorted(set(options) - set(spec.options))
    if unknown:
        raise UsageError(f"the {fmt} writer takes no option {', '.join(unknown)} (it takes: "
                         f"{', '.join(spec.options) or 'none'})")
    writer = getattr(importlib.import_module(f"{__name__}.{spec.module}"), spec.function)
    multi = isinstance(bakes, list)
    if fmt in MESH_FORMATS:
        _refuse_primitives_without_triangles(bakes[0][1] if multi else bakes, fmt)
    if not spec.folder:  # one file (a Bake streams: its frames are written as they are evaluated)
        return writer(bakes, path, **options)
    final = os.fspath(path)
    frames = 0
    with atomic_folder(final) as tmp:  # the folder is replaced whole: it holds this bake only
        for label, b in (bakes if multi else [(None, bakes)]):
            where = tmp if label is None else os.path.join(tmp, label)  # a subfolder per clip
            if label is not None:
                os.mkdir(where)
            frames += writer(b, where, **options)
        files = _files_below(tmp, final)
        size = sum(os.path.getsize(os.path.join(tmp, os.path.relpath(f, final))) for f in files)
    return WriteReport(files, size, frames)


def write(bake, path, format: str | None = None, **options) -> WriteReport:
    """Write ``bake`` (a :class:`~gltfbake.engine.bake.Bake` or the
    :class:`~gltfbake.engine.result.BakeResult` it made) with the writer's own options;
    returns what was written (:class:`WriteReport`).  :func:`gltfbake.write` is the public
    form (options as a :class:`~gltfbake.engine.options.WriteOptions`)."""
    return _write(bake, path, infer_format(path, format), options)


def write_source(source, path, options) -> WriteReport:
    """Write ``source`` (a frame source, or [(clip label, frame source)] for several clips of one
    asset) as :class:`~gltfbake.engine.options.WriteOptions` ``options`` say: each format takes the
    options it declares (:data:`WRITERS`), and normals when its source has them."""
    from dataclasses import asdict

    fmt = infer_format(path, options.format)
    first = source[0][1] if isinstance(source, list) else source
    return _write(source, path, fmt, options_for(fmt, dict(asdict(options), normals=first.normals)))


def write_multi(bakes, path, format: str | None = None, **options) -> WriteReport:
    """Write several clips of one asset ([(label, Bake)]): NPZ members under ``{label}/``, one
    glTF animation per clip, or a subfolder per clip for OBJ, PC2 and MDD."""
    return _write(list(bakes), path, infer_format(path, format), options)

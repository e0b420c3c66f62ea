"""Output formats.  Every writer takes a prepared :class:`gltfbake.bake.Bake` and a path and
writes atomically: a failed bake leaves nothing behind (see :mod:`.atomic`).

What a writer may use of a Bake (its public interface): ``times`` [F], ``clip`` (None for the
rest pose), ``rule``, ``fps`` and ``fps_grid``, ``space``, ``normals``, ``manifest()``; ``prims``,
a list of :class:`gltfbake.bake.PreparedPrimitive` (key, instance, geometry, flat, info);
``chunk_frames()`` and ``chunks(n)``, which yield ``(start, stop, {key: (positions, normals)})``
a chunk of frames at a time; ``asset`` for what is copied from the source, through
:mod:`.source` (extra attributes, materials, textures, images).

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

import os

from dataclasses import dataclass

from ..errors import ParameterError, UsageError
from .atomic import MARKER, atomic_folder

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
    "glb": Writer(False, ("interpolation", "normals", "tolerance", "basis"), "gltf", "write_glb"),
    "gltf": Writer(False, ("interpolation", "normals", "tolerance", "basis"), "gltf", "write_gltf"),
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


def check_options(fmt: str, given) -> None:
    """Refuse, naming it, a format option among ``given`` (the parameters a caller set) that
    ``fmt`` does not take, or that does nothing without another: it would be ignored."""
    for name in sorted(given):
        if name in FORMAT_OPTIONS and name not in WRITERS[fmt].options:
            takers = ", ".join(f for f, w in WRITERS.items() if name in w.options)
            raise ParameterError("{%s} does nothing for {fmt} output (it is for {takers})" % name, name,
                                 fmt=fmt, takers=takers)
    if "basis" in given and "tolerance" not in given:
        raise ParameterError("{basis} does nothing without {tolerance}: it shapes compact replays", "basis")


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


def infer_format(path, format: str | None = None) -> str:
    if format:
        if format not in FORMATS:
            raise UsageError(f"unknown output format {format!r} (known: {', '.join(FORMATS)})")
        return format
    ext = os.path.splitext(os.fspath(path))[1].lower().lstrip(".")
    if ext in ("npz", "glb", "gltf"):
        return ext
    if ext in ("usd", "usda", "usdc"):
        return "usd"
    raise UsageError(f"cannot tell the output format from {os.fspath(path)!r}: name it .npz, .glb, .gltf, .usd, "
                     ".usda or .usdc, or give --format (obj, pc2, mdd and vat write a folder)")


def _files_below(tmp: str, final: str) -> list:
    out = []
    for root, _, names in os.walk(tmp):
        for n in names:
            if n != MARKER:
                out.append(os.path.join(final, os.path.relpath(os.path.join(root, n), tmp)))
    return sorted(out)


def _write(bakes, path, fmt: str, options: dict) -> dict:
    """``bakes``: one Bake (or BakeResult for npz), or [(label, Bake)] for several clips."""
    import importlib

    spec = WRITERS[fmt]
    unknown = sorted(set(options) - set(spec.options))
    if unknown:
        raise UsageError(f"the {fmt} writer takes no option {', '.join(unknown)} (it takes: "
                         f"{', '.join(spec.options) or 'none'})")
    writer = getattr(importlib.import_module(f"{__name__}.{spec.module}"), spec.function)
    multi = isinstance(bakes, list)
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
    return {"files": files, "bytes": size, "frames": frames}


def write(bake, path, format: str | None = None, **options) -> dict:
    """Write ``bake`` (a :class:`~gltfbake.bake.Bake`, or a :class:`~gltfbake.bake.BakeResult`
    for npz); returns {"files": [...], "bytes": N}."""
    return _write(bake, path, infer_format(path, format), options)


def write_multi(bakes, path, format: str | None = None, **options) -> dict:
    """Write several clips of one asset ([(label, Bake)]): NPZ members under ``{label}/``, one
    glTF animation per clip, or a subfolder per clip for OBJ, PC2 and MDD."""
    return _write(list(bakes), path, infer_format(path, format), options)

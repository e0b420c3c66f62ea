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

from ..errors import UsageError
from .atomic import MARKER, atomic_folder

@dataclass(frozen=True)
class Writer:
    """A format: whether it writes a folder, the options it takes, and where its function is
    (imported on first use, so choosing a format costs nothing until it writes)."""

    folder: bool
    options: tuple
    module: str
    function: str


WRITERS = {
    "npz": Writer(False, ("compress", "normals"), "npz", "write_npz"),
    "glb": Writer(False, ("interpolation", "normals", "tolerance", "basis"), "gltf", "write_glb"),
    "gltf": Writer(False, ("interpolation", "normals", "tolerance", "basis"), "gltf", "write_gltf"),
    "obj": Writer(True, ("frame_start", "normals"), "obj", "write_obj"),
    "pc2": Writer(True, ("frame_start",), "pc2", "write_pc2"),
    "mdd": Writer(True, (), "mdd", "write_mdd"),
    "usd": Writer(False, ("normals",), "usd", "write_usd"),  # usd-core: the [usd] extra
    "vat": Writer(True, ("vat_width", "vat_encoding", "normals"), "vat", "write_vat"),  # EXR: the [vat] extra
}
FORMATS = tuple(WRITERS)
FOLDER_FORMATS = tuple(f for f, w in WRITERS.items() if w.folder)  # replaced whole by each bake


def options_for(fmt: str, available: dict) -> dict:
    """The options format ``fmt`` declares, taken from ``available`` (others are not its business)."""
    return {k: available[k] for k in WRITERS[fmt].options if k in available}


EXTENSIONS = {"npz": (".npz",), "glb": (".glb",), "gltf": (".gltf",), "usd": (".usd", ".usda", ".usdc")}


def infer_format(path, format: str | None = None) -> str:
    """The format of an output ``path``: ``format`` if given, else its extension's.  A
    single-file format is written to exactly the name given, so a name with another format's
    extension is refused (``-o mine.glb --format usd``), as is a USD name that is not
    ``.usd``/``.usda``/``.usdc`` (USD readers tell a layer's format by its extension)."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    named = next((f for f, exts in EXTENSIONS.items() if ext in exts), None)
    if format:
        if format not in FORMATS:
            raise UsageError(f"unknown output format {format!r} (known: {', '.join(FORMATS)})")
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

"""Output formats.  Every writer takes a prepared :class:`gltfbake.bake.Bake` and a path and
writes atomically: a failed bake leaves nothing behind (see :mod:`.atomic`).

| format | output | memory |
|---|---|---|
| npz  | one ``.npz`` file                      | two chunks of frames (``--compress``: the whole bake) |
| glb / gltf | one file (+ ``.bin`` for gltf) | the whole bake |
| obj  | a folder: one ``.obj`` per frame + ``.mtl`` | one chunk of frames (``Bake.chunk_frames``) |
| pc2  | a folder: one ``.pc2`` per primitive      | one chunk of frames |
| mdd  | a folder: one ``.mdd`` per primitive      | one chunk of frames |
"""
from __future__ import annotations

import os

from ..errors import UsageError
from .atomic import MARKER, atomic_folder

FORMATS = ("npz", "glb", "gltf", "obj", "pc2", "mdd")
FOLDER_FORMATS = ("obj", "pc2", "mdd")  # these write a folder, replaced whole by each bake


def infer_format(path, format: str | None = None) -> str:
    if format:
        if format not in FORMATS:
            raise UsageError(f"unknown output format {format!r} (known: {', '.join(FORMATS)})")
        return format
    ext = os.path.splitext(os.fspath(path))[1].lower().lstrip(".")
    if ext in ("npz", "glb", "gltf"):
        return ext
    raise UsageError(f"cannot tell the output format from {os.fspath(path)!r}: name it .npz, .glb or .gltf, "
                     "or give --format (obj, pc2 and mdd write a folder)")


# Formats that write a folder: module and function, imported on first use.
_FOLDER_WRITERS = {"obj": ("obj", "write_obj"), "pc2": ("pc2", "write_pc2"), "mdd": ("mdd", "write_mdd")}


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

    multi = isinstance(bakes, list)
    if fmt == "npz":
        from .npz import write_npz

        write_npz(bakes, path, **options)  # a Bake streams: its frames are written as they are evaluated
        frames = sum(len(b.times) for _, b in bakes) if multi else len(bakes.times)
        return {"files": [os.fspath(path)], "bytes": _size(path), "frames": frames}
    if fmt in ("glb", "gltf"):
        from .gltf import write_gltf

        return write_gltf(bakes, path, binary=(fmt == "glb"), **options)
    module, name = _FOLDER_WRITERS[fmt]
    writer = getattr(importlib.import_module(f"{__name__}.{module}"), name)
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


def _size(path) -> int:
    """The size of a written output; inside a transaction it is still at its temporary name."""
    from .atomic import pending_path

    return os.path.getsize(pending_path(path))


def write(bake, path, format: str | None = None, **options) -> dict:
    """Write ``bake`` (a :class:`~gltfbake.bake.Bake`, or a :class:`~gltfbake.bake.BakeResult`
    for npz); returns {"files": [...], "bytes": N}."""
    return _write(bake, path, infer_format(path, format), options)


def write_multi(bakes, path, format: str | None = None, **options) -> dict:
    """Write several clips of one asset ([(label, Bake)]): NPZ members under ``{label}/``, one
    glTF animation per clip, or a subfolder per clip for OBJ, PC2 and MDD."""
    return _write(list(bakes), path, infer_format(path, format), options)

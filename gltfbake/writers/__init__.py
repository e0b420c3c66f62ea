"""Output formats.  Each writer takes a :class:`gltfbake.bake.BakeResult` and a path, and writes
atomically (see :mod:`.atomic`)."""
from __future__ import annotations

import os

from ..errors import UsageError

FORMATS = ("npz",)


def infer_format(path) -> str:
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext == ".npz":
        return "npz"
    raise UsageError(f"cannot tell the output format from {os.fspath(path)!r}; use a .npz name or --format")


def write(result, path, format: str | None = None, **options) -> None:
    fmt = format or infer_format(path)
    if fmt == "npz":
        from .npz import write_npz

        write_npz(result, path, **options)
    else:
        raise UsageError(f"unknown output format {fmt!r} (known: {', '.join(FORMATS)})")

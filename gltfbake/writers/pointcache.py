"""What the point-cache writers (PC2, MDD) share: one file per primitive, a header, then the
positions frame after frame, streamed a chunk of frames at a time into an atomic folder."""
from __future__ import annotations

import os

import numpy as np

from . import chunk_frames
from .atomic import atomic_folder


def write_point_caches(bake, folder, ext: str, header, dtype: str, frames: int | None = None,
                       stem: str | None = None) -> dict:
    """``header(prim) -> bytes``; positions as ``dtype`` (e.g. "<f4"); the first ``frames`` only."""
    n = len(bake.times) if frames is None else frames
    stem = stem or os.path.splitext(bake.asset.doc.name)[0]
    with atomic_folder(folder) as tmp:
        handles = {}
        try:
            for pr in bake.prims:
                fh = open(os.path.join(tmp, f"{stem}_{pr.key}.{ext}"), "wb")
                handles[pr.key] = fh
                fh.write(header(pr))
            for s, _, chunk in bake.chunks(chunk_frames(bake)):
                if s >= n:
                    break
                for key, fh in handles.items():
                    fh.write(np.ascontiguousarray(chunk[key][0][: n - s], dtype).tobytes())
        finally:
            for fh in handles.values():
                fh.close()
        files = sorted(os.listdir(tmp))
    paths = [os.path.join(os.fspath(folder), f) for f in files]
    return {"files": paths, "bytes": sum(os.path.getsize(p) for p in paths)}

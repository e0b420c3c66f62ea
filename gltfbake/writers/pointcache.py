"""What the point-cache writers (PC2, MDD) share: one file per primitive, a header, then the
positions frame after frame, streamed a chunk of frames at a time into an atomic folder."""
from __future__ import annotations

import os

import numpy as np

from . import chunk_frames


def write_point_caches(bake, folder, ext: str, header, dtype: str, frames: int | None = None,
                       stem: str | None = None) -> int:
    """Write into ``folder``: ``header(prim) -> bytes``, then positions as ``dtype`` (e.g. "<f4"),
    the first ``frames`` only.  Returns the number of frames written."""
    n = len(bake.times) if frames is None else frames
    stem = stem or os.path.splitext(bake.asset.doc.name)[0]
    handles = {}
    try:
        for pr in bake.prims:
            fh = open(os.path.join(folder, f"{stem}_{pr.key}.{ext}"), "wb")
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
    return n

"""MDD point caches (LightWave, Blender's Mesh Cache modifier, 3ds Max): one
``DIR/<stem>_<key>.mdd`` per baked primitive, big-endian:

    int32 frames, int32 points, float32 time of each frame (seconds), then float32 x, y, z
    per point per frame.

Unlike PC2, MDD stores every frame's time, so any times can be written.  Memory: one chunk of
frames at a time."""
from __future__ import annotations

import os
import struct

import numpy as np

from . import chunk_frames
from .atomic import atomic_folder


def write_mdd(bake, folder, stem: str | None = None, **_ignored) -> dict:
    stem = stem or os.path.splitext(bake.asset.doc.name)[0]
    times = np.asarray(bake.times, ">f4")
    with atomic_folder(folder) as tmp:
        handles = {}
        try:
            for pr in bake.prims:
                fh = open(os.path.join(tmp, f"{stem}_{pr.key}.mdd"), "wb")
                handles[pr.key] = fh
                fh.write(struct.pack(">ii", len(times), pr.geom.vertex_count))
                fh.write(times.tobytes())
            for _, _, frames in bake.chunks(chunk_frames(bake)):
                for key, fh in handles.items():
                    fh.write(np.ascontiguousarray(frames[key][0], ">f4").tobytes())
        finally:
            for fh in handles.values():
                fh.close()
        files = sorted(os.listdir(tmp))
    paths = [os.path.join(os.fspath(folder), f) for f in files]
    return {"files": paths, "bytes": sum(os.path.getsize(p) for p in paths)}

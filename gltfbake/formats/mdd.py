"""MDD point caches (LightWave, Blender's Mesh Cache modifier, 3ds Max): one
``DIR/<stem>_<name>.mdd`` per baked primitive (``name`` by
:func:`gltfbake.io.names.primitive_names`), big-endian:

    int32 frames, int32 points, float32 time of each frame (seconds), then float32 x, y, z
    per point per frame.

Unlike PC2, MDD stores every frame's time, so any times can be written.  Memory: one chunk of
frames at a time."""
from __future__ import annotations

import struct

import numpy as np

from ..errors import UsageError
from .pointcache import write_point_caches


def write_mdd(bake, folder, stem: str | None = None) -> int:
    with np.errstate(over="ignore"):
        seconds = np.asarray(bake.times, ">f4")
    if not np.all(np.isfinite(seconds)):
        raise UsageError("MDD stores each frame's time as float32; a time past 3.4e38 s does not fit")
    times = seconds.tobytes()
    return write_point_caches(bake, folder, "mdd",
                              lambda pr, points: struct.pack(">ii", len(bake.times), points) + times,
                              ">f4", stem=stem)

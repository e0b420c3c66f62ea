"""Point caches: one ``DIR/<stem>_<name>.pc2`` per baked primitive (``name`` by
:func:`gltfbake.io.names.primitive_names`), the format of Blender's Mesh
Cache modifier, 3ds Max's Point Cache and Houdini:

    char[12] "POINTCACHE2\\0", int32 version = 1, int32 points, float32 start frame,
    float32 sample rate (frames between samples), int32 samples, then float32 x, y, z
    per point per sample, little-endian.

Frames are counted at the bake's ``fps``: start frame = first time x fps (+ ``frame_start``),
sample rate = time step x fps.  The samples must be evenly spaced: an ``--fps`` bake whose
clip does not end on the grid drops its extra end sample (with a warning); uneven ``--times``
are refused.  Memory: one chunk of frames at a time."""
from __future__ import annotations

import struct

import numpy as np

from ..errors import UsageError, warn
from ..evaluate.times import grid_tolerance
from .pointcache import write_point_caches

HEADER = struct.Struct("<12siiffi")


def uniform_frames(bake) -> int:
    """How many leading samples are evenly spaced (all of them, or all but an off-grid end).

    "Evenly" is the grid's own rule (:func:`gltfbake.evaluate.times.grid_tolerance`): the ``--fps`` grid
    puts its end sample at the clip's end when that is within the tolerance of a grid point, so
    such an end is on the grid here too and is written."""
    t = np.asarray(bake.times)
    if len(t) < 3:
        return len(t)
    d = np.diff(t)
    even = np.abs(d - d[0]) <= grid_tolerance(t[-1] - t[0])
    if even.all():
        return len(t)
    if bake.fps_grid and even[:-1].all():
        warn(f"PC2 needs evenly spaced samples: the clip's end sample at {t[-1]:.9g} s is off the {bake.fps:g} fps "
             "grid and is not written", None, bake.input.label)
        return len(t) - 1
    raise UsageError("PC2 needs evenly spaced times; these are not (use --fps, or evenly spaced --times)")


def header_numbers(bake, n: int, frame_start: int) -> tuple[float, float]:
    """(start frame, sample rate) for the header, refused unless float32 holds them (finite,
    and a positive rate)."""
    t = bake.times
    step = float(t[1] - t[0]) * bake.fps if n > 1 else 1.0
    start = float(t[0]) * bake.fps + frame_start
    f32 = np.float32
    with np.errstate(over="ignore"):
        if n > 1 and not t[1] > t[0]:  # (evenly spaced, but not forward: a rate cannot be 0 or negative)
            raise UsageError("PC2 plays frames forward at one rate: its times must increase (these "
                             f"{'decrease' if t[1] < t[0] else 'repeat'}; give --times in increasing order)")
        if not (np.isfinite(f32(start)) and np.isfinite(f32(step)) and f32(step) > 0):
            raise UsageError(f"PC2 stores the start frame and the sample rate as float32; {start:.6g} and {step:.6g} "
                             "(from --fps, the times and --frame-start) do not fit")
    return start, step


def write_pc2(bake, folder, frame_start: int = 0, stem: str | None = None) -> int:
    n = uniform_frames(bake)
    start, step = header_numbers(bake, n, frame_start)
    return write_point_caches(
        bake, folder, "pc2", lambda pr, points: HEADER.pack(b"POINTCACHE2\0", 1, points, start, step, n),
        "<f4", frames=n, stem=stem)

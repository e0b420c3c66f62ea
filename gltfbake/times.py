"""Which times a bake samples: the ``--fps`` grid closed at the clip's end, or explicit times."""
from __future__ import annotations

import math

import numpy as np


MAX_FRAMES = 10_000_000  # beyond this a corrupt duration or a typo, not a bake


def fps_times(duration: float, fps: float) -> np.ndarray:
    """t = k / fps for k = 0, 1, ... up to ``duration``, with the final sample exactly at the
    duration.  A grid point within 1e-6 (relative) of the end is replaced by the end itself
    rather than followed by a near-duplicate sample, so a 3.4167 s clip at 30 fps has 104
    samples and a 0.6667 s one has 21, matching three.js's reference sampling."""
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be a positive number, not {fps}")
    duration = max(float(duration), 0.0)
    eps = 1e-6 * max(1.0, duration)
    n = int(math.floor((duration + eps) * fps))
    if n > MAX_FRAMES:
        raise ValueError(f"{duration:g} s at {fps:g} fps is {n + 1} frames; at most {MAX_FRAMES} are baked at once")
    t = np.arange(n + 1, dtype=np.float64) / fps
    if duration - t[-1] > eps:
        t = np.append(t, duration)
    elif n > 0:
        t[-1] = duration
    return t


def parse_times(text: str) -> np.ndarray:
    """Comma-separated seconds, kept in the order given; each finite and non-negative."""
    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            v = float(part)
        except ValueError:
            raise ValueError(f"{part!r} is not a number") from None
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"{part!r} must be a finite, non-negative number of seconds")
        out.append(v)
    if not out:
        raise ValueError("no times given")
    return np.asarray(out, dtype=np.float64)

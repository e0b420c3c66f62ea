"""Which times a bake samples: the ``--fps`` grid closed at the clip's end, or explicit times."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..defaults import FPS
from ..errors import ParameterError


MAX_FRAMES = 10_000_000  # beyond this a corrupt duration or a typo, not a bake
GRID_RTOL = 1e-6  # times this close (relative to the clip, at least 1 s) are the same grid point


def grid_tolerance(duration: float) -> float:
    """How far apart (seconds) two times may be and still be one point of an fps grid over a
    clip of ``duration``: the one rule that places the end sample and tests evenness (PC2)."""
    return GRID_RTOL * max(1.0, abs(float(duration)))


def fps_times(duration: float, fps: float) -> np.ndarray:
    """t = k / fps for k = 0, 1, ... up to ``duration``, with the final sample exactly at the
    duration.  A grid point within 1e-6 (relative) of the end is replaced by the end itself
    rather than followed by a near-duplicate sample, so a 3.4167 s clip at 30 fps has 104
    samples and a 0.6667 s one has 21, matching three.js's reference sampling."""
    if not (fps > 0 and math.isfinite(fps)):
        raise ParameterError("{fps} must be a positive, finite number, not {value}", "fps", value=fps)
    duration = max(float(duration), 0.0)
    eps = grid_tolerance(duration)
    n = (duration + eps) * fps
    if not n <= MAX_FRAMES:
        raise ParameterError("{duration:g} s at {value:g} fps is {n:.3g} frames; at most {most} are baked at once "
                             "(use a lower {fps}, {frames} or {times})", "fps", duration=duration, value=fps, n=n,
                             most=MAX_FRAMES)
    n = int(math.floor(n))
    t = np.arange(n + 1, dtype=np.float64) / fps
    if duration - t[-1] > eps:
        t = np.append(t, duration)
    elif n > 0:
        t[-1] = duration
    return t


def parse_times(text: str) -> np.ndarray:
    """Comma-separated seconds, kept in the order given; each finite and non-negative."""
    out = []
    parts = [p.strip() for p in text.split(",")]
    if len(parts) > 1 and not all(parts):  # "0,,1" or "0,1,": a time left out by mistake is not guessed
        raise ValueError(f"{text!r} has an empty item between commas")
    for part in parts:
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


@dataclass
class TimeSpec:
    """Which times to bake, resolved against a clip (so one spec serves every clip of a batch).

    ``times``: explicit seconds (used as given).  Otherwise samples within [start, end] (the
    clip by default; both clamped to [0, duration]): every key time with ``keys``, ``frames``
    evenly spaced samples, or start + k / fps up to end with end itself last.  ``cycle`` drops
    the last sample when the clip's pose there equals its first pose (a loop's closing frame).
    """

    fps: float = FPS
    times: object = None
    start: float | None = None
    end: float | None = None
    frames: int | None = None
    keys: bool = False
    cycle: bool = False

    def __post_init__(self):
        """Refuse what would be ignored: explicit times are baked as given, and key times are
        neither a number of samples nor a grid."""
        idle = [n for n, v in (("start", self.start), ("end", self.end), ("frames", self.frames)) if v is not None]
        idle += [n for n, v in (("keys", self.keys), ("cycle", self.cycle)) if v]
        if self.times is not None and idle:
            raise ParameterError("{%s} does nothing with {times}: explicit times are baked as given" % idle[0],
                                 idle[0])
        if self.keys and self.frames is not None:
            raise ParameterError("{frames} does nothing with {keys}: the clip's key times are baked", "frames")

    def resolve(self, clip) -> tuple[np.ndarray, str, bool]:
        """(times, rule, evenly spaced grid?) for ``clip`` (None: the rest pose)."""
        if self.times is not None:
            t = np.asarray(self.times, dtype=np.float64).reshape(-1)
            if t.size == 0 or not np.all(np.isfinite(t)) or np.any(t < 0):
                raise ParameterError("{times} must be a non-empty list of finite, non-negative seconds", "times")
            if t.size > MAX_FRAMES:
                raise ParameterError("{times}: {size} times; at most {most} are baked at once", "times", size=t.size,
                                     most=MAX_FRAMES)
            return t, "explicit", False
        if clip is None:  # the rest pose: one frame at 0 s, whatever span or key rule is asked for
            idle = [n for n, v in (("start", self.start), ("end", self.end)) if v is not None]
            idle += [n for n, v in (("keys", self.keys), ("cycle", self.cycle)) if v]
            if idle:
                raise ParameterError("{%s} does nothing for the rest pose: it is one frame at 0 s ({frames} N gives N "
                                     "of it)" % idle[0], idle[0])
        duration = clip.end if clip is not None else 0.0
        for name, value in (("start", self.start), ("end", self.end)):
            if value is not None and not math.isfinite(value):
                raise ParameterError(f"{{{name}}} must be a finite number of seconds, not {{value}}", name, value=value)
        start = 0.0 if self.start is None else min(max(float(self.start), 0.0), duration)
        end = duration if self.end is None else min(max(float(self.end), 0.0), duration)
        if end < start:
            raise ParameterError("{start} {s:g} is after {end} {e:g} (clip: 0 to {duration:.9g} s)", "start",
                                 s=self.start, e=self.end, duration=duration)
        span = f"[{start:.9g}, {end:.9g}] s"
        if self.keys:
            kt = clip.key_times() if clip is not None else np.zeros(1)
            t = kt[(kt >= start) & (kt <= end)]
            if t.size == 0:
                t = np.array([start])
            rule, grid = f"the clip's key times in {span}", False
        elif self.frames is not None:
            if not 1 <= self.frames <= MAX_FRAMES:
                raise ParameterError("{frames} must be between 1 and {most}, not {value}", "frames", most=MAX_FRAMES,
                                     value=self.frames)
            t = np.linspace(start, end, self.frames) if self.frames > 1 else np.array([start])
            rule, grid = f"{self.frames} evenly spaced samples over {span}", True
        else:
            t = start + fps_times(end - start, self.fps)
            t[-1] = end  # exactly: start + (end - start) can miss it by a rounding step
            rule = f"{start:.9g} + k/{self.fps:g} s up to {end:.9g} s, which is the last sample"
            grid = True
        if self.cycle and len(t) > 1 and clip is not None and _same_pose(clip, t[0], t[-1]):
            t = t[:-1]
            rule += ", without the last (it repeats the first pose: --cycle)"
        return t, rule, grid


def _same_pose(clip, t0: float, t1: float, tol: float = 1e-6) -> bool:
    """Whether every channel of ``clip`` has the same value at t0 and t1 (q and -q alike)."""
    for ch in clip.channels:
        a, b = ch.sampler.evaluate(np.array([t0, t1]), rotation=ch.path == "rotation")
        if ch.path == "rotation":
            if abs(abs(float(np.dot(a, b))) - 1.0) > tol:
                return False
        elif np.abs(a - b).max() > tol * max(1.0, np.abs(a).max()):
            return False
    return True

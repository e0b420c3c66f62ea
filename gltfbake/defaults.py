"""The one home of gltfbake's defaults, read by the library, the command line and the pytest
plugin alike (so ``--help``, ``asset.bake()`` and the fixture cannot disagree)."""
from __future__ import annotations

from dataclasses import dataclass


class _FirstClip:
    """The default clip: the asset's first animation, or the rest pose when it has none.

    A sentinel object, not a string, so that a clip really named "default" can be asked for."""

    _instance = None

    def __new__(cls):
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "FIRST_CLIP"

    def __reduce__(self):  # batch workers receive it pickled: it must stay the one object
        return (_FirstClip, ())


FIRST_CLIP = _FirstClip()
FPS = 30.0
MAX_OUTPUT_GB = 16.0
MAX_OUTPUT_BYTES = int(MAX_OUTPUT_GB * 2**30)  # refused unless raised: a corrupt input, not real work
COMPARE_TOLERANCE = 1e-4  # gltfbake compare: largest error allowed, relative to the diagonal
GOLDEN_RTOL = 1e-5  # the pytest plugin's default


@dataclass(frozen=True)
class BakeOptions:
    """What to bake, with gltfbake's defaults: the command line's options take their defaults
    from here, and :meth:`bake_kwargs` gives :class:`gltfbake.bake.Bake` its arguments."""

    animation: object = FIRST_CLIP  # a name, an index, None / "none" (the rest pose)
    fps: float = FPS
    times: tuple | None = None  # explicit seconds (override everything below)
    start: float | None = None
    end: float | None = None
    frames: int | None = None
    keys: bool = False
    cycle: bool = False
    space: str = "world"
    normals: bool = True
    precision: str = "single"
    max_output_gb: float = MAX_OUTPUT_GB

    def time_spec(self):
        from .times import TimeSpec

        return TimeSpec(fps=self.fps, times=self.times, start=self.start, end=self.end, frames=self.frames,
                        keys=self.keys, cycle=self.cycle)

    def bake_kwargs(self) -> dict:
        return dict(times=self.time_spec(), normals=self.normals, space=self.space, precision=self.precision,
                    max_output_bytes=int(self.max_output_gb * 2**30))


@dataclass(frozen=True)
class WriteOptions:
    """How to write it; each writer takes the options it declares (:data:`gltfbake.writers.WRITERS`)."""

    format: str | None = None  # from the output's extension when None
    all_animations: bool = False
    interpolation: str = "linear"  # glb / gltf
    frame_start: int = 0  # obj / pc2
    compress: bool = False  # npz

"""What to bake and how to write it, as option objects holding gltfbake's defaults: the command
line takes its defaults from them, :func:`gltfbake.bake`, :func:`gltfbake.write` and the pytest
plugin theirs (light to import: ``gltfbake --help`` reads them).

Each is frozen; :meth:`BakeOptions.replace` and :meth:`WriteOptions.replace` give a copy with some
fields changed, refusing names that are not fields (a typo must not be ignored)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..defaults import FIRST_CLIP, FPS, MAX_OUTPUT_GB, gib_bytes
from ..errors import ParameterError, UsageError


def _replace(options, overrides: dict):
    fields = {f.name for f in dataclasses.fields(options)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise UsageError(f"{type(options).__name__} has no option {', '.join(unknown)} (it has: "
                         f"{', '.join(sorted(fields))})")
    if "times" in overrides and overrides["times"] is not None:  # any sequence of seconds, kept as given
        import numpy as np

        overrides = {**overrides, "times": tuple(float(t) for t in np.asarray(overrides["times"], np.float64).reshape(-1))}
    return dataclasses.replace(options, **overrides) if overrides else options


def _choice(name: str, value, allowed: tuple) -> None:
    if not isinstance(value, str) or value not in allowed:
        raise ParameterError("{%s} must be {known}, not {value!r}" % name, name,
                             known=" or ".join(repr(a) for a in allowed), value=value)


def _threads(value) -> None:
    import operator

    try:  # (any whole number: numpy's too)
        whole = None if value is None or isinstance(value, bool) else operator.index(value)
    except TypeError:
        whole = None
    if value is not None and (whole is None or whole < 1):
        raise ParameterError("{threads} must be a whole number from 1 up, or None (the CPUs available), not {value!r}",
                             "threads", value=value)


@dataclass(frozen=True)
class BakeOptions:
    """What to bake, with gltfbake's defaults (the command line's options take theirs from here).

    ``animation``: a clip's name or index, ``None`` (or ``"none"``) for the rest pose, or
    :data:`~gltfbake.defaults.FIRST_CLIP` (the default: the first clip, or the rest pose when the
    asset has none).  ``times``: explicit seconds, kept in the order given (then ``fps``,
    ``start``, ``end``, ``frames``, ``keys`` do not apply); otherwise the ``fps`` grid over
    [``start``, ``end``] of the clip, closed at ``end``, or ``frames`` evenly spaced samples, or
    the clip's own key times (``keys``); ``cycle`` drops a last sample that repeats the first
    pose.  ``space``: ``"world"`` or ``"local"`` (each primitive in the frame of the node holding
    its mesh).  ``skinning``: ``"lbs"`` (glTF's) or ``"dqs"`` (UsdSkel's dual quaternions).
    ``precision``: ``"single"`` (float32 skinning products) or ``"double"``.
    ``max_output_gb``: refuse larger bakes (None: no limit).  ``scene``: an index (None: the
    file's default scene).  ``instances``: one output per EXT_mesh_gpu_instancing instance.
    ``threads``: worker threads (None: the CPUs available; the bytes do not depend on it)."""

    animation: object = FIRST_CLIP
    fps: float = FPS
    times: tuple | None = None  # explicit seconds (override everything below)
    start: float | None = None
    end: float | None = None
    frames: int | None = None
    keys: bool = False
    cycle: bool = False
    space: str = "world"
    skinning: str = "lbs"  # "dqs": dual quaternions, as UsdSkel defines them
    normals: bool = True
    precision: str = "single"
    max_output_gb: float | None = MAX_OUTPUT_GB
    scene: int | None = None
    instances: bool = True
    threads: int | None = None

    def __post_init__(self):
        _choice("space", self.space, ("world", "local"))
        _choice("skinning", self.skinning, ("lbs", "dqs"))
        _choice("precision", self.precision, ("single", "double"))
        _threads(self.threads)

    def replace(self, **overrides) -> BakeOptions:
        """A copy with ``overrides`` (field names) changed."""
        return _replace(self, overrides)

    @property
    def max_output_bytes(self) -> int | None:
        return None if self.max_output_gb is None else gib_bytes(self.max_output_gb)

    def time_spec(self):
        from ..evaluate.times import TimeSpec

        return TimeSpec(fps=self.fps, times=self.times, start=self.start, end=self.end, frames=self.frames,
                        keys=self.keys, cycle=self.cycle)


@dataclass(frozen=True)
class WriteOptions:
    """How to write it; each writer takes the options it declares (:data:`gltfbake.formats.WRITERS`)."""

    format: str | None = None  # from the output's extension when None
    all_animations: bool = False
    interpolation: str = "linear"  # glb / gltf
    frame_start: int = 0  # obj / pc2
    compress: bool = False  # npz
    tolerance: float | None = None  # glb / gltf: a compact replay within this of the diagonal
    basis: str = "auto"  # compact replays: auto (regions), global, frames or a number of targets
    replay: str = "morph"  # glb / gltf: "morph" (targets: exact, or compact with tolerance) or "skin" (4 influences)
    bones: int | None = None  # skinned replays: decompose into this many new bones per primitive (None: the source's joints)
    vat_width: int | None = None  # vat: texels per row (None: the smallest power of two that fits, <= 8192)
    vat_encoding: str = "png16"  # vat: png16 (smaller and more precise than float16: README), float16 / float32 (EXR)

    def __post_init__(self):
        _choice("replay", self.replay, ("morph", "skin"))

    def replace(self, **overrides) -> WriteOptions:
        """A copy with ``overrides`` (field names) changed."""
        return _replace(self, overrides)

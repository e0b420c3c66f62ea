"""What to bake and how to write it, as option objects holding gltfbake's defaults: the command
line takes its defaults from them, the pipeline its arguments, :class:`gltfbake.bake.Bake`
and the pytest plugin their defaults (light to import: ``gltfbake --help`` reads them)."""
from __future__ import annotations

from dataclasses import dataclass

from .defaults import FIRST_CLIP, FPS, MAX_OUTPUT_GB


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
    skinning: str = "lbs"  # "dqs": dual quaternions, as UsdSkel defines them
    normals: bool = True
    precision: str = "single"
    max_output_gb: float = MAX_OUTPUT_GB
    scene: int | None = None  # None: the file's default scene
    instances: bool = True  # EXT_mesh_gpu_instancing: one output per instance

    def time_spec(self):
        from .times import TimeSpec

        return TimeSpec(fps=self.fps, times=self.times, start=self.start, end=self.end, frames=self.frames,
                        keys=self.keys, cycle=self.cycle)

    def bake_kwargs(self) -> dict:
        return dict(times=self.time_spec(), normals=self.normals, space=self.space, precision=self.precision,
                    skinning=self.skinning, scene=self.scene, instances=self.instances,
                    max_output_bytes=int(self.max_output_gb * 2**30))


@dataclass(frozen=True)
class WriteOptions:
    """How to write it; each writer takes the options it declares (:data:`gltfbake.writers.WRITERS`)."""

    format: str | None = None  # from the output's extension when None
    all_animations: bool = False
    interpolation: str = "linear"  # glb / gltf
    frame_start: int = 0  # obj / pc2
    compress: bool = False  # npz
    tolerance: float | None = None  # glb / gltf: a compact replay within this of the diagonal
    basis: str = "auto"  # compact replays: auto (regions), global, frames or a number of targets
    vat_width: int | None = None  # vat: texels per row (None: the smallest power of two that fits, <= 8192)
    vat_encoding: str = "png16"  # vat: png16 (smaller and more precise than float16: README), float16 / float32 (EXR)

"""A bake evaluated in memory: :class:`BakeResult`, every frame of every primitive as arrays,
and itself a :class:`~gltfbake.engine.frames.FrameSource`, so that any writer takes it."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .frames import FrameSource, PrimitiveInfo, reorder_primitive


@dataclass
class BakedPrimitive:
    """One primitive instance's frames.

    ``positions`` float32 [F, V, 3] in world space (or its node's, ``space="local"``);
    ``normals`` float32 [F, V, 3] unit vertex normals (None for a flat primitive, one without
    NORMAL, whose normals are per face: ``face_normals`` [F, T, 3]); ``indices`` uint32 [T, 3]."""

    key: str
    node: int
    mesh: int
    primitive: int
    positions: np.ndarray
    normals: np.ndarray | None
    indices: np.ndarray
    info: PrimitiveInfo | None = None
    face_normals: np.ndarray | None = None

    def to_trimesh(self, frame: int = 0):
        """Frame ``frame`` as a ``trimesh.Trimesh`` (vertices in glTF order, not merged), for
        trimesh's measurements (volume, area, watertightness) and exporters."""
        import trimesh

        normals = None if self.normals is None else self.normals[frame]
        return trimesh.Trimesh(self.positions[frame], self.indices, vertex_normals=normals, process=False)


class BakeResult(FrameSource):
    """Every frame of a bake, in memory: ``result[key]`` is a :class:`BakedPrimitive`.

    Attributes
    ----------
    times : numpy.ndarray
        float64 [F], seconds.
    primitives : dict
        key -> :class:`BakedPrimitive`, in node order.
    manifest : dict
        What was baked (the NPZ's ``manifest``).

    Writers take it as they take the :class:`~gltfbake.engine.bake.Bake` that made it."""

    def __init__(self, times, primitives: dict, manifest: dict, source: Any = None):
        self.times, self.primitives, self.manifest = times, primitives, manifest
        self._source = source
        if source is not None:  # what writers read besides the frames: the bake's own description
            self.prims = list(source.prims)
            for name in ("asset", "input", "clip", "rule", "fps", "fps_grid", "space", "skinning", "normals",
                         "group_frames", "frame_bytes", "frame_cost", "threads", "max_output_bytes"):
                setattr(self, name, getattr(source, name))

    def __getitem__(self, key) -> BakedPrimitive:
        return self.primitives[key]

    # the rest of a mapping's reading side over the keys, as result[key] suggests (without them
    # list(result) and `key in result` fell back to __getitem__(0) and raised KeyError: 0)
    def __iter__(self):
        return iter(self.primitives)

    def __contains__(self, key) -> bool:
        return key in self.primitives

    def __len__(self) -> int:
        return len(self.primitives)

    def keys(self):
        return self.primitives.keys()

    def items(self):
        return self.primitives.items()

    def scene(self, frame: int = 0):
        """Frame ``frame`` as a ``trimesh.Scene``, one geometry per primitive, named by its key."""
        import trimesh

        return trimesh.Scene({key: p.to_trimesh(frame) for key, p in self.primitives.items()})

    def _arrays(self, key: str):
        bp = self.primitives[key]
        return bp.positions, bp.face_normals if bp.normals is None else bp.normals

    def frames(self, start: int = 0, stop: int | None = None, into: dict | None = None, normals: bool = True) -> dict:
        if self._source is None:
            raise TypeError("this BakeResult was not made by a bake (gltfbake.bake(...).result()): "
                            "a writer needs the bake's primitives")
        stop = len(self.times) if stop is None else stop
        out = {}
        for pr in self.prims:
            pos, nrm = self._arrays(pr.key)
            pos, nrm = pos[start:stop], None if nrm is None or not (self.normals and normals) else nrm[start:stop]
            if pr.order is not None:  # (a flat primitive's face normals keep the faces' order)
                pos, nrm = pos[:, pr.order], nrm if nrm is None or pr.flat else nrm[:, pr.order]
            if into is not None:
                got = into[pr.key]
                got[0][:len(pos)] = pos
                if nrm is not None:
                    got[1][:len(pos)] = nrm
                pos, nrm = got[0][:len(pos)], None if nrm is None else got[1][:len(pos)]
            out[pr.key] = (pos, nrm)
        return out

    def _bake(self):
        if self._source is None or any(a is not b for a, b in zip(self.prims, self._source.prims)):
            raise TypeError("this BakeResult's primitives are not its bake's (made by gltfbake.bake(...).result(), "
                            "not reordered): a skinned replay needs the bake's skeletons")
        return self._source

    def skeletons(self) -> dict:
        """The bake's skeletons (:meth:`~gltfbake.engine.bake.Bake.skeletons`)."""
        return self._bake().skeletons()

    def joint_worlds(self, start: int = 0, stop: int | None = None) -> dict:
        """The bake's joint transforms (:meth:`~gltfbake.engine.bake.Bake.joint_worlds`)."""
        return self._bake().joint_worlds(start, stop)

    def result(self) -> BakeResult:
        """Itself: every frame is already in memory."""
        return self

    def reordered(self, orders: dict) -> BakeResult:
        """The same frames with the vertices of the primitives ``orders`` names in that order."""
        import copy

        out = copy.copy(self)
        out.prims = [reorder_primitive(pr, orders[pr.key])[0] if orders.get(pr.key) is not None else pr
                     for pr in self.prims]
        return out

"""The one thing every writer reads: a :class:`FrameSource`, a bake's primitives and their frames.

A source is either a :class:`~gltfbake.engine.bake.Bake` (its frames are evaluated as a writer
asks for them, a chunk at a time) or a :class:`~gltfbake.engine.result.BakeResult` (every frame
already in memory); writers cannot tell them apart and do not need to.  What a writer may use:

- ``times`` [F] float64 seconds; ``clip`` (None for the rest pose); ``rule`` (how the times were
  chosen, in words); ``fps`` and ``fps_grid`` (whether the times are that fps grid); ``space``,
  ``skinning``, ``normals``; ``manifest`` (a JSON-ready dict); ``input`` (a :class:`gltfbake.gltf.source.Input`) for what is
  carried over from the source file (its name, materials, images, texture coordinates), the only
  way a writer sees the input;
- ``prims``: one :class:`Primitive` per baked primitive instance (static data: key, indices,
  geometry, names, vertex order), in node order;
- :meth:`FrameSource.chunks` (``(start, stop, {key: (positions, normals)})`` over the bake; with
  ``ahead=True`` the next chunk is evaluated on a thread meanwhile),
  :meth:`FrameSource.frames` (one span into caller-owned buffers),
  :meth:`FrameSource.reordered` (the same frames in another vertex order, for the compact replay)
  and ``result()`` (every frame in memory, for formats written whole);
- :meth:`FrameSource.skeletons` and :meth:`FrameSource.joint_worlds` (what moves each
  primitive: its joints, their inverse binds and influences, and the joints' transforms at any
  span of frames), for the skinned replay.

The NPZ writer writes a result's arrays as they are (no copy); every other writer reads frames
only through the calls above.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..gltf.source import Input

CHUNK_BYTES = 64 << 20  # what one chunk of a streaming writer holds, outputs included


@dataclass(frozen=True)
class PrimitiveInfo:
    """What was baked for one primitive instance: its manifest entry (:meth:`to_json`).

    ``normals`` says where its normals come from: ``"from NORMAL"``, ``"flat: per face
    (face_normals)"`` (the primitive has no NORMAL) or ``"none"`` (not baked)."""

    node: int
    mesh: int
    primitive: int
    node_name: str | None
    mesh_name: str | None
    vertex_count: int
    triangle_count: int
    skinned: bool
    skin: int | None
    influences: int  # joints per vertex after compaction (0 for a rigid primitive)
    morph_targets: int
    normals: str
    compression: str | None = None  # the extension its geometry was decoded from, if any
    instance: int | None = None  # EXT_mesh_gpu_instancing: which instance of its node

    def to_json(self) -> dict:
        """The manifest entry (``compression`` and ``instance`` only where they apply)."""
        out = asdict(self)
        for optional in ("compression", "instance"):
            if out[optional] is None:
                del out[optional]
        return out


@dataclass(frozen=True)
class Primitive:
    """One baked primitive instance, as writers see it.

    ``key`` is ``node{N}_mesh{M}_prim{P}`` (``_inst{I}`` for a GPU instance); ``inst`` the
    :class:`~gltfbake.engine.asset.Instance` (node, mesh, instance); ``geom`` its
    :class:`~gltfbake.skin.primitives.Geometry` in the vertex order of its frames (``vertex_count``,
    ``triangles`` [T, 3] uint32, rest ``positions`` [V, 3]); ``flat``: it has no NORMAL, so its
    normals are per face ([F, T, 3]); ``order``: vertex i of its frames is the file's vertex
    ``order[i]`` (None: the file's order)."""

    key: str
    inst: Any
    geom: Any
    flat: bool
    info: PrimitiveInfo
    order: np.ndarray | None = None

    @property
    def primitive(self) -> int:
        return self.geom.primitive


@dataclass(frozen=True)
class Skeleton:
    """What moves one baked primitive, as the bake skins it (a rigid primitive is one joint,
    its node, with weight 1 and an identity inverse bind).

    ``group``: primitives with equal groups have the same joint transforms at every frame (the
    same skin in world space), so a replay can share their joints; ``joint_nodes`` [J] the
    source's joint nodes and ``names`` theirs; ``inverse_binds`` [J, 4, 4] float64;
    ``joints``/``weights`` [V, I] the influences (slots into ``joint_nodes``, weights summing
    to one); ``rest`` [V, 3] float64 the positions the joints move (the bind pose with the
    rest morph weights), ``rest_normals`` [V, 3] likewise (None without normals, or for a
    flat primitive)."""

    group: tuple
    joint_nodes: np.ndarray
    names: tuple
    inverse_binds: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    rest: np.ndarray
    rest_normals: np.ndarray | None


def normal_rows(geom) -> int:
    """Rows of a primitive's normals per frame: one per vertex, or one per triangle where the
    primitive has no NORMAL (flat normals cannot be shared by vertices)."""
    return len(geom.triangles) if geom.normals is None else geom.vertex_count


class FrameSource:
    """The frames of a bake, walked in chunks; subclasses say how one span is made (:meth:`frames`).

    Subclasses set ``times``, ``prims``, ``input`` (what writers read of the source file),
    ``normals``, ``group_frames``, ``frame_cost`` and ``progress`` (called with (frames done,
    frames in all) as spans are handed on, or None)."""

    times: np.ndarray
    prims: list
    input: Input
    normals: bool
    group_frames: int
    frame_cost: int
    progress: Any = None

    def frames(self, start: int = 0, stop: int | None = None, into: dict | None = None, normals: bool = True) -> dict:
        """{key: (positions, normals)} float32 [f, V, 3] for frames ``start:stop`` (normals
        [f, T, 3] per face for a flat primitive, None without normals, or with ``normals``
        False: positions only, the normals not evaluated), written into the first frames of
        ``into`` where given (buffers from :meth:`buffers`)."""
        raise NotImplementedError

    def result(self):
        """Every frame in memory (a :class:`~gltfbake.engine.result.BakeResult`)."""
        raise NotImplementedError

    def reordered(self, orders: dict) -> FrameSource:
        """The same frames with the vertices of the primitives ``orders`` names ({key: vertex
        order [V]}) in that order (triangles renumbered to match)."""
        raise NotImplementedError

    def skeletons(self) -> dict:
        """{key: :class:`Skeleton`} of every primitive, in the vertex order of its frames."""
        raise NotImplementedError

    def joint_worlds(self, start: int = 0, stop: int | None = None) -> dict:
        """{key: [f, J, 4, 4] float64}: each joint's transform in the bake's space (world, or
        the primitive's node's for ``space="local"``) at frames ``start:stop``; a joint matrix
        of the bake is this times the joint's inverse bind."""
        raise NotImplementedError

    def chunk_frames(self, at_most: int | None = None) -> int:
        """Frames per chunk for a streaming writer: all that a chunk allocates (its outputs and
        the node and joint matrices behind them, :attr:`frame_cost`) stays within
        :data:`CHUNK_BYTES` (and ``at_most`` frames, if given), a multiple of
        :attr:`group_frames` (at least one)."""
        g = self.group_frames
        n = CHUNK_BYTES // max(1, self.frame_cost)
        if at_most is not None:
            n = min(n, -(-at_most // g) * g)
        return max(g, n // g * g)

    def buffers(self, frames: int) -> dict:
        """{key: (positions, normals or None)}: empty float32 arrays of ``frames`` frames; the
        normals of a flat primitive (no NORMAL) are per face, [frames, T, 3]."""
        return {pr.key: (np.empty((frames, pr.geom.vertex_count, 3), np.float32),
                         np.empty((frames, normal_rows(pr.geom), 3), np.float32)
                         if self.normals else None)
                for pr in self.prims}

    def spans(self, frames_per_chunk: int):
        """(start, stop) over the whole bake; progress is reported as each span is handed on."""
        f = len(self.times)
        for s in range(0, f, frames_per_chunk):
            e = min(f, s + frames_per_chunk)
            yield s, e
            if self.progress:
                self.progress(e, f)

    def chunks(self, frames_per_chunk: int, ahead: bool = False, normals: bool = True):
        """Yield (start, stop, frames(start, stop)) over the whole bake.  Every chunk is written
        into the same arrays (warm pages): copy what must outlive the next step.  ``ahead``:
        the next chunk is evaluated (on a thread, into a second set of arrays) while the caller
        works on this one, for writers whose own work per chunk is long (the kernel's pool
        runs beside it); the same frames.  ``normals`` False: positions only (see :meth:`frames`)."""
        if not ahead or len(self.times) <= frames_per_chunk:
            into = None
            for s, e in self.spans(frames_per_chunk):
                if into is None:
                    into = self.buffers(min(frames_per_chunk, len(self.times)))
                yield s, e, self.frames(s, e, into=into, normals=normals)
            return
        yield from self._chunks_ahead(frames_per_chunk, normals)

    def _chunks_ahead(self, n: int, normals: bool = True):
        from concurrent.futures import ThreadPoolExecutor

        f = len(self.times)
        starts = list(range(0, f, n))
        sets = [self.buffers(n), self.buffers(n)]
        with ThreadPoolExecutor(1, thread_name_prefix="gltfbake-ahead") as pool:
            pending = pool.submit(self.frames, 0, min(f, n), into=sets[0], normals=normals)
            for i, (s, e) in enumerate(self.spans(n)):  # (progress: as each chunk is handed on)
                frames = pending.result()
                if i + 1 < len(starts):  # into the set whose chunk the caller is done with
                    nxt = starts[i + 1]
                    pending = pool.submit(self.frames, nxt, min(f, nxt + n), into=sets[(i + 1) % 2], normals=normals)
                yield s, e, frames


def reorder_primitive(pr: Primitive, order) -> tuple[Primitive, np.ndarray]:
    """``pr`` with its vertices in ``order`` (rows of its geometry taken, triangles renumbered),
    and the order as an index array."""
    from dataclasses import replace

    order = np.asarray(order, np.intp)
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    g = pr.geom

    def rows(a, axis=0):
        return None if a is None else np.take(a, order, axis=axis)

    geom = replace(g, positions=rows(g.positions), normals=rows(g.normals),
                   triangles=inv[g.triangles].astype(g.triangles.dtype),
                   morph_positions=rows(g.morph_positions, 1), morph_normals=rows(g.morph_normals, 1),
                   joints=rows(g.joints), weights=rows(g.weights))
    return replace(pr, geom=geom, order=order if pr.order is None else pr.order[order]), order

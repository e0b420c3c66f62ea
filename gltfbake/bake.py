"""The bake: sample a clip, evaluate the hierarchy, morph and skin every primitive instance.

Data flow: times -> local matrices [F, N, 4, 4] -> world matrices -> per instance: morph weights
[F, K] -> morphed positions -> joint matrices [F, J, 4, 4] -> skinned positions/normals
[F, V, 3], in chunks of frames so memory stays bounded by the output itself.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from . import dqs, kernel, meshopt, skinning
from .asset import Asset
from .defaults import FIRST_CLIP, MAX_OUTPUT_BYTES
from .document import load_document
from .options import BakeOptions
from .primitives import declared, primitive_compression
from .transforms import normal_matrices
from .times import TimeSpec

DEFAULT = FIRST_CLIP  # (kept as a name: the API has exported it)
_D = BakeOptions()  # the defaults


@dataclass
class BakedPrimitive:
    key: str
    node: int
    mesh: int
    primitive: int
    positions: np.ndarray  # float32 [F, V, 3]
    normals: np.ndarray | None  # float32 [F, V, 3] unit vertex normals (None for flat primitives)
    indices: np.ndarray  # uint32 [T, 3]
    info: dict = field(default_factory=dict)
    face_normals: np.ndarray | None = None  # float32 [F, T, 3]: a primitive without NORMAL is flat

    def to_trimesh(self, frame: int = 0):
        """Frame ``frame`` as a ``trimesh.Trimesh`` (vertices in glTF order, not merged), for
        trimesh's measurements (volume, area, watertightness) and exporters."""
        import trimesh

        normals = None if self.normals is None else self.normals[frame]
        return trimesh.Trimesh(self.positions[frame], self.indices, vertex_normals=normals, process=False)


@dataclass
class BakeResult:
    times: np.ndarray
    primitives: dict  # key -> BakedPrimitive, in node order
    manifest: dict

    def __getitem__(self, key) -> BakedPrimitive:
        return self.primitives[key]

    def scene(self, frame: int = 0):
        """Frame ``frame`` as a ``trimesh.Scene``, one geometry per primitive, named by its key."""
        import trimesh

        return trimesh.Scene({key: p.to_trimesh(frame) for key, p in self.primitives.items()})


def normal_rows(geom) -> int:
    """Rows of a primitive's normals per frame: one per vertex, or one per triangle where the
    primitive has no NORMAL (flat normals cannot be shared by vertices)."""
    return len(geom.triangles) if geom.normals is None else geom.vertex_count


def _key(node, mesh, prim, instance=None) -> str:
    return f"node{node}_mesh{mesh}_prim{prim}" + ("" if instance is None else f"_inst{instance}")


def resolve_times(clip, times, fps) -> tuple:
    """``times``: None (the fps grid over the clip), explicit seconds, or a TimeSpec."""
    spec = times if isinstance(times, TimeSpec) else TimeSpec(fps=fps, times=times)
    return spec.resolve(clip)


def _rest_weights(asset, inst, k) -> np.ndarray:
    """Morph weights without animation [K]: node.weights > mesh.weights > 0 (glTF precedence)."""
    w = np.zeros(k)
    for ptr, given in ((f"/meshes/{inst.mesh}/weights", asset.gltf.meshes[inst.mesh].weights),
                       (f"/nodes/{inst.node}/weights", asset.gltf.nodes[inst.node].weights)):
        if given is None:
            continue
        if ptr.startswith("/nodes") and len(given) != k:
            raise asset.doc.error(f"node has {len(given)} weights, its mesh has {k} morph targets", ptr)
        w = np.asarray(given, np.float64)
        if not np.all(np.isfinite(w)):
            raise asset.doc.error("weights must be finite", ptr)
    return w


def _weights_channel(asset, inst, clip, k):
    """The clip's weights channel for ``inst``'s node (checked against K), or None."""
    for ch in clip.channels if clip is not None else ():
        if ch.node == inst.node and ch.path == "weights":
            width = ch.sampler.values.shape[-1]
            if width != k:
                raise asset.doc.error(f"animates {width} weights, the mesh has {k} morph targets", ch.pointer)
            return ch
    return None


def _inverse(doc, m, node, times):
    """Inverses of a node's world matrices [F, 4, 4], or an error naming the frame where it has none."""
    det = np.linalg.det(m[:, :3, :3])
    scale = np.abs(m[:, :3, :3]).max(axis=(1, 2)) ** 3
    bad = ~(np.abs(det) > 1e-12 * np.maximum(scale, 1e-300))
    if bad.any():
        f = int(np.argmax(bad))
        raise doc.error(f"node {node}'s world matrix is singular at t = {times[f]:.9g} s (a zero scale): "
                        "there is no local space to express the bake in", f"/nodes/{node}")
    return np.linalg.inv(m)


def _check_finite(doc, key, times, pos, nrm, order=None):
    """Finite input can still overflow float32 (a scale of 1e30); say so rather than write inf.
    ``order``: the vertex order of ``pos`` and ``nrm`` (:meth:`Bake.reordered`), so that the
    message names the file's vertex."""
    for name, arr in (("positions", pos), ("normals", nrm)):
        if arr is None:
            continue
        bad = ~np.isfinite(arr)
        if bad.any():
            f, v, _ = np.unravel_index(int(np.argmax(bad)), arr.shape)
            v = v if order is None else int(order[v])
            raise doc.error(f"{key}: {name} are not finite at t = {times[f]:.9g} s, vertex {v} "
                            "(transforms or morph weights overflow float32)")


def _relevant_nodes(asset, baked):
    """Nodes whose animation can move something that is baked (to warn when a clip moves nothing)."""
    parents = asset.hierarchy.parents
    rel = set()

    def up(n):
        while n >= 0 and n not in rel:
            rel.add(n)
            n = int(parents[n])

    for inst, skin in baked:
        if skin is None:
            up(inst.node)
        else:
            for j in skin:
                up(int(j))
    return rel


@dataclass
class PreparedPrimitive:
    """One primitive instance of a :class:`Bake`: what writers read besides its frames.

    ``key`` is ``node{N}_mesh{M}_prim{P}``; ``inst`` the (node, mesh) instance; ``primitive`` the
    primitive's index in its mesh; ``geom`` its :class:`~gltfbake.primitives.Geometry`
    (``vertex_count``, ``triangles`` [T, 3], rest positions and normals); ``flat``: it has no
    NORMAL, so its normals are per face ([F, T, 3] in :meth:`Bake.frames`); ``skinned``;
    ``info``: its manifest entry.  The rest is the kernel's (plan, joints, morph weights)."""

    key: str
    inst: Any  # asset.Instance
    geom: Any  # primitives.Geometry
    skinned: bool
    joint_nodes: np.ndarray | None
    ibm: np.ndarray | None
    plan: object  # kernel.SkinPlan
    flat: bool
    info: dict
    rest_weights: np.ndarray | None = None  # morph weights [K] without animation
    weights_channel: object = None  # the clip's weights channel for this node, if any
    instance_matrix: object = None  # EXT_mesh_gpu_instancing: this instance's transform within its node
    reflection_warned: bool = False  # dual quaternions: a reflecting joint was reported
    order: np.ndarray | None = None  # the vertex order of its frames (Bake.reordered; None: the file's)

    @property
    def primitive(self) -> int:
        return self.geom.primitive


WORLD_CACHE_BYTES = 64 << 20  # all frames' world matrices are kept when they fit in this
CHUNK_WORK = 64 << 20  # node and joint matrices of one chunk of frames, at most
CHUNK_BYTES = 64 << 20  # what one chunk of a streaming writer holds, outputs included
# What each baked primitive (each GPU instance is one) costs besides its vertices, measured: 15.6 KB
# for a 3-vertex instance, and its node, joint and normal matrices per frame (float64 4x4)
PRIMITIVE_BYTES, PRIMITIVE_FRAME_BYTES = 16 << 10, 3 * 128
GROUP_BYTES = 64 << 20  # what one group of frames (the kernel's products, see Bake.group_frames) holds at most


class Bake:
    """A bake prepared once (clip, times, per-primitive kernel plans) and evaluated for any
    slice of its frames: all at once for :meth:`result`, or chunk by chunk for writers that
    stream (:meth:`chunks`), so memory is bounded by the chunk, not the clip."""

    def __init__(self, asset, animation=_D.animation, times=None, fps: float = _D.fps, normals: bool = _D.normals,
                 max_output_bytes: int | None = MAX_OUTPUT_BYTES, precision: str = _D.precision,
                 threads: int | None = None, space: str = _D.space, progress=None, skinning: str = _D.skinning,
                 scene: int | None = _D.scene, instances: bool = _D.instances):
        if precision not in ("single", "double"):
            raise ValueError(f"precision must be 'single' or 'double', not {precision!r}")
        if space not in ("world", "local"):
            raise ValueError(f"space must be 'world' or 'local', not {space!r}")
        if skinning not in ("lbs", "dqs"):
            raise ValueError(f"skinning must be 'lbs' or 'dqs', not {skinning!r}")
        self.skinning, self.scene, self.gpu_instances = skinning, scene, instances
        self.asset, self.normals, self.threads, self.space = asset, normals, threads, space
        self.progress = progress  # called with (frames done, frames in all) as chunks finish
        self._world_all: Any = None  # every frame's world matrices, once evaluated (see _world)
        self._samples_all: Any = None  # every frame's channel samples, once evaluated (see _channel_samples)
        self._lineage: set | None = None  # the nodes whose channels the bake samples (see _channel_samples)
        self.dtype = np.float32 if precision == "single" else np.float64
        doc = asset.doc
        if animation is FIRST_CLIP:
            animation = 0 if asset.gltf.animations else None
        self.clip = clip = asset.clip(animation)
        try:
            self.times, self.rule, self.fps_grid = resolve_times(clip, times, fps)
        except ValueError as exc:
            if times is not None and not isinstance(times, TimeSpec):
                raise
            raise doc.error(str(exc), None if clip is None else f"/animations/{clip.index}") from None
        self.fps = times.fps if isinstance(times, TimeSpec) else fps

        self._check_size(max_output_bytes)
        found = []
        for inst in asset.instances(scene, instances):
            mesh = asset.gltf.meshes[inst.mesh]
            for p in range(len(mesh.primitives or [])):
                geom = asset.geometry(inst.mesh, p)
                if geom is not None:
                    found.append((inst, p, geom))
        if not found:
            raise doc.error(f"nothing to bake: {'the default scene' if scene is None else f'scene {scene}'} has "
                            "no triangle mesh")
        self.frame_bytes = sum(12 * (g.vertex_count + (normal_rows(g) if normals else 0)) for _, _, g in found)
        self.prims = [self._prepare(inst, p, geom) for inst, p, geom in found]
        self._needed = sorted({pr.inst.node for pr in self.prims}
                              | {int(j) for pr in self.prims if pr.skinned for j in pr.joint_nodes})
        # What one frame costs beyond its output: local, world and temporary node matrices,
        # joint and normal matrices (float64 4x4: 128 bytes each).  Chunks are sized by it.
        joints = sum(len(pr.joint_nodes) for pr in self.prims if pr.skinned) + len(self.prims)
        matrices = asset.hierarchy.frame_bytes(self.clip, self._needed) + 128 * 3 * joints
        self.frame_cost = self.frame_bytes + matrices
        if skinning == "dqs":  # dual quaternions keep the scaled, morphed frames beside the output
            self.frame_cost += self.frame_bytes
        # Frames per kernel product; every chunk starts at a multiple of it, so the bytes do not
        # depend on how a writer walks the bake.  The most (up to the kernel's default) whose
        # frames of a linear blend bake with normals fit GROUP_BYTES, so that neither
        # --no-normals nor the skinning method changes it.
        full = matrices + sum(12 * (g.vertex_count + normal_rows(g)) for _, _, g in found)
        self.group_frames = kernel.GROUP_FRAMES
        while self.group_frames > 1 and self.group_frames * full > GROUP_BYTES:
            self.group_frames //= 2
        self._warn_if_static()

    def _check_size(self, limit) -> None:
        """Refuse, from the sizes the accessors declare and before any vertex data is decoded,
        a bake whose frames plus decoded geometry would exceed ``limit`` bytes; each GPU instance
        is a primitive of its own, with its frames and its fixed cost."""
        if limit is None:
            return
        asset = self.asset
        frames = len(self.times)
        total = 0
        decoded = {}
        for inst in asset.instances(self.scene, gpu_instances=False):
            copies = asset.declared_instances(inst.node) if self.gpu_instances else 1
            for p in range(len(asset.gltf.meshes[inst.mesh].primitives or [])):
                if (inst.mesh, p) not in decoded:
                    decoded[inst.mesh, p] = declared(asset.doc, asset.accessors, inst.mesh, p)
                d = decoded[inst.mesh, p]
                if d is not None:
                    per_frame = 12 * (d.vertices + (max(d.vertices, d.triangles) if self.normals else 0))
                    total += copies * (frames * (per_frame + PRIMITIVE_FRAME_BYTES) + d.triangles * 12
                                       + PRIMITIVE_BYTES)
        total += sum(d.static_bytes() for d in decoded.values() if d is not None)
        total += meshopt.decoded_bytes(asset.gltf, [k for k, d in decoded.items() if d is not None])
        if total > limit:
            gib = f"{total / 2**30:.1f}" if total < 1 << 100 else f"about 10^{len(str(total >> 30)) - 1}"
            raise asset.doc.error(f"the bake would hold {gib} GiB ({frames} frames, with the decoded "
                                  f"geometry); the limit is {limit / 2**30:.3g} GiB (--max-output-gb)")

    def _prepare(self, inst, p, geom):
        asset = self.asset
        node = asset.gltf.nodes[inst.node]
        skinned = node.skin is not None
        v = geom.vertex_count
        if skinned:
            joint_nodes, ibm, jidx, w = asset.skin_inputs(node.skin, inst, p)
        else:
            # A rigid primitive is one joint (its node) with weight 1 at every vertex.
            joint_nodes, ibm, jidx, w = None, None, np.zeros((v, 1), np.intp), np.ones((v, 1))
        flat = geom.normals is None
        morph = geom.target_count > 0
        plan = kernel.SkinPlan(jidx, w, geom.positions, geom.normals if (self.normals and not flat) else None,
                               geom.morph_positions if morph else None, geom.morph_normals if morph else None,
                               dtype=self.dtype)
        mesh = asset.gltf.meshes[inst.mesh]
        info = {
            "node": inst.node, "mesh": inst.mesh, "primitive": p, "node_name": node.name, "mesh_name": mesh.name,
            "vertex_count": v, "triangle_count": int(len(geom.triangles)), "skinned": skinned, "skin": node.skin,
            "influences": int(jidx.shape[1]) if skinned else 0, "morph_targets": geom.target_count,
            "normals": ("none" if not self.normals else "flat: per face (face_normals)" if flat else "from NORMAL"),
        }
        compression = primitive_compression(asset.gltf, inst.mesh, p)
        if compression:  # (only then: manifests of uncompressed assets keep their bytes)
            info["compression"] = compression
        if inst.instance is not None:
            info["instance"] = inst.instance
        pr = PreparedPrimitive(_key(inst.node, inst.mesh, p, inst.instance), inst, geom, skinned, joint_nodes, ibm, plan,
                               flat, info)
        if inst.instance is not None:
            pr.instance_matrix = asset.instance_matrices(inst.node)[inst.instance]
        if morph:
            pr.rest_weights = _rest_weights(asset, inst, geom.target_count)
            pr.weights_channel = _weights_channel(asset, inst, self.clip, geom.target_count)
        return pr

    def _warn_if_static(self):
        clip = self.clip
        if clip is None:
            return
        rel = _relevant_nodes(self.asset, [(pr.inst, pr.joint_nodes) for pr in self.prims])
        nodes = {pr.inst.node for pr in self.prims}
        if not any((ch.node in rel and ch.path != "weights") or (ch.path == "weights" and ch.node in nodes)
                   for ch in clip.channels):
            self.asset.doc.warn(f"animation {clip.index} ({clip.name!r}) animates nothing that is baked; every frame "
                                "is the rest pose", f"/animations/{clip.index}")

    def frames(self, start: int = 0, stop: int | None = None, into: dict | None = None) -> dict:
        """{key: (positions, normals)} float32 [f, V, 3] for frames ``start:stop``.  With ``into``
        ({key: (positions, normals)} of at least ``stop - start`` frames, e.g. from
        :meth:`buffers`) they are written into its first frames: buffers reused chunk after chunk
        cost no page faults, where new arrays are zeroed by the kernel first.  A ``start`` and a
        ``stop`` that are multiples of :attr:`group_frames` (or the end) give the bytes of the
        whole bake's frames there (the kernel's products are that many frames from ``start``)."""
        stop = len(self.times) if stop is None else stop
        t = self.times[start:stop]
        world = self._world(start, stop)
        result = {}
        for pr in self.prims:
            v = pr.geom.vertex_count
            node_world = world[:, pr.inst.node]
            if pr.instance_matrix is not None:  # an instance sits in its node's frame
                node_world = node_world @ pr.instance_matrix
            if pr.skinned:
                mats = skinning.joint_matrices(world, pr.joint_nodes, pr.ibm)
                if self.space == "local":
                    mats = _inverse(self.asset.doc, node_world, pr.inst.node, t)[:, None] @ mats
            elif self.space == "local":
                local = np.eye(4) if pr.instance_matrix is None else pr.instance_matrix
                mats = np.broadcast_to(local, (len(t), 1, 4, 4))
            else:
                mats = node_world[:, None]
            if into is not None:
                pos = into[pr.key][0][:len(t)]
                nrm = into[pr.key][1][:len(t)] if self.normals else None
            else:
                pos = np.empty((len(t), v, 3), np.float32)
                nrm = np.empty((len(t), normal_rows(pr.geom), 3), np.float32) if self.normals else None
            smooth = self.normals and not pr.flat
            coef = None
            if pr.rest_weights is not None:  # animated weights replace the rest ones
                coef = (pr.weights_channel.sampler.evaluate(t) if pr.weights_channel is not None
                        else np.broadcast_to(pr.rest_weights, (len(t), len(pr.rest_weights))))
            if pr.skinned and self.skinning == "dqs":
                finite, fallback = dqs.skin_frames(pr.plan, mats, coef, pos, nrm if smooth else None,
                                                   threads=self.threads, group=self.group_frames)
                if fallback and not pr.reflection_warned:
                    pr.reflection_warned = True
                    self.asset.doc.warn(f"{pr.key}: a joint matrix has a reflection (negative determinant), which no "
                                        "rotation can give: the vertices it moves are skinned linearly at those frames "
                                        f"({fallback} vertex-frames in the first chunk with one)",
                                        f"/nodes/{pr.inst.node}/skin")
            else:
                finite = kernel.skin_frames(pr.plan, mats, normal_matrices(mats) if smooth else None, coef, pos,
                                            nrm if smooth else None, threads=self.threads, group=self.group_frames)
            if nrm is not None and pr.flat:
                skinning.fill_face_normals(pos, pr.geom.triangles, nrm)
                if not pr.skinned and self.space == "world":
                    # glTF: a negative determinant of the node's world transform makes the
                    # triangles clockwise, so the face normals of the placed triangles flip back.
                    mirrored = np.linalg.det(node_world[:, :3, :3]) < 0
                    nrm[mirrored] *= -1
            if not finite:  # the kernel's cheap test tripped: find the first bad value, if any
                _check_finite(self.asset.doc, pr.key, t, pos, None if pr.flat else nrm, pr.order)
                if pr.flat:  # per face: the faces keep their order
                    _check_finite(self.asset.doc, pr.key, t, None, nrm)
            elif self.normals and pr.flat:  # face normals of finite (huge) positions can still overflow
                _check_finite(self.asset.doc, pr.key, t, None, nrm)
            result[pr.key] = (pos, nrm)
        return result

    def reordered(self, orders: dict) -> Bake:
        """This bake with the vertices of the primitives ``orders`` names ({key: vertex order
        [V]}) in that order: vertex i of their frames is the file's vertex ``order[i]``.  A
        writer that wants the frames so gets them from the kernel rather than by gathering
        every frame (spatially coherent orders also skin faster: a block touches fewer joints).
        Triangles are renumbered to match."""
        out = copy.copy(self)
        out.prims = []
        for pr in self.prims:
            order = orders.get(pr.key)
            if order is not None:
                order = np.asarray(order, np.intp)
                inv = np.empty_like(order)
                inv[order] = np.arange(len(order))
                g = pr.geom

                def rows(a, axis=0, order=order):
                    return None if a is None else np.take(a, order, axis=axis)

                geom = replace(g, positions=rows(g.positions), normals=rows(g.normals),
                               triangles=inv[g.triangles].astype(g.triangles.dtype),
                               morph_positions=rows(g.morph_positions, 1), morph_normals=rows(g.morph_normals, 1),
                               joints=rows(g.joints), weights=rows(g.weights))
                pr = replace(pr, geom=geom, plan=pr.plan.permuted(order),
                             order=order if pr.order is None else pr.order[order])
            out.prims.append(pr)
        return out

    def _world(self, start: int, stop: int) -> np.ndarray:
        """World matrices [f, N, 4, 4] of frames ``start:stop``.  Sampling every channel costs
        per call more than per frame, so when the whole bake's matrices are small they are
        evaluated once and sliced for every chunk."""
        hier = self.asset.hierarchy
        everything = len(self.times) * len(hier.parents) * 128 <= WORLD_CACHE_BYTES
        if not everything:
            return hier.world(self.times[start:stop], self._channel_samples(start, stop), self._needed)
        if self._world_all is None:
            self._world_all = hier.world(self.times, self._channel_samples(0, len(self.times), cache=False),
                                         self._needed)
        return self._world_all[start:stop]

    def _channel_samples(self, start: int, stop: int, cache: bool = True):
        """The channels of the bake's nodes and their ancestors (no other node's channel moves
        what the bake reads) at frames ``start:stop``: sliced from one evaluation over the whole
        bake where that is small (it is per channel, so very many channels would otherwise cost
        per chunk), else evaluated for these frames."""
        if self.clip is None:
            return None
        if self._lineage is None:
            self._lineage = self.asset.hierarchy.lineage(self._needed)
        if not cache:
            return self.clip.sampled(self.times[start:stop], self._lineage)
        if self._samples_all is None:
            width = sum(3 + (c.path == "rotation") for c in self.clip.channels
                        if c.path != "weights" and c.node in self._lineage)
            if len(self.times) * width * 8 > WORLD_CACHE_BYTES:
                return self.clip.sampled(self.times[start:stop], self._lineage)
            self._samples_all = self.clip.sampled(self.times, self._lineage)
        return self._samples_all.frames(start, stop)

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

    def chunks(self, frames_per_chunk: int):
        """Yield (start, stop, frames(start, stop)) over the whole bake.  Every chunk is written
        into the same arrays (warm pages): copy what must outlive the next step."""
        into = None
        for s, e in self.spans(frames_per_chunk):
            if into is None:
                into = self.buffers(min(frames_per_chunk, len(self.times)))
            yield s, e, self.frames(s, e, into=into)

    def manifest(self) -> dict:
        clip = self.clip
        return {
            "generator": "gltfbake",
            "input": self.asset.doc.name,
            "animation": None if clip is None else {"index": clip.index, "name": clip.name, "duration": clip.end},
            "frames": int(len(self.times)),
            "times_rule": self.rule,
            "space": self.space,
            "normals": bool(self.normals),
            "primitives": {pr.key: pr.info for pr in self.prims},
            **({"skinning": "dqs (UsdSkel's dual-quaternion skinning)"} if self.skinning == "dqs" else {}),
            **({"scene": self.scene} if self.scene is not None else {}),
        }

    def result(self) -> BakeResult:
        arrays = self.buffers(len(self.times))
        # the kernel's own frame block (spans cost nothing), fewer where node matrices are many
        g = self.group_frames
        step = max(g, min(kernel.BLOCK_FRAMES, CHUNK_WORK // max(1, self.frame_cost - self.frame_bytes)) // g * g)
        for s, e in self.spans(step):
            self.frames(s, e, into={k: (p[s:e], None if n is None else n[s:e]) for k, (p, n) in arrays.items()})
        prims = {}
        for pr in self.prims:
            pos, nrm = arrays[pr.key]
            prims[pr.key] = BakedPrimitive(pr.key, pr.inst.node, pr.inst.mesh, pr.info["primitive"], pos,
                                           None if pr.flat else nrm, pr.geom.triangles, pr.info,
                                           face_normals=nrm if pr.flat else None)
        return BakeResult(self.times, prims, self.manifest())


def bake(asset, animation=_D.animation, times=None, fps: float = _D.fps, normals: bool = _D.normals,
         **options) -> BakeResult:
    """Bake every triangle primitive of every mesh instance in the default scene.

    ``animation``: index, name, or ``None``/``"none"`` for the rest pose (default: the first
    clip, or the rest pose if there is none).  ``times``: explicit seconds; otherwise the
    ``fps`` grid over the clip closed at its end.  ``space``: "world" (default) or "local"
    (each primitive in the frame of the node that holds its mesh).  ``precision``: "single"
    (float32 skinning products, the default: their rounding is that of the float32 output) or
    "double".  ``threads``: worker threads (default: the CPUs available).
    ``max_output_bytes``: refuse larger bakes (None: no limit).
    """
    return Bake(asset, animation, times, fps, normals, **options).result()


class BakeableAsset(Asset):
    """An :class:`~gltfbake.asset.Asset` that bakes itself: what :func:`gltfbake.load` returns.

    The bake is a later stage than the model, so the model does not know it; this class, at the
    bake's stage, adds the convenience."""

    def bake(self, animation=_D.animation, times=None, fps: float = _D.fps, normals: bool = _D.normals,
             **options) -> BakeResult:
        """Evaluate the asset; see :func:`bake` for the options (``animation`` defaults to the
        first clip, or the rest pose when there is none)."""
        return bake(self, animation=animation, times=times, fps=fps, normals=normals, **options)


def load(path, name: str | None = None) -> BakeableAsset:
    """Read a .gltf or .glb file.  Raises :class:`gltfbake.GltfError` on invalid input."""
    return BakeableAsset(load_document(path, name))

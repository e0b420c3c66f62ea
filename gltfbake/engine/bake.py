"""The bake: sample a clip, evaluate the hierarchy, morph and skin every primitive instance.

Data flow: times -> local matrices [F, N, 4, 4] -> world matrices -> per instance: morph weights
[F, K] -> morphed positions -> joint matrices [F, J, 4, 4] -> skinned positions/normals
[F, V, 3], in chunks of frames so memory stays bounded by the output itself.

A :class:`Bake` is prepared once (clip, times, budget, one plan per primitive, the skinning
strategy) and evaluated for any span of its frames; :meth:`Bake.result` evaluates them all.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..skin import skinning
from .options import BakeOptions
from . import plan as plans
from .budget import WORLD_CACHE_BYTES, Budget, check_size
from .frames import FrameSource, Skeleton, normal_rows
from .result import BakedPrimitive, BakeResult
from .strategy import Job, mirrored, strategy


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
            f, v, _ = (int(i) for i in np.unravel_index(int(np.argmax(bad)), arr.shape))
            vertex = v if order is None else int(order[v])
            raise doc.error(f"{key}: {name} are not finite at t = {times[f]:.9g} s, vertex {vertex} "
                            "(transforms or morph weights overflow float32)")


def resolve_times(asset, clip, options: BakeOptions) -> tuple:
    """(times, rule, evenly spaced grid?) of ``options`` over ``clip``.  A problem with explicit
    ``times`` is the caller's (raised as it is); one with the grid over a clip names the clip."""
    try:
        return options.time_spec().resolve(clip)
    except ValueError as exc:
        if options.times is not None:
            raise
        raise asset.doc.error(str(exc), None if clip is None else f"/animations/{clip.index}") from None


def _skeleton(asset, pr, plan, space: str) -> Skeleton:
    """A primitive's :class:`Skeleton` (see :meth:`Bake.skeletons`)."""
    k = plan.kernel
    rest = np.array(k.points[:, :3], np.float64)
    normals = None if k.normals is None else np.array(k.normals, np.float64)
    if plan.rest_weights is not None and k.morph_points is not None:
        rest += np.tensordot(plan.rest_weights, k.morph_points, axes=1)
        if normals is not None and k.morph_normals is not None:
            normals += np.tensordot(plan.rest_weights, k.morph_normals, axes=1)
    if normals is not None:  # unit, as glTF's NORMAL must be (and as the bake's normals are)
        normals = skinning.normalise_rows(normals)
    inst = pr.inst
    if plan.skinned:
        nodes = np.asarray(plan.joint_nodes, np.intp)
        group: tuple = ("skin", pr.info.skin) + ((inst.node, inst.instance) if space == "local" else ())
        ibm = np.asarray(plan.ibm, np.float64)
    else:
        nodes, group, ibm = np.array([inst.node], np.intp), ("node", inst.node, inst.instance), np.eye(4)[None]
    names = tuple(asset.gltf.nodes[int(n)].name or f"node{int(n)}" for n in nodes)
    return Skeleton(group, nodes, names, ibm, np.asarray(k.joints, np.intp), np.asarray(k.weights, np.float64), rest,
                    normals)


class Bake(FrameSource):
    """A bake prepared once (clip, times, per-primitive plans) and evaluated for any span of
    its frames: all at once for :meth:`result`, or chunk by chunk for writers that stream
    (:meth:`chunks`), so memory is bounded by the chunk, not the clip.

    Parameters
    ----------
    asset : gltfbake.Asset
        The loaded asset.
    options : BakeOptions, optional
        What to bake (defaults: :class:`~gltfbake.engine.options.BakeOptions`); ``overrides`` replace
        single fields, e.g. ``Bake(asset, animation="Walk", fps=24)``.
    progress : callable, optional
        Called with (frames done, frames in all) as chunks finish.
    """

    def __init__(self, asset, options: BakeOptions | None = None, *, progress=None, **overrides):
        o = (options or BakeOptions()).replace(**overrides)
        self.options, self.asset, self.progress = o, asset, progress
        self.input = asset.input
        self.normals, self.space, self.skinning, self.scene, self.threads = o.normals, o.space, o.skinning, o.scene, o.threads
        self.gpu_instances, self.max_output_bytes = o.instances, o.max_output_bytes  # (writers that hold more count it)
        self.dtype = np.float32 if o.precision == "single" else np.float64
        self._strategy = strategy(o.skinning)
        self._world_all: Any = None  # every frame's world matrices, once evaluated (see _world)
        self._samples_all: Any = None  # every frame's channel samples, once evaluated (see _channel_samples)
        self._lineage: set | None = None  # the nodes whose channels the bake samples (see _channel_samples)
        self.clip = clip = asset.clip(o.animation)
        self.times, self.rule, self.fps_grid = resolve_times(asset, clip, o)
        self.fps = o.fps
        check_size(asset, o.scene, o.instances, len(self.times), o.normals, o.max_output_bytes)
        instances = asset.instances(o.scene, o.instances)
        found = [(inst, p, geom) for inst in instances for p in range(len(asset.gltf.meshes[inst.mesh].primitives or []))
                 for geom in [asset.geometry(inst.mesh, p)] if geom is not None]
        if not found:
            raise asset.doc.error(f"nothing to bake: {'the default scene' if o.scene is None else f'scene {o.scene}'} "
                                  "has no triangle mesh")
        prepared = [plans.prepare(asset, inst, p, geom, clip, o.normals, self.dtype) for inst, p, geom in found]
        self.prims = [pr for pr, _ in prepared]
        self._plans = [plan for _, plan in prepared]
        self._skin_keys: dict = {}
        self._joint_keys = [self._joint_key(pr, plan) for pr, plan in zip(self.prims, self._plans)]
        joint_sets = [plan.joint_nodes for plan in self._plans if plan.joint_nodes is not None]
        self._needed = sorted({pr.inst.node for pr in self.prims} | {int(j) for js in joint_sets for j in js})
        # joint matrices are made once per joint key (primitives of one skin share them)
        per_key = {key: 1 if plan.joint_nodes is None else len(plan.joint_nodes)
                   for key, plan in zip(self._joint_keys, self._plans)}
        joints = sum(per_key.values()) + len(self.prims)
        self.budget = Budget.of(asset, clip, [g for _, _, g in found], joints, self._needed, o.normals,
                                self._strategy.extra_frame_cost)
        self.frame_bytes, self.frame_cost = self.budget.frame_bytes, self.budget.frame_cost
        self.group_frames = self.budget.group_frames
        self._warn_if_static()

    def _warn_if_static(self):
        clip = self.clip
        if clip is None:
            return
        rel = plans.relevant_nodes(self.asset, [(pr.inst, plan.joint_nodes) for pr, plan in zip(self.prims, self._plans)])
        nodes = {pr.inst.node for pr in self.prims}
        if not any((ch.node in rel and ch.path != "weights") or (ch.path == "weights" and ch.node in nodes)
                   for ch in clip.channels):
            self.asset.doc.warn(f"animation {clip.index} ({clip.name!r}) animates nothing that is baked; every frame "
                                "is the rest pose", f"/animations/{clip.index}")

    def frames(self, start: int = 0, stop: int | None = None, into: dict | None = None, normals: bool = True) -> dict:
        """{key: (positions, normals)} float32 [f, V, 3] for frames ``start:stop``.  With ``into``
        ({key: (positions, normals)} of at least ``stop - start`` frames, e.g. from
        :meth:`buffers`) they are written into its first frames: buffers reused chunk after chunk
        cost no page faults, where new arrays are zeroed by the kernel first.  A ``start`` and a
        ``stop`` that are multiples of :attr:`group_frames` (or the end) give the bytes of the
        whole bake's frames there (the kernel's products are that many frames from ``start``).
        ``normals`` False: positions only, the same positions (the kernel's products for normals
        are apart from theirs)."""
        # Transforms that overflow become inf and NaN on the way (numpy would warn at each step):
        # the finite check of every primitive's output (_finish) reports them in one line
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return self._frames(start, stop, into, normals)

    def _frames(self, start: int, stop: int | None, into: dict | None, normals: bool) -> dict:
        stop = len(self.times) if stop is None else stop
        normals = normals and self.normals
        t = self.times[start:stop]
        world = self._world(start, stop)
        jobs: list = []
        shared: dict = {}  # joint matrices by joint key, made once per span
        for pr, plan, key in zip(self.prims, self._plans, self._joint_keys):
            if into is not None:
                pos = into[pr.key][0][:len(t)]
                nrm = into[pr.key][1][:len(t)] if normals else None
            else:
                pos = np.empty((len(t), pr.geom.vertex_count, 3), np.float32)
                nrm = np.empty((len(t), normal_rows(pr.geom), 3), np.float32) if normals else None
            jobs.append(self._job(pr, plan, key, world, t, shared, pos, nrm))
        finite = self._strategy.skin_all(self, [job for job, _, _ in jobs])
        result = {}
        for (job, node_world, nrm), ok in zip(jobs, finite):
            self._finish(job, node_world, t, nrm, ok)
            result[job.pr.key] = (job.pos, nrm)
        return result

    def _joint_key(self, pr, plan) -> tuple:
        """Primitives with equal keys are moved by the same joint matrices: one skin's joints and
        inverse binds (in world space), or one node (and GPU instance) for rigid ones and for
        skins in local space, which each node's inverse moves."""
        own = (pr.inst.node, pr.inst.instance)
        if not plan.skinned:
            return ("rigid", *own)
        skin = (plan.joint_nodes.tobytes(), np.ascontiguousarray(plan.ibm).tobytes())
        return ("skin", self._skin_keys.setdefault(skin, len(self._skin_keys)), *(own if self.space == "local" else ()))

    def _joint_matrices(self, pr, plan, world, node_world, t) -> np.ndarray:
        """[f, J, 4, 4]: what moves each of the primitive's joints (its node, for a rigid one)."""
        if plan.skinned:
            mats = skinning.joint_matrices(world, plan.joint_nodes, plan.ibm)
            if self.space == "local":
                mats = _inverse(self.asset.doc, node_world, pr.inst.node, t)[:, None] @ mats
            return mats
        if self.space == "local":
            local = np.eye(4) if plan.instance_matrix is None else plan.instance_matrix
            return np.broadcast_to(local, (len(t), 1, 4, 4))
        return node_world[:, None]

    def _job(self, pr, plan, key, world, t, shared, pos, nrm) -> tuple:
        """(the strategy's :class:`~gltfbake.engine.strategy.Job` for one primitive's frames at
        ``t``, its node's world matrices, its normals buffer)."""
        node_world = world[:, pr.inst.node]
        if plan.instance_matrix is not None:  # an instance sits in its node's frame
            node_world = node_world @ plan.instance_matrix
        if key not in shared:
            shared[key] = self._joint_matrices(pr, plan, world, node_world, t)
        coef = None
        if plan.rest_weights is not None:  # animated weights replace the rest ones
            coef = (plan.weights_channel.sampler.evaluate(t) if plan.weights_channel is not None
                    else np.broadcast_to(plan.rest_weights, (len(t), len(plan.rest_weights))))
        smooth = nrm is not None and not pr.flat
        return Job(pr, plan, shared[key], key, coef, pos, nrm if smooth else None), node_world, nrm

    def _finish(self, job, node_world, t, nrm, finite: bool) -> None:
        """After the kernel: a flat primitive's face normals, and the check of what overflowed."""
        pr, plan, pos = job.pr, job.plan, job.pos
        if nrm is not None and pr.flat:
            skinning.fill_face_normals(pos, pr.geom.triangles, nrm)
            if not plan.skinned and self.space == "world":
                nrm[mirrored(node_world)] *= -1
        if not finite:  # the kernel's cheap test tripped: find the first bad value, if any
            _check_finite(self.asset.doc, pr.key, t, pos, None if pr.flat else nrm, pr.order)
            if pr.flat:  # per face: the faces keep their order
                _check_finite(self.asset.doc, pr.key, t, None, nrm)
        elif nrm is not None and pr.flat:  # face normals of finite (huge) positions can still overflow
            _check_finite(self.asset.doc, pr.key, t, None, nrm)

    def skeletons(self) -> dict:
        """{key: :class:`~gltfbake.engine.frames.Skeleton`}: what moves each primitive."""
        return {pr.key: _skeleton(self.asset, pr, plan, self.space) for pr, plan in zip(self.prims, self._plans)}

    def joint_worlds(self, start: int = 0, stop: int | None = None) -> dict:
        """{key: [f, J, 4, 4] float64}: the joints' transforms in the bake's space at frames
        ``start:stop`` (the bake's joint matrices are these times the inverse binds)."""
        stop = len(self.times) if stop is None else stop
        t = self.times[start:stop]
        world = self._world(start, stop)
        out = {}
        for pr, plan in zip(self.prims, self._plans):
            node_world = world[:, pr.inst.node]
            if plan.instance_matrix is not None:
                node_world = node_world @ plan.instance_matrix
            if plan.skinned:
                mats = world[:, plan.joint_nodes]
                if self.space == "local":
                    mats = _inverse(self.asset.doc, node_world, pr.inst.node, t)[:, None] @ mats
            else:
                mats = self._joint_matrices(pr, plan, world, node_world, t)
            out[pr.key] = np.array(mats, np.float64)
        return out

    def reordered(self, orders: dict) -> Bake:
        """This bake with the vertices of the primitives ``orders`` names ({key: vertex order
        [V]}) in that order: vertex i of their frames is the file's vertex ``order[i]``.  The
        frames come from the kernel in that order rather than by gathering every frame
        (spatially coherent orders also skin faster: a block touches fewer joints).  Triangles
        are renumbered to match.  This bake is not changed."""
        import copy

        out = copy.copy(self)
        out.prims, out._plans = plans.reordered(self.prims, self._plans, orders)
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

    @property
    def manifest(self) -> dict:
        """What was baked, as JSON: the NPZ's ``manifest`` member and :attr:`BakeResult.manifest`."""
        clip = self.clip
        return {
            "generator": "gltfbake",
            "input": self.asset.doc.name,
            "animation": None if clip is None else {"index": clip.index, "name": clip.name, "duration": clip.end},
            "frames": int(len(self.times)),
            "times_rule": self.rule,
            "space": self.space,
            "normals": bool(self.normals),
            "primitives": {pr.key: pr.info.to_json() for pr in self.prims},
            **({"skinning": "dqs (UsdSkel's dual-quaternion skinning)"} if self.skinning == "dqs" else {}),
            **({"scene": self.scene} if self.scene is not None else {}),
        }

    def result(self) -> BakeResult:
        """Every frame, in memory.

        Returns
        -------
        BakeResult
            ``times`` [F] and, per primitive key, positions [F, V, 3] and normals float32."""
        arrays = self.buffers(len(self.times))
        for s, e in self.spans(self.budget.result_step()):
            self.frames(s, e, into={k: (p[s:e], None if n is None else n[s:e]) for k, (p, n) in arrays.items()})
        prims = {}
        for pr in self.prims:
            pos, nrm = arrays[pr.key]
            prims[pr.key] = BakedPrimitive(pr.key, pr.inst.node, pr.inst.mesh, pr.info.primitive, pos,
                                           None if pr.flat else nrm, pr.geom.triangles, pr.info,
                                           face_normals=nrm if pr.flat else None)
        return BakeResult(self.times, prims, self.manifest, source=self)

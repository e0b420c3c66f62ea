"""The bake: sample a clip, evaluate the hierarchy, morph and skin every primitive instance.

Data flow: times -> local matrices [F, N, 4, 4] -> world matrices -> per instance: morph weights
[F, K] -> morphed positions -> joint matrices [F, J, 4, 4] -> skinned positions/normals
[F, V, 3], in chunks of frames so memory stays bounded by the output itself.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import kernel, skinning
from .times import fps_times

DEFAULT = "default"
MAX_OUTPUT_BYTES = 16 << 30  # refused unless max_output_bytes is raised (corrupt input, not real work)


@dataclass
class BakedPrimitive:
    key: str
    node: int
    mesh: int
    primitive: int
    positions: np.ndarray  # float32 [F, V, 3]
    normals: np.ndarray | None  # float32 [F, V, 3]
    indices: np.ndarray  # uint32 [T, 3]
    info: dict = field(default_factory=dict)


@dataclass
class BakeResult:
    times: np.ndarray
    primitives: dict  # key -> BakedPrimitive, in node order
    manifest: dict

    def __getitem__(self, key) -> BakedPrimitive:
        return self.primitives[key]

    def save(self, path, **kwargs) -> None:
        """Write the bake; the format follows the extension (see :mod:`gltfbake.writers`)."""
        from .writers import write

        write(self, path, **kwargs)


def _key(node, mesh, prim) -> str:
    return f"node{node}_mesh{mesh}_prim{prim}"


def resolve_times(clip, times, fps):
    if times is not None:
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        if t.size == 0 or not np.all(np.isfinite(t)) or np.any(t < 0):
            raise ValueError("times must be a non-empty list of finite, non-negative seconds")
        return t, "explicit"
    duration = clip.duration if clip is not None else 0.0
    return fps_times(duration, fps), f"k/{fps:g} for k = 0, 1, ... and the clip's end ({duration:.9g} s)"


def _morph_weights(asset, inst, geom, clip, times):
    """Morph weights [F, K]: animated > node.weights > mesh.weights > 0 (glTF precedence)."""
    k = geom.target_count
    mesh = asset.gltf.meshes[inst.mesh]
    w = np.zeros(k)
    if mesh.weights is not None:
        w = np.asarray(mesh.weights, np.float64)
        if not np.all(np.isfinite(w)):
            raise asset.doc.error("weights must be finite", f"/meshes/{inst.mesh}/weights")
    node_weights = asset.doc.raw["nodes"][inst.node].get("weights")  # not in pygltflib's Node
    if node_weights is not None:
        if len(node_weights) != k:
            raise asset.doc.error(f"node has {len(node_weights)} weights, its mesh has {k} morph targets",
                                  f"/nodes/{inst.node}/weights")
        w = np.asarray(node_weights, np.float64)
        if not np.all(np.isfinite(w)):
            raise asset.doc.error("weights must be finite", f"/nodes/{inst.node}/weights")
    out = np.broadcast_to(w, (len(times), k))
    if clip is not None:
        for ch in clip.channels:
            if ch.node == inst.node and ch.path == "weights":
                vals = ch.sampler.evaluate(times)
                if vals.shape[1] != k:
                    raise asset.doc.error(f"animates {vals.shape[1]} weights, the mesh has {k} morph targets",
                                          ch.pointer)
                out = vals
    return out


def _skin_data(asset, skin_index, geom, inst, prim_ptr):
    """Joint nodes, inverse bind matrices and the influences, checked against each other."""
    doc = asset.doc
    skins = asset.gltf.skins or []
    if not isinstance(skin_index, int) or not 0 <= skin_index < len(skins):
        raise doc.error(f"skin {skin_index!r} does not exist ({len(skins)} skins)", f"/nodes/{inst.node}/skin")
    skin = skins[skin_index]
    sptr = f"/skins/{skin_index}"
    joints = skin.joints or []
    if not joints:
        raise doc.error("skin has no joints", sptr + "/joints")
    n_nodes = len(asset.gltf.nodes)
    for j, node in enumerate(joints):
        if not isinstance(node, int) or not 0 <= node < n_nodes:
            raise doc.error(f"node {node!r} does not exist ({n_nodes} nodes)", f"{sptr}/joints/{j}")
    if len(set(joints)) != len(joints):
        raise doc.error("skin lists a joint node twice", sptr + "/joints")
    if skin.inverseBindMatrices is None:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    else:
        iptr = sptr + "/inverseBindMatrices"
        meta = asset.accessors.meta(skin.inverseBindMatrices, iptr)
        if meta.type != "MAT4" or meta.componentType != 5126:
            raise doc.error(f"accessor {skin.inverseBindMatrices} must be MAT4 float, is {meta.type}", iptr)
        if meta.count < len(joints):
            raise doc.error(f"accessor {skin.inverseBindMatrices} has {meta.count} matrices, skin has "
                            f"{len(joints)} joints", iptr)
        ibm = asset.accessors.floats(skin.inverseBindMatrices, iptr)[: len(joints)]
        ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major in the file
        if not np.all(np.isfinite(ibm)):
            raise doc.error("inverse bind matrices have non-finite values", iptr)
    if geom.joints is None:
        raise doc.error("node has a skin but the primitive has no JOINTS_0/WEIGHTS_0", prim_ptr + "/attributes")
    bad = (geom.joints >= len(joints)) & (geom.weights > 0)
    if bad.any():
        v = int(np.argmax(bad.any(axis=1)))
        slot = int(np.argmax(bad[v]))
        raise doc.error(f"vertex {v} uses joint {int(geom.joints[v, slot])}, skin {skin_index} has {len(joints)} joints",
                        f"{prim_ptr}/attributes/JOINTS_{slot // 4}")
    jidx, w = skinning.compact_influences(geom.joints, geom.weights)
    jidx = np.where(jidx >= len(joints), 0, jidx)  # out-of-range slots with zero weight do nothing
    w, off, zero = skinning.normalise_weights(jidx, w)
    if off:
        doc.warn(f"{off} of {len(w)} vertices have weights that do not sum to 1; renormalised", prim_ptr)
    if zero:
        doc.warn(f"{zero} vertices have no weight; bound to their first joint", prim_ptr)
    return np.asarray(joints, np.intp), ibm, jidx, w


def _check_finite(doc, key, times, pos, nrm):
    """Finite input can still overflow float32 (a scale of 1e30); say so rather than write inf."""
    for name, arr in (("positions", pos), ("normals", nrm)):
        if arr is None:
            continue
        bad = ~np.isfinite(arr)
        if bad.any():
            f, v, _ = np.unravel_index(int(np.argmax(bad)), arr.shape)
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


def bake(asset, animation=DEFAULT, times=None, fps: float = 30.0, normals: bool = True,
         max_output_bytes: int = MAX_OUTPUT_BYTES, precision: str = "single", threads: int | None = None,
         ) -> "BakeResult":
    """Bake every triangle primitive of every mesh instance in the default scene.

    ``animation``: index, name, or ``None``/``"none"`` for the rest pose (default: the first
    clip, or the rest pose if there is none).  ``times``: explicit seconds; otherwise the
    ``fps`` grid over the clip closed at its end.  Positions and normals are world space.
    ``precision``: "single" (float32 skinning products, the default: their rounding is that of
    the float32 output) or "double".  ``threads``: worker threads (default: the CPUs available).
    """
    if precision not in ("single", "double"):
        raise ValueError(f"precision must be 'single' or 'double', not {precision!r}")
    precision = np.float32 if precision == "single" else np.float64
    doc = asset.doc
    if animation is DEFAULT:
        animation = 0 if asset.gltf.animations else None
    clip = asset.clip(animation)
    try:
        t, rule = resolve_times(clip, times, fps)
    except ValueError as exc:
        if times is not None:
            raise
        raise doc.error(str(exc), None if clip is None else f"/animations/{clip.index}") from None
    hier = asset.hierarchy
    world = hier.world_matrices(hier.local_matrices(t, clip))

    plan = []
    for inst in asset.instances():
        mesh = asset.gltf.meshes[inst.mesh]
        for p in range(len(mesh.primitives or [])):
            geom = asset.geometry(inst.mesh, p)
            if geom is not None:
                plan.append((inst, p, geom))
    if not plan:
        raise doc.error("nothing to bake: the default scene has no triangle mesh")
    total = sum(len(t) * g.vertex_count * 3 * 4 * (2 if normals else 1) for _, _, g in plan)
    if total > max_output_bytes:
        raise doc.error(f"the bake would hold {total / 2**30:.1f} GiB ({len(t)} frames); raise the output limit "
                        f"(--max-output-gb) if this is intended")

    prims = {}
    skins_used = []
    for inst, p, geom in plan:
        node = asset.gltf.nodes[inst.node]
        prim_ptr = f"/meshes/{inst.mesh}/primitives/{p}"
        weights = _morph_weights(asset, inst, geom, clip, t) if geom.target_count else None
        skinned = node.skin is not None
        if skinned:
            joint_nodes, ibm, jidx, w = _skin_data(asset, node.skin, geom, inst, prim_ptr)
            skins_used.append((inst, joint_nodes))
        else:
            skins_used.append((inst, None))
        f, v = len(t), geom.vertex_count
        pos_out = np.empty((f, v, 3), np.float32)
        nrm_out = np.empty((f, v, 3), np.float32) if normals else None
        flat = geom.normals is None
        if skinned:
            mats = skinning.joint_matrices(world, joint_nodes, ibm)
        else:
            # A rigid primitive is one joint (its node) with weight 1 at every vertex.
            mats = world[:, [inst.node]]
            jidx, w = np.zeros((v, 1), np.intp), np.ones((v, 1))
        plan_ = kernel.SkinPlan(jidx, w, geom.positions, geom.normals if (normals and not flat) else None,
                                geom.morph_positions if weights is not None else None,
                                geom.morph_normals if weights is not None else None, dtype=precision)
        nmats = skinning.normal_matrices(mats) if (normals and not flat) else None
        kernel.skin_frames(plan_, mats, nmats, weights, pos_out, None if flat else nrm_out, threads=threads)
        if normals and flat:
            skinning.fill_flat_normals(pos_out, geom.triangles, nrm_out)
        key = _key(inst.node, inst.mesh, p)
        _check_finite(doc, key, t, pos_out, nrm_out)
        mesh = asset.gltf.meshes[inst.mesh]
        info = {
            "node": inst.node,
            "mesh": inst.mesh,
            "primitive": p,
            "node_name": node.name,
            "mesh_name": mesh.name,
            "vertex_count": v,
            "triangle_count": int(len(geom.triangles)),
            "skinned": skinned,
            "skin": node.skin,
            "influences": int(jidx.shape[1]) if skinned else 0,
            "morph_targets": geom.target_count,
            "normals": ("none" if not normals else "flat (computed)" if flat else "from NORMAL"),
        }
        prims[key] = BakedPrimitive(key, inst.node, inst.mesh, p, pos_out, nrm_out, geom.triangles, info)

    if clip is not None:
        rel = _relevant_nodes(asset, skins_used)
        moved = any((ch.node in rel and ch.path != "weights") for ch in clip.channels) or any(
            ch.path == "weights" and any(i.node == ch.node for i, _ in skins_used) for ch in clip.channels
        )
        if not moved:
            doc.warn(f"animation {clip.index} ({clip.name!r}) animates nothing that is baked; every frame is the rest pose",
                     f"/animations/{clip.index}")
    manifest = {
        "generator": "gltfbake",
        "input": doc.name,
        "animation": None if clip is None else {"index": clip.index, "name": clip.name, "duration": clip.duration},
        "frames": int(len(t)),
        "times_rule": rule,
        "space": "world",
        "normals": bool(normals),
        "primitives": {k: bp.info for k, bp in prims.items()},
    }
    return BakeResult(t, prims, manifest)

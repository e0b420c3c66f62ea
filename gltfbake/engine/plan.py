"""The per-primitive plan of a bake: what the engine needs to evaluate one primitive instance at
any frames (its joints, inverse binds, kernel plan, morph weights), prepared once per bake.

Writers never see it: they see the :class:`~gltfbake.engine.frames.Primitive` beside it."""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..skin import kernel
from ..skin.primitives import primitive_compression
from .frames import Primitive, PrimitiveInfo, reorder_primitive


@dataclass
class Evaluation:
    """How one primitive instance is evaluated.

    ``joint_nodes`` [J] and ``ibm`` [J, 4, 4] for a skinned primitive (None for a rigid one,
    which is one joint: its node); ``kernel`` the :class:`~gltfbake.skin.kernel.SkinPlan` of its
    vertices; ``rest_weights`` [K] its morph weights without animation and ``weights_channel``
    the clip's channel that animates them (morph targets only); ``instance_matrix`` [4, 4] its
    transform within its node (GPU instances only)."""

    skinned: bool
    joint_nodes: np.ndarray | None
    ibm: np.ndarray | None
    kernel: Any
    rest_weights: np.ndarray | None = None
    weights_channel: Any = None
    instance_matrix: np.ndarray | None = None
    reflection_warned: bool = False  # dual quaternions: a reflecting joint was reported once

    def permuted(self, order: np.ndarray) -> Evaluation:
        return replace(self, kernel=self.kernel.permuted(order))


def key_of(node, mesh, prim, instance=None) -> str:
    return f"node{node}_mesh{mesh}_prim{prim}" + ("" if instance is None else f"_inst{instance}")


def rest_weights(asset, inst, k) -> np.ndarray:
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


def weights_channel(asset, inst, clip, k):
    """The clip's weights channel for ``inst``'s node (checked against K), or None."""
    for ch in clip.channels if clip is not None else ():
        if ch.node == inst.node and ch.path == "weights":
            width = ch.sampler.values.shape[-1]
            if width != k:
                raise asset.doc.error(f"animates {width} weights, the mesh has {k} morph targets", ch.pointer)
            return ch
    return None


def prepare(asset, inst, p: int, geom, clip, normals: bool, dtype) -> tuple[Primitive, Evaluation]:
    """The writer's view and the engine's plan of primitive ``p`` of instance ``inst``."""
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
    skin_plan = kernel.SkinPlan(jidx, w, geom.positions, geom.normals if (normals and not flat) else None,
                                geom.morph_positions if morph else None, geom.morph_normals if morph else None,
                                dtype=dtype)
    mesh = asset.gltf.meshes[inst.mesh]
    info = PrimitiveInfo(node=inst.node, mesh=inst.mesh, primitive=p, node_name=node.name, mesh_name=mesh.name,
                         vertex_count=v, triangle_count=int(len(geom.triangles)), skinned=skinned, skin=node.skin,
                         influences=int(jidx.shape[1]) if skinned else 0, morph_targets=geom.target_count,
                         normals=("none" if not normals else "flat: per face (face_normals)" if flat
                                  else "from NORMAL"),
                         compression=primitive_compression(asset.gltf, inst.mesh, p) or None,
                         instance=inst.instance)
    plan = Evaluation(skinned, joint_nodes, ibm, skin_plan)
    if inst.instance is not None:
        plan.instance_matrix = asset.instance_matrices(inst.node)[inst.instance]
    if morph:
        plan.rest_weights = rest_weights(asset, inst, geom.target_count)
        plan.weights_channel = weights_channel(asset, inst, clip, geom.target_count)
    return Primitive(key_of(inst.node, inst.mesh, p, inst.instance), inst, geom, flat, info), plan


def reordered(prims: list, plans: list, orders: dict) -> tuple[list, list]:
    """``prims`` and ``plans`` with the primitives ``orders`` names in those vertex orders."""
    out_prims, out_plans = [], []
    for pr, plan in zip(prims, plans):
        if orders.get(pr.key) is not None:
            pr, order = reorder_primitive(pr, orders[pr.key])
            plan = plan.permuted(order)
        out_prims.append(pr)
        out_plans.append(plan)
    return out_prims, out_plans


def relevant_nodes(asset, baked) -> set:
    """Nodes whose animation can move something that is baked (to warn when a clip moves nothing):
    ``baked`` is [(instance, joint nodes or None)]."""
    parents = asset.hierarchy.parents
    rel: set = set()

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

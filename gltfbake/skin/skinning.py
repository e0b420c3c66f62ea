"""Skinning inputs and flat normals.

The joint matrix of joint j at frame f is ``world[f, joint_node[j]] @ inverse_bind[j]`` (the
"offset matrix" of classic skinning).  A skinned vertex is ``sum_i w_i * joint[f, j_i] @ p``
over every influence of every JOINTS_n/WEIGHTS_n set; normals use the inverse-transpose of
each joint matrix, blended by the same weights and normalised (the N = M^-T rule).  The
products themselves run in :mod:`gltfbake.skin.kernel`.
"""
from __future__ import annotations

import numpy as np

from ..gltf.spec import FLOAT


WEIGHT_TOLERANCE = 2e-3  # |sum - 1| above this is reported; quantised weights sit below it


def joint_matrices(world: np.ndarray, joint_nodes: np.ndarray, inverse_bind: np.ndarray) -> np.ndarray:
    """[F, J, 4, 4] joint matrices from world matrices [F, N, 4, 4]."""
    return world[:, joint_nodes] @ inverse_bind


def compact_influences(joints: np.ndarray, weights: np.ndarray):
    """Drop influence slots whose weight is zero for every vertex (common: sets padded with zeros)."""
    used = np.any(weights != 0, axis=0)
    if not used.any():
        used[0] = True
    return np.ascontiguousarray(joints[:, used]), np.ascontiguousarray(weights[:, used])


def normalise_weights(weights: np.ndarray):
    """Weights scaled to sum to one; a vertex with no weight at all is bound fully to the joint
    of its first slot (as three.js does).  Returns (weights, rows that were off, rows with none)."""
    sums = weights.sum(axis=1)
    off = np.abs(sums - 1.0) > WEIGHT_TOLERANCE
    zero = sums <= 0
    w = weights / np.where(zero, 1.0, sums)[:, None]
    if zero.any():
        w[zero] = 0.0
        w[zero, 0] = 1.0
    return w, int(off.sum()), int(zero.sum())


def normalise_rows(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(np.einsum("...i,...i->...", v, v))
    np.divide(v, n[..., None], out=v, where=n[..., None] > 0)
    return v


def face_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit normals [F, T, 3] of the deformed triangles (counter-clockwise: glTF's front face).

    glTF asks for flat normals where a primitive has none.  A vertex shared by triangles that
    face different ways cannot hold them all, so they are kept per face, not per vertex."""
    p0 = positions[:, triangles[:, 0]]
    e1 = positions[:, triangles[:, 1]] - p0
    e2 = positions[:, triangles[:, 2]] - p0
    return normalise_rows(np.cross(e1, e2))


FACE_BLOCK_BYTES = 16 << 20  # temporaries of one block of face normals (frames x triangles)


def fill_face_normals(positions: np.ndarray, triangles: np.ndarray, out: np.ndarray) -> None:
    """Face normals of ``positions`` [F, V, 3] into ``out`` [F, T, 3], a block of frames and
    triangles at a time, so that the temporaries stay small whatever the triangle count."""
    f, t = len(positions), len(triangles)
    per_frame = max(1, FACE_BLOCK_BYTES // (t * 60 + 1)) if t else f
    tris = max(1, min(t, FACE_BLOCK_BYTES // 60)) if t else 1
    # positions that overflowed are the bake's finite check's to report (one line), not numpy's
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for s in range(0, f, per_frame):
            for k in range(0, t, tris):
                out[s:s + per_frame, k:k + tris] = face_normals(positions[s:s + per_frame], triangles[k:k + tris])


def skin_inputs(doc, accessors, skin_index, geom, node: int, prim_ptr: str):
    """(joint nodes [J], inverse bind matrices [J, 4, 4], joint slots [V, I], weights [V, I]) of
    primitive ``geom`` skinned by skin ``skin_index`` at ``node``: the skin, its inverse bind
    matrices and the primitive's influences checked against each other, influence slots that
    carry no weight dropped and the weights normalised (warned where they do not sum to 1)."""
    skins = doc.gltf.skins
    if not isinstance(skin_index, int) or not 0 <= skin_index < len(skins):
        raise doc.error(f"skin {skin_index!r} does not exist ({len(skins)} skins)", f"/nodes/{node}/skin")
    skin = skins[skin_index]
    sptr = f"/skins/{skin_index}"
    joints = skin.joints or []
    if not joints:
        raise doc.error("skin has no joints", sptr + "/joints")
    n_nodes = len(doc.gltf.nodes)
    for j, node in enumerate(joints):
        if not isinstance(node, int) or not 0 <= node < n_nodes:
            raise doc.error(f"node {node!r} does not exist ({n_nodes} nodes)", f"{sptr}/joints/{j}")
    if len(set(joints)) != len(joints):
        raise doc.error("skin lists a joint node twice", sptr + "/joints")
    if skin.inverseBindMatrices is None:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    else:
        iptr = sptr + "/inverseBindMatrices"
        meta = accessors.meta(skin.inverseBindMatrices, iptr)
        if meta.type != "MAT4" or meta.componentType != FLOAT:
            raise doc.error(f"accessor {skin.inverseBindMatrices} must be MAT4 float, is {meta.type}", iptr)
        if meta.count < len(joints):
            raise doc.error(f"accessor {skin.inverseBindMatrices} has {meta.count} matrices, skin has "
                            f"{len(joints)} joints", iptr)
        ibm = accessors.floats(skin.inverseBindMatrices, iptr)[: len(joints)]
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
    jidx, w = compact_influences(geom.joints, geom.weights)
    jidx = np.where(jidx >= len(joints), 0, jidx)  # out-of-range slots with zero weight do nothing
    w, off, zero = normalise_weights(w)
    if off:
        doc.warn(f"{off} of {len(w)} vertices have weights that do not sum to 1; renormalised", prim_ptr)
    if zero:
        doc.warn(f"{zero} vertices have no weight; bound to their first joint", prim_ptr)
    return np.asarray(joints, np.intp), ibm, jidx, w

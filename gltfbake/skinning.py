"""Skinning inputs and flat normals.

The joint matrix of joint j at frame f is ``world[f, joint_node[j]] @ inverse_bind[j]`` (the
"offset matrix" of classic skinning).  A skinned vertex is ``sum_i w_i * joint[f, j_i] @ p``
over every influence of every JOINTS_n/WEIGHTS_n set; normals use the inverse-transpose of
each joint matrix, blended by the same weights and normalised (the N = M^-T rule).  The
products themselves run in :mod:`gltfbake.kernel`.
"""
from __future__ import annotations

import numpy as np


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
    for s in range(0, f, per_frame):
        for k in range(0, t, tris):
            out[s:s + per_frame, k:k + tris] = face_normals(positions[s:s + per_frame], triangles[k:k + tris])

"""Linear blend skinning and rigid placement, vectorised over vertices and a chunk of frames.

The joint matrix of joint j at frame f is ``world[f, joint_node[j]] @ inverse_bind[j]`` (the
"offset matrix" of classic skinning).  A skinned vertex is ``sum_i w_i * joint[f, j_i] @ p``
over every influence of every JOINTS_n/WEIGHTS_n set.  Normals use the inverse-transpose of
each joint matrix, blended by the same weights and normalised (the N = M^-T rule).
"""
from __future__ import annotations

import numpy as np

from .transforms import normal_matrices

WEIGHT_TOLERANCE = 2e-3  # |sum - 1| above this is reported; quantised weights sit below it


def joint_matrices(world: np.ndarray, joint_nodes: np.ndarray, inverse_bind: np.ndarray) -> np.ndarray:
    """[F, J, 4, 4] joint matrices from world matrices [F, N, 4, 4]."""
    return world[:, joint_nodes] @ inverse_bind


def compact_influences(joints: np.ndarray, weights: np.ndarray):
    """Drop influence slots whose weight is zero for every vertex (common: sets padded with zeros),
    and return the weight sums so the caller can report and renormalise."""
    used = np.any(weights != 0, axis=0)
    if not used.any():
        used[0] = True
    return np.ascontiguousarray(joints[:, used]), np.ascontiguousarray(weights[:, used])


def normalise_weights(joints: np.ndarray, weights: np.ndarray):
    """Weights scaled to sum to one; a vertex with no weight at all is bound fully to the joint
    of its first slot (as three.js does).  Returns (weights, count of rows that were off)."""
    sums = weights.sum(axis=1)
    off = np.abs(sums - 1.0) > WEIGHT_TOLERANCE
    zero = sums <= 0
    w = weights / np.where(zero, 1.0, sums)[:, None]
    if zero.any():
        w[zero] = 0.0
        w[zero, 0] = 1.0
    return w, int(off.sum()), int(zero.sum())


def _blend(mats: np.ndarray, joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-vertex blended matrices [Fc, V, k] from flattened joint matrices [Fc, J, k]."""
    out = weights[None, :, 0, None] * mats[:, joints[:, 0]]
    for i in range(1, joints.shape[1]):
        out += weights[None, :, i, None] * mats[:, joints[:, i]]
    return out


def _apply_affine(b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply blended 3x4 matrices b [Fc, V, 12] (row-major) to points p [V, 3] or [Fc, V, 3]."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    out = np.empty(np.broadcast_shapes(b.shape[:-1], p.shape[:-1]) + (3,), dtype=b.dtype)
    for r in range(3):
        out[..., r] = b[..., 4 * r] * x + b[..., 4 * r + 1] * y + b[..., 4 * r + 2] * z + b[..., 4 * r + 3]
    return out


def _apply_linear(b: np.ndarray, n: np.ndarray) -> np.ndarray:
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    out = np.empty(np.broadcast_shapes(b.shape[:-1], n.shape[:-1]) + (3,), dtype=b.dtype)
    for r in range(3):
        out[..., r] = b[..., 3 * r] * x + b[..., 3 * r + 1] * y + b[..., 3 * r + 2] * z
    return out


def normalise_rows(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(np.einsum("...i,...i->...", v, v))
    np.divide(v, n[..., None], out=v, where=n[..., None] > 0)
    return v


def skin(points, normals, joints, weights, mats):
    """Skinned positions (and normals) [Fc, V, 3] for one chunk of frames.

    ``points``/``normals``: [V, 3] or [Fc, V, 3] (morphed per frame); ``mats``: [Fc, J, 4, 4].
    """
    fc, nj = mats.shape[:2]
    flat = np.ascontiguousarray(mats[:, :, :3, :]).reshape(fc, nj, 12)
    pos = _apply_affine(_blend(flat, joints, weights), points)
    nrm = None
    if normals is not None:
        nm = np.ascontiguousarray(normal_matrices(mats)).reshape(fc, nj, 9)
        nrm = normalise_rows(_apply_linear(_blend(nm, joints, weights), normals))
    return pos, nrm


def place(points, normals, mats):
    """Rigidly placed positions (and normals) [Fc, V, 3] under world matrices [Fc, 4, 4]."""
    pos = points @ np.swapaxes(mats[:, :3, :3], -1, -2) + mats[:, None, :3, 3]
    nrm = None
    if normals is not None:
        nm = normal_matrices(mats)
        nrm = normalise_rows(normals @ np.swapaxes(nm, -1, -2))
    return pos, nrm


def flat_normals(positions: np.ndarray, triangles: np.ndarray, first_face: np.ndarray) -> np.ndarray:
    """Face normals of the deformed triangles, given to each vertex from ``first_face``.

    glTF asks for flat normals where a primitive has none.  A vertex used by one triangle gets
    exactly that triangle's normal; a vertex shared by several triangles gets the normal of the
    first triangle (in index order) that uses it; a vertex no triangle uses gets (0, 0, 0).
    """
    p0 = positions[:, triangles[:, 0]]
    e1 = positions[:, triangles[:, 1]] - p0
    e2 = positions[:, triangles[:, 2]] - p0
    fn = normalise_rows(np.cross(e1, e2))
    out = np.zeros_like(positions)
    used = first_face >= 0
    out[:, used] = fn[:, first_face[used]]
    return out


def first_faces(triangles: np.ndarray, vertex_count: int) -> np.ndarray:
    """For each vertex, the index of the first triangle that uses it, or -1."""
    none = np.iinfo(np.intp).max
    first = np.full(vertex_count, none, dtype=np.intp)
    if len(triangles):
        np.minimum.at(first, triangles.reshape(-1).astype(np.intp), np.repeat(np.arange(len(triangles)), 3))
    first[first == none] = -1
    return first

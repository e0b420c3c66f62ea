"""Batched rigid-body maths: quaternions (x, y, z, w as glTF stores them) and 4x4 matrices.

Every function takes arrays with any number of leading batch axes (frames, nodes, ...) and works
on all of them at once, the way scipy's ``Rotation`` holds a whole batch in one object.
"""
from __future__ import annotations

import numpy as np


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis; zero vectors are left as they are."""
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    return np.divide(q, n, out=np.array(q, dtype=np.float64, copy=True), where=n > 0)


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc, ``u`` in [0, 1] of shape [...]."""
    q0 = normalize(q0)
    q1 = normalize(q1)
    d = np.sum(q0 * q1, axis=-1)
    q1 = np.where((d < 0)[..., None], -q1, q1)  # shortest path: q and -q are the same rotation
    d = np.abs(d)
    u = np.asarray(u, dtype=np.float64)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_t = np.sin(theta)
    # Nearly parallel keys: sin(theta) -> 0, fall back to normalised lerp (exact in the limit).
    near = sin_t < 1e-9
    safe = np.where(near, 1.0, sin_t)
    a = np.where(near, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    b = np.where(near, u, np.sin(u * theta) / safe)
    return normalize(a[..., None] * q0 + b[..., None] * q1)


def quat_to_matrix3(q: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] from quaternions [..., 4] (normalised first)."""
    q = normalize(q)
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (yy + zz)
    m[..., 0, 1] = 2 * (xy - wz)
    m[..., 0, 2] = 2 * (xz + wy)
    m[..., 1, 0] = 2 * (xy + wz)
    m[..., 1, 1] = 1 - 2 * (xx + zz)
    m[..., 1, 2] = 2 * (yz - wx)
    m[..., 2, 0] = 2 * (xz - wy)
    m[..., 2, 1] = 2 * (yz + wx)
    m[..., 2, 2] = 1 - 2 * (xx + yy)
    return m


def compose_trs(t: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Local matrices T * R * S [..., 4, 4] from translation [..., 3], rotation [..., 4], scale [..., 3]."""
    t, r, s = (np.asarray(a, np.float64) for a in (t, r, s))
    shape = np.broadcast_shapes(np.shape(t)[:-1], np.shape(r)[:-1], np.shape(s)[:-1])
    m = np.zeros(shape + (4, 4))
    m[..., :3, :3] = quat_to_matrix3(r) * s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def decompose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation, rotation (x, y, z, w) and scale of affine matrices [..., 4, 4].

    Used only for nodes that store ``matrix`` and are also animated (the spec forbids it, three.js
    and Blender decompose), so that an animated path replaces just its own component.
    """
    m = np.asarray(m, np.float64)
    t = m[..., :3, 3].copy()
    basis = m[..., :3, :3]
    s = np.linalg.norm(basis, axis=-2)
    det = np.linalg.det(basis)
    s[..., 0] = np.where(det < 0, -s[..., 0], s[..., 0])
    rot = basis / np.where(s == 0, 1.0, s)[..., None, :]
    return t, matrix3_to_quat(rot), s


def matrix3_to_quat(m: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotation matrices [..., 3, 3] (Shepperd's method, batched)."""
    m = np.asarray(m, np.float64)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cand = np.stack(
        [
            np.stack([1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0],
                      m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], -1),
            np.stack([m[..., 0, 1] + m[..., 1, 0], 1 + m[..., 1, 1] - m[..., 0, 0] - m[..., 2, 2],
                      m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1],
                      1 + m[..., 2, 2] - m[..., 0, 0] - m[..., 1, 1], m[..., 1, 0] - m[..., 0, 1]], -1),
            np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                      m[..., 1, 0] - m[..., 0, 1], 1 + tr], -1),
        ],
        -2,
    )
    # Pick the candidate with the largest diagonal term: numerically the best conditioned.
    diag = np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2], tr], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    return normalize(q)


def normal_matrices(m: np.ndarray) -> np.ndarray:
    """The inverse-transpose of the upper-left 3x3 of each matrix [..., 4, 4] -> [..., 3, 3].

    In closed form: row i of A^-T is the cross product of A's other two rows over det(A)
    (np.linalg.inv would run LAPACK once per 3x3 matrix: once per joint and frame)."""
    a = np.asarray(m[..., :3, :3], np.float64)
    cof = np.stack([np.cross(a[..., 1, :], a[..., 2, :]),
                    np.cross(a[..., 2, :], a[..., 0, :]),
                    np.cross(a[..., 0, :], a[..., 1, :])], axis=-2)
    det = np.einsum("...j,...j->...", a[..., 0, :], cof[..., 0, :])
    ok = np.abs(det) > 1e-300
    # A collapsed joint (scale 0) has no inverse; its normals get no contribution rather than NaN.
    return np.where(ok[..., None, None], cof / np.where(ok, det, 1.0)[..., None, None], 0.0)

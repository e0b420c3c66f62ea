"""Dual-quaternion skinning, opt-in (``--skinning dqs``), as UsdSkel defines it
(``UsdSkelSkinPoints`` / ``UsdSkelSkinNormals`` with ``dualQuaternion``), so that Pixar's
implementation can check it.

glTF specifies linear blend skinning only; blending rotations instead of matrices keeps a twisted
forearm's volume (no candy wrapper) and an elbow's (no collapse).  Per frame and joint, the joint
matrix M = [A | t] (world x inverse bind) is split into its rigid part, the rotation R of the
polar decomposition A = R P and the translation t, as a unit dual quaternion, and the scale and
shear left over, S = R^T A.  Per vertex:

- the scale parts blend linearly and apply first: p_s = sum_i w_i S_i p (morph targets applied
  before, as for LBS);
- the dual quaternions blend linearly after each is flipped onto the hemisphere of the
  reference quaternion, that of the vertex's influence with the largest weight (the first such
  slot, in JOINTS_0, JOINTS_1, ... order: UsdSkel's pivot), then the blend is normalised (its
  dual part made orthogonal to its real part) and applied: p' = rotate(r, p_s) + t(r, d);
- normals likewise: each joint's normal matrix A^-T = R P^-1 has the same rotation, so its
  scale part P^-1 blends linearly, the blended rotation turns the result, and it is normalised.

A vertex with one influence gets M p (linear blend skinning's result, to rounding).  A joint
matrix with a reflection (negative determinant) has no rotation: the vertices that joint
influences at such a frame get linear blend skinning there instead, with one warning per
primitive.

Vectorised over frames and vertices (blocks of vertices on the kernel's thread pool); the scale
parts go through the linear-blend kernel itself (:func:`gltfbake.skin.kernel.skin_frames`) with the
matrices S (and P^-1 for normals).
"""
from __future__ import annotations

import numpy as np

from . import kernel
from ..evaluate.transforms import matrix3_to_quat, normal_matrices

BLOCK = 2048  # vertices per blending task


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products a b, (x, y, z, w) along the last axis."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv), aw * bw - np.sum(av * bv, -1, keepdims=True)], -1)


def decompose(mats: np.ndarray):
    """Per joint matrix [..., 4, 4]: (rotation quaternion [..., 4], dual part [..., 4], scale
    and shear S [..., 4, 4] as an affine matrix without translation, its normal matrix
    [..., 3, 3], and whether it reflects [...])."""
    a = np.asarray(mats[..., :3, :3], np.float64)
    u, _, vt = np.linalg.svd(a)
    reflect = np.linalg.det(a) < 0
    u[..., :, 2] *= np.where(np.linalg.det(u @ vt) < 0, -1.0, 1.0)[..., None]  # a rotation, even there
    r = u @ vt
    scale = np.swapaxes(r, -1, -2) @ a  # P: A = R P
    s4 = np.zeros(a.shape[:-2] + (4, 4))
    s4[..., :3, :3] = scale
    s4[..., 3, 3] = 1.0
    q = matrix3_to_quat(r)
    t = np.concatenate([np.asarray(mats[..., :3, 3], np.float64), np.zeros(a.shape[:-2] + (1,))], -1)
    dual = 0.5 * _qmul(t, q)
    return q, dual, s4, normal_matrices(s4), reflect


def reference_slots(weights: np.ndarray) -> np.ndarray:
    """Each vertex's reference influence (the hemisphere the others are flipped onto): the first
    slot holding its largest weight, as UsdSkel's pivot joint."""
    return np.argmax(weights, axis=1)


class _Groups:
    """The plan's vertices grouped by reference joint, in runs of at most :data:`BLOCK`: within a
    group every joint's hemisphere flip is the same for all its vertices (it depends only on the
    joint, the reference joint and the frame), so the blend of a whole group over a chunk of
    frames is one matrix product, [n, U] weights @ [U, frames x 8] signed dual quaternions."""

    def __init__(self, joints: np.ndarray, weights: np.ndarray):
        pivot = np.take_along_axis(joints, reference_slots(weights)[:, None], 1)[:, 0]
        order = np.argsort(pivot, kind="stable")
        self.groups = []
        bounds = np.flatnonzero(np.diff(pivot[order])) + 1
        for run in np.split(order, bounds):
            for s in range(0, len(run), BLOCK):
                idx = np.sort(run[s:s + BLOCK])
                used, inverse = np.unique(joints[idx], return_inverse=True)
                dense = np.zeros((len(idx), len(used)))
                np.add.at(dense, (np.repeat(np.arange(len(idx)), joints.shape[1]), inverse.ravel()),
                          weights[idx].ravel())
                # [U, n] float32 in Fortran order, as the product takes it (BLAS reads it transposed)
                self.groups.append((int(pivot[idx[0]]), idx, used, dense.T.astype(np.float32)))


def _groups(plan) -> _Groups:
    if "dqs" not in plan.cache:
        plan.cache["dqs"] = _Groups(plan.joints, np.asarray(plan.weights, np.float64))
    return plan.cache["dqs"]


def _apply(b: np.ndarray, p: np.ndarray, n: np.ndarray | None):
    """Normalise blended dual quaternions ``b`` [8, F, n] and apply them to points ``p``
    [3, F or 1, n] (and normals ``n``): the new points [3, F, n] (and unit normals).  float32:
    the blend's rounding is then that of the float32 output."""
    inv = 1.0 / np.sqrt(np.sum(b[:4] * b[:4], 0))
    b *= inv
    x, y, z, w, dx, dy, dz, dw = b
    b[4:] -= np.sum(b[:4] * b[4:], 0) * b[:4]  # the dual part made orthogonal to the real one
    # translation 2 (w d - dw r + r x d), rotation p + 2 w (r x p) + 2 r x (r x p)
    t = np.stack([w * dx - dw * x + (y * dz - z * dy), w * dy - dw * y + (z * dx - x * dz),
                  w * dz - dw * z + (x * dy - y * dx)])

    def rotate(v):
        px, py, pz = v
        cx, cy, cz = y * pz - z * py, z * px - x * pz, x * py - y * px
        return v + 2.0 * np.stack([w * cx + (y * cz - z * cy), w * cy + (z * cx - x * cz), w * cz + (x * cy - y * cx)])

    out = rotate(p)
    out += 2.0 * t
    if n is None:
        return out, None
    m = rotate(n)
    length = np.sqrt(np.sum(m * m, 0))
    length[length == 0] = 1.0
    m /= length
    return out, m


def _blend_group(group, q, d, points, normals, out_pos, out_nrm, frames: slice) -> bool:
    """Blend, normalise and apply the dual quaternions of one group over one span of frames (at
    most the ``group`` frames of :func:`skin_frames`: one product, as the kernel's, see
    :func:`kernel.skin_frames`), so that the blend is still in cache when it is applied.  False
    if what it wrote may hold a non-finite value."""
    ref, idx, used, weights = group
    qu, du = q[frames, used], d[frames, used]  # [fc, U, 4]
    sign = np.where(np.sum(qu * q[frames, ref:ref + 1], -1) < 0, -1.0, 1.0)[..., None]
    table = np.ascontiguousarray(np.concatenate([qu * sign, du * sign], -1).transpose(2, 0, 1), np.float32)
    blend = np.matmul(table, weights)  # [8, fc, U] @ [U, n] -> [8, fc, n]
    p = points(idx, frames)  # [3, fc or 1, n] float32
    n = normals(idx, frames) if out_nrm is not None else None
    pos = out_pos[frames]
    nrm = None if out_nrm is None else out_nrm[frames]
    native = kernel.NATIVE  # (None unless built; native_epilogue is False then)
    if native is not None and kernel.native_epilogue(np.float32):  # the same bytes, in one pass
        return native.dqs_apply(blend, np.ascontiguousarray(p), None if n is None else np.ascontiguousarray(n),
                                np.ascontiguousarray(idx, np.intp), pos, nrm)
    new_p, new_n = _apply(blend, p, n)
    pos[:, idx] = np.moveaxis(new_p, 0, -1)
    finite = bool(np.isfinite(new_p).all())
    if nrm is not None and new_n is not None:
        nrm[:, idx] = np.moveaxis(new_n, 0, -1)
        finite = finite and bool(np.isfinite(new_n).all())
    return finite


def _inputs(plan, out_pos, out_nrm, skinned_first: bool):
    """(points, normals): each a function of (vertex indices, frames) giving the group's input
    [3, frames or 1, n] float32.  After a first linear pass (scale parts, morphs) those are the
    output's own cells, which the group's task reads before it overwrites them (tasks own
    disjoint vertices and frames, so none reads what another wrote)."""
    if skinned_first:
        def points(idx, frames):
            return np.moveaxis(out_pos[frames, idx], -1, 0)

        def normals(idx, frames):
            return np.moveaxis(out_nrm[frames, idx], -1, 0)

        return points, normals
    rest_p = plan.points[:, :3].astype(np.float32)
    rest_n = None if plan.normals is None else plan.normals.astype(np.float32)

    def rest_points(idx, frames):
        return rest_p[idx].T[:, None, :]

    def rest_normals(idx, frames):
        assert rest_n is not None, "out_nrm needs a plan with normals"  # (asked for only with out_nrm)
        return rest_n[idx].T[:, None, :]

    return rest_points, rest_normals


def skin_frames(plan, mats, coef, out_pos, out_nrm, threads=None,
                group: int = kernel.GROUP_FRAMES) -> tuple[bool, int]:
    """Dual-quaternion skinning of ``plan``'s vertices for joint matrices ``mats`` [F, J, 4, 4]
    into ``out_pos`` / ``out_nrm`` [F, V, 3] (``coef``: morph weights [F, K] or None), a
    product per ``group`` frames (see :func:`kernel.skin_frames`).  Returns (all finite?,
    vertex-frames that fell back to linear blend skinning at a reflection)."""
    q, d, s4, sn, reflect = decompose(mats)
    # UsdSkel blends the scale parts only where some joint has one (beyond 1e-6 of the identity);
    # otherwise every point is taken as it is (morphed, here)
    scaled = bool(np.any(np.abs(s4 - np.eye(4)) > 1e-6))
    finite = True
    if scaled or plan.targets:
        finite = kernel.skin_frames(plan, s4 if scaled else np.broadcast_to(np.eye(4), s4.shape),
                                    (sn if scaled else np.broadcast_to(np.eye(3), sn.shape))
                                    if out_nrm is not None else None, coef, out_pos, out_nrm,
                                    threads=threads, group=group)
    points, normals = _inputs(plan, out_pos, out_nrm, scaled or bool(plan.targets))
    group = max(1, int(group))
    spans = [slice(f0, min(len(mats), f0 + group)) for f0 in range(0, len(mats), group)]
    tasks = [(g, span) for span in spans for g in _groups(plan).groups]

    def task(t):
        with np.errstate(over="ignore", invalid="ignore"):
            return _blend_group(t[0], q, d, points, normals, out_pos, out_nrm, t[1])

    threads = kernel.default_threads() if threads is None else threads
    if len(tasks) * plan.vertex_count < 1 << 16:
        threads = 1  # tiny: the pool costs more than it saves
    finite = all(kernel.map_tasks(task, tasks, threads)) and finite  # (map_tasks holds BLAS at one thread)
    fallback = 0
    if reflect.any():
        fallback = _reflections_by_lbs(plan, mats, coef, reflect, out_pos, out_nrm, threads, group)
    return finite, fallback


def _reflections_by_lbs(plan, mats, coef, reflect, out_pos, out_nrm, threads, group) -> int:
    """Where a vertex's joint reflects at a frame, that vertex-frame is linear blend skinned."""
    touched = np.any(reflect[:, plan.joints] & (np.asarray(plan.weights)[None] > 0), axis=2)  # [F, V]
    if not touched.any():
        return 0
    pos = np.empty_like(out_pos)
    nrm = None if out_nrm is None else np.empty_like(out_nrm)
    kernel.skin_frames(plan, mats, None if nrm is None else normal_matrices(mats), coef, pos, nrm,
                       threads=threads, group=group)
    out_pos[touched] = pos[touched]
    if nrm is not None:
        out_nrm[touched] = nrm[touched]
    return int(touched.sum())

"""Skinning decomposition (Le and Deng, "Smooth Skinning Decomposition with Rigid Bones", 2012):
N new rigid bones (a rotation and a translation per frame) and at most four weights per vertex
fitted to a bake's vertex animation, for sources whose own joints cannot replay it (morph
targets, node animation, DQS, more than four influences).

1. Initialisation: the vertices' trajectories (every frame's positions, one row per vertex) are
   clustered by k-means (k-means++ seeding from a fixed seed, Lloyd's iterations by distances as
   one matrix product); each cluster's bone is the rigid transform (Kabsch) taking its rest
   positions to its positions at each frame.
2. Alternation, ``iterations`` times: the weights by the constrained least squares of
   :mod:`.skinfit` (non-negative, summing to one, at most four; the candidates of a vertex are the
   eight bones that alone move it best), then each bone in turn by weighted Procrustes against the
   residual the other bones leave (Le and Deng's closed form: the weighted centroids and one SVD
   per frame, all frames at once); the best iterate (the least squared error) is kept.

Everything is vectorised over vertices and frames; the loops are over iterations and bones.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import skinfit

KMEANS_ITERATIONS = 12
CANDIDATES = 8  # bones a vertex's weights are chosen among: those that alone move it best


@dataclass(frozen=True)
class Decomposition:
    """``transforms`` [F, B, 4, 4] float64 rigid bone matrices (rest to frame), ``candidates``
    [V, C] the bones each vertex's weights were chosen among (best first), ``joints``/``weights``
    [V, 4] the weights, ``sse`` the squared error summed over frames and vertices."""

    transforms: np.ndarray
    candidates: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    sse: float


def _sq_distances(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    """|x_i - c_j|^2 [n, k] by one matrix product."""
    return np.maximum((x * x).sum(1)[:, None] - 2 * x @ c.T + (c * c).sum(1)[None, :], 0.0)


def kmeans(x: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Cluster labels [n] of rows ``x`` [n, d]: k-means++ seeding, then Lloyd's iterations (an
    emptied cluster takes the row farthest from its centre)."""
    rng = np.random.default_rng(seed)
    n = len(x)
    centres = np.empty((k, x.shape[1]))
    centres[0] = x[rng.integers(n)]
    d2 = _sq_distances(x, centres[:1])[:, 0]
    for i in range(1, k):  # over clusters (seeding), each step one pass over the rows
        total = d2.sum()
        pick = rng.choice(n, p=d2 / total) if total > 0 else rng.integers(n)
        centres[i] = x[pick]
        d2 = np.minimum(d2, _sq_distances(x, centres[i:i + 1])[:, 0])
    labels = np.zeros(n, np.intp)
    for _ in range(KMEANS_ITERATIONS):
        dist = _sq_distances(x, centres)
        labels = np.argmin(dist, axis=1)
        counts = np.bincount(labels, minlength=k)
        sums = np.zeros_like(centres)
        np.add.at(sums, labels, x)
        for j in np.flatnonzero(counts == 0):  # (rare) an empty cluster: reseeded, not lost
            far = int(np.argmax(dist[np.arange(n), labels]))
            labels[far] = j
            counts = np.bincount(labels, minlength=k)
            sums = np.zeros_like(centres)
            np.add.at(sums, labels, x)
        centres = sums / np.maximum(counts, 1)[:, None]
    return labels


def procrustes(rest: np.ndarray, w: np.ndarray, q: np.ndarray, normals=None) -> np.ndarray:
    """Rigid matrices [F, 4, 4] minimising ``sum_v |w_v (R rest_v + t) - q_v(f)|^2`` per frame
    (``rest`` [n, 3], ``w`` [n] > 0, ``q`` [F, n, 3]): with ``p* = sum w^2 rest / sum w^2`` and
    ``q* = sum w q / sum w^2``, R is the rotation (Kabsch, no reflection) best taking
    ``w (rest - p*)`` to ``q - w q*``, and ``t = q* - R p*``.  ``normals``: (rest [n, 3], baked
    [F, n, 3], scale) adds ``scale^2 sum_v w_v |R n_v - n_v(f)|^2``, which decides the rotations
    that the positions leave open (a bone over coincident or collinear vertices)."""
    s = float((w * w).sum())
    p_star = (w[:, None] ** 2 * rest).sum(0) / s
    q_star = np.einsum("v,fvi->fi", w, q) / s
    x = w[:, None] * (rest - p_star)
    y = q - w[None, :, None] * q_star[:, None, :]
    h = np.einsum("vi,fvj->fij", x, y)  # sum_v x_v y_v^T
    if normals is not None:
        n_rest, n_baked, scale = normals
        h += scale * scale * np.einsum("v,vi,fvj->fij", w, n_rest, n_baked)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.transpose(0, 2, 1) @ u.transpose(0, 2, 1)))
    d[d == 0] = 1.0
    u[:, :, 2] *= d[:, None]
    r = vt.transpose(0, 2, 1) @ u.transpose(0, 2, 1)
    out = np.zeros((len(q), 4, 4))
    out[:, :3, :3] = r
    out[:, :3, 3] = q_star - r @ p_star
    out[:, 3, 3] = 1.0
    return out


def _normals_of(normals, sel):
    """The ``normals`` argument of :func:`procrustes` for vertices ``sel`` (None without normals)."""
    if normals is None:
        return None
    n_rest, n_baked, scale = normals
    return n_rest[sel], np.asarray(n_baked[:, sel], np.float64), scale


def _initial_bones(positions: np.ndarray, rest: np.ndarray, bones: int, seed: int, normals) -> np.ndarray:
    f, v, _ = positions.shape
    labels = kmeans(np.ascontiguousarray(positions.transpose(1, 0, 2).reshape(v, 3 * f), np.float64), bones, seed)
    mats = np.tile(np.eye(4), (f, bones, 1, 1))
    for b in range(bones):  # over bones: each a Procrustes over all frames
        sel = np.flatnonzero(labels == b)
        if len(sel):
            mats[:, b] = procrustes(rest[sel], np.ones(len(sel)), np.asarray(positions[:, sel], np.float64),
                                    _normals_of(normals, sel))
    return mats


def _candidates(mats: np.ndarray, positions: np.ndarray, rest_h: np.ndarray) -> np.ndarray:
    """[V, C]: the bones that alone move each vertex best (least squared error over the frames,
    ``r^T Q_b r - 2 r . (M_b^T p) + |p|^2`` with ``Q_b = sum_f M_b^T M_b``), a block of vertices at
    a time (the errors are [block, B])."""
    f, b = mats.shape[:2]
    r = mats[:, :, :3, :].transpose(0, 2, 1, 3).reshape(3 * f, 4 * b)
    q = np.einsum("xbk,xbl->bkl", r.reshape(3 * f, b, 4), r.reshape(3 * f, b, 4))
    c = min(CANDIDATES, b)
    out = np.empty((len(rest_h), c), np.intp)
    step = max(1, (1 << 22) // max(1, 3 * f + 4 * b))
    for s in range(0, len(rest_h), step):  # blocks of vertices
        e = min(len(rest_h), s + step)
        p = np.asarray(positions[:, s:e], np.float64).transpose(0, 2, 1).reshape(3 * f, e - s)
        h = rest_h[s:e]
        err = (np.einsum("vk,bkl,vl->vb", h, q, h) - 2 * np.einsum("bkv,vk->vb", (r.T @ p).reshape(b, 4, -1), h)
               + (p * p).sum(0)[:, None])
        out[s:e] = np.argsort(err, axis=1, kind="stable")[:, :c]
    return out


def _weights(mats, positions, rest, rest_h):
    cand = _candidates(mats, positions, rest_h)
    eqs = skinfit.NormalEquations(rest, cand, np.ones(cand.shape, bool))
    eqs.add(mats, positions)
    joints, weights = eqs.solve()
    return cand, joints, weights


def _fitted(mats, joints, weights, rest_h) -> np.ndarray:
    out = np.zeros((len(mats), len(rest_h), 3))
    for k in range(joints.shape[1]):  # the four influence slots
        out += np.einsum("fvij,vj->fvi", mats[:, joints[:, k], :3, :], rest_h) * weights[None, :, k, None]
    return out


def _update_bones(mats, positions, rest, rest_h, joints, weights, normals) -> np.ndarray:
    """Each bone in turn by weighted Procrustes against what the others leave."""
    mats = mats.copy()
    fit = _fitted(mats, joints, weights, rest_h)
    for b in range(mats.shape[1]):  # over bones (Le and Deng's order: one at a time)
        wb = np.where(joints == b, weights, 0.0).sum(1)
        sel = np.flatnonzero(wb > 0)
        if not len(sel):
            continue
        mine = np.einsum("fij,vj->fvi", mats[:, b, :3, :], rest_h[sel]) * wb[None, sel, None]
        q = np.asarray(positions[:, sel], np.float64) - (fit[:, sel] - mine)
        new = procrustes(rest[sel], wb[sel], q, _normals_of(normals, sel))
        fit[:, sel] += np.einsum("fij,vj->fvi", (new - mats[:, b])[:, :3, :], rest_h[sel]) * wb[None, sel, None]
        mats[:, b] = new
    return mats


NORMAL_SCALE = 0.01  # a normal's error weighs in the bones' rotations as this fraction of the diagonal


def decompose(positions: np.ndarray, rest: np.ndarray, bones: int, iterations: int = 10, seed: int = 0,
              normals=None, rest_normals=None) -> Decomposition:
    """The decomposition of ``positions`` [F, V, 3] (rest pose ``rest`` [V, 3]) into ``bones``
    rigid bones (at most V) and at most four weights per vertex (see the module's text); the
    baked ``normals`` [F, V, 3] and ``rest_normals`` [V, 3], where given, settle the rotations
    the positions leave open."""
    rest = np.asarray(rest, np.float64)
    rest_h = np.concatenate([rest, np.ones((len(rest), 1))], 1)
    bones = max(1, min(int(bones), len(rest)))
    flat = positions.reshape(len(positions), -1)
    diag = float(np.linalg.norm(flat.max(0).reshape(-1, 3).max(0) - flat.min(0).reshape(-1, 3).min(0))) or 1.0
    aid = None if normals is None or rest_normals is None else (np.asarray(rest_normals, np.float64), normals,
                                                                 NORMAL_SCALE * diag)
    mats = _initial_bones(positions, rest, bones, seed, aid)
    best = None
    for _ in range(max(1, iterations)):  # over iterations of the alternation
        cand, joints, weights = _weights(mats, positions, rest, rest_h)
        sse = float(((_fitted(mats, joints, weights, rest_h) - positions) ** 2).sum())
        if best is None or sse < best.sse:
            best = Decomposition(mats, cand, joints, weights, sse)
        mats = _update_bones(mats, positions, rest, rest_h, joints, weights, aid)
    assert best is not None
    return best

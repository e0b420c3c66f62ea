"""Skinned replays: refit a bake on its source's joints as a 4-influence linear blend skin.

The joints keep their transforms at the baked times; only each vertex's influences are solved.
A vertex v at frame f plays back (glTF's skinning equation) as ``sum_i w_i M_{j_i}(f) r_v``, M
the joint matrices the file's own TRS keys and inverse binds make (:func:`playback_matrices`,
float32 as written) and r the rest position.  Its weights minimise the squared error over every
baked frame, ``|sum_i w_i a_i - p|^2`` with ``a_i`` [3F] the candidate joint i's motion of the
vertex and ``p`` [3F] the baked positions, subject to ``w >= 0``, ``sum w = 1`` and at most four
weights non-zero.

The candidates of a vertex are the source's influences on it (at most :data:`MAX_CANDIDATES`,
the largest).  The problem is a small convex QP per support; over a support S with the
non-negativity constraints left out it is an equality-constrained least squares, solved by its
KKT system.  Its optimum over all supports of at most four candidates is the feasible
(non-negative) solution of smallest error among every support's: the optimum of the
constrained problem solves the equality-constrained one on its own support.  So every support
of size 1 to 4 is solved, for a block of vertices at a time in one batched ``numpy.linalg.solve``
(C(8, 4) + C(8, 3) + C(8, 2) + 8 = 162 systems per vertex at most), and the best kept: the
support is chosen by the error, not by the size of the source's weights.  The normal
equations (Gram matrices [V, C, C] of the candidates' motions) are summed a chunk of frames at
a time, so the frames need not be in memory together.

A 4-influence LBS source is reproduced exactly (its own weights are a zero-error solution); an
8-influence one, a DQS bake or morph targets under the skin are fitted in the least-squares sense
and the error that remains is measured (:class:`Measure`) at every baked frame and vertex.
"""
from __future__ import annotations

from itertools import combinations

import numpy as np

MAX_INFLUENCES = 4  # what every engine's linear blend skinning takes
MAX_CANDIDATES = 8  # source influences a vertex's weights are chosen among (the largest)
BLOCK_VERTICES = 2048  # vertices per block of the normal equations (fewer joints per block)
SOLVE_ELEMENTS = 1 << 21  # float64 elements of one block's KKT systems [v, supports, k + 1, k + 1]


# -- joints as TRS ----------------------------------------------------------------------------

def _rotation_quaternions(r: np.ndarray) -> np.ndarray:
    """Unit quaternions [n, 4] (x, y, z, w) of rotation matrices [n, 3, 3] (Shepperd's method:
    each from its largest component, so none loses precision)."""
    tr = np.trace(r, axis1=1, axis2=2)
    cand = np.stack([tr, r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], axis=1)
    pick = np.argmax(cand, axis=1)
    q = np.empty((len(r), 4))
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.sqrt(np.maximum(1.0 + 2.0 * cand[np.arange(len(r)), pick] - tr, 1e-300)) * 2.0  # 4 * |largest|
        rows = {
            0: (r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1], s * s / 4),
            1: (s * s / 4, r[:, 0, 1] + r[:, 1, 0], r[:, 0, 2] + r[:, 2, 0], r[:, 2, 1] - r[:, 1, 2]),
            2: (r[:, 0, 1] + r[:, 1, 0], s * s / 4, r[:, 1, 2] + r[:, 2, 1], r[:, 0, 2] - r[:, 2, 0]),
            3: (r[:, 0, 2] + r[:, 2, 0], r[:, 1, 2] + r[:, 2, 1], s * s / 4, r[:, 1, 0] - r[:, 0, 1]),
        }
        for k, comps in rows.items():
            sel = pick == k
            q[sel] = np.stack([c[sel] for c in comps], axis=1) / s[sel, None]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def trs(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translation [..., 3], rotation [..., 4] unit xyzw, scale [..., 3]) float32 of affine
    matrices [..., 4, 4]: the scale is each column's length (negative along x for a mirroring
    matrix) and the rotation the one nearest the columns so scaled (SVD).  Exact for a matrix
    that is a TRS (no shear); for one that is not, the playback matrices
    (:func:`playback_matrices`) are what the fit measures, so the difference is in its error."""
    shape = matrices.shape[:-2]
    m = np.asarray(matrices, np.float64).reshape(-1, 4, 4)
    a = m[:, :3, :3]
    s = np.linalg.norm(a, axis=1)
    s[:, 0] *= np.where(np.linalg.det(a) < 0, -1.0, 1.0)
    u, _, vt = np.linalg.svd(a / np.where(s == 0, 1.0, s)[:, None, :])
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= np.where(d == 0, 1.0, d)[:, None]
    q = _rotation_quaternions(u @ vt)
    return (m[:, :3, 3].astype(np.float32).reshape(*shape, 3), q.astype(np.float32).reshape(*shape, 4),
            s.astype(np.float32).reshape(*shape, 3))


def continuous(q: np.ndarray) -> np.ndarray:
    """Quaternion keys [F, ..., 4] with each sign chosen nearest the previous key's (the same
    rotations: linear interpolation between keys then turns the short way).  Key f is flipped
    when an odd number of the steps up to it turn more than half a turn: a running product of
    the steps' signs."""
    q = np.array(q)
    if len(q) < 2:
        return q
    step = np.where(np.einsum("f...i,f...i->f...", q[1:], q[:-1]) < 0, -1.0, 1.0)
    q[1:] *= np.cumprod(step, axis=0)[..., None].astype(q.dtype)
    return q


def compose(t: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Matrices [..., 4, 4] float64 of T * R * S (glTF's node transform) from float values."""
    t, q, s = (np.asarray(a, np.float64) for a in (t, q, s))
    x, y, z, w = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    r = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                  2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                  2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1).reshape(*q.shape[:-1], 3, 3)
    out = np.zeros((*q.shape[:-1], 4, 4))
    out[..., :3, :3] = r * s[..., None, :]
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def playback_matrices(t, q, s, inverse_binds) -> np.ndarray:
    """Joint matrices [F, J, 4, 4] float64 a glTF player makes of TRS keys [F, J, *] and inverse
    binds [J, 4, 4], all as the file stores them (float32)."""
    return compose(t, q, s) @ np.asarray(inverse_binds, np.float32).astype(np.float64)


# -- the weight solve -------------------------------------------------------------------------

def candidates(joints: np.ndarray, weights: np.ndarray, limit: int = MAX_CANDIDATES) -> tuple[np.ndarray, np.ndarray]:
    """(joint indices [V, C], valid [V, C]): each vertex's distinct influencing joints (weight
    above 0), the ``limit`` largest at most; C is the most any vertex has (others padded)."""
    joints = np.asarray(joints, np.intp)
    w = np.where(np.asarray(weights) > 0, np.asarray(weights, np.float64), 0.0)
    if joints.shape[1] == 0:
        return np.zeros((len(joints), 1), np.intp), np.ones((len(joints), 1), bool)
    order = np.argsort(joints, axis=1, kind="stable")
    j, w = np.take_along_axis(joints, order, 1), np.take_along_axis(w, order, 1)
    dup = np.zeros_like(j, bool)
    dup[:, 1:] = j[:, 1:] == j[:, :-1]
    group = np.cumsum(~dup, axis=1) - 1  # a joint listed twice: one candidate, its weights summed
    rows = np.arange(len(j))[:, None]
    total = np.zeros_like(w)
    np.add.at(total, (rows, group), w)
    gj = np.zeros_like(j)
    gj[rows, group] = j
    j = gj
    rank = np.argsort(-total, axis=1, kind="stable")
    c = min(limit, int(max(1, (total > 0).sum(axis=1).max(initial=1))))
    rank = rank[:, :c]
    cand = np.take_along_axis(j, rank, 1)
    valid = np.take_along_axis(total, rank, 1) > 0
    valid[:, 0] = True  # a vertex without weight keeps its first joint (as the bake binds it)
    return cand, valid


class NormalEquations:
    """The least-squares problem of every vertex's weights, summed over frames.

    A candidate's motion of vertex v is ``M_j(f) r`` (r: the homogeneous rest position), so the
    Gram matrix of a vertex's candidates is ``r^T Q_jk r`` with ``Q = sum_f M_j^T M_k``, and their
    products with the positions ``r . (sum_f M_j^T p(f))``.  Vertices are taken in blocks, each
    over the joints its candidates name: per chunk of frames and block, two matrix products
    (BLAS) accumulate the block's Q and the products with the positions; the Gram matrices are
    made once, at :meth:`solve`."""

    def __init__(self, rest: np.ndarray, cand: np.ndarray, valid: np.ndarray):
        v, c = cand.shape
        self.rest_h = np.concatenate([np.asarray(rest, np.float64), np.ones((v, 1))], 1)
        self.cand, self.valid = cand, valid
        self.rhs, self.sq = np.zeros((v, c)), np.zeros(v)
        self.blocks = []  # (start, stop, joints used, candidates as indices into them, Q [4U, 4U])
        for s in range(0, v, BLOCK_VERTICES):
            e = min(v, s + BLOCK_VERTICES)
            used, local = np.unique(cand[s:e], return_inverse=True)
            self.blocks.append((s, e, used, local.reshape(e - s, c), np.zeros((4 * len(used), 4 * len(used)))))

    def add(self, mats: np.ndarray, positions: np.ndarray) -> None:
        """Add frames: joint matrices [f, J, 4, 4] and the baked positions [f, V, 3] there."""
        f = len(mats)
        rows = np.asarray(mats[:, :, :3, :], np.float64).transpose(0, 2, 1, 3)  # [f, 3, J, 4]
        for s, e, used, local, q in self.blocks:
            r = rows[:, :, used].reshape(3 * f, 4 * len(used))  # [(f, i), (j, k)]
            q += r.T @ r
            p = np.asarray(positions[:, s:e], np.float64).transpose(0, 2, 1).reshape(3 * f, e - s)  # [(f, i), v]
            mp = (r.T @ p).reshape(len(used), 4, e - s)  # [j, k, v]
            self.rhs[s:e] += np.einsum("vck,vk->vc", mp[local, :, np.arange(e - s)[:, None]], self.rest_h[s:e])
            self.sq[s:e] += np.einsum("iv,iv->v", p, p)

    def gram(self) -> np.ndarray:
        """[V, C, C]: each vertex's Gram matrix of its candidates' motions over the frames added."""
        v, c = self.cand.shape
        out = np.zeros((v, c, c))
        for s, e, used, local, q in self.blocks:
            qv = q.reshape(len(used), 4, len(used), 4)[local[:, :, None], :, local[:, None, :], :]  # [v, C, C, 4, 4]
            h = self.rest_h[s:e]
            out[s:e] = np.einsum("vcdl,vl->vcd", np.einsum("vcdkl,vk->vcdl", qv, h), h)
        return out

    def solve(self, influences: int = MAX_INFLUENCES) -> tuple[np.ndarray, np.ndarray]:
        """(joints [V, influences] intp, weights [V, influences] float64): each vertex's best
        weights over every support of at most ``influences`` of its candidates, largest first."""
        return solve_weights(self.gram(), self.rhs, self.sq, self.cand, self.valid, influences)


def _small_solve(h: np.ndarray, g: np.ndarray) -> np.ndarray:
    """x [..., n] with h x = g for symmetric positive semi-definite h [..., n, n], n <= 3, by
    the adjugate (elementwise over the batch: no per-system call), a small ridge keeping
    singular systems (joints moving a vertex alike) solvable."""
    n = h.shape[-1]
    scale = np.trace(h, axis1=-2, axis2=-1) / n
    h = h + (1e-12 * scale + 1e-200)[..., None, None] * np.eye(n)
    if n == 1:
        return g / h[..., 0]
    if n == 2:
        a, b, d = h[..., 0, 0], h[..., 0, 1], h[..., 1, 1]
        det = a * d - b * b
        return np.stack([d * g[..., 0] - b * g[..., 1], a * g[..., 1] - b * g[..., 0]], -1) / det[..., None]
    adj = np.empty_like(h)
    for i in range(3):  # the cofactors, a 3 x 3 pattern at a time over the whole batch
        for j in range(3):
            r = [x for x in range(3) if x != j]
            c = [x for x in range(3) if x != i]
            adj[..., i, j] = (-1) ** (i + j) * (h[..., r[0], c[0]] * h[..., r[1], c[1]] - h[..., r[0], c[1]] * h[..., r[1], c[0]])
    det = np.einsum("...j,...j->...", h[..., 0, :], adj[..., :, 0])
    return np.einsum("...ij,...j->...i", adj, g) / det[..., None]


def _support_solve(gram, rhs, sq, valid, sup) -> tuple[np.ndarray, np.ndarray]:
    """(weights [v, n, k], squared error [v, n]; inf where infeasible) of each support ``sup``
    [n, k] (slots into the candidates) for a block of vertices.  With the last weight
    ``1 - sum`` of the others, the equality-constrained problem is an unconstrained least
    squares in k - 1 unknowns: ``h x = g``, error ``c - g . x`` at its solution."""
    v, (n, k) = len(gram), sup.shape
    last = sup[:, -1]
    ok = valid[:, sup].all(-1)
    gll = gram[:, last, last]  # [v, n]
    c = sq[:, None] - 2 * rhs[:, last] + gll
    if k == 1:
        return np.ones((v, n, 1)), np.where(ok, np.maximum(c, 0.0), np.inf)
    head = sup[:, :-1]
    gil = gram[:, head, last[:, None]]  # [v, n, k - 1]
    h = gram[:, head[:, :, None], head[:, None, :]] - gil[..., :, None] - gil[..., None, :] + gll[..., None, None]
    g = rhs[:, head] - rhs[:, last][..., None] - gil + gll[..., None]
    with np.errstate(all="ignore"):
        x = _small_solve(h, g)
        err = c - np.einsum("vnk,vnk->vn", g, x)
    w = np.concatenate([x, 1.0 - x.sum(-1, keepdims=True)], -1)
    ok &= (w >= -1e-9).all(-1) & np.isfinite(w).all(-1) & np.isfinite(err)
    w = np.clip(np.where(np.isfinite(w), w, 0.0), 0.0, None)
    w /= np.where(w.sum(-1, keepdims=True) > 0, w.sum(-1, keepdims=True), 1.0)
    return w, np.where(ok, np.maximum(err, 0.0), np.inf)


def solve_weights(gram, rhs, sq, cand, valid, influences: int = MAX_INFLUENCES) -> tuple[np.ndarray, np.ndarray]:
    """The constrained least squares of :class:`NormalEquations` (see the module's text)."""
    v, c = cand.shape
    best = np.full(v, np.inf)
    joints = np.zeros((v, influences), np.intp)
    weights = np.zeros((v, influences))
    for k in range(1, min(influences, c) + 1):
        sup = np.array(list(combinations(range(c), k)), np.intp)
        step = max(1, SOLVE_ELEMENTS // (len(sup) * k * k))
        for s in range(0, v, step):
            e = min(v, s + step)
            w, err = _support_solve(gram[s:e], rhs[s:e], sq[s:e], valid[s:e], sup)
            pick = np.argmin(err, axis=1)
            got = err[np.arange(e - s), pick]
            better = got < best[s:e]
            rows = np.flatnonzero(better)
            best[s + rows] = got[rows]
            joints[s + rows] = 0
            weights[s + rows] = 0.0
            joints[s + rows, :k] = np.take_along_axis(cand[s:e][rows], sup[pick[rows]], 1)
            weights[s + rows, :k] = w[rows, pick[rows]]
    order = np.argsort(-weights, axis=1, kind="stable")
    joints, weights = np.take_along_axis(joints, order, 1), np.take_along_axis(weights, order, 1)
    joints[weights == 0] = 0  # an unused slot holds joint 0 (the glTF-Validator's rule)
    return joints, weights


def stored_weights(weights: np.ndarray) -> np.ndarray:
    """Weights [V, I] as float32 summing to one as closely as float32 allows (the rounding
    left in the largest, the first), as WEIGHTS_0 stores them."""
    w = np.asarray(weights, np.float32)
    w[:, 0] += (1.0 - w.astype(np.float64).sum(axis=1)).astype(np.float32)
    return w


# -- measurement ------------------------------------------------------------------------------

class Measure:
    """The fit's error at every baked frame and vertex of one primitive: the largest and the
    RMS distance (relative to the diagonal of the baked positions' bounding box) and the
    largest angle between its normals and the bake's (degrees).  The fitted skin's frames are
    skinned by the bake's own kernel (float64 products, normals by the inverse transpose)."""

    def __init__(self, rest, rest_normals, joints, weights, threads=None):
        from ..skin import kernel

        self.nrm = None if rest_normals is None else np.asarray(rest_normals, np.float64)
        self.plan = kernel.SkinPlan(joints, np.asarray(weights, np.float64), np.asarray(rest, np.float64), self.nrm,
                                    dtype=np.float64)
        self.threads = threads
        self.max_dist, self.sum_sq, self.count, self.max_angle = 0.0, 0.0, 0, 0.0
        self.lo, self.hi = np.full(3, np.inf), np.full(3, -np.inf)

    def add(self, mats: np.ndarray, positions: np.ndarray, normals: np.ndarray | None) -> None:
        """Measure frames: joint matrices [f, J, 4, 4], the bake's positions and normals there."""
        from ..evaluate.transforms import normal_matrices
        from ..skin import kernel

        f, v = len(mats), self.plan.vertex_count
        smooth = normals is not None and self.nrm is not None
        got = np.empty((f, v, 3), np.float32)
        got_n = np.empty((f, v, 3), np.float32) if smooth else None
        with np.errstate(all="ignore"):
            kernel.skin_frames(self.plan, mats, normal_matrices(mats) if smooth else None, None, got, got_n,
                               threads=self.threads)
        flat = np.asarray(positions, np.float32).reshape(f, -1)  # frames first: fast reductions
        self.lo = np.minimum(self.lo, flat.min(axis=0).reshape(-1, 3).min(axis=0, initial=np.inf))
        self.hi = np.maximum(self.hi, flat.max(axis=0).reshape(-1, 3).max(axis=0, initial=-np.inf))
        d = got.astype(np.float64)
        d -= positions
        d2 = np.einsum("fvi,fvi->fv", d, d)
        self.max_dist = max(self.max_dist, float(np.sqrt(d2.max(initial=0.0))))
        self.sum_sq += float(d2.sum())
        self.count += d2.size
        if got_n is not None and normals is not None:
            ref = np.asarray(normals, np.float64)
            length = np.sqrt(np.einsum("fvi,fvi->fv", ref, ref) * np.einsum("fvi,fvi->fv", got_n, got_n, dtype=np.float64))
            live = length > 0
            if live.any():
                cos = np.einsum("fvi,fvi->fv", got_n, ref)[live] / length[live]
                self.max_angle = max(self.max_angle, float(np.degrees(np.arccos(np.clip(cos.min(), -1.0, 1.0)))))

    @property
    def diagonal(self) -> float:
        d = float(np.linalg.norm(self.hi - self.lo)) if np.all(np.isfinite(self.lo)) else 0.0
        return d if d > 0 else 1.0

    @property
    def max_error(self) -> float:
        return self.max_dist / self.diagonal

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(self.sum_sq / max(1, self.count))) / self.diagonal

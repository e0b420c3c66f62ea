"""The skinning kernel: linear blend skinning of many frames as dense matrix products.

For a block of vertices and the joints they use (``U``, the union over the block), all three
output components of a chunk of frames are one GEMM, [3 * frames, U * 4] @ [U * 4, vertices]:

    out[f, v, r] = sum_{j in U, c} A[r, f, j, c] * X[j, c, v]
    A[r, f, j, c] = row r of joint j's matrix at frame f      (c = x, y, z, 1)
    X[j, c, v]    = weight of joint j at vertex v  *  (x, y, z, 1)_v

so BLAS does the arithmetic and numpy only interleaves the three components into the
``[F, V, 3]`` output.  Normals use the blended inverse-transposes the same way, then are
normalised while the block is still in cache.  Morph targets enter by linearity: a target's
deltas get their own ``X`` (homogeneous 0) and their product is scaled by that frame's weight.

Blocks are independent, so they run on a thread pool with BLAS held to one thread each (two
levels of threads on two cores only fight).
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

BLOCK_VERTICES = 2048  # measured best on 2 cores (python -m gltfbake.bench): fewer, larger GEMMs
BLOCK_FRAMES = 128  # with 2048 vertices: a task's three [128, 2048] products stay in L2


def default_threads() -> int:
    env = os.environ.get("GLTFBAKE_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, min(len(os.sched_getaffinity(0)), 8))
    except AttributeError:  # not on Linux
        return max(1, min(os.cpu_count() or 1, 8))


@dataclass
class Block:
    start: int
    stop: int
    joints: np.ndarray  # [U] joint slots used by the block
    inverse: np.ndarray  # [vb, I] each influence's position in ``joints``
    weights: np.ndarray  # [vb, I]
    x: np.ndarray | None  # rest positions expanded, [U*4, vb], when the plan caches them
    xn: np.ndarray | None  # rest normals expanded, [U*3, vb]
    _dense: np.ndarray | None = None

    def dense_weights(self) -> np.ndarray:
        """[U, vb]: the weight each vertex gives each of the block's joints (a joint named in two
        slots of a vertex adds up)."""
        if self._dense is None:
            vb, u = self.stop - self.start, len(self.joints)
            flat = (np.arange(vb)[:, None] * u + self.inverse).ravel()
            self._dense = np.bincount(flat, weights=self.weights.ravel(), minlength=vb * u).reshape(vb, u).T.copy()
        return self._dense

    def expand(self, vec: np.ndarray, dtype) -> np.ndarray:
        """X[j, c, v] = (weight vertex v gives joint j) * vec[v, c], as [U*C, vb]."""
        w = self.dense_weights().astype(dtype, copy=False)
        return (w[:, None, :] * vec.T.astype(dtype)[None]).reshape(-1, self.stop - self.start)


PLAN_BYTES = 128 << 20  # expanded rest data kept between frame chunks; beyond it, rebuilt per task


class SkinPlan:
    """The per-primitive, frame-independent half of the kernel (built once per bake).

    Each block's expanded rest positions/normals are kept when they fit in ``PLAN_BYTES`` in all
    (vertex orders that scatter a block over many joints make them large) and rebuilt per task
    otherwise.  Morph deltas are expanded per block only when a chunk of frames gives them
    weight, so memory stays that of the rest pose whatever the target count."""

    def __init__(self, joints, weights, points, normals=None, morph_points=None, morph_normals=None,
                 dtype=np.float32, block=BLOCK_VERTICES):
        v = len(points)
        self.vertex_count = v
        self.dtype = np.dtype(dtype)
        self.has_normals = normals is not None
        self.morph_points = morph_points
        self.morph_normals = morph_normals if normals is not None else None
        self.targets = 0 if morph_points is None else len(morph_points)
        self.points = np.concatenate([points, np.ones((v, 1))], 1)
        self.normals = normals
        self.blocks = []
        for s in range(0, v, block):
            e = min(v, s + block)
            jb, wb = joints[s:e], weights[s:e]
            # only joints that carry weight count: padding slots (weight 0) would widen every product
            used = np.unique(jb[wb > 0])
            if used.size == 0:
                used = np.unique(jb[:, :1])
            inv = np.clip(np.searchsorted(used, jb), 0, len(used) - 1)  # a 0-weight slot's target is moot
            self.blocks.append(Block(s, e, used, inv, wb, None, None))
        per_vertex = 4 + (3 if normals is not None else 0)
        size = sum(len(b.joints) * per_vertex * (b.stop - b.start) for b in self.blocks) * self.dtype.itemsize
        self.cached = size <= PLAN_BYTES
        if self.cached:
            for b in self.blocks:
                b.x, b.xn = self.expanded(b)

    def expanded(self, b: Block):
        """(X, Xn) of block ``b``: cached, or built now."""
        if b.x is not None:
            return b.x, b.xn
        x = b.expand(self.points[b.start:b.stop], self.dtype)
        xn = b.expand(self.normals[b.start:b.stop], self.dtype) if self.normals is not None else None
        return x, xn


def skin_frames(plan: SkinPlan, mats: np.ndarray, normal_mats, coef, out_pos, out_nrm, threads=None) -> None:
    """Fill ``out_pos``/``out_nrm`` [F, V, 3] for joint matrices ``mats`` [F, J, 4, 4] (and
    their inverse-transposes [F, J, 3, 3]); ``coef`` [F, K] morph weights or None."""
    f_total = len(mats)
    dt = plan.dtype
    # Products run relative to a per-frame centre (the mean joint translation), added back at
    # the end: an asset far from the origin then loses no float32 digits in the sums.  Exact
    # because every vertex's weights sum to 1 (they are normalised before).
    trans = np.asarray(mats[:, :, :3, 3], np.float64)
    centre = trans.mean(axis=1)  # [F, 3]
    shifted = np.array(mats[:, :, :3, :], np.float64)
    spread = np.abs(trans - centre[:, None]).max(initial=0.0)
    recentre = dt == np.float32 and np.abs(centre).max(initial=0.0) > 4 * spread
    if recentre:  # only where it buys digits: near the origin the extra pass is pure cost
        shifted[..., 3] -= centre[:, None, :]
    rows = np.ascontiguousarray(shifted.transpose(2, 0, 1, 3), dtype=dt)  # [3, F, J, 4]: row r of each matrix
    centre = np.ascontiguousarray(centre.T, dtype=dt)  # [3, F]
    nrows = None
    if out_nrm is not None and plan.has_normals:
        nrows = np.ascontiguousarray(np.asarray(normal_mats).transpose(2, 0, 1, 3), dtype=dt)  # [3, F, J, 3]
    coef = None if coef is None else np.asarray(coef, dtype=dt)

    def run(task):
        b, f0, f1 = task
        fs = slice(f0, f1)
        fc = f1 - f0
        u = b.joints
        bx, bxn = plan.expanded(b)
        # Targets weighted somewhere in this chunk, expanded like the rest pose (homogeneous 0:
        # a delta turns with the joints but is not translated).
        active = [k for k in range(plan.targets) if np.any(coef[fs, k])]
        vb = b.stop - b.start
        dx = [b.expand(np.concatenate([plan.morph_points[k][b.start:b.stop], np.zeros((vb, 1))], 1), dt)
              for k in active]
        # All three rows of every frame in one product: [3 * fc, U * 4] @ [U * 4, vb].
        a = rows[:, fs][:, :, u].reshape(3 * fc, -1)
        acc = a @ bx
        for k, x in zip(active, dx):
            acc += np.tile(coef[fs, k], 3)[:, None] * (a @ x)
        acc = acc.reshape(3, fc, vb)
        if recentre:
            acc += centre[:, fs, None]
        for r in range(3):
            out_pos[fs, b.start:b.stop, r] = acc[r]
        if nrows is not None:
            a = nrows[:, fs][:, :, u].reshape(3 * fc, -1)
            n = a @ bxn
            if plan.morph_normals is not None:
                for k in active:
                    x = b.expand(plan.morph_normals[k][b.start:b.stop], dt)
                    n += np.tile(coef[fs, k], 3)[:, None] * (a @ x)
            n = n.reshape(3, fc, vb)
            n2 = np.einsum("rfv,rfv->fv", n, n)
            np.sqrt(n2, out=n2)
            np.divide(1.0, n2, out=n2, where=n2 > 0)
            n *= n2
            for r in range(3):
                out_nrm[fs, b.start:b.stop, r] = n[r]

    tasks = [(b, f0, min(f_total, f0 + BLOCK_FRAMES)) for f0 in range(0, f_total, BLOCK_FRAMES) for b in plan.blocks]
    threads = default_threads() if threads is None else threads
    if len(tasks) * plan.vertex_count < 1 << 16:
        for t in tasks:  # tiny: threads and BLAS limits cost more than they save
            run(t)
        return
    from threadpoolctl import threadpool_limits

    # One BLAS thread per product, whatever the thread count: the same summation order in every
    # run keeps the output bytes identical from run to run.
    with threadpool_limits(limits=1, user_api="blas"):
        if threads <= 1:
            for t in tasks:
                run(t)
        else:
            with ThreadPoolExecutor(threads) as pool:
                for _ in pool.map(run, tasks):
                    pass

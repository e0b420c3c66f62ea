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

Vectorised over frames and vertices: vertices grouped by reference joint, each group's blend
over a span of frames one matrix product, and each (group, span) a task on the kernel's thread
pool, whose epilogue (the optional C file, else numpy with the same bytes) applies the blend while
it is still in cache.  The scale parts go through the linear-blend kernel itself
(:func:`gltfbake.skin.kernel.skin_frames`) with the matrices S (and P^-1 for normals), into the
output, which the tasks then read and overwrite cell by cell.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernel
from ..evaluate.transforms import matrix3_to_quat, normal_matrices

BLOCK = 2048  # vertices per blending task
TASK_WORK = 1 << 15  # vertex-frames handed to the pool at once, at least (see skin_batch)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products a b, (x, y, z, w) along the last axis."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv), aw * bw - np.sum(av * bv, -1, keepdims=True)], -1)


def decompose(mats: np.ndarray):
    """Per joint matrix [..., 4, 4]: (rotation quaternion [..., 4], dual part [..., 4], scale
    and shear S [..., 4, 4] as an affine matrix without translation, and whether it reflects
    [...])."""
    a = np.asarray(mats[..., :3, :3], np.float64)
    # A matrix that overflowed has no decomposition (LAPACK's SVD fails on it): its joint gets
    # NaN, which the bake's finite check reports where a vertex follows that joint
    broken = ~np.isfinite(a).all(axis=(-1, -2))
    if broken.any():
        a = a.copy()
        a[broken] = np.eye(3)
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
    if broken.any():
        q[broken], dual[broken], s4[broken] = np.nan, np.nan, np.nan
    return q, dual, s4, reflect


def reference_slots(weights: np.ndarray) -> np.ndarray:
    """Each vertex's reference influence (the hemisphere the others are flipped onto): the first
    slot holding its largest weight, as UsdSkel's pivot joint."""
    return np.argmax(weights, axis=1)


@dataclass
class _Group:
    """Vertices ``idx`` (increasing) sharing reference joint ``ref``; ``used`` the joints they
    name, ``weights`` [U, n] float32 (C order), ``column`` where ``used`` starts in
    :class:`_Groups`' concatenated columns, ``start`` where ``idx`` starts in its ``idx``."""
    ref: int
    idx: np.ndarray
    used: np.ndarray
    weights: np.ndarray
    column: int
    start: int


class _Groups:
    """The plan's vertices grouped by reference joint, in runs of at most :data:`BLOCK`: within a
    group every joint's hemisphere flip is the same for all its vertices (it depends only on the
    joint, the reference joint and the frame), so a whole group's blend over a span of frames
    is a sum over its few joints U of [8, frames] signed dual quaternions times [n] weights.
    The groups' joints side by side are ``columns`` (and each one's reference joint ``refs``), so
    that one call signs every group's table at once (:func:`signed_table`); ``rows`` [G, 5]
    int64 (column, U, start, n, first weight), ``weights`` (every group's [U, n], flat) and
    ``idx`` (every group's vertices) are what the C epilogue reads."""

    def __init__(self, joints: np.ndarray, weights: np.ndarray):
        pivot = np.take_along_axis(joints, reference_slots(weights)[:, None], 1)[:, 0]
        order = np.argsort(pivot, kind="stable")
        self.groups: list[_Group] = []
        bounds = np.flatnonzero(np.diff(pivot[order])) + 1
        column = start = 0
        for run in np.split(order, bounds):
            for s in range(0, len(run), BLOCK):
                idx = np.sort(run[s:s + BLOCK])
                used, inverse = np.unique(joints[idx], return_inverse=True)
                dense = np.zeros((len(idx), len(used)))
                np.add.at(dense, (np.repeat(np.arange(len(idx)), joints.shape[1]), inverse.ravel()),
                          weights[idx].ravel())
                self.groups.append(_Group(int(pivot[idx[0]]), np.ascontiguousarray(idx, np.intp), used,
                                          np.ascontiguousarray(dense.T, np.float32), column, start))
                column += len(used)
                start += len(idx)
        gs = self.groups
        self.columns = np.concatenate([g.used for g in gs]) if gs else np.zeros(0, np.intp)
        self.refs = np.concatenate([np.full(len(g.used), g.ref) for g in gs]) if gs else np.zeros(0, np.intp)
        self.idx = np.concatenate([g.idx for g in gs]) if gs else np.zeros(0, np.intp)
        self.weights = np.concatenate([g.weights.ravel() for g in gs]) if gs else np.zeros(0, np.float32)
        first = np.cumsum([0] + [g.weights.size for g in gs[:-1]]) if gs else np.zeros(0, np.int64)
        self.rows = np.array([[g.column, len(g.used), g.start, len(g.idx), w] for g, w in zip(gs, first)],
                             np.int64).reshape(-1, 5)
        self._rest: tuple | None = None

    def rest(self, points: np.ndarray, normals: np.ndarray | None) -> tuple:
        """Every group's rest points (and normals) in ``idx``'s order, [3, Vt] float32, kept."""
        if self._rest is None:  # two threads may race to make it: same values, harmless
            self._rest = (np.ascontiguousarray(points[self.idx].T, np.float32),
                          None if normals is None else np.ascontiguousarray(normals[self.idx].T, np.float32))
        return self._rest


def signed_table(q: np.ndarray, d: np.ndarray, columns: np.ndarray, refs: np.ndarray) -> np.ndarray:
    """[8, F, C] float32: joints ``columns``' dual quaternions (q [F, J, 4], d [F, J, 4]), each
    flipped onto the hemisphere of joint ``refs``' (same length), frame by frame."""
    # The sign test once per distinct (joint, reference) pair, the flip in float32 (negation is
    # exact, so the same values as flipping in float64 and rounding after)
    pairs, which = np.unique(np.asarray(columns, np.int64) * q.shape[1] + refs, return_inverse=True)
    negative = (np.sum(q[:, pairs // q.shape[1]] * q[:, pairs % q.shape[1]], -1) < 0)[:, which.ravel()]  # [F, C]
    table = np.ascontiguousarray(np.concatenate([q, d], -1).transpose(2, 0, 1), np.float32)[:, :, columns]
    np.negative(table, out=table, where=negative[None])
    return table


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


def _blend(a: np.ndarray, w: np.ndarray) -> np.ndarray:
    """[8, fc, U] signed dual quaternions by [U, n] weights, summed over U in order: [8, fc, n]
    float32, rounded as the C epilogue's loop rounds (a multiply and an add per joint)."""
    out = a[:, :, 0, None] * w[0]
    for u in range(1, len(w)):
        out += a[:, :, u, None] * w[u]
    return out


class _Call:
    """One call of :func:`skin_frames`, prepared: the signed table of every group's joints and
    where each group's inputs come from; :meth:`task` blends and applies a range of groups over
    one span of frames."""

    def __init__(self, plan, table, out_pos, out_nrm, skinned_first: bool):
        self.groups = _groups(plan)
        self.table = table  # [8, F, columns]: the groups' signed dual quaternions (signed_table)
        # a plan without normals leaves out_nrm alone, as the linear kernel does
        self.out_pos, self.out_nrm = out_pos, out_nrm if plan.has_normals else None
        self.skinned_first = skinned_first
        self.rest_p, self.rest_n = plan.points[:, :3], plan.normals
        self.native = kernel.native_epilogue(np.float32) and hasattr(kernel.NATIVE, "dqs_groups")

    def task(self, task) -> bool:
        """Blend, normalise and apply groups ``g0:g1``'s dual quaternions over one span of frames
        (at most the ``group`` frames of :func:`skin_frames`), a vertex's blend still in cache
        when it is applied.  After a first linear pass (scale parts, morphs) a group's points are
        the output's own cells, which the task reads before it overwrites them (tasks own
        disjoint vertices and frames, so none reads what another wrote).  False if what it wrote
        may hold a non-finite value.  Under the caller's errstate (see :func:`_run`)."""
        frames, g0, g1 = task
        pos = self.out_pos[frames]
        nrm = None if self.out_nrm is None else self.out_nrm[frames]
        rest_p, rest_n = (None, None) if self.skinned_first else self.groups.rest(self.rest_p, self.rest_n)
        if self.native:  # the same bytes, in one pass
            assert kernel.NATIVE is not None  # (native_epilogue says it is built)
            return kernel.NATIVE.dqs_groups(self.table[:, frames], self.groups.rows[g0:g1], self.groups.weights,
                                            self.groups.idx, rest_p, None if nrm is None else rest_n, pos, nrm)
        finite = True
        for g in self.groups.groups[g0:g1]:
            blend = _blend(self.table[:, frames, g.column:g.column + len(g.used)], g.weights)
            here = slice(g.start, g.start + len(g.idx))
            if self.skinned_first:
                p = np.ascontiguousarray(np.moveaxis(pos[:, g.idx], -1, 0))
                n = None if nrm is None else np.ascontiguousarray(np.moveaxis(nrm[:, g.idx], -1, 0))
            else:
                assert rest_p is not None
                p, n = rest_p[:, None, here], (None if nrm is None or rest_n is None else rest_n[:, None, here])
            new_p, new_n = _apply(blend, p, n)
            pos[:, g.idx] = np.moveaxis(new_p, 0, -1)
            finite = finite and bool(np.isfinite(new_p).all())
            if nrm is not None and new_n is not None:
                nrm[:, g.idx] = np.moveaxis(new_n, 0, -1)
                finite = finite and bool(np.isfinite(new_n).all())
        return finite


@dataclass
class Decomposed:
    """One set of joint matrices [F, J, 4, 4] split as :func:`decompose` splits them, made once
    and shared by every primitive those matrices move: ``scaled`` whether some joint has a
    scale part (beyond 1e-6 of the identity), ``mats`` the matrices themselves."""
    mats: np.ndarray
    q: np.ndarray
    d: np.ndarray
    s4: np.ndarray
    reflect: np.ndarray
    scaled: bool

    @classmethod
    def of(cls, mats: np.ndarray) -> Decomposed:
        q, d, s4, reflect = decompose(mats)
        # UsdSkel blends the scale parts only where some joint has one; otherwise every point is
        # taken as it is (morphed, here)
        return cls(mats, q, d, s4, reflect, bool(np.any(np.abs(s4 - np.eye(4)) > 1e-6)))

    def linear_table(self, normals: bool, dtype, group: int) -> kernel.JointTable:
        """The kernel's table for the linear first pass: the scale parts (and their normal
        matrices), or the identity where there are none (morph targets alone)."""
        if not self.scaled:
            eye4 = np.broadcast_to(np.eye(4), self.s4.shape)
            return kernel.JointTable(eye4, np.broadcast_to(np.eye(3), self.s4.shape[:-2] + (3, 3)) if normals else None,
                                     dtype, group)
        return kernel.JointTable(self.s4, normal_matrices(self.s4) if normals else None, dtype, group)


def skin_frames(plan, mats, coef, out_pos, out_nrm, threads=None,
                group: int = kernel.GROUP_FRAMES) -> tuple[bool, int]:
    """Dual-quaternion skinning of ``plan``'s vertices for joint matrices ``mats`` [F, J, 4, 4]
    into ``out_pos`` / ``out_nrm`` [F, V, 3] (``coef``: morph weights [F, K] or None), a
    product per ``group`` frames (see :func:`kernel.skin_frames`).  Returns (all finite?,
    vertex-frames that fell back to linear blend skinning at a reflection)."""
    return skin_batch([(plan, Decomposed.of(mats), coef, out_pos, out_nrm)], threads, group)[0]


def skin_batch(jobs, threads=None, group: int = kernel.GROUP_FRAMES) -> list:
    """:func:`skin_frames` of several primitives at once: ``jobs`` is [(plan, :class:`Decomposed`,
    coef, out_pos, out_nrm)], primitives moved by the same joint matrices sharing one
    :class:`Decomposed` (their polar decompositions are then made once, not once per primitive).
    Every job's linear first pass goes to the kernel in one batch and every job's blending tasks
    to the pool together, so that many small primitives still fill the threads; each task is that
    of :func:`skin_frames`, so the bytes are the same.  Returns (finite?, fallback vertex-frames)
    per job."""
    group = max(1, int(group))
    first = [i for i, (plan, dec, _, _, _) in enumerate(jobs) if dec.scaled or plan.targets]
    finite = [True] * len(jobs)
    if first:
        tables: dict = {}  # one linear table per decomposition (and whether it carries normals)
        linear_jobs = []
        for i in first:
            plan, dec, coef, out_pos, out_nrm = jobs[i]
            normals = out_nrm is not None and plan.has_normals
            if (id(dec), normals) not in tables:
                tables[id(dec), normals] = dec.linear_table(normals, plan.dtype, group)
            linear_jobs.append((plan, tables[id(dec), normals], coef, out_pos, out_nrm))
        for i, ok in zip(first, kernel.skin_batch(linear_jobs, threads)):
            finite[i] = ok
    calls = [_Call(plan, table, out_pos, out_nrm, dec.scaled or bool(plan.targets))
             for (plan, dec, _, out_pos, out_nrm), table in zip(jobs, _signed_tables(jobs))]
    threads = kernel.default_threads() if threads is None else threads
    spans = [[slice(f0, min(len(dec.mats), f0 + group)) for f0 in range(0, len(dec.mats), group)]
             for _, dec, _, _, _ in jobs]
    work = sum(len(calls[i].groups.idx) * (s.stop - s.start) for i, sp in enumerate(spans) for s in sp)
    if work < 1 << 16:
        threads = 1  # tiny: the pool costs more than it saves
    # A task is a range of one primitive's groups over one span, about TASK_WORK vertex-frames
    # (a small primitive's group is a few dozen vertices, shorter than the pool's hand-over)
    target = max(TASK_WORK, work // (8 * max(1, threads)))
    tasks = []
    for i, sp in enumerate(spans):
        sizes = [len(g.idx) for g in calls[i].groups.groups]
        for span in sp:
            tasks += [(i, span, g0, g1) for g0, g1 in _runs([n * (span.stop - span.start) for n in sizes], target)]
    done = kernel.map_tasks(lambda t: _run(calls[t[0]], t[1:]), tasks, threads)  # (BLAS at one thread)
    for (i, *_), ok in zip(tasks, done):
        finite[i] = finite[i] and ok
    out = []
    for i, (plan, dec, coef, out_pos, out_nrm) in enumerate(jobs):
        fallback, ok = 0, True
        if dec.reflect.any():
            fallback, ok = _reflections_by_lbs(plan, dec.mats, coef, dec.reflect, out_pos, out_nrm, threads, group)
        out.append((finite[i] and ok, fallback))
    return out


def _run(call: _Call, task: tuple) -> bool:
    with np.errstate(over="ignore", invalid="ignore"):  # worker threads do not inherit errstate
        return call.task(task)


def _runs(sizes: list, work: int) -> list:
    """[(start, stop)]: consecutive tasks of ``sizes`` cut into runs of about ``work`` each."""
    runs, start, acc = [], 0, 0
    for k, size in enumerate(sizes):
        acc += size
        if acc >= work:
            runs.append((start, k + 1))
            start, acc = k + 1, 0
    if start < len(sizes):
        runs.append((start, len(sizes)))
    return runs


def _signed_tables(jobs) -> list:
    """Each job's :meth:`_Groups.table`, made for all the jobs of one decomposition at once (one
    gather and one sign test instead of one per primitive) and handed out as views."""
    by_dec: dict = {}
    for i, (_, dec, _, _, _) in enumerate(jobs):
        by_dec.setdefault(id(dec), (dec, []))[1].append(i)
    tables: list = [None] * len(jobs)
    for dec, members in by_dec.values():
        groups = [_groups(jobs[i][0]) for i in members]
        whole = signed_table(dec.q, dec.d, np.concatenate([g.columns for g in groups]),
                             np.concatenate([g.refs for g in groups]))
        start = 0
        for i, g in zip(members, groups):
            tables[i] = whole[:, :, start:start + len(g.columns)]
            start += len(g.columns)
    return tables


def _reflections_by_lbs(plan, mats, coef, reflect, out_pos, out_nrm, threads, group) -> tuple[int, bool]:
    """Where a vertex's joint reflects at a frame, that vertex-frame is linear blend skinned.
    Returns (vertex-frames so skinned, whether what they got is all finite)."""
    touched = np.any(reflect[:, plan.joints] & (np.asarray(plan.weights)[None] > 0), axis=2)  # [F, V]
    if not touched.any():
        return 0, True
    pos = np.empty_like(out_pos)
    nrm = None if out_nrm is None or not plan.has_normals else np.empty_like(out_nrm)
    kernel.skin_frames(plan, mats, None if nrm is None else normal_matrices(mats), coef, pos, nrm,
                       threads=threads, group=group)
    out_pos[touched] = pos[touched]
    finite = bool(np.isfinite(out_pos[touched]).all())
    if nrm is not None:
        out_nrm[touched] = nrm[touched]
        finite = finite and bool(np.isfinite(out_nrm[touched]).all())
    return int(touched.sum()), finite

"""Compact morph-target replays (``--tolerance D`` on glb / gltf output): the smallest replay that
stays within D of the full bake at every baked time and vertex, D a fraction of each primitive's
bounding-box diagonal (the measure ``gltfbake compare`` uses).  The bake knows every vertex at
every frame, so the error is measured on the deformed vertices themselves.

The budget D is split three ways, and the errors add at most (triangle inequality):

1. frame reduction: only the frames that linear interpolation between kept neighbours
   cannot reproduce are kept, measured on all primitives together; the animation's keys are the
   kept times (a frame share of 0 or 0.3 of D is tried);
2. bases (``--basis auto``, ``global`` or K): a truncated SVD of the kept frames' deltas
   from the first (the right singular vectors from the small float64 Gram matrix), the
   smallest K meeting the budget at every vertex of every kept frame (all clips share it); the
   weights animation holds each kept frame's K coefficients.  ``auto`` gives each region of a
   primitive its own basis where that makes the file smaller (:mod:`.regions`: a skinned part
   moves in far fewer ways than the whole mesh), stored as sparse targets over the region's
   vertices; ``global`` and K use one basis per primitive (the fewest targets).  With normals
   the SVD is of positions and normals together (normals scaled so that NORMAL_FIT is their
   budget): one set of weights serves both, as glTF's targets share them.  Linear
   interpolation of the coefficients is linear interpolation of the positions, so the bound
   holds between keys as at them.  K is searched with a watch list: the vertex-frames that were
   worst in the passes so far give, in a few small products, a lower bound of any K's error, so
   a search costs a few passes over the data (each a block GEMM fused with the error measure).
   The plan takes the bound after a pass that misses as K unmeasured (the build measures every
   frame anyway) and searches again to measured Ks only if that build misses D.
   ``--basis frames`` keeps one target per kept frame instead (two active at a time: viewers
   that blend only 8 targets still play it);
3. rounding (the rest of D): each target scaled to [-1, 1] (its scale moves into the weights)
   and stored as SHORT normalized, or BYTE normalized for the targets that move vertices least
   while the sum of their rounding bounds fits, under KHR_mesh_quantization (used and
   required); float32 where even 16 bits do not fit.

The basis share is 0.9 of D less the frame share, then 0.75 if no build of the first is within
D; candidates' sizes are estimated and the smallest is built first; the first whose measured
error is within D is written.  Every candidate is measured, not assumed: every baked frame
reconstructed from what the file would store (float32 weights interpolated at the baked times,
dequantised targets).  Normal targets are 8- or 16-bit where they fit, float32 otherwise; their
largest angular error over every baked frame is reported.

Work: the bake is skinned straight into the regions' vertex order (``Bake.reordered``); every
pass over a region is a set of tiles (all or 256 of its frames x 512 vertices) that make their
deltas from the bake, multiply and measure in cache, run as tasks on the kernel's thread pool
with BLAS held to one thread (so the bytes do not depend on the thread count).  Memory: the
whole bake, one region's kept residual (two reused scratch buffers), and the bases.
"""
from __future__ import annotations

import threading

import numpy as np

from ..builder import sparse_index_type
from ..errors import UsageError
from ..kernel import map_tasks, one_blas_thread
from . import regions


def _runner(threads):
    """``run(fn, items)`` = ``[fn(i) for i in items]`` on the kernel's pool of ``threads``
    (None: its default).  The plan runs with BLAS held to one thread, so every product's bytes
    are those of one thread whatever the count: the tasks, not BLAS, use the cores."""
    def run(fn, items):
        return map_tasks(fn, list(items), threads)
    return run

class _Scratch:
    """Buffers kept for a whole plan and handed out again by name: a page touched for the first
    time costs the kernel's zeroing (and, in a VM, the host's), and every region's residuals,
    singular vectors and dequantised targets would otherwise be new memory.  Each thread has
    its own (regions are built on several at once)."""

    def __init__(self):
        self.buffers: dict = {}

    def take(self, name: str, shape: tuple, dtype=np.float32) -> np.ndarray:
        """An uninitialised array of ``shape`` in this thread's buffer ``name`` (valid until
        this thread takes it again)."""
        size = int(np.prod(shape)) * np.dtype(dtype).itemsize
        key = (name, threading.get_ident())
        buf = self.buffers.get(key)
        if buf is None or buf.size < size:
            buf = self.buffers[key] = np.empty(size, np.uint8)
        return buf[:size].view(dtype).reshape(shape)


def _peak(a: np.ndarray, axis: int) -> np.ndarray:
    """Largest |value| along ``axis`` (0 for none), without an |a| temporary as large as ``a``."""
    return np.maximum(a.max(axis=axis, initial=0.0), -a.min(axis=axis, initial=0.0))


def _gather(bakes, normals: bool, arrange=None):
    """({key: (positions [F_total, V, 3] float32, normals or None)} over every clip, the clip
    spans [(start, stop)] in that frame axis, {key: what ``arrange`` returned}).
    ``arrange(points [V, 3])``, called with each primitive's first frame, may return (vertex
    order, anything): the frames are then in that order (the bake skins them so)."""
    first = bakes[0][1]
    total = sum(len(bk.times) for _, bk in bakes)
    out, arranged = {}, {}
    if arrange is not None:
        for key, (p, _) in first.frames(0, 1).items():
            got = arrange(p[0])
            if got is not None:
                arranged[key] = got
    for pr in first.prims:
        v = pr.geom.vertex_count
        keep_n = normals and first.normals and not pr.flat
        out[pr.key] = (np.empty((total, v, 3), np.float32), np.empty((total, v, 3), np.float32) if keep_n else None)
    spans, offset = [], 0
    for _, bake in bakes:
        bake = bake.reordered({key: got[0] for key, got in arranged.items()})
        step = bake.chunk_frames()
        scratch = None  # what the bake computes and is not kept (a flat primitive's face normals)
        for s, e in bake.spans(step):
            into = {}
            for pr in bake.prims:
                pos, nrm = out[pr.key]
                if nrm is None and bake.normals:
                    scratch = scratch or bake.buffers(step)
                    nrm = scratch[pr.key][1]
                else:
                    nrm = None if nrm is None else nrm[offset + s:offset + e]
                into[pr.key] = (pos[offset + s:offset + e], nrm)
            bake.frames(s, e, into=into, chunk=step)
        spans.append((offset, offset + len(bake.times)))
        offset += len(bake.times)
    return out, spans, arranged


def _diagonals(data) -> dict:
    out = {}
    for key, (pos, _) in data.items():
        flat = pos.reshape(len(pos), -1)  # frames first: numpy reduces a narrow last axis slowly
        hi = flat.max(axis=0).reshape(-1, 3).max(axis=0).astype(np.float64)
        lo = flat.min(axis=0).reshape(-1, 3).min(axis=0).astype(np.float64)
        d = float(np.linalg.norm(hi - lo))
        out[key] = d if d > 0 else 1.0
    return out


SAMPLE = 1024  # vertices per primitive that test a frame span before all of them do


def _interp_error(data, diag, times, a: int, b: int, budget: float = np.inf) -> float:
    """Largest error (relative to each primitive's diagonal) of linear interpolation between
    frames a and b, over the frames between them; a value over ``budget`` as soon as a sample
    of the vertices shows one."""
    if b - a < 2:
        return 0.0
    u = ((times[a + 1:b] - times[a]) / (times[b] - times[a]))[:, None, None]
    worst = 0.0
    for key, (pos, _) in data.items():
        step = max(1, pos.shape[1] // SAMPLE)
        for sel in ((slice(None, None, step), slice(None)) if step > 1 else (slice(None),)):
            pa, pb = pos[a, sel].astype(np.float64), pos[b, sel].astype(np.float64)
            err = float(np.linalg.norm((1 - u) * pa + u * pb - pos[a + 1:b, sel], axis=-1).max()) / diag[key]
            worst = max(worst, err)
            if worst > budget:
                return worst
    return worst


def keep_frames(data, diag, times, spans, budget: float) -> list:
    """Indices (into the gathered frame axis) of the frames kept: each clip's first and last, and
    every frame that interpolation between kept neighbours cannot reproduce within ``budget``."""
    kept = []
    for s, e in spans:
        a = s
        kept.append(a)
        while a < e - 1:
            b = a + 1
            while b + 1 < e and _interp_error(data, diag, times, a, b + 1, budget) <= budget:
                b += 1
            kept.append(b)
            a = b
    return kept


WATCH = 256  # worst vertex-frames per block that join the K search's watch list
WATCH_CUT = 0.5  # of the budget: vertex-frames this close at one K are the ones that bound smaller Ks
_ONES = np.ones(3, np.float32)


def _length2(a: np.ndarray) -> np.ndarray:
    """Squared lengths of the 3-vectors in ``a`` (any shape whose size divides by 3), flat:
    one BLAS product (numpy reduces a last axis of 3 slowly)."""
    return np.square(a).reshape(-1, 3) @ _ONES

VT_COLUMNS = 3 << 11  # columns of the singular vectors per task (its tile of the data stays in cache)
ROWS_AHEAD = 1.5
FUSED_FRAMES = 768  # up to this many kept frames a tile of a pass holds them all (see _step)
TILE = (256, 3 << 9)  # frames and columns (512 vertices) per task of a pass: tall (BLAS is fast) and in cache


class _Deltas:
    """The deltas x [n, M] of one region at the kept frames, never stored whole: each pass
    makes the tiles it reads from the bake.  Columns 0:3 n_r are the positions' deltas from
    the first kept frame, 3 n_r:6 n_r (with normals) the normals', times ``scale`` (float32,
    so every tile holds the same values whoever makes it)."""

    def __init__(self, pos, nrm, kept, a: int, b: int, scale: float):
        kept = np.asarray(kept)
        run_ = len(kept) and np.array_equal(kept, np.arange(kept[0], kept[0] + len(kept)))
        self.rows = slice(int(kept[0]), int(kept[0]) + len(kept)) if run_ else kept
        self.nr = nr = b - a
        self.pos = pos[:, a:b].reshape(len(pos), 3 * nr)
        self.base = pos[kept[0], a:b].reshape(-1)
        self.nrm = None if nrm is None else nrm[:, a:b].reshape(len(nrm), 3 * nr)
        self.n0 = None if nrm is None else nrm[kept[0], a:b].reshape(-1)
        self.scale = np.float32(scale)
        self.shape = (len(kept), (3 if nrm is None else 6) * nr)

    def spans(self, width: int) -> list:
        """Column ranges [(c0, c1)] of at most ``width``, none across the positions' end."""
        m, half = self.shape[1], 3 * self.nr
        return [(c, min(c + width, half if c < half else m)) for c in
                list(range(0, half, width)) + list(range(half, m, width))]

    def tile(self, f0: int, f1: int, c0: int, c1: int) -> np.ndarray:
        """x[f0:f1, c0:c1] as a new float32 array (c0:c1 within one of the two halves)."""
        half, f1 = 3 * self.nr, min(f1, self.shape[0])
        rows = (slice(self.rows.start + f0, self.rows.start + f1) if isinstance(self.rows, slice)
                else self.rows[f0:f1])
        if c0 < half:
            return np.subtract(self.pos[rows, c0:c1], self.base[c0:c1])
        assert self.nrm is not None and self.n0 is not None
        t = np.subtract(self.nrm[rows, c0 - half:c1 - half], self.n0[c0 - half:c1 - half])
        t *= self.scale
        return t

    def at(self, frames: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """x[frames[:, None], cols] (any shapes that broadcast), float32."""
        rows = np.arange(self.rows.start, self.rows.stop) if isinstance(self.rows, slice) else self.rows
        f, half = rows[frames], 3 * self.nr
        out = np.subtract(self.pos[f, np.minimum(cols, half - 1)], self.base[np.minimum(cols, half - 1)])
        if self.nrm is not None and self.n0 is not None:
            nc = np.maximum(cols - half, 0)
            t = np.subtract(self.nrm[f, nc], self.n0[nc])
            t *= self.scale
            out = np.where(cols >= half, t, out)
        return out

    def columns(self, c0: int, c1: int) -> np.ndarray:
        return self.tile(0, self.shape[0], c0, c1)

    def gram(self, run=None) -> np.ndarray:
        """x @ x.T [n, n], summed in float64 (the tail eigenvalues decide K), a tile of columns
        per task of ``run`` (the partial sums are added in one order)."""
        def part(span) -> np.ndarray:
            t = self.columns(*span).astype(np.float64)
            return t @ t.T

        g = np.zeros((self.shape[0], self.shape[0]))
        for p in (run or _runner(1))(part, self.spans(TILE[1])):
            g += p
        return g


class _Residuals:
    """The SVD of deltas ``x`` [n, M] (:class:`_Deltas`; n frames, M = 3V or 6V) and the search for the
    smallest K whose residual ``x - c[:, :K] @ vt[:K]`` is within a distance at every vertex of
    every row.  The residual of the largest K known to fail is kept, so each step of the search
    is one pass over the data (a block GEMM fused with the error measure), whatever K is."""

    def __init__(self, x: _Deltas, gram: np.ndarray | None = None, run=None, scratch: _Scratch | None = None):
        self.x = x
        self.run = run = run or _runner(1)
        self.scratch = scratch or _Scratch()
        n, m = x.shape
        if gram is None:
            gram = x.gram(run)
        evals, evecs = np.linalg.eigh(gram)
        order = np.argsort(evals)[::-1]
        sv = np.sqrt(np.maximum(evals[order], 0.0))
        self.rank = int(np.sum(sv > sv.max(initial=0.0) * 1e-7)) if n else 0
        self.sv = sv[:self.rank]
        self.u = u = evecs[:, order[:self.rank]]
        self.c = u * self.sv  # [n, rank] float64
        # the right singular vectors, as float32 [<= rank, M]: the first few a pass needs,
        # made on its first need (see rows); the coefficients u * sv are x @ vt.T
        self.vt = np.zeros((0, m), np.float32)
        self._vt: np.ndarray | None = None
        self.base = 0  # the largest K known to miss, and its residual (None: x itself)
        self.r_base: np.ndarray | None = None
        self.r_slot = 1  # its scratch buffer's number
        self.ok: dict = {}  # K -> its largest vertex distance, for every K evaluated
        self.watched = np.zeros(0, np.int64)
        self.found: dict = {}  # (budget, verify) -> its smallest K
        self.verified = True  # every K this search returned was measured
        self.w_x: np.ndarray | None = None
        self.w_c: np.ndarray | None = None
        self.w_vt: np.ndarray | None = None

    def _vectors(self, rows: slice, x: np.ndarray) -> np.ndarray:
        """Rows ``rows`` of the right singular vectors at the columns ``x`` [n, c] of the data."""
        return (self.u[:, rows].T.astype(np.float32) @ x) * (1.0 / self.sv[rows, None]).astype(np.float32)

    def rows(self, k: int) -> None:
        """Make ``vt`` hold at least its first ``k`` rows (of ``rank``): only as many as the
        search evaluates are ever made, as they cost a product over all the data."""
        have, k = self._room(k)
        if k > have:
            def columns(s: tuple) -> None:
                self._make(have, k, s, self.x.columns(*s))

            self.run(columns, self.x.spans(VT_COLUMNS))
            self.vt = self._all[:k]

    def _room(self, k: int) -> tuple:
        """(rows held, rows wanted): room for every row is made once (its pages are only
        touched as rows are made)."""
        if self._vt is None:
            self._vt = np.empty((self.rank, self.x.shape[1]), np.float32)  # (the caller keeps its rows)
        return len(self.vt), min(k, self.rank)

    @property
    def _all(self) -> np.ndarray:
        assert self._vt is not None
        return self._vt

    def _make(self, have: int, k: int, span: tuple, x: np.ndarray) -> None:
        """Rows have:k of the singular vectors at the columns ``span`` (``x``: the data there)."""
        self._all[have:k, span[0]:span[1]] = self._vectors(slice(have, k), x)

    def _step(self, k0: int, r0, k1: int, out: np.ndarray | None, budget: float) -> float:
        """The residual at K = k1 from the one at k0 (``r0``; None: ``x``), into ``out`` (None:
        not kept); its largest vertex distance.  Its vertex-frames over WATCH_CUT x ``budget``
        with the largest residuals join the watch list.  A task is a block of frames and of
        columns, small enough that its product, residual and distances stay in cache."""
        n, m = self.x.shape
        # Few frames (a tile of columns holds them all): the singular vectors the pass needs are
        # made in its own tasks from the tile it reads anyway, one read of the data for both.
        fused = n <= FUSED_FRAMES
        rows = n if fused else TILE[0]
        # (the first pass makes ROWS_AHEAD x as many: the search ends a little above it, and
        # rows made now cost no second read of the data)
        have, want = self._room(k1 if len(self.vt) else int(ROWS_AHEAD * k1)) if fused else (len(self.vt), len(self.vt))
        want = max(want, min(k1, self.rank))
        if not fused:
            self.rows(k1)
        c = self.c[:, k0:k1].astype(np.float32)
        v = m // 3
        cut = min(WATCH_CUT * budget, 1e150) ** 2  # (a budget of 1e300 squared overflows)

        def block(task):
            f0, (s, e) = task
            f1 = min(n, f0 + rows)
            x = self.x.tile(f0, f1, s, e) if r0 is None or want > have else None
            if want > have:
                self._make(have, want, (s, e), x)
            src = x if r0 is None else r0[f0:f1, s:e]
            r = src if k1 == k0 else np.subtract(src, c[f0:f1] @ self._all[k0:k1, s:e],
                                                 out=None if out is None else out[f0:f1, s:e])
            if out is not None and k1 == k0:
                np.copyto(out[f0:f1, s:e], r)
            d2 = _length2(r)
            worst = float(d2.max(initial=0.0))
            if worst <= cut:
                return worst, None, None
            over = np.flatnonzero(d2 > cut)
            if len(over) > WATCH:
                over = over[np.argpartition(d2[over], len(over) - WATCH)[-WATCH:]]
            f, j = np.divmod(over, r.shape[1] // 3)
            return worst, d2[over], (f0 + f) * v + s // 3 + j

        got = self.run(block, [(f0, span) for f0 in range(0, n, rows) for span in self.x.spans(TILE[1])])
        if want > have:
            self.vt = self._all[:want]
        tops = [(d, i) for _, d, i in got if d is not None]
        if tops:
            d, i = np.concatenate([t[0] for t in tops]), np.concatenate([t[1] for t in tops])
            self._watch(i[np.argsort(d, kind="stable")[-WATCH:]])
        return float(np.sqrt(max(w for w, _, _ in got)))

    def _watch(self, flat: np.ndarray) -> None:
        """Add vertex-frames (flat indices f * V + v) to the watch list, whose residual at any K
        is a few small products: a lower bound of the whole residual's largest distance."""
        v = self.x.shape[1] // 3
        flat = np.union1d(self.watched, flat)
        self.watched = flat
        f, vi = np.divmod(flat, v)
        cols = (3 * vi[:, None] + np.arange(3)).reshape(-1)
        self.w_x = self.x.at(f[:, None], 3 * vi[:, None] + np.arange(3)).astype(np.float64)  # [N, 3]
        self.w_c = self.c[f]  # [N, rank]
        # every row at the watched columns, made from the data there (a lower bound for any K,
        # whatever rows vt holds yet)
        self.w_vt = self._vectors(slice(None), self.x.at(np.arange(self.x.shape[0])[:, None], cols[None])).reshape(
            self.rank, len(flat), 3).astype(np.float64)

    def _watched_error(self, k: int) -> float:
        assert self.w_x is not None and self.w_c is not None and self.w_vt is not None
        r = self.w_x - np.einsum("nk,knc->nc", self.w_c[:, :k], self.w_vt[:k])
        return float(np.sqrt(np.einsum("nc,nc->n", r, r).max(initial=0.0)))

    def smallest_k(self, budget: float, hint: int | None = None, verify: bool = True) -> int:
        """The smallest K within ``budget`` at every vertex of every row (the error does not grow
        with K), its search starting at ``hint`` if given.  A failure stays one for smaller
        budgets, so calls with decreasing budgets search on from one another; a budget asked
        again is answered from memory.  ``verify=False``: after a pass that misses, the lower
        bound its worst vertex-frames give is the answer, unmeasured (``verified`` says so):
        for a caller that measures what it builds anyway, a pass fewer."""
        if (budget, verify) not in self.found:
            self.found[budget, verify] = self._search(budget, hint, verify)
        return self.found[budget, verify]

    def _search(self, budget: float, hint: int | None, verify: bool = True) -> int:
        n, m = self.x.shape
        if self.rank == 0:
            return 0
        # no K whose RMS residual (from the singular values) is over the budget can meet it
        tail = regions.residual_rms(self.sv ** 2, n * (m // 3))
        k_rms = int(np.argmax(tail <= budget))
        lo = max([k for k, e in self.ok.items() if e > budget] + [k_rms - 1])  # known to fail (-1: none)
        hi = min([k for k, e in self.ok.items() if e <= budget and k > lo], default=None)
        work: np.ndarray | None = None

        def evaluate(k: int, keep: bool) -> bool:
            """``keep``: keep the residual, should it miss (not at the lower bound, which is
            expected to meet the budget: not writing it saves a pass over memory)."""
            nonlocal work
            if work is None and keep:  # (two scratch buffers: the kept residual's and the next)
                work = self.scratch.take("residual " + str(1 - self.r_slot), self.x.shape)
            err = self._step(self.base, self.r_base, k, work if keep else None, budget)
            self.ok[k] = err
            if err > budget and k > self.base and keep:  # the furthest failure: later searches start from it
                self.r_base, work = work, self.r_base
                self.base, self.r_slot = k, 1 - self.r_slot
            return err <= budget

        # Each round: the smallest K the watched vertex-frames allow (a lower bound, as their
        # residual is part of the whole), then one pass over everything at that K; a miss
        # adds that pass's worst vertex-frames to the watch list.  A pass at the lower bound
        # ends the search; one at a larger K (the hint) narrows it.
        k = max(lo + 1, k_rms if hint is None else min(int(hint), self.rank))
        misses = 0
        while hi is None or hi - lo > 1:
            if hi is not None:
                k = min(k, hi - 1)
            bound = self._lower_bound(lo, self.rank if hi is None else hi, budget)
            if hi is not None and bound >= hi:
                break  # nothing below hi can do
            if not verify and hi is None and misses and bound > lo:
                self.verified = False
                return bound
            # at least a quarter of the way up (a weak bound must not creep by ones)
            k = max(k, bound, lo + 1) if hi is None else max(lo + 1, bound, (3 * lo + hi) // 4)
            if evaluate(k, k != bound) or k >= self.rank:
                hi = k
                if k == bound:
                    break
            else:
                # the miss's worst vertex-frames usually make the next bound the answer; a second
                # miss in a row jumps a quarter up (a weak bound must not creep by ones)
                lo, misses = k, misses + 1
                k = lo + 1 if misses < 2 else min(self.rank, (5 * k) // 4)
        return hi

    def _lower_bound(self, lo: int, hi: int, budget: float) -> int:
        """The smallest K in (lo, hi] the watched vertex-frames allow (hi if none is watched)."""
        if not len(self.watched):
            return lo + 1
        a, b = lo, hi
        while b - a > 1:
            mid = (a + b) // 2
            if self._watched_error(mid) <= budget:
                b = mid
            else:
                a = mid
        return b


ENCODINGS = {"int16": (np.int16, 32767.0, 8), "int8": (np.int8, 127.0, 4), "float": (np.float32, None, 12)}


def _choose(targets: np.ndarray, amplitude: np.ndarray, budget: float, mode: int, scale=None):
    """(encoding names [K], scales [K]) of targets [K, V*3] stored within ``budget`` of rounding
    at any vertex, as ``mode`` asks: 0 float32; 1 16-bit; 2, 3, ... 16-bit and, for the targets
    that move vertices least, 8-bit while the sum of their rounding bounds stays within
    budget / 2^(mode - 2) (a target's rounding moves a vertex by at most amplitude x scale x
    sqrt(3) x 0.5 / Q, ``amplitude`` its largest |coefficient|).  ``scale``: each target's
    scale, at least its largest |value| (default: that)."""
    k = len(targets)
    if scale is None:
        scale = _peak(targets, 1) if k else np.zeros(0)
    scale = np.where(scale > 0, scale, 1.0)
    names = ["float" if mode == 0 else "int16"] * k
    if mode >= 2 and k:
        cost = amplitude * scale * np.sqrt(3) * 0.5 / 127.0
        allowed, spent = budget / 2 ** (mode - 2), 0.0
        for i in np.argsort(cost):
            if spent + cost[i] > allowed:
                break
            names[i], spent = "int8", spent + cost[i]
    return names, np.where(np.array([n == "float" for n in names], bool), 1.0, scale) if k else scale


def _store(targets: np.ndarray, names: list, scale: np.ndarray, scratch: _Scratch):
    """(stored arrays [K], dequantised [K, V*3] float32: what a unit of weight moves, in
    ``scratch``)."""
    stored, deq = [], scratch.take("dequantised", targets.shape)
    for i, name in enumerate(names):
        dtype, q, _ = ENCODINGS[name]
        if q is None:
            stored.append(targets[i].astype(np.float32))
            deq[i] = stored[-1]
        else:
            t = np.round(targets[i] / scale[i] * q).astype(dtype)
            stored.append(t)
            deq[i] = np.maximum(t.astype(np.float32) / np.float32(q), -1.0)
    return stored, deq


def _weights_at(key_times, weights, times):
    """Weights [F, K] at ``times``: linear between the float32 keys, as a viewer plays them."""
    kt = np.asarray(key_times, np.float32).astype(np.float64)
    w = np.asarray(weights, np.float32).astype(np.float64)
    return np.stack([np.interp(times, kt, w[:, k]) for k in range(w.shape[1])], 1) if w.shape[1] else \
        np.zeros((len(times), 0))


FRAME_SHARES = (0.0, 0.3)  # shares of D tried for frame reduction
BASIS_SHARES = (0.9, 0.75)  # frames + basis shares; the rest of D is left for the rounding
# (rounding mode, shared scales) tried in turn, see _choose and _shared_scales
QUANTISE_MODES = ((2, True), (2, False), (4, False), (1, False), (0, False))
NORMAL_FIT = 0.05  # a basis fits the kept frames' normals within this distance (about 3 degrees) too
NORMAL_ROUND = 0.03  # rounding of the normal targets kept, at most (a unit-vector length)
NORMAL_LIMIT = float(np.degrees(np.arcsin(NORMAL_FIT + NORMAL_ROUND)))  # what those two allow at kept frames


def plan(bakes, tolerance: float, basis="auto", normals: bool = True, frame_shares=FRAME_SHARES) -> dict:
    """Everything the compact replay stores, per primitive, and its measured errors: of the
    budget splits tried (each frame share with each basis share; the rest of D is left for
    rounding), the smallest by estimate whose measured error is within D."""
    if not (tolerance > 0 and np.isfinite(tolerance)):
        raise UsageError(f"--tolerance must be a positive fraction of the diagonal, not {tolerance}")
    k_fixed = None if basis in ("auto", "global", "frames") else int(basis)
    if k_fixed is not None and k_fixed < 1:
        raise UsageError(f"--basis must be auto, global, frames or a positive number of targets, not {basis}")
    # auto: each primitive's vertices in k-d tree order, so that every region is a range
    arrange = None
    if basis == "auto":
        def arrange(points):
            return regions.tree(points.astype(np.float64)) if len(points) >= 2 * regions.MIN_REGION else None
    data, spans, trees = _gather(bakes, normals, arrange)
    times = np.concatenate([np.asarray(bk.times, np.float64) for _, bk in bakes])
    with one_blas_thread():
        return _plan(data, spans, trees, times, tolerance, basis, k_fixed, frame_shares, _runner(bakes[0][1].threads))


def _plan(data, spans, trees, times, tolerance, basis, k_fixed, frame_shares, run) -> dict:
    diag = _diagonals(data)
    scratch = _Scratch()
    best = None
    # frame shares give kept-frame sets; each set is built with the least frame share that
    # gives it (the rest of D is the basis's and the rounding's) and two basis shares, the
    # larger first (one search per region answers both: a smaller budget needs a larger K)
    groups: dict = {}
    for f1 in sorted(set(frame_shares)):
        groups.setdefault(tuple(keep_frames(data, diag, times, spans, tolerance * f1)), f1)
    # Rounds: each kept set with its larger basis share first (the estimates order the builds
    # within a round); the smaller shares, which leave more of D to the rounding, only if no
    # build of the round is within D.
    with_normals = any(nrm is not None for _, nrm in data.values()) and basis != "frames"

    def all_bases(kept, f2, verify):
        return {key: None if basis == "frames" else
                _bases(pos, nrm, kept, basis, k_fixed, tolerance * f2 * diag[key], diag[key], trees.get(key), run,
                       scratch, verify)
                for key, (pos, nrm) in data.items()}

    for round_ in range(len(BASIS_SHARES)):
        candidates = []  # (estimated bytes, kept, f1, f2, bases)
        for kept_t, f1 in groups.items():
            kept = list(kept_t)
            shares = sorted({share - f1 for share in BASIS_SHARES if share - f1 > 0}, reverse=True)
            if basis == "frames" or k_fixed is not None:
                shares = shares[:1]  # the basis share changes nothing then
            if round_ >= len(shares):
                continue
            f2 = shares[round_]
            bases = all_bases(kept, f2, verify=False)
            candidates.append((_estimate(data, diag, kept, tolerance * (1 - f1 - f2), bases), kept, f1, f2, bases))
        # build the smallest first; the first within D is kept (a fixed K: the most accurate)
        for _, kept, f1, f2, bases in sorted(candidates, key=lambda c: c[0]):
            modes = [m for m in QUANTISE_MODES if with_normals or not m[1]]  # shared scales are for normal targets
            unmeasured = not all(b is None or b["verified"] for b in bases.values())
            for mode in modes:  # 8 and 16 bits, fewer 8-bit targets, 16 bits only, float32
                result = _build(data, diag, times, spans, kept, tolerance * (1 - f1 - f2), mode, bases, run, scratch)
                if unmeasured and (result["max_error"] > tolerance or result["max_normal_error"] > NORMAL_LIMIT):
                    # Ks from lower bounds missed D, or the normals' bound a measured search holds:
                    # search on to measured Ks and build again
                    bases, unmeasured = all_bases(kept, f2, verify=True), False
                    result = _build(data, diag, times, spans, kept, tolerance * (1 - f1 - f2), mode, bases, run,
                                    scratch)
                if result["max_error"] <= tolerance:
                    break
            if k_fixed is not None:
                if best is None or result["max_error"] < best["max_error"]:
                    best = result
            elif result["max_error"] <= tolerance:
                best = result
                break
        if best is not None and k_fixed is None:
            break
    if best is None:  # cannot happen while a split keeps every frame exactly; say so if it does
        raise UsageError(f"no compact replay within {tolerance:g} of the diagonal was found; raise --tolerance")
    return _file_order(best, run)


def _measure(pos, nrm, base_frame, kept, times, spans, weights, deq, ntargets, diag: float, run=None):
    """(largest position error relative to ``diag``, largest normal error in degrees) of the
    replay as stored, over every baked frame, a block of frames per task (BLAS products):
    float32 weights interpolated at the baked times, dequantised targets.  ``pos``, ``nrm``:
    [F, n, 3] of the vertices measured (one region)."""
    v = pos.shape[1]
    base = pos[base_frame].astype(np.float32).reshape(1, -1)
    flat = deq  # [K, n*3]: what each unit of weight moves (the weights carry the targets' scales)
    n0 = None if nrm is None else nrm[base_frame].astype(np.float32).reshape(1, -1)
    blocks = []
    for s, e in spans:
        ks = [i for i, k in enumerate(kept) if s <= k < e]
        w_all = _weights_at(times[[kept[i] for i in ks]], weights[ks], times[s:e]).astype(np.float32)
        blocks += [(w_all[f0 - s:min(e, f0 + TILE[0]) - s], f0, c0)
                   for f0 in range(s, e, TILE[0]) for c0 in range(0, 3 * v, TILE[1])]

    def block(task):
        w, f0, c0 = task
        f1, c1 = f0 + len(w), min(3 * v, c0 + TILE[1])
        want = pos[f0:f1].reshape(f1 - f0, -1)[:, c0:c1]
        d = (base[:, c0:c1] + w @ flat[:, c0:c1]) - want
        err = float(np.sqrt(_length2(d).max(initial=0.0))) / diag
        if ntargets is None:
            return err, 1.0
        rn = n0[:, c0:c1] + w @ ntargets[:, c0:c1]
        want = nrm[f0:f1].reshape(f1 - f0, -1)[:, c0:c1]
        dot = (rn * want).reshape(-1, 3) @ _ONES
        norms = np.sqrt(_length2(rn) * _length2(want))
        return err, float((dot / np.maximum(norms, 1e-30)).min(initial=1.0))

    got = (run or _runner(1))(block, blocks)
    err = max([e for e, _ in got], default=0.0)
    cos_min = min([c for _, c in got], default=1.0)
    return err, float(np.degrees(np.arccos(np.clip(cos_min, -1.0, 1.0))))


def _frame_normals(nrm, kept, base_frame) -> np.ndarray:
    """The kept frames' normal deltas [n, 3V] float32: the normal targets of ``--basis frames``."""
    return (nrm[kept] - nrm[base_frame]).reshape(len(kept), -1).astype(np.float32)


def _normal_store(fit: np.ndarray, k: int, amp: np.ndarray, scratch: _Scratch):
    """The first len(``fit``) of ``k`` normal targets stored (the rest empty: zero deltas, no
    bytes), each 8- or 16-bit where its values fit [-1, 1] and the rounding stays within
    NORMAL_ROUND, float32 otherwise (``amp``: each target's largest |weight|).
    Returns (stored: [K] arrays or None, as used [K, V*3] float32, encodings [K])."""
    kn = len(fit)
    used = scratch.take("normals", (k, fit.shape[1]))  # as the file will have them: rounded, or zero
    used[kn:] = 0.0
    peak = _peak(fit, 1) if kn else np.zeros(0)
    names = ["empty"] * k
    stored: list = [None] * k
    spent = 0.0
    for i in sorted(range(kn), key=lambda j: amp[j] * peak[j]):
        for enc in ("int8", "int16"):
            dtype, q, _ = ENCODINGS[enc]
            rounding = amp[i] * np.sqrt(3) * 0.5 / q
            if peak[i] <= 1.0 and spent + rounding <= NORMAL_ROUND:
                t = np.round(fit[i] * q).astype(dtype)
                stored[i], used[i], names[i] = t, np.maximum(t.astype(np.float32) / np.float32(q), -1.0), enc
                spent += rounding
                break
        else:
            names[i], stored[i] = "float", fit[i].copy()  # (fit may be a scratch buffer)
            used[i] = fit[i]
    return stored, used, names


GRAM_BYTES = 512e6  # the region tree's Gram matrices (float64 [n, n] each) take at most this
EIGEN_FLOPS = 2e10  # and their eigenvalues about this much work


def _depth(frames: int) -> int:
    """The deepest region tree whose Gram matrices and eigenvalues stay within GRAM_BYTES and
    EIGEN_FLOPS for ``frames`` kept frames (a tree of depth d has 2^(d+1) - 1 regions)."""
    nodes = min(GRAM_BYTES / (8.0 * frames * frames), EIGEN_FLOPS / float(frames) ** 3)
    return max(0, min(regions.MAX_DEPTH, int(np.floor(np.log2(nodes + 1))) - 1))


def _bases(pos, nrm, kept, basis, k_fixed, budget: float, diag: float, tree=None, run=None,
           scratch: _Scratch | None = None, verify: bool = True) -> dict:
    """One primitive's bases at the kept frames: {"order": the vertex order of ``pos`` (None:
    the file's), "regions": [(start, stop, coefficients [n, K] float64, position vectors
    [K, 3 n_r] and normal vectors [K, 3 n_r] or None, float32)]}, a region being vertices
    start:stop of ``pos``, K the smallest within ``budget`` (a distance) at every vertex of
    every kept frame (or ``k_fixed``).  With normals,
    the SVD is of the positions' and the normals' deltas together, the normals scaled so that
    the same search holds them within NORMAL_FIT: one set of weights serves both, as glTF's
    targets share them.  ``tree`` (order, root: ``pos`` is in that order) lets ``auto`` choose
    regions (:mod:`.regions`); without it one basis covers the whole primitive."""
    n, v = len(kept), pos.shape[1]
    # normal deltas in units where NORMAL_FIT is the position budget (past a budget of the
    # whole diagonal, positions and normals alike may be anything; below float32's resolution
    # of the positions no basis meets it anyway)
    scale = min(max(budget, 1e-9 * diag), diag) / NORMAL_FIT
    run = run or _runner(1)

    def deltas(a: int, b: int) -> _Deltas:
        return _Deltas(pos, nrm, kept, a, b, scale)

    parts: list = [(0, v, None, None)]
    if tree is not None and n > 1:
        root = regions.pruned(tree[1], _depth(n))
        if root.children:
            # the leaves are the tasks (a task's own work cannot queue on the pool it runs on)
            regions.grams(root, lambda node: deltas(node.start, node.stop).gram(), run)
            per = (_bytes("int16", False) + (_bytes("int8", False) if nrm is not None else 0),
                   _bytes("int16", True) + (_bytes("int8", True) if nrm is not None else 0))
            chosen = regions.choose(root, budget, n, (*per, sparse_index_type(v).itemsize), run=run)
            parts = [(p.start, p.stop, p.gram, p.k) for p in chosen]
    out, verified = [], True
    for a, b, gram, hint in parts:
        res = _Residuals(deltas(a, b), gram, run, scratch)
        k = min(int(k_fixed), res.rank) if k_fixed is not None else res.smallest_k(budget, hint, verify)
        verified = verified and res.verified
        res.rows(k)
        m = 3 * (b - a)
        vt = res.vt[:k]  # kept as they are (views: copying them would touch as much new memory again)
        if nrm is not None:
            np.divide(vt[:, m:], np.float32(scale), out=vt[:, m:])
        out.append((a, b, res.c[:, :k].copy(), vt[:, :m], None if nrm is None else vt[:, m:]))
        del res, vt  # the next region's search starts with this one's memory free
    return {"order": None if tree is None else tree[0], "regions": out, "verified": verified}


def _targets(pos, nrm, kept, key, bases) -> list:
    """[(start, stop, coefficients [n, K], position targets [K, 3 n_r] float32, normal targets
    [K, 3 n_r] or None)] of one primitive's regions at the kept frames."""
    if bases[key] is None:  # --basis frames: one target per kept frame
        return [(0, pos.shape[1], np.eye(len(kept)), (pos[kept] - pos[kept[0]]).reshape(len(kept), -1),
                 None if nrm is None else _frame_normals(nrm, kept, kept[0]))]
    return bases[key]["regions"]


def _bytes(name: str, sparse: bool) -> int:
    """Bytes per vertex of a VEC3 target: padded to 4 as a vertex attribute, tight as sparse values."""
    dtype, _, dense = ENCODINGS[name]
    return 3 * np.dtype(dtype).itemsize if sparse else dense


def _estimate(data, diag, kept, d3, bases) -> int:
    """The bytes a build would write (normal targets counted as 16-bit): to build the
    smallest candidate first."""
    total = 0
    for key, (pos, nrm) in data.items():
        for a, b, coef, vecs, _ in _targets(pos, nrm, kept, key, bases):
            amplitude = _peak(coef, 0) if len(vecs) else np.zeros(0)
            names, _ = _choose(vecs, amplitude, d3 * diag[key], QUANTISE_MODES[0][0])
            verts = b - a
            sparse = verts < pos.shape[1]
            per = sum(_bytes(n, sparse) for n in names) + (len(names) * _bytes("int16", sparse) if nrm is not None else 0)
            total += verts * per + coef.size * 4 + (verts * sparse_index_type(pos.shape[1]).itemsize if sparse else 0)
    return total + 4 * len(kept)  # and the key times


def _file_order(result: dict, run) -> dict:
    """The built ``result`` with every region's targets [V_r, 3] in the file's vertex order (the
    order of its sparse indices), a target per task: only the build written pays for it."""
    for c in result["prims"].values():
        for p in c["regions"]:
            perm, n_r = p.pop("perm"), p["vertices"]
            flat = (3 * perm[:, None] + np.arange(3)).reshape(-1)  # (a flat take: 7x a take of 3-wide rows)

            def put(t, flat=flat, n_r=n_r):
                return None if t is None else np.take(t.reshape(-1), flat).reshape(n_r, 3)

            p["targets"] = run(put, p["targets"])
            if p["normal_targets"] is not None:
                p["normal_targets"] = run(put, p["normal_targets"])
    return result


def _build(data, diag, times, spans, kept, d3, mode, bases, run=None, scratch: _Scratch | None = None) -> dict:
    """``mode``: (the rounding mode of :func:`_choose`, whether positions and normals share
    each target's scale).  Several regions are built at once, a region per task (one region:
    its measurement's tiles are the tasks)."""
    mode, shared = mode
    scratch = scratch or _Scratch()
    run = run or _runner(1)
    base_frame = kept[0]
    prims, worst, worst_n = {}, 0.0, 0.0
    for key, (pos, nrm) in data.items():
        v = pos.shape[1]
        order = None if bases[key] is None else bases[key]["order"]
        regions_ = _targets(pos, nrm, kept, key, bases)
        inner = run if len(regions_) == 1 else _runner(1)

        def region(task, pos=pos, nrm=nrm, key=key, v=v, order=order, inner=inner):
            a, b, coef, vecs, nfit = task
            pos_r = pos[:, a:b]
            nrm_r = None if nrm is None else nrm[:, a:b]
            n_r = pos_r.shape[1]
            amplitude = _peak(coef, 0) if len(vecs) else np.zeros(0)
            if nfit is not None and not len(vecs):
                nfit = None
            kn = 0 if nfit is None else len(nfit)
            scales = None
            if shared and mode and nfit is not None:
                # a morph target's weight moves its position and its normal deltas: one scale that
                # both fit within lets the normal targets be 8- or 16-bit too (the positions then
                # use less of their bits; their rounding is measured like the rest)
                scales = _peak(vecs, 1)
                scales[:kn] = np.maximum(scales[:kn], _peak(nfit, 1))
            names, scale = _choose(vecs, amplitude, d3 * diag[key], mode, scales)
            stored, deq = _store(vecs, names, scale, scratch)
            w = (coef * scale).astype(np.float32)
            ntargets = nstored = nnames = None
            if nfit is not None:
                fit = np.divide(nfit, scale[:kn, None].astype(np.float32), out=scratch.take("fit", nfit.shape))
                nstored, ntargets, nnames = _normal_store(fit, len(vecs), _peak(w, 0), scratch)
            e, ne = _measure(pos_r, nrm_r, base_frame, kept, times, spans, w, deq,
                             None if nrm_r is None else (ntargets if ntargets is not None
                                                         else np.zeros((0, n_r * 3), np.float32)), diag[key], inner)
            # back to the file's vertex order (sparse indices must increase): see _file_order
            ids = np.arange(a, b) if order is None else order[a:b]
            perm = np.argsort(ids, kind="stable")
            part = {"indices": None if n_r == v else ids[perm], "vertices": n_r, "perm": perm,
                    "targets": stored, "encodings": names,
                    "normal_targets": None if nrm is None else (nstored or []),
                    "normal_encodings": nnames or []}
            return part, w, e, ne

        built = (run if len(regions_) > 1 else _runner(1))(region, regions_)
        parts = [p for p, _, _, _ in built]
        weights = [w for _, w, _, _ in built]
        err = max([e for _, _, e, _ in built], default=0.0)
        nerr = max([ne for _, _, _, ne in built], default=0.0)
        worst, worst_n = max(worst, err), max(worst_n, nerr)
        back = slice(None) if order is None else np.argsort(order)
        prims[key] = {"base": (pos[base_frame][back], None if nrm is None else nrm[base_frame][back]), "vertices": v,
                      "regions": parts, "targets": sum(len(p["targets"]) for p in parts),
                      "weights": np.hstack(weights) if weights else np.zeros((len(kept), 0), np.float32),
                      "error": err, "normal_error": nerr}
    size = 4 * len(kept)
    for c in prims.values():
        size += c["weights"].size * 4
        for p in c["regions"]:
            sparse = p["indices"] is not None
            size += p["vertices"] * (sum(_bytes(n, sparse) for n in p["encodings"])
                                     + sum(_bytes(n, sparse) for n in p["normal_encodings"] if n != "empty")
                                     + (sparse_index_type(c["vertices"]).itemsize if sparse and p["encodings"] else 0))
    return {"prims": prims, "kept": kept, "times": times, "spans": spans, "max_error": worst,
            "max_normal_error": worst_n, "bytes": size}

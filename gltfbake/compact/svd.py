"""The truncated SVD of one region's deltas and the search for its K (compact replays, see
:mod:`.compact`).

The deltas are never stored whole (:class:`Deltas`: each pass makes the tiles it reads from the
bake).  The right singular vectors come from the small float64 Gram matrix, made only as far as
the search evaluates; of a Gram matrix of many frames only the leading eigenvectors are found
(:func:`leading`: a block Krylov subspace, not the whole n^3 eigendecomposition), enough for
the K the region's estimate expects, twice as many again should the search reach them all.
K is searched with a watch list: the vertex-frames that were worst in the passes so far give,
in a few small products, a lower bound of any K's error, so a search costs a pass or two over
the data (each a tiled GEMM fused with the error measure).  The tiles
run as tasks on the kernel's thread pool with BLAS held to one thread (:func:`runner`), so the
bytes do not depend on the thread count.
"""
from __future__ import annotations

import threading

import numpy as np

from ..skin.kernel import map_tasks
from . import regions


def runner(threads):
    """``run(fn, items)`` = ``[fn(i) for i in items]`` on the kernel's pool of ``threads``
    (None: its default).  The plan runs with BLAS held to one thread, so every product's bytes
    are those of one thread whatever the count: the tasks, not BLAS, use the cores."""
    def run(fn, items):
        return map_tasks(fn, list(items), threads)
    return run


class Scratch:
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


WATCH = 256  # worst vertex-frames per block that join the K search's watch list
WATCH_CUT = 0.5  # of the budget: vertex-frames this close at one K are the ones that bound smaller Ks
ONES = np.ones(3, np.float32)


def length2(a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Squared lengths of the 3-vectors in ``a`` (any shape whose size divides by 3), flat:
    one BLAS product (numpy reduces a last axis of 3 slowly).  ``out``: where the squares go
    (a buffer of ``a``'s shape, or ``a`` itself when it is not needed after)."""
    return np.square(a, out=out).reshape(-1, 3) @ ONES

VT_COLUMNS = 3 << 11  # columns of the singular vectors per task (its tile of the data stays in cache)
FUSED_FRAMES = 768  # up to this many kept frames a tile of a pass holds them all (see _step)
TILE = (256, 3 << 9)  # frames and columns (512 vertices) per task of a pass: tall (BLAS is fast) and in cache


class Deltas:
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

    def tile(self, f0: int, f1: int, c0: int, c1: int, out: np.ndarray | None = None) -> np.ndarray:
        """x[f0:f1, c0:c1], float32, in ``out`` if given (c0:c1 within one of the two halves)."""
        half, f1 = 3 * self.nr, min(f1, self.shape[0])
        rows = (slice(self.rows.start + f0, self.rows.start + f1) if isinstance(self.rows, slice)
                else self.rows[f0:f1])
        if c0 < half:
            return np.subtract(self.pos[rows, c0:c1], self.base[c0:c1], out=out)
        assert self.nrm is not None and self.n0 is not None
        t = np.subtract(self.nrm[rows, c0 - half:c1 - half], self.n0[c0 - half:c1 - half], out=out)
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

    def picked(self, cols: np.ndarray) -> np.ndarray:
        """x[:, cols] (every kept frame; ``cols`` [c]), float32: :meth:`at`'s values, gathered
        along the columns of each frame (kept frames that are a run: no index per element)."""
        if not isinstance(self.rows, slice):
            return self.at(np.arange(self.shape[0])[:, None], cols[None])
        half = 3 * self.nr
        pc = np.minimum(cols, half - 1)
        out = np.subtract(self.pos[self.rows][:, pc], self.base[pc])
        if self.nrm is not None and self.n0 is not None:
            nc = np.maximum(cols - half, 0)
            t = np.subtract(self.nrm[self.rows][:, nc], self.n0[nc])
            t *= self.scale
            out = np.where(cols >= half, t, out)
        return out

    def columns(self, c0: int, c1: int, out: np.ndarray | None = None) -> np.ndarray:
        """x[:, c0:c1] (every kept frame), in ``out`` if given."""
        return self.tile(0, self.shape[0], c0, c1, out)

    def gram(self, run=None, out: np.ndarray | None = None, scratch: Scratch | None = None) -> np.ndarray:
        """x @ x.T [n, n], summed in float64, a tile of columns per task of ``run`` (the partial
        sums are added in one order).  The positions' products are float64: the tail
        eigenvalues that decide K can be 1e-7 of the largest, below float32's rounding of
        their sums.  The normals' are float32: scaled, their deltas are at most
        2 / NORMAL_FIT = 40 budgets long whatever the tolerance, so their rounding is far below
        any eigenvalue a budget's residual leaves (and float32 products are twice as fast).
        ``out`` (float64 [n, n]): made there, the tiles one after another in this thread, each
        product in ``scratch``'s buffers (the same sums: no new pages for any of them)."""
        half = 3 * self.nr
        if out is not None:
            return self._gram_into(out, scratch or Scratch())

        def part(span) -> np.ndarray:
            t = self.columns(*span)
            if span[0] >= half:
                return t @ t.T  # (float32, added to the float64 sum as it is)
            t = t.astype(np.float64)
            return t @ t.T

        parts = (run or runner(1))(part, self.spans(TILE[1]))
        if not parts:
            return np.zeros((self.shape[0], self.shape[0]))
        # the parts added in order to the first: the sums from zeros (+ 0.0 makes its -0.0s what
        # they were), without new pages for a float64 copy of every part
        g = parts[0].astype(np.float64, copy=False)
        g += 0.0
        for p in parts[1:]:
            g += p
        return g

    def _gram_into(self, g: np.ndarray, scratch: Scratch) -> np.ndarray:
        """:meth:`gram` into ``g``, the tiles and products in ``scratch``."""
        n, half = self.shape[0], 3 * self.nr
        g[...] = 0.0
        for i, (c0, c1) in enumerate(self.spans(TILE[1])):
            t = self.columns(c0, c1, out=scratch.take("gram x", (n, c1 - c0)))
            if c0 < half:  # (the positions' products in float64)
                t64 = scratch.take("gram x64", t.shape, np.float64)
                np.copyto(t64, t)
                t = t64
            p = g if i == 0 and t.dtype == np.float64 else scratch.take("gram " + t.dtype.name, (n, n), t.dtype)
            np.matmul(t, t.T, out=p)
            if i == 0:  # (as in gram: the first part, + 0.0)
                if p is not g:
                    np.copyto(g, p)
                g += 0.0
            else:
                g += p
        return g


OVERSAMPLE = 32  # dimensions of the search subspace beyond the eigenvectors wanted
BLOCKS = 4  # blocks of the Krylov subspace: gram^1..BLOCKS times a random start of 1/BLOCKS of it
WHOLE = (0.4, 512)  # the whole eigendecomposition past this fraction of n wanted, or up to this n (it is cheap)
SEED = 20261220  # the random start's: the same vectors on every run, thread and machine


def leading(gram: np.ndarray, count: int | None) -> tuple:
    """(eigenvalues [l] largest first, eigenvectors [n, l], whole) of the symmetric positive
    semidefinite ``gram`` [n, n]: its ``count`` leading ones (None: all; ``whole``: whether they
    are all).  The Rayleigh-Ritz eigenpairs in a block Krylov subspace (an orthonormal basis
    of gram^i times a seeded random block, i = 1 .. BLOCKS, each block made orthogonal to the
    ones before twice): products of [n, n] by [n, count + OVERSAMPLE] twice over, instead of
    a whole [n, n] eigendecomposition, which costs n^3 whatever the few vectors a search
    reaches.  Any orthonormal vectors make the residual an orthogonal projection whose size is
    measured, so a less accurate subspace costs at most a few more targets, never the bound."""
    n = len(gram)
    if count is None or count + OVERSAMPLE >= WHOLE[0] * n or n <= WHOLE[1]:
        evals, evecs = np.linalg.eigh(gram)
        return evals[::-1], evecs[:, ::-1], True
    width = -(-(count + OVERSAMPLE) // BLOCKS)
    blocks = [np.linalg.qr(gram @ np.random.default_rng(SEED).standard_normal((n, width)))[0]]
    products = []  # gram @ each block: the next block's start, and the Rayleigh quotient's
    for _ in range(BLOCKS - 1):
        products.append(gram @ blocks[-1])
        basis = np.hstack(blocks)
        w = products[-1] - basis @ (basis.T @ products[-1])
        w -= basis @ (basis.T @ w)
        blocks.append(np.linalg.qr(w)[0])
    products.append(gram @ blocks[-1])
    basis = np.hstack(blocks)
    b = basis.T @ np.hstack(products)
    evals, w = np.linalg.eigh(np.add(b, b.T) * 0.5)
    return evals[::-1][:count], basis @ w[:, ::-1][:, :count], False


class Residuals:
    """The SVD of deltas ``x`` [n, M] (:class:`Deltas`; n frames, M = 3V or 6V) and the search for the
    smallest K whose residual ``x - c[:, :K] @ vt[:K]`` is within a distance at every vertex of
    every row.  The residual of the largest K known to fail is kept, so each step of the search
    is one pass over the data (a block GEMM fused with the error measure), whatever K is."""

    def __init__(self, x: Deltas, gram: np.ndarray | None = None, run=None, scratch: Scratch | None = None,
                 vectors: str | None = None, count: int | None = None):
        """``vectors``: the scratch buffer that holds the singular vectors (None: their own
        memory, for a caller that keeps them); ``count``: how many leading singular vectors
        to find (None: all; see :func:`leading`): ``whole`` says whether they are all, and
        ``rest`` is the squared size of the data beyond them."""
        self.x = x
        self.run = run = run or runner(1)
        self.scratch = scratch or Scratch()
        n, m = x.shape
        if gram is None:
            gram = x.gram(run)
        evals, u, self.whole = leading(gram, count) if n else (np.zeros(0), np.zeros((0, 0)), True)
        sv = np.sqrt(np.maximum(evals, 0.0))
        self.rank = int(np.sum(sv > sv.max(initial=0.0) * 1e-7)) if n else 0
        self.sv = sv[:self.rank]
        self.u = u = np.ascontiguousarray(u[:, :self.rank])
        self.c = u * self.sv  # [n, rank] float64
        # the squares beyond the vectors kept (their RMS bounds every K from below)
        self.rest = 0.0 if self.whole else max(float(np.trace(gram)) - float(np.sum(self.sv ** 2)), 0.0)
        # the right singular vectors, float32 [rank, M]: room for all (pages are touched only as
        # rows are made), the first ``made`` made, as far as a pass needs (see rows); the
        # coefficients u * sv are x @ vt.T
        self._vt = np.empty((self.rank, m), np.float32) if vectors is None else self.scratch.take(vectors, (self.rank, m))
        self.made = 0
        self.base = 0  # the largest K known to miss, and its residual (None: x itself)
        self.r_base: np.ndarray | None = None
        self.r_slot = 1  # its scratch buffer's number
        self.ok: dict = {}  # K -> its largest vertex distance, for every K evaluated
        self.watched = np.zeros(0, np.int64)
        self.verified = True  # every K this search returned was measured
        self.w_x: np.ndarray | None = None
        self.w_c: np.ndarray | None = None
        self.w_vt: np.ndarray | None = None

    def _left(self, rows: slice) -> np.ndarray:
        """(u / sv)[:, rows].T, float32: what makes rows ``rows`` of the right singular vectors
        from the data (vt = (u / sv).T @ x)."""
        return (self.u[:, rows] / self.sv[rows]).T.astype(np.float32)

    def _vectors(self, rows: slice, x: np.ndarray) -> np.ndarray:
        """Rows ``rows`` of the right singular vectors at the columns ``x`` [n, c] of the data."""
        return self._left(rows) @ x

    @property
    def vt(self) -> np.ndarray:
        """The right singular vectors made so far [made, M] (a view: the caller keeps its rows)."""
        return self._vt[:self.made]

    def rows(self, k: int) -> None:
        """Make at least the first ``k`` rows (of ``rank``): only as many as the search
        evaluates are ever made, as they cost a product over all the data."""
        have, k = self.made, min(k, self.rank)
        if k > have:
            left = self._left(slice(have, k))

            def columns(s: tuple) -> None:
                x = self.x.columns(s[0], s[1], out=self.scratch.take("x", (self.x.shape[0], s[1] - s[0])))
                self._make(left, have, k, s, x)

            self.run(columns, self.x.spans(VT_COLUMNS))
            self.made = k

    def _make(self, left: np.ndarray, have: int, k: int, span: tuple, x: np.ndarray) -> None:
        """Rows have:k of the singular vectors at the columns ``span``, straight into their rows
        (``left``: :meth:`_left` of those rows; ``x``: the data at the span)."""
        np.matmul(left, x, out=self._vt[have:k, span[0]:span[1]])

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
        # (only the rows this pass needs: the rows above that the search then wants cost one more
        # read of the data, where rows made ahead and never used cost products and memory)
        if not fused:
            self.rows(k1)
        have = self.made
        want = max(have, min(self.rank, k1)) if fused else have
        c = self.c[:, k0:k1].astype(np.float32)
        left = self._left(slice(have, want)) if want > have else None
        v = m // 3
        cut = min(WATCH_CUT * budget, 1e150) ** 2  # (a budget of 1e300 squared overflows)
        take = self.scratch.take  # (a tile's temporaries in this thread's warm buffers)

        def block(task):
            f0, (s, e) = task
            f1 = min(n, f0 + rows)
            if r0 is None or left is not None:  # (the data's tile: the residual's start, or the vectors' source)
                x = self.x.tile(f0, f1, s, e, out=take("x", (f1 - f0, e - s)))
                if left is not None:
                    self._make(left, have, want, (s, e), x)
                src = x if r0 is None else r0[f0:f1, s:e]
            else:
                src = r0[f0:f1, s:e]
            kept = None if out is None else out[f0:f1, s:e]
            squares = take("squares", (f1 - f0, e - s))
            if k1 == k0:
                r = src
                if kept is not None:
                    np.copyto(kept, r)
            else:
                r = np.subtract(src, np.matmul(c[f0:f1], self._vt[k0:k1, s:e], out=squares),
                                out=squares if kept is None else kept)
            d2 = length2(r, out=squares)
            worst = float(d2.max(initial=0.0))
            if worst <= cut:
                return worst, None, None
            over = np.flatnonzero(d2 > cut)
            if len(over) > WATCH:
                over = over[np.argpartition(d2[over], len(over) - WATCH)[-WATCH:]]
            f, j = np.divmod(over, r.shape[1] // 3)
            return worst, d2[over], (f0 + f) * v + s // 3 + j

        got = self.run(block, [(f0, span) for f0 in range(0, n, rows) for span in self.x.spans(TILE[1])])
        self.made = max(have, want)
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
        self.w_vt = self._vectors(slice(None), self.x.picked(cols)).reshape(
            self.rank, len(flat), 3).astype(np.float64)

    def _watched_error(self, k: int) -> float:
        assert self.w_x is not None and self.w_c is not None and self.w_vt is not None
        r = self.w_x - np.einsum("nk,knc->nc", self.w_c[:, :k], self.w_vt[:k])
        return float(np.sqrt(np.einsum("nc,nc->n", r, r).max(initial=0.0)))

    def smallest_k(self, budget: float, hint: int | None = None, verify: bool = True) -> int:
        """The smallest K within ``budget`` at every vertex of every row (the error does not grow
        with K), its search starting at ``hint`` if given.  A failure stays one for smaller
        budgets, so calls with decreasing budgets search on from one another.
        ``verify=False``: after a pass that misses, the lower bound its worst vertex-frames give
        is the answer, unmeasured (``verified`` says so): for a caller that measures what it
        builds anyway, a pass fewer."""
        n, m = self.x.shape
        self.verified = True
        if self.rank == 0:
            return 0
        k_rms = self._k_rms(budget)
        if k_rms is None:
            return self.rank  # (too few vectors for any K to: the caller finds more, see short)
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
            # (unverified, a miss ends the search: its residual would never be read)
            if evaluate(k, verify and k != bound) or k >= self.rank:
                hi = k
                if k == bound:
                    break
            else:
                # the miss's worst vertex-frames usually make the next bound the answer; a second
                # miss in a row jumps a quarter up (a weak bound must not creep by ones)
                lo, misses = k, misses + 1
                k = lo + 1 if misses < 2 else min(self.rank, (5 * k) // 4)
        return hi

    def _k_rms(self, budget: float) -> int | None:
        """The smallest K whose RMS residual (from the singular values) is within the budget:
        none below can meet it (None: not even all the vectors found)."""
        n, m = self.x.shape
        tail = regions.residual_rms(np.append(self.sv ** 2, self.rest), n * (m // 3))[:self.rank + 1]
        return int(np.argmax(tail <= budget)) if tail[-1] <= budget else None

    def short(self, k: int, budget: float | None = None) -> bool:
        """Whether K = ``k`` may be short of what the data needs, for want of vectors: it is
        all of them, and they are not all there are (and, given ``budget``, it is not measured
        within it)."""
        return not self.whole and k >= self.rank and (budget is None or not self.ok.get(k, np.inf) <= budget)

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

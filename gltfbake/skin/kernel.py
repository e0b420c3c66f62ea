"""The skinning kernel: linear blend skinning of many frames as dense matrix products.

For a block of vertices and the joints they use (``U``, the union over the block), all three
output components of a chunk of frames are one GEMM, [3 * frames, U * 4] @ [U * 4, vertices]:

    out[f, v, r] = sum_{j in U, c} A[r, f, j, c] * X[j, c, v]
    A[r, f, j, c] = row r of joint j's matrix at frame f      (c = x, y, z, 1)
    X[j, c, v]    = weight of joint j at vertex v  *  (x, y, z, 1)_v

so BLAS does the arithmetic and an epilogue interleaves the three components into the
``[F, V, 3]`` output (the optional C file ``_interleave.c`` in one pass, else numpy in strided
copies, with the same bytes).  Normals use the blended inverse-transposes the same way, then
are normalised while the block is still in cache.  Morph targets enter by linearity: a target's
deltas get their own ``X`` (homogeneous 0) and their product is scaled by that frame's weight.

Blocks are independent, so they run on a thread pool with BLAS held to one thread each (two
levels of threads on a few cores only fight).  Where the time goes, and the alternatives tried
and not kept (sorting vertices by joint set, smaller tiles, numba), is in BENCHMARKS.md.
"""
from __future__ import annotations

import contextlib
import functools
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from types import ModuleType

import numpy as np

try:  # the optional C epilogue (setup.py): one pass where numpy needs three to seven
    from . import _interleave
    NATIVE: ModuleType | None = _interleave  # the C epilogue module, or None (tests call it directly)
except ImportError:  # not built (no C compiler at install time): numpy, with the same bytes
    NATIVE = None  # (and _interleave is not defined: it is used only where NATIVE is set)

BLOCK_VERTICES = 1024  # vertices per task: a [3 x 128, 1024] float32 product stays inside a 2 MB L2
BLOCK_FRAMES = 128  # frames a task's product may hold (see BENCHMARKS.md for the sizes compared)
GROUP_FRAMES = 24  # frames per product, by default (see skin_frames; BENCHMARKS.md for the sizes compared)


def native_epilogue(dtype) -> bool:
    """Whether the C epilogue runs: built, float32, and not turned off (GLTFBAKE_KERNEL=numpy)."""
    return (NATIVE is not None and np.dtype(dtype) == np.float32
            and os.environ.get("GLTFBAKE_KERNEL", "").lower() != "numpy")


def native(name: str):
    """Function ``name`` of the C module where it runs (built, with that function, and not turned
    off by GLTFBAKE_KERNEL=numpy), else None."""
    return getattr(NATIVE, name, None) if native_epilogue(np.float32) else None


def delta_stats(src: np.ndarray, base: np.ndarray | None = None, out: np.ndarray | None = None) -> tuple | None:
    """Per row of ``src`` [n, V, 3] float32 (``src - base`` [V, 3] if given, written into ``out``
    [n, V, 3] if given), in one pass of the C module: (moving vertices int64 [n], lows and
    highs float32 [n, 3], flags uint8 [n]: 1 where a component is -0.0, 2 where one is NaN), what
    numpy's reductions over a row give (the bounds hold where the flags are 0).  None where the
    C module does not run (not built, GLTFBAKE_KERNEL=numpy, other dtypes or layouts): the
    caller does it with numpy."""
    arrays = [a for a in (src, base, out) if a is not None]
    fn = native("delta_stats")
    if (fn is None or src.ndim != 3 or src.shape[1] == 0 or src.shape[2] != 3
            or any(a.dtype != np.float32 or a.strides[-2:] != (12, 4) for a in arrays)
            or (base is not None and (not base.flags.c_contiguous or base.shape != src.shape[1:]))
            or (out is not None and (out.shape != src.shape or np.may_share_memory(out, src)
                                     or (base is not None and np.may_share_memory(out, base))))):
        return None
    n = len(src)
    counts, lo, hi, flags = np.empty(n, np.int64), np.empty((n, 3), np.float32), np.empty((n, 3), np.float32), \
        np.empty(n, np.uint8)
    fn(src, base, out, counts, lo, hi, flags)
    return counts, lo, hi, flags


def default_threads() -> int:
    """GLTFBAKE_THREADS, else the CPUs this process may use (at most 8)."""
    env = os.environ.get("GLTFBAKE_THREADS")
    if env:
        if not env.strip().isdigit() or int(env) < 1:
            from ..errors import UsageError

            raise UsageError(f"GLTFBAKE_THREADS must be a positive whole number, not {env!r}")
        return int(env)
    try:
        return max(1, min(len(os.sched_getaffinity(0)), 8))
    except AttributeError:  # not on Linux
        return max(1, min(os.cpu_count() or 1, 8))


_pools: dict = {}  # {threads: pool}: the kept pool (one at most)
_users: dict = {}  # {pool: calls using it now}
_pools_lock = threading.Lock()


@contextlib.contextmanager
def _pool(threads: int):
    """The kernel's worker pool, kept between calls: a streamed bake calls the kernel once per
    chunk, and starting threads for every call costs more than small chunks can carry.  At most
    one is kept: asking for another thread count retires the old one, which is shut down once
    no call uses it (calls on other threads may still be submitting to it)."""
    with _pools_lock:
        pool = _pools.get(threads)
        if pool is None:
            for old in _pools.values():
                if not _users.get(old):
                    old.shutdown(wait=False)
            _pools.clear()
            pool = _pools[threads] = ThreadPoolExecutor(threads, thread_name_prefix="gltfbake-kernel")
        _users[pool] = _users.get(pool, 0) + 1
    try:
        yield pool
    finally:
        with _pools_lock:
            _users[pool] -= 1
            if not _users[pool]:
                del _users[pool]
                if pool not in _pools.values():  # retired while in use: this was its last call
                    pool.shutdown(wait=False)


@functools.cache
def _blas():
    """A kept threadpoolctl controller: making one scans every loaded library, which would be
    paid once per primitive and chunk; limiting through a kept one costs next to nothing."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def map_tasks(fn, tasks, threads: int | None = None) -> list:
    """``[fn(t) for t in tasks]`` on the kept pool (inline for one thread or one task), BLAS at
    one thread in whichever thread runs a task (see :class:`_OneBlasThread`).  Shared: the
    skinning here, :mod:`gltfbake.skin.dqs` and the compact replay's planner
    (:func:`gltfbake.compact.svd.runner`) run their tasks on it."""
    threads = default_threads() if threads is None else threads
    with _one_blas_thread:
        if threads <= 1 or len(tasks) <= 1:
            return [fn(t) for t in tasks]
        with _pool(threads) as pool:
            futures = []
            try:
                for t in tasks:
                    futures.append(pool.submit(_in_worker, fn, t))
                return [f.result() for f in futures]
            except KeyboardInterrupt:
                _drop(pool)
                raise
            finally:  # failed or interrupted: this call's tasks not yet started never will be
                for f in futures:
                    f.cancel()


def _drop(pool: ThreadPoolExecutor) -> None:
    """Retire a kept pool whose call was interrupted (the next call makes another; the pool is
    shut down as its last call ends).  An interrupt (Ctrl-C, SIGTERM) raised while a submit
    starts a worker leaves that worker unknown to concurrent.futures' exit hook, and the
    interpreter would wait for it forever on its way out; shutting down wakes every worker,
    known or not, once the queue's tasks are done."""
    with _pools_lock:
        for k in [k for k, p in _pools.items() if p is pool]:
            del _pools[k]


_thread = threading.local()  # this thread's own BLAS limit, where BLAS keeps one per thread


def _blas_libraries() -> list:
    return [c for c in _blas().lib_controllers if c.user_api == "blas"]


def _set_threads(pairs) -> None:
    """Set each (BLAS controller, thread count).  threadpoolctl 3.8+ lets one "controlling"
    thread set OpenBLAS's process-wide count and silently ignores every other thread; gltfbake's
    own lock (:class:`_OneBlasThread`) already orders its changes, so the control is taken for
    the call and released after."""
    import threadpoolctl

    release = getattr(getattr(threadpoolctl, "OpenBLASController", None), "clear_controlling_thread", None)
    for c, n in pairs:
        if release is not None:
            release(force=True)
        c.set_num_threads(n)
    if release is not None:
        release(force=True)


def _this_thread_to_one() -> list:
    """Where BLAS keeps a count per thread (OpenBLAS on OpenMP), set this thread's to one;
    returns the (controller, count) pairs it changed (none where the count is the process's,
    which the caller's limit already holds at one)."""
    before = [(c, n) for c in _blas_libraries() if (n := c.get_num_threads()) != 1]
    _set_threads([(c, 1) for c, _ in before])
    return before


def _in_worker(fn, task):
    """``fn(task)`` on a pool thread, within the caller's limit; the pool thread's own count is
    set once and kept (the pool runs only gltfbake's tasks)."""
    if not getattr(_thread, "worker", False):
        _this_thread_to_one()
        _thread.worker = True
    return fn(task)


class _OneBlasThread:
    """BLAS held to one thread while any bake in this process runs its products, so that the
    summation order, and so the bytes, do not depend on what else runs.  Most BLAS builds keep
    one count for the process: it is counted, the first bake to enter sets it and the last to
    leave restores it (two bakes on two threads cannot undo each other's limit).  Where the
    count is per thread (OpenBLAS on OpenMP), each thread that enters with another count also
    sets its own, restored as it leaves."""

    def __init__(self):
        self.lock = threading.Lock()
        self.users = 0
        self.before: list = []

    def __enter__(self):
        with self.lock:
            if self.users == 0:
                self.before = [(c, c.get_num_threads()) for c in _blas_libraries()]
                _set_threads([(c, 1) for c, _ in self.before])
            self.users += 1
        depth = getattr(_thread, "depth", 0)
        if depth == 0:
            _thread.own = _this_thread_to_one()
        _thread.depth = depth + 1

    def __exit__(self, *exc):
        _thread.depth -= 1
        if _thread.depth == 0:
            _set_threads(_thread.own)
        with self.lock:
            self.users -= 1
            if self.users == 0:
                _set_threads(self.before)
                self.before = []


_one_blas_thread = _OneBlasThread()


def one_blas_thread() -> _OneBlasThread:
    """The context in which BLAS runs one thread per product (for callers with their own tasks:
    the compact replay's plan, :func:`gltfbake.compact.plan.plan`, holds it for its whole
    search, so that its bytes do not depend on the thread count)."""
    return _one_blas_thread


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
    keep: bool = True  # whether expanded() keeps x and xn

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
        v = np.ascontiguousarray(vec.T, dtype=dtype)  # [C, vb]; a transposed view would make the product F-ordered
        out = np.empty((len(w), len(v), self.stop - self.start), dtype)
        np.multiply(w[:, None, :], v[None], out=out)
        return out.reshape(-1, self.stop - self.start)


PLAN_BYTES = 128 << 20  # expanded rest data kept between frame chunks; beyond it, rebuilt per task


def block_for(frames: int) -> int:
    """Vertices per task for products of ``frames`` frames: fewer frames, more vertices, so that
    a task's products stay large (every product and copy hands the GIL over: at 10-frame
    chunks, 1,024-vertex tasks ran at half the speed of 8,192-vertex ones)."""
    k = max(1, min(8, BLOCK_FRAMES // max(1, frames)))
    return BLOCK_VERTICES << (k.bit_length() - 1)


class SkinPlan:
    """The per-primitive, frame-independent half of the kernel (built once per bake).

    Vertices are cut into blocks (``block`` vertices, or :func:`block_for` the frames per
    product; each block size's cut is made once and kept).  Each block's expanded rest
    positions/normals are kept when that cut's expansions fit in ``PLAN_BYTES`` (vertex orders
    that scatter a block over many joints make them large) and rebuilt per task otherwise.
    Morph deltas are expanded per block only when a chunk of frames gives them weight, so memory
    stays that of the rest pose whatever the target count."""

    def __init__(self, joints, weights, points, normals=None, morph_points=None, morph_normals=None,
                 dtype=np.float32, block=None):
        v = len(points)
        self.vertex_count = v
        self.dtype = np.dtype(dtype)
        self.has_normals = normals is not None
        self.morph_points = morph_points
        self.morph_normals = morph_normals if normals is not None else None
        self.targets = 0 if morph_points is None else len(morph_points)
        self.points = np.concatenate([points, np.ones((v, 1))], 1)
        self.normals = normals
        self.joints = np.asarray(joints, np.intp)
        self.weights = np.asarray(weights)
        self.block = block  # None: chosen per call from the frames per product
        self.cache: dict = {}  # what other skinning methods derive from the plan once (dqs.py)
        self._cuts: dict[int, list[Block]] = {}

    def permuted(self, order: np.ndarray) -> SkinPlan:
        """The same plan for the vertices in ``order`` (vertex i is this plan's ``order[i]``)."""
        def rows(a, axis=0):
            return None if a is None else np.take(a, order, axis=axis)

        return SkinPlan(self.joints[order], self.weights[order], self.points[order, :3], rows(self.normals),
                        rows(self.morph_points, 1), rows(self.morph_normals, 1), dtype=self.dtype, block=self.block)

    def blocks_for(self, block: int) -> list:
        if block not in self._cuts:
            self._cuts[block] = self._cut(block)
        return self._cuts[block]

    def _cut(self, block: int) -> list:
        # Each block's joint set at once for all blocks: a [blocks, joints] presence table.
        # Only joints that carry weight count: padding slots (weight 0) would widen every product.
        joints, weights, v = self.joints, self.weights, self.vertex_count
        nb = -(-v // block)
        bid = np.repeat(np.arange(nb), block)[:v, None]
        width = int(joints.max(initial=0)) + 1
        present = np.zeros((nb, width), bool)
        cell = bid * width + joints  # flat [block, joint] index of every slot
        present.ravel()[cell[weights > 0]] = True
        empty = np.logical_not(present.any(axis=1))  # a block whose every weight is 0 keeps its first slots' joints
        if empty.any():
            present.ravel()[cell[empty[bid[:, 0]], 0]] = True
        count = present.sum(axis=1)
        # a joint's place in its block's sorted set; a 0-weight slot's target is moot, so clipped
        rank = np.cumsum(present, axis=1) - 1
        inv = np.minimum(np.maximum(rank.ravel()[cell], 0), (count - 1)[bid])
        _, used = np.nonzero(present)
        blocks = [Block(s, min(v, s + block), u, inv[s:s + block], weights[s:s + block], None, None)
                  for u, s in zip(np.split(used, np.cumsum(count)[:-1]), range(0, v, block))]
        per_vertex = 4 + (3 if self.normals is not None else 0)
        size = sum(len(b.joints) * per_vertex * (b.stop - b.start) for b in blocks) * self.dtype.itemsize
        for b in blocks:
            b.keep = size <= PLAN_BYTES
        return blocks

    def expanded(self, b: Block):
        """(X, Xn) of block ``b``: built on first use (inside the kernel's threads, so both cores
        share the work) and kept when the plan caches."""
        if b.x is not None:
            return b.x, b.xn
        x = b.expand(self.points[b.start:b.stop], self.dtype)
        xn = b.expand(self.normals[b.start:b.stop], self.dtype) if self.normals is not None else None
        if b.keep:  # two threads may race to build the same block: same values, harmless
            b.x, b.xn = x, xn
        return x, xn


def _all_finite(a: np.ndarray) -> bool:
    """False if ``a`` (contiguous) may hold inf or NaN; True only if it holds none."""
    flat = a.reshape(-1)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow here is expected, not news
        return bool(np.isfinite(np.dot(flat, flat)))


def _joint_rows(m: np.ndarray, dtype) -> np.ndarray:
    """[fc, J, R, C] matrices -> [J, C * R * fc]: joint j's row holds m[f, j, r, c] at (c, r, f)."""
    fc, j = m.shape[:2]
    return np.ascontiguousarray(m.transpose(1, 3, 2, 0), dtype=dtype).reshape(j, -1)


def skin_frames(plan: SkinPlan, mats: np.ndarray, normal_mats, coef, out_pos, out_nrm, threads=None,
                group: int = GROUP_FRAMES) -> bool:
    """Fill ``out_pos``/``out_nrm`` [F, V, 3] for joint matrices ``mats`` [F, J, 4, 4] (and
    their inverse-transposes [F, J, 3, 3]); ``coef`` [F, K] morph weights or None.  Returns
    False if the output may hold a non-finite value (True: it holds none).

    ``group``: frames per product, frames [0, group), [group, 2 group), ... of the call (and
    blocks of :func:`block_for` ``group`` vertices).  BLAS rounds a product's rows differently
    by the product's shape and a row's place in it (on some CPUs), so it is the products, not
    the calls, that fix the bytes: calls that start at multiples of ``group`` frames write the
    bytes of one call over all of them."""
    table = JointTable(mats, normal_mats if out_nrm is not None and plan.has_normals else None, plan.dtype, group)
    return skin_batch([(plan, table, coef, out_pos, out_nrm)], threads)[0]


def skin_batch(jobs, threads=None) -> list:
    """:func:`skin_frames` of several primitives at once: ``jobs`` is [(plan, :class:`JointTable`,
    coef, out_pos, out_nrm)], primitives skinned by the same joint matrices sharing one table.
    Every job's tasks go to the pool together, so that many small primitives (each too small
    for the pool alone) still fill the threads; each task's products are those of
    :func:`skin_frames`, so the bytes are the same.  Returns each job's finiteness flag."""
    # The caller reports inf/NaN output in one line (which primitive, which frame); numpy's
    # overflow warnings on the way would only be noise on stderr.
    with np.errstate(over="ignore", invalid="ignore"):
        chunks, tasks, work = [], [], 0
        for i, (plan, table, coef, out_pos, out_nrm) in enumerate(jobs):
            blocks = plan.blocks_for(plan.block or block_for(table.group))
            chunks.append(_Chunk(plan, table, coef, out_pos, out_nrm))
            tasks += [(i, b, si) for si in range(len(table.spans)) for b in blocks]
            work += len(table.spans) * len(blocks) * plan.vertex_count
        threads = default_threads() if threads is None else threads  # (a bad GLTFBAKE_THREADS is refused even here)
        if work < 1 << 16:
            threads = 1  # tiny: the pool costs more than it saves
        # One BLAS thread per product, whatever the thread count (map_tasks holds it): BLAS on
        # several threads splits a product, and on some CPUs how it is split changes the bytes.
        done = map_tasks(lambda t: chunks[t[0]].task((t[1], t[2])), tasks, threads)
        finite = [True] * len(jobs)
        for (i, _, _), ok in zip(tasks, done):
            finite[i] = finite[i] and ok
        return finite


class JointTable:
    """The joint half of one kernel call, shared by every primitive skinned by the same joint
    matrices ``mats`` [F, J, 4, 4] (and ``normal_mats`` [F, J, 3, 3], or None: no normals): the
    joints' rows per span of ``group`` frames and the recentring."""

    def __init__(self, mats, normal_mats, dtype, group: int = GROUP_FRAMES):
        # matrices past float32 overflow in the cast: the bake reports that in one line (see
        # skin_batch), numpy's warnings would only be noise
        with np.errstate(over="ignore", invalid="ignore"):
            self._make(mats, normal_mats, dtype, group)

    def _make(self, mats, normal_mats, dtype, group: int) -> None:
        f_total = len(mats)
        dt = self.dtype = np.dtype(dtype)
        self.group = group = max(1, min(int(group), BLOCK_FRAMES))
        # Products run relative to a per-frame centre (the mean joint translation), added back at
        # the end: an asset far from the origin then loses no float32 digits in the sums.  Exact
        # because every vertex's weights sum to 1 (they are normalised before).  Only frames
        # where it buys digits are recentred (near the origin the extra pass is pure cost),
        # decided per frame so that a frame's bytes do not depend on the frames beside it.
        trans = np.asarray(mats[:, :, :3, 3], np.float64)
        centre = trans.mean(axis=1)  # [F, 3]
        shifted = np.array(mats[:, :, :3, :], np.float64)
        spread = np.abs(trans - centre[:, None]).max(axis=(1, 2), initial=0.0)
        self.far = (np.abs(centre).max(axis=1, initial=0.0) > 4 * spread) if dt == np.float32 else \
            np.zeros(f_total, bool)
        centre[~self.far] = 0.0
        if self.far.any():
            shifted[..., 3] -= centre[:, None, :]
        self.spans = [(f0, min(f_total, f0 + group)) for f0 in range(0, f_total, group)]
        # Per frame span, each joint's rows as one contiguous row of a [J, C * 3 * fc] table (order
        # c, r, f): a block's joints are then gathered as whole rows (a memcpy each, where fancy
        # indexing the frame-major layout cost a quarter of the kernel), and the product reads that
        # gather transposed, which BLAS takes as is.
        self.rows = [_joint_rows(shifted[f0:f1], dt) for f0, f1 in self.spans]  # from [fc, J, 3, 4]
        self.centre = np.ascontiguousarray(centre.T, dtype=dt)  # [3, F]
        self.normal_rows = None
        if normal_mats is not None:
            self.normal_rows = [_joint_rows(np.asarray(normal_mats[f0:f1]), dt) for f0, f1 in self.spans]


class _Chunk:
    """One primitive's part of a kernel call, prepared: its :class:`JointTable` and morph
    weights; :meth:`task` skins one block of vertices over one span."""

    def __init__(self, plan, table: JointTable, coef, out_pos, out_nrm):
        assert table.dtype == plan.dtype, "a joint table is made in its plans' dtype"
        dt = self.dtype = plan.dtype
        self.plan, self.out_pos, self.out_nrm = plan, out_pos, out_nrm
        self.far, self.spans, self.rows, self.centre = table.far, table.spans, table.rows, table.centre
        self.normal_rows = table.normal_rows if out_nrm is not None and plan.has_normals else None
        assert self.normal_rows is not None or out_nrm is None or not plan.has_normals, "normals need the table's rows"
        self.coef = None if coef is None else np.asarray(coef, dtype=dt)
        self.tiny = np.finfo(dt).tiny
        self.native = native_epilogue(dt)

    def task(self, task) -> bool:
        """Skin block ``b`` over span ``si``; False if its output may hold a non-finite value."""
        with np.errstate(over="ignore", invalid="ignore"):  # worker threads do not inherit errstate
            b, si = task
            f0, f1 = self.spans[si]
            frames = slice(f0, f1)
            # Targets weighted somewhere in this span, expanded like the rest pose (homogeneous 0:
            # a delta turns with the joints but is not translated).
            active = []
            if self.plan.targets:
                assert self.coef is not None, "coef must be given for a plan with morph targets"
                active = [k for k in range(self.plan.targets) if np.any(self.coef[frames, k])]
            finite = self._positions(b, si, frames, active)
            if self.normal_rows is not None:
                finite = self._normals(b, si, frames, active) and finite
            return finite

    def _product(self, table, b, frames, rest, deltas):
        """All three rows of every frame of the span in one product, [3 * fc, U * C] @ [U * C, vb],
        plus each active target's product scaled by its weight."""
        count = frames.stop - frames.start
        rows = table.take(b.joints, axis=0).reshape(-1, 3 * count).T
        out = rows @ rest
        for k, x in deltas:
            assert self.coef is not None  # deltas are of the active targets, which coef weights
            out += np.tile(self.coef[frames, k], 3)[:, None] * (rows @ x)
        return out.reshape(3, count, b.stop - b.start)

    def _positions(self, b, si, frames, active) -> bool:
        plan, dt = self.plan, self.dtype
        rest, _ = plan.expanded(b)
        vb = b.stop - b.start
        deltas = [(k, b.expand(np.concatenate([plan.morph_points[k][b.start:b.stop], np.zeros((vb, 1))], 1), dt))
                  for k in active]
        out = self._product(self.rows[si], b, frames, rest, deltas)
        far = self.far[frames]
        if far.all():
            out += self.centre[:, frames, None]
        elif far.any():  # (only those frames: x + 0 would turn a -0 into +0)
            idx = np.flatnonzero(far)
            out[:, idx] += self.centre[:, frames][:, idx, None]
        dest = self.out_pos[frames, b.start:b.stop]
        if self.native:  # it also says whether every value was finite, on the way
            return _interleave.put(out, dest)
        for r in range(3):
            dest[:, :, r] = out[r]
        # x . x is finite only if every x is (an overflow past 1e19 is a false alarm that the
        # caller's exact check clears): one BLAS pass over data still in cache, cheaper than
        # numpy's sum or isfinite().all().
        return _all_finite(out)

    def _normals(self, b, si, frames, active) -> bool:
        plan, dt = self.plan, self.dtype
        _, rest = plan.expanded(b)
        deltas = ([(k, b.expand(plan.morph_normals[k][b.start:b.stop], dt)) for k in active]
                  if plan.morph_normals is not None else [])
        assert self.normal_rows is not None  # task skins normals only where there are rows
        n = self._product(self.normal_rows[si], b, frames, rest, deltas)
        dest = self.out_nrm[frames, b.start:b.stop]
        if self.native:
            return _interleave.put_unit(n, dest, self.tiny)
        # (x*x + y*y) + z*z in separate ufuncs, rounded as the C epilogue rounds
        length = n[0] * n[0]
        length += n[1] * n[1]
        length += n[2] * n[2]
        # a zero normal stays zero (0 / tiny) instead of becoming NaN
        np.sqrt(np.maximum(length, self.tiny, out=length), out=length)
        for r in range(3):  # normalised on the way out: no separate scaling pass
            np.divide(n[r], length, out=dest[:, :, r])
        return _all_finite(n)  # n / length is finite where n is

"""Compact morph-target replays (``--tolerance D`` on glb / gltf output): the smallest replay that
stays within D of the full bake at every baked time and vertex, D a fraction of each primitive's
bounding-box diagonal (the measure ``gltfbake compare`` uses).  The bake knows every vertex at
every frame, so the error is measured on the deformed vertices themselves.

The budget D is split three ways, and the errors add at most (triangle inequality):

1. frame reduction: only the frames that linear interpolation between kept neighbours
   cannot reproduce are kept, measured on all primitives together; the animation's keys are the
   kept times (a frame share of 0 or 0.3 of D is tried);
2. bases (``--basis auto``, ``global`` or K): a truncated SVD of the kept frames' deltas
   from the first (the right singular vectors from the small float64 Gram matrix: its
   leading eigenvectors only, :func:`.svd.leading`, where a search needs few of many), the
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
   frame anyway); a region whose build then misses D (or the normals' limit) is searched on
   to a measured K and built again, alone, from the search it has.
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

Modules: this one holds the plan (gather, frame reduction, the budget's rounds, builds and
their measurement); :mod:`.regions` the regions, :mod:`.svd` each region's basis and K
search, :mod:`.quantise` how targets are stored.  :func:`plan` returns a :class:`CompactPlan`
(a :class:`PrimitivePlan` per primitive, a :class:`RegionTargets` per region), which
:mod:`.gltf` writes.

Work: the bake is skinned straight into the regions' vertex order (``Bake.reordered``); every
pass over a region is a set of tiles (all or 256 of its frames x 512 vertices) that make their
deltas from the bake, multiply and measure in cache.  The primitives are searched (and built)
a primitive per task on the kernel's thread pool, the largest first, so that one primitive's
serial steps (its eigenvectors, watch lists, rounding) run beside another's products; a
primitive of more than its share of the vertices runs alone, its regions the tasks (the most
work first), or a single region's tiles.  BLAS is held to one thread, so the bytes do not
depend on the thread count or on which thread ran a primitive or region.  Memory: the whole
bake, per-thread scratch buffers (a region tree's leaf Grams among them: an inner region's is
summed, in place, only where it is chosen, and the estimates read strided samples), and the
stored targets.  With one candidate (one kept-frame set: nothing to estimate between) each
region is built as soon as its basis is found, its singular vectors in its thread's scratch
buffer that the thread's next region reuses; several candidates keep every region's vectors
until their estimates are compared.  A residual is kept only by a measured search (two reused
scratch buffers), which an
unmeasured one falls back to.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..gltf.builder import column_bounds, sparse_index_type
from ..errors import ParameterError, warn
from ..skin.kernel import default_threads, one_blas_thread
from . import regions
from .quantise import NORMAL_ROUND, choose, normal_store, peak, store, vertex_bytes
from .svd import ONES, TILE, Deltas, Residuals, Scratch, length2, runner


@dataclass(frozen=True, eq=False)
class RegionTargets:
    """One region's morph targets as the file stores them (K targets over n vertices).

    Attributes
    ----------
    indices : numpy.ndarray or None
        [n] int64: the primitive's vertex indices (the file's order) that the region covers,
        strictly increasing, the indices of its sparse targets; None when it covers every
        vertex (dense targets).
    vertices : int
        n, how many vertices the region covers.
    targets : list of numpy.ndarray
        K position targets, each [n, 3] in the file's vertex order: int8 or int16 (normalised
        integers; the weights carry each target's scale) or float32, as ``encodings`` says.
    encodings : list of str
        K: each position target's encoding, "int8", "int16" or "float".
    normal_targets : list of (numpy.ndarray or None), or None
        None when the primitive has no normals; else K normal targets, each [n, 3] int8,
        int16 or float32 as ``normal_encodings`` says, or None where its deltas are left out
        (an accessor with no data: zeros).
    normal_encodings : list of str
        The normal targets' encodings ("int8", "int16", "float", or "empty" for a None
        target); empty when the primitive has no normals.
    bounds : list of (list, list), or None
        The accessors' per-component (min, max) of each target, position targets first, then
        each normal target's (None for an empty one), as the file lists them (a sparse
        target's unlisted zeros included); made with the targets, on the plan's threads.
        None: the writer computes them.
    """

    indices: np.ndarray | None
    vertices: int
    targets: list
    encodings: list
    normal_targets: list | None
    normal_encodings: list
    bounds: list | None = None


@dataclass(frozen=True, eq=False)
class PrimitivePlan:
    """What the compact replay stores for one primitive (K targets over all its regions, n kept
    frames, V vertices).

    Attributes
    ----------
    base_positions : numpy.ndarray
        [V, 3] float32, the first kept frame's positions in the file's vertex order: the mesh's
        POSITION, from which the targets are deltas.
    base_normals : numpy.ndarray or None
        [V, 3] float32, that frame's normals (NORMAL), or None when none are written.
    vertices : int
        V.
    regions : tuple of RegionTargets
        The regions' targets, in the order the mesh lists them (one region covering every
        vertex unless ``--basis auto`` cut the primitive).
    targets : int
        K, the targets of all regions together.
    weights : numpy.ndarray
        [n, K] float32: each kept frame's target weights (the animation's keys), the regions'
        columns side by side.
    error : float
        Largest position error over every baked frame and vertex, relative to the diagonal.
    normal_error : float
        Largest normal error over every baked frame and vertex, degrees (0 without normals).
    """

    base_positions: np.ndarray
    base_normals: np.ndarray | None
    vertices: int
    regions: tuple
    targets: int
    weights: np.ndarray
    error: float
    normal_error: float


@dataclass(frozen=True, eq=False)
class CompactPlan:
    """Everything a compact replay stores, and its measured errors (F baked frames over every
    clip, n kept).

    Attributes
    ----------
    prims : dict of str to PrimitivePlan
        Per primitive key.
    kept : list of int
        n indices into the baked frame axis (every clip's frames one after another) of the
        frames kept, increasing: each clip's first and last among them.
    times : numpy.ndarray
        [F] float64, the baked times, clip after clip.
    spans : list of (int, int)
        Each clip's (start, stop) in the baked frame axis, in the order of the bakes.
    max_error : float
        Largest position error over every primitive, relative to its diagonal.
    max_normal_error : float
        Largest normal error, degrees (0 when no primitive has normals).
    normals : bool
        Whether any primitive's normals were replayed (and so measured).
    bytes : int
        What the targets, weights and key times take in the file (the estimate's measure).
    """

    prims: dict
    kept: list
    times: np.ndarray
    spans: list
    max_error: float
    max_normal_error: float
    normals: bool
    bytes: int


class RegionBasis(NamedTuple):
    """One region's basis at the kept frames (n kept, K targets): vertices start:stop of the
    primitive in its bases' vertex order (:attr:`PrimitiveBases.order`)."""

    start: int
    stop: int
    coefficients: np.ndarray  # [n, K] float64: each kept frame's weight of each vector
    positions: np.ndarray  # [K, 3 (stop - start)] float32, the position vectors
    normals: np.ndarray | None  # [K, 3 (stop - start)] float32, the normal vectors, or None


class BuiltRegion(NamedTuple):
    """One region stored and measured (:func:`_builder`)."""

    targets: RegionTargets
    weights: np.ndarray  # [n, K] float32: the kept frames' weights (coefficients times scales)
    error: float  # largest position error over every baked frame, relative to the diagonal
    normal_error: float  # largest normal error, degrees


@dataclass(frozen=True, eq=False)
class PrimitiveBases:
    """One primitive's bases (:func:`_bases`): ``order`` [V] the vertex order the regions'
    ranges index (None: the file's), ``regions`` a RegionBasis per region (or, given a
    ``build``, what it made of each), ``verified`` whether every K was measured, not taken
    from a lower bound."""

    order: np.ndarray | None
    regions: list
    verified: bool


def _gather(bakes, normals: bool, arrange=None):
    """({key: (positions [F_total, V, 3] float32, normals or None)} over every clip, the clip
    spans [(start, stop)] in that frame axis, {key: what ``arrange`` returned}).
    ``arrange(points [V, 3])``, called with each primitive's own (bind-pose) positions, may
    return (vertex order, anything): the frames are then in that order (the bake skins them so)."""
    first = bakes[0][1]
    total = sum(len(bk.times) for _, bk in bakes)
    out, arranged = {}, {}
    if arrange is not None:
        for pr in first.prims:
            got = arrange(np.asarray(pr.geom.positions))
            if got is not None:
                arranged[pr.key] = got
    for pr in first.prims:
        v = pr.geom.vertex_count
        keep_n = normals and first.normals and not pr.flat
        out[pr.key] = (np.empty((total, v, 3), np.float32), np.empty((total, v, 3), np.float32) if keep_n else None)
    spans, offset = [], 0
    for _, bake in bakes:
        bake = bake.reordered({key: got[0] for key, got in arranged.items()})
        step = bake.chunk_frames()
        unkept = None  # what the bake computes and is not kept (a flat primitive's face normals)
        for s, e in bake.spans(step):
            into = {}
            for pr in bake.prims:
                pos, nrm = out[pr.key]
                if nrm is None and bake.normals:
                    unkept = unkept or bake.buffers(step)
                    nrm = unkept[pr.key][1]
                else:
                    nrm = None if nrm is None else nrm[offset + s:offset + e]
                into[pr.key] = (pos[offset + s:offset + e], nrm)
            bake.frames(s, e, into=into)
        spans.append((offset, offset + len(bake.times)))
        offset += len(bake.times)
    return out, spans, arranged


COMPACT_REACH = float(np.finfo(np.float32).max) / 16  # coordinates and extents a compact replay's sums hold


def _diagonals(data, source=None) -> dict:
    """{key: the bounding-box diagonal of its every frame}; refused in one line (``source``'s
    error) where the box is wider than float32 holds: the targets, offsets from a frame, would
    not fit their accessors (a vertex at -3e38 then +3e38)."""
    out = {}
    for key, (pos, _) in data.items():
        flat = pos.reshape(len(pos), -1)  # frames first: numpy reduces a narrow last axis slowly
        hi32 = flat.max(axis=0, initial=-np.inf).reshape(-1, 3).max(axis=0, initial=-np.inf)
        lo32 = flat.min(axis=0, initial=np.inf).reshape(-1, 3).min(axis=0, initial=np.inf)
        with np.errstate(over="ignore", invalid="ignore"):
            extent = hi32 - lo32
        if pos.size and not (np.isfinite(extent).all() and max(extent.max(), np.abs(lo32).max(), np.abs(hi32).max())
                             <= COMPACT_REACH):
            span = ", ".join(f"{a:.6g}..{b:.6g}" for a, b in zip(lo32.tolist(), hi32.tolist()))
            why = ("is wider than float32 holds: no morph target can hold its offsets"
                   if not np.isfinite(extent).all() else
                   f"reaches past {COMPACT_REACH:.2g}, more than a compact replay's float32 arithmetic holds (the "
                   "exact replay, without --tolerance, stores it)")
            msg = f"{key}: its bounding box over the frames ({span}) {why}"
            raise source.error(msg) if source is not None else ValueError(msg)
        hi, lo = hi32.astype(np.float64), lo32.astype(np.float64)
        d = float(np.linalg.norm(hi - lo)) if pos.size else 0.0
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


def _weights_at(key_times, weights, times):
    """Weights [F, K] at ``times``: linear between the float32 keys, as a viewer plays them."""
    kt = np.asarray(key_times, np.float32).astype(np.float64)
    w = np.asarray(weights, np.float32).astype(np.float64)
    return np.stack([np.interp(times, kt, w[:, k]) for k in range(w.shape[1])], 1) if w.shape[1] else \
        np.zeros((len(times), 0))


FRAME_SHARES = (0.0, 0.3)  # shares of D tried for frame reduction
BASIS_SHARES = (0.9, 0.75)  # frames + basis shares; the rest of D is left for the rounding
# (rounding mode, shared scales) tried in turn, see quantise.choose
QUANTISE_MODES = ((2, True), (2, False), (4, False), (1, False), (0, False))
NORMAL_FIT = 0.05  # a basis fits the kept frames' normals within this distance (about 3 degrees) too
NORMAL_LIMIT = float(np.degrees(np.arcsin(NORMAL_FIT + NORMAL_ROUND)))  # what those two allow at kept frames


def plan(bakes, tolerance: float, basis="auto", normals: bool = True, frame_shares=FRAME_SHARES) -> CompactPlan:
    """Everything the compact replay stores, per primitive, and its measured errors: of the
    budget splits tried (each frame share with each basis share; the rest of D is left for
    rounding), the smallest by estimate whose measured error is within D."""
    if not (tolerance > 0 and np.isfinite(tolerance)):
        raise ParameterError("{tolerance} must be a positive fraction of the diagonal, not {value}", "tolerance",
                             value=tolerance)
    k_fixed = None if basis in ("auto", "global", "frames") else int(basis)
    if k_fixed is not None and k_fixed < 1:
        raise ParameterError("{basis} must be auto, global, frames or a positive number of targets, not {value}",
                             "basis", value=basis)
    # auto: each primitive's vertices in k-d tree order, so that every region is a range
    arrange = None
    if basis == "auto":
        def arrange(points):
            return regions.tree(points.astype(np.float64)) if len(points) >= 2 * regions.MIN_REGION else None
    data, spans, trees = _gather(bakes, normals, arrange)
    times = np.concatenate([np.asarray(bk.times, np.float64) for _, bk in bakes])
    with one_blas_thread():
        threads = bakes[0][1].threads
        best = _Search(data, spans, trees, times, tolerance, basis, k_fixed, runner(threads),
                       default_threads() if threads is None else threads,
                       _diagonals(data, bakes[0][1].input)).best(frame_shares)
    if k_fixed is not None and best.max_error > tolerance:  # a fixed K is the caller's choice: kept, and said
        warn(f"a basis of {k_fixed} target{'s' if k_fixed != 1 else ''} replays within {best.max_error:.3g} of "
             f"the diagonal at worst, more than the tolerance {tolerance:g}; more targets (or auto) would hold it")
    return best


class _Search:
    """The plan's search over budget splits (see :func:`plan`): the gathered frames ``data``
    ({key: (positions [F, V, 3], normals or None)}), their clips' ``spans`` and ``times``, the
    region ``trees`` ({key: (order, root)}), and the runner (of ``threads``) and scratch buffers
    every pass shares."""

    def __init__(self, data, spans, trees, times, tolerance: float, basis, k_fixed: int | None, run,
                 threads: int = 1, diag: dict | None = None):
        self.data, self.spans, self.trees, self.times = data, spans, trees, times
        self.tolerance, self.basis, self.k_fixed, self.run, self.threads = tolerance, basis, k_fixed, run, threads
        self.diag = diag if diag is not None else _diagonals(data)
        self.scratch = Scratch()
        with_normals = any(nrm is not None for _, nrm in data.values()) and basis != "frames"
        self.modes = [m for m in QUANTISE_MODES if with_normals or not m[1]]  # shared scales are for normal targets

    def best(self, frame_shares) -> CompactPlan:
        """Rounds: each kept set with its larger basis share first (the estimates order the
        builds within a round); the smaller shares, which leave more of D to the rounding, only
        if no build of the round is within D."""
        groups = self.kept_sets(frame_shares)
        best = None
        for round_ in range(len(BASIS_SHARES)):
            plans = self.round_plans(groups, round_)
            verify_first = False
            if len(plans) == 1 and self.basis in ("auto", "global"):
                # One candidate (no estimates to compare): built as it is searched, the common
                # case, a region whose unmeasured K misses D (or the normals' limit) searched on
                # to a measured K at once.  Should a region still miss D, the general path builds
                # them all again from kept vectors, every mode in turn, to measured Ks.
                result, held = self.streamed(*plans[0])
                if held and self.holds(result, True):
                    best = result
                    break
                verify_first = True
            best = self.general(plans, verify_first, best)
            if best is not None and self.k_fixed is None:
                break
        if best is None:  # cannot happen while a split keeps every frame exactly; say so if it does
            raise ParameterError("no compact replay within {value:g} of the diagonal was found; raise {tolerance}",
                                 "tolerance", value=self.tolerance)
        return best

    def kept_sets(self, frame_shares) -> dict:
        """{kept frames (a tuple): the least frame share that gives them}: each set is built with
        that share (the rest of D is the basis's and the rounding's) and two basis shares, the
        larger first (one search per region answers both: a smaller budget needs a larger K)."""
        groups: dict = {}
        for f1 in sorted(set(frame_shares)):
            groups.setdefault(tuple(keep_frames(self.data, self.diag, self.times, self.spans, self.tolerance * f1)), f1)
        return groups

    def round_plans(self, groups: dict, round_: int) -> list:
        """[(kept, frame share, basis share)] built in round ``round_``."""
        plans = []
        for kept_t, f1 in groups.items():
            shares = sorted({share - f1 for share in BASIS_SHARES if share - f1 > 0}, reverse=True)
            if self.basis == "frames" or self.k_fixed is not None:
                shares = shares[:1]  # the basis share changes nothing then
            if round_ < len(shares):
                plans.append((list(kept_t), f1, shares[round_]))
        return plans

    def all_bases(self, kept, f2: float, verify: bool, build=None, accept=None) -> dict:
        """{key: :func:`_bases` of each primitive (None for ``--basis frames``)};
        ``build(key, order, region, run)``: each region built as soon as its basis is found
        (``accept``: see :func:`_bases`).  A primitive of more than its share of the work runs
        alone, its regions or tiles the pool's tasks; the others are a task each, the largest
        first, so that one primitive's serial steps (eigenvectors, watch lists, a single
        region's) run beside another's (every product's bytes are one thread's either way)."""
        if self.basis == "frames":
            return {key: None for key in self.data}

        def one(key, run) -> PrimitiveBases:
            pos, nrm = self.data[key]
            return _bases(pos, nrm, kept, self.basis, self.k_fixed, self.tolerance * f2 * self.diag[key],
                          self.diag[key], self.trees.get(key), run, self.scratch, verify,
                          None if build is None else functools.partial(build, key), accept)

        alone, shared = self.schedule()
        got = {key: one(key, self.run) for key in alone}
        got.update(zip(shared, self.run(lambda key: one(key, runner(1)), shared)))
        return {key: got[key] for key in self.data}

    def schedule(self) -> tuple[list, list]:
        """(the primitives searched alone, in turn; those searched a primitive per task, the
        largest first): alone while the largest left has more than 1 / threads of the vertices
        left (it would otherwise keep one thread busy after the others finish)."""
        left = sorted(self.data, key=lambda key: -self.data[key][0].shape[1])  # (stable: ties in file order)
        alone = []
        while left and (self.threads <= 1 or len(left) == 1 or
                        self.data[left[0]][0].shape[1] * self.threads > sum(self.data[k][0].shape[1] for k in left)):
            alone.append(left.pop(0))
        return alone, left

    def holds(self, result: CompactPlan, measured: bool) -> bool:
        """A build to write: within D, and, its Ks unmeasured, its normals within the bound a
        measured search holds (the build measures positions against D only)."""
        return result.max_error <= self.tolerance and (measured or result.max_normal_error <= NORMAL_LIMIT)

    def streamed(self, kept, f1: float, f2: float) -> tuple[CompactPlan, bool]:
        """(the build in the first mode of the unverified bases at (kept, f2), whether every
        region's build holds): each region built as soon as its basis is found, so that their
        vectors are never all in memory at once; one that misses D, or whose unmeasured K misses
        the normals' limit, searched on to a measured K and built again."""
        region = _builder(self.data, self.diag, self.times, self.spans, kept, self.tolerance * (1 - f1 - f2),
                          self.modes[0], self.scratch)

        def accept(built: BuiltRegion, measured: bool) -> bool:
            return built.error <= self.tolerance and (measured or built.normal_error <= NORMAL_LIMIT)

        bases = self.all_bases(kept, f2, False, region, accept)
        built = {key: b.regions for key, b in bases.items()}
        orders = {key: b.order for key, b in bases.items()}
        return (_assemble(self.data, kept, self.times, self.spans, orders, built),
                all(b.verified for b in bases.values()))

    def general(self, plans: list, verify_first: bool, best: CompactPlan | None) -> CompactPlan | None:
        """The plans' bases kept, the smallest by estimate built first: the first within D (a
        fixed K: the most accurate of these and ``best``)."""
        candidates = []  # (estimated bytes, kept, f1, f2, bases)
        for kept, f1, f2 in plans:
            bases = self.all_bases(kept, f2, verify=verify_first)
            candidates.append((_estimate(self.data, self.diag, kept, self.tolerance * (1 - f1 - f2), bases),
                               kept, f1, f2, bases))
        for _, kept, f1, f2, bases in sorted(candidates, key=lambda c: c[0]):
            result = self.build_modes(kept, f1, f2, bases)
            if self.k_fixed is not None:
                if best is None or result.max_error < best.max_error:
                    best = result
            elif result.max_error <= self.tolerance:
                return result
        return best

    def build_modes(self, kept, f1: float, f2: float, bases: dict) -> CompactPlan:
        """The build of ``bases`` in each rounding mode in turn (8 and 16 bits, fewer 8-bit
        targets, 16 bits only, float32) until one is within D, or the last; Ks from lower bounds
        that miss are searched on to measured Ks and built again."""
        unmeasured = not all(b is None or b.verified for b in bases.values())
        d3 = self.tolerance * (1 - f1 - f2)
        result: CompactPlan | None = None
        for mode in self.modes:
            result = _build(self.data, self.diag, self.times, self.spans, kept, d3, mode, bases, self.run,
                            self.scratch, self.schedule())
            if unmeasured and not self.holds(result, False):
                bases, unmeasured = self.all_bases(kept, f2, verify=True), False
                result = _build(self.data, self.diag, self.times, self.spans, kept, d3, mode, bases, self.run,
                                self.scratch, self.schedule())
            if result.max_error <= self.tolerance:
                break
        assert result is not None  # (modes is never empty)
        return result


def _measure(pos, nrm, base_frame, kept, times, spans, weights, deq, ntargets, diag: float, run=None,
             scratch: Scratch | None = None):
    """(largest position error relative to ``diag``, largest normal error in degrees) of the
    replay as stored, over every baked frame, a block of frames per task (BLAS products):
    float32 weights interpolated at the baked times, dequantised targets.  ``pos``, ``nrm``:
    [F, n, 3] of the vertices measured (one region)."""
    take = (scratch or Scratch()).take  # (a tile's temporaries in its thread's warm buffers)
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
        d = np.matmul(w, flat[:, c0:c1], out=take("measured", (f1 - f0, c1 - c0)))
        d += base[:, c0:c1]
        d -= pos[f0:f1].reshape(f1 - f0, -1)[:, c0:c1]
        err = float(np.sqrt(length2(d, out=d).max(initial=0.0))) / diag
        if ntargets is None or n0 is None:  # (normals are measured where the primitive has them)
            return err, 1.0
        rn = np.matmul(w, ntargets[:, c0:c1], out=d)
        rn += n0[:, c0:c1]
        want = nrm[f0:f1].reshape(f1 - f0, -1)[:, c0:c1]
        squares = take("squares", rn.shape)
        dot = np.multiply(rn, want, out=squares).reshape(-1, 3) @ ONES
        norms = length2(rn, out=rn)
        norms *= length2(want, out=squares)
        np.sqrt(norms, out=norms)
        return err, float((dot / np.maximum(norms, 1e-30)).min(initial=1.0))

    got = (run or runner(1))(block, blocks)
    err = max([e for e, _ in got], default=0.0)
    cos_min = min([c for _, c in got], default=1.0)
    return err, float(np.degrees(np.arccos(np.clip(cos_min, -1.0, 1.0))))


def _frame_normals(nrm, kept, base_frame) -> np.ndarray:
    """The kept frames' normal deltas [n, 3V] float32: the normal targets of ``--basis frames``."""
    return (nrm[kept] - nrm[base_frame]).reshape(len(kept), -1).astype(np.float32)


GRAM_BYTES = 512e6  # the region tree's Gram matrices (float64 [n, n] each) take at most this
EIGEN_FLOPS = 2e10  # and their eigenvalues about this much work


def _depth(frames: int) -> int:
    """The deepest region tree whose Gram matrices and eigenvalues stay within GRAM_BYTES and
    EIGEN_FLOPS for ``frames`` kept frames (a tree of depth d has 2^(d+1) - 1 regions)."""
    nodes = min(GRAM_BYTES / (8.0 * frames * frames), EIGEN_FLOPS / float(frames) ** 3)
    return max(0, min(regions.MAX_DEPTH, int(np.floor(np.log2(nodes + 1))) - 1))


LEADING = (64, 1.3)  # singular vectors a region's search starts with: at least the first, or the second times its estimated K


class _RegionSearch:
    """One primitive's regions searched and made (see :func:`_bases`, whose arguments these
    are): ``solve((start, stop, gram or None, estimated K or None))`` -> (the region's
    :class:`RegionBasis`, or what ``build`` made of it; whether it holds, see ``verified``)."""

    def __init__(self, deltas, normals: bool, scale: float, k_fixed, budget: float, inner, scratch, verify: bool,
                 order, build, accept):
        self.deltas, self.normals, self.scale, self.k_fixed, self.budget = deltas, normals, scale, k_fixed, budget
        self.inner, self.scratch, self.verify, self.order, self.build, self.accept = (inner, scratch, verify, order,
                                                                                       build, accept)

    def made(self, res: Residuals, a: int, b: int, k: int):
        """The region's first ``k`` vectors (built, given ``build``)."""
        res.rows(k)
        m = 3 * (b - a)
        vt = res.vt[:k]  # kept as they are (views: copying them would touch as much new memory again)
        if self.normals:
            np.divide(vt[:, m:], np.float32(self.scale), out=vt[:, m:])
            res.made = 0  # (its normal rows are scaled now: a search on makes them again)
        item = RegionBasis(a, b, res.c[:, :k].copy(), vt[:, :m], vt[:, m:] if self.normals else None)
        # (built before this thread's next region reuses the vectors' buffer)
        return item if self.build is None else self.build(self.order, item, self.inner)

    def search(self, a: int, b: int, gram, hint, verify: bool) -> tuple:
        """(the region's :class:`Residuals`, its K), with leading singular vectors enough for
        that K (found again, twice as many, while it is all of them)."""
        x = self.deltas(a, b)
        if gram is None:
            gram = x.gram(self.inner)
        k_fixed = self.k_fixed
        count = int(k_fixed) if k_fixed is not None else max(LEADING[0], int(LEADING[1] * (hint or 0)))
        while True:
            res = Residuals(x, gram, self.inner, self.scratch, vectors=None if self.build is None else "vectors",
                            count=count)
            if k_fixed is not None:  # (as many as asked for, or all the data has)
                return res, min(int(k_fixed), res.rank)
            k = res.smallest_k(self.budget, hint, verify)
            if not res.short(k, self.budget):
                return res, k
            count *= 2

    def solve(self, part) -> tuple:
        a, b, gram, hint = part
        res, k = self.search(a, b, gram, hint, self.verify)
        item = self.made(res, a, b, k)
        if self.accept is None:
            return item, res.verified
        if not res.verified and not self.accept(item, False):
            # its unmeasured K missed: this region alone is searched on to a measured K and built
            # again, from the Gram, eigenvectors and watch list it has (not the whole plan again)
            k = res.smallest_k(self.budget, hint, True)
            if res.short(k, self.budget):
                res, k = self.search(a, b, gram, hint, True)
            item = self.made(res, a, b, k)
        return item, self.accept(item, res.verified)


def _bases(pos, nrm, kept, basis, k_fixed, budget: float, diag: float, tree=None, run=None,
           scratch: Scratch | None = None, verify: bool = True, build=None, accept=None) -> PrimitiveBases:
    """One primitive's bases at the kept frames: a :class:`RegionBasis` per region, a region
    being vertices start:stop of ``pos``, K the smallest within ``budget`` (a distance) at
    every vertex of every kept frame (or ``k_fixed``).  With normals, the SVD is of the
    positions' and the normals' deltas together, the normals scaled so that the same search
    holds them within NORMAL_FIT: one set of weights serves both, as glTF's targets share them.
    ``tree`` (order, root: ``pos`` is in that order) lets ``auto`` choose regions
    (:mod:`.regions`); without it one basis covers the whole primitive.  ``build(order, region,
    run)``: each region's basis is passed to it as soon as it is found (with the runner its
    build may use), and ``regions`` holds what it returns (the vectors are then in a scratch
    buffer of the thread's that its next region reuses: they are never all in memory at once).
    ``accept(built, measured)`` (with ``build``): whether a region's build holds; one whose
    unmeasured K fails it is searched on to a measured K and built again, and ``verified`` then
    says whether every region's build held."""
    n, v = len(kept), pos.shape[1]
    # normal deltas in units where NORMAL_FIT is the position budget (past a budget of the
    # whole diagonal, positions and normals alike may be anything; below float32's resolution
    # of the positions no basis meets it anyway)
    scale = min(max(budget, 1e-9 * diag), diag) / NORMAL_FIT
    run = run or runner(1)

    def deltas(a: int, b: int) -> Deltas:
        return Deltas(pos, nrm, kept, a, b, scale)

    parts: list = [(0, v, None, None)]
    if tree is not None and n > 1:
        root = regions.pruned(tree[1], _depth(n))
        if root.children:
            # the leaves are the tasks (a task's own work cannot queue on the pool it runs on),
            # each into a matrix of this thread's kept for the next primitive's leaves
            scratch = scratch or Scratch()
            into = {id(leaf): scratch.take(f"gram {i}", (n, n), np.float64) for i, leaf in enumerate(regions.leaves(root))}
            step = regions.stride(n)
            regions.grams(root, lambda node: deltas(node.start, node.stop).gram(out=into[id(node)], scratch=scratch),
                          run, step)
            per = (vertex_bytes("int16", False) + (vertex_bytes("int8", False) if nrm is not None else 0),
                   vertex_bytes("int16", True) + (vertex_bytes("int8", True) if nrm is not None else 0))
            chosen = regions.choose(root, budget, n, (*per, sparse_index_type(v).itemsize), run=run)
            regions.summed(chosen, run, step)
            parts = [(p.start, p.stop, p.gram, p.k) for p in chosen]
            del root, chosen  # the other regions' Grams: their memory is reused warm by what follows
    order = None if tree is None else tree[0]
    # Several regions: each is searched (and built) on one thread of the pool, the most work
    # first, so that one region's serial steps (its eigenvectors, watch list, rounding) run
    # beside the other's products.  One region: the tiles of its passes are the tasks.
    inner = runner(1) if len(parts) > 1 else run
    solve = _RegionSearch(deltas, nrm is not None, scale, k_fixed, budget, inner, scratch, verify, order, build,
                          accept).solve
    first = sorted(range(len(parts)), key=lambda i: -(parts[i][1] - parts[i][0]) * max(parts[i][3] or 1, 1))
    got = dict(zip(first, run(solve, [parts[i] for i in first])))
    out = [got[i][0] for i in range(len(parts))]
    verified = all(got[i][1] for i in range(len(parts)))
    return PrimitiveBases(order, out, verified)


def _targets(pos, nrm, kept, key, bases) -> list:
    """[:class:`RegionBasis`] of one primitive's regions at the kept frames."""
    if bases[key] is None:  # --basis frames: one target per kept frame
        return [RegionBasis(0, pos.shape[1], np.eye(len(kept)), (pos[kept] - pos[kept[0]]).reshape(len(kept), -1),
                            None if nrm is None else _frame_normals(nrm, kept, kept[0]))]
    return bases[key].regions


def _estimate(data, diag, kept, d3, bases) -> int:
    """The bytes a build would write (normal targets counted as 16-bit): to build the
    smallest candidate first."""
    total = 0
    for key, (pos, nrm) in data.items():
        for a, b, coef, vecs, _ in _targets(pos, nrm, kept, key, bases):
            amplitude = peak(coef, 0) if len(vecs) else np.zeros(0)
            names, _ = choose(vecs, amplitude, d3 * diag[key], QUANTISE_MODES[0][0])
            total += _region_bytes(b - a, pos.shape[1], names, ["int16"] * len(names) if nrm is not None else [])
            total += coef.size * 4
    return total + 4 * len(kept)  # and the key times


def _region_bytes(vertices: int, of: int, names: list, normal_names: list) -> int:
    """Bytes of one region's targets (``vertices`` of the primitive's ``of``; sparse unless
    all): position and normal values in their encodings, and the index list they share."""
    sparse = vertices < of
    per = sum(vertex_bytes(n, sparse) for n in names) + sum(vertex_bytes(n, sparse) for n in normal_names if n != "empty")
    return vertices * (per + (sparse_index_type(of).itemsize if sparse and names else 0))


def _build(data, diag, times, spans, kept, d3, mode, bases, run=None, scratch: Scratch | None = None,
           schedule: tuple | None = None) -> CompactPlan:
    """``mode``: (the rounding mode of :func:`choose`, whether positions and normals share
    each target's scale).  ``schedule``: (the primitives built alone, those built a primitive per
    task of ``run``), as :meth:`_Search.schedule` says (None: every one alone).  Alone, several
    regions are built at once, a region per task (one region: its measurement's tiles are the
    tasks)."""
    scratch = scratch or Scratch()
    run = run or runner(1)
    region = _builder(data, diag, times, spans, kept, d3, mode, scratch)
    orders = {key: None if bases[key] is None else bases[key].order for key in data}

    def one(key, run) -> list:
        pos, nrm = data[key]
        regions_ = _targets(pos, nrm, kept, key, bases)
        inner = run if len(regions_) == 1 else runner(1)
        return (run if len(regions_) > 1 else runner(1))(lambda task: region(key, orders[key], task, inner), regions_)

    alone, shared = schedule if schedule is not None else (list(data), [])
    built = {key: one(key, run) for key in alone}
    built.update(zip(shared, run(lambda key: one(key, runner(1)), shared)))
    return _assemble(data, kept, times, spans, orders, {key: built[key] for key in data})


def _builder(data, diag, times, spans, kept, d3, mode, scratch: Scratch):
    """``region(key, order, basis, run)`` -> :class:`BuiltRegion`: one region's targets (its
    :class:`RegionBasis`)
    stored as ``mode`` says (see :func:`_build`) and measured, ``order`` the primitive's vertex
    order (None: the file's).  Nothing it returns shares memory with the vectors."""
    mode, shared = mode
    base_frame = kept[0]

    def region(key, order, task, inner):
        pos, nrm = data[key]
        v = pos.shape[1]
        a, b, coef, vecs, nfit = task
        pos_r = pos[:, a:b]
        nrm_r = None if nrm is None else nrm[:, a:b]
        n_r = pos_r.shape[1]
        amplitude = peak(coef, 0) if len(vecs) else np.zeros(0)
        if nfit is not None and not len(vecs):
            nfit = None
        kn = 0 if nfit is None else len(nfit)
        scales = None
        if shared and mode and nfit is not None:
            # a morph target's weight moves its position and its normal deltas: one scale that
            # both fit within lets the normal targets be 8- or 16-bit too (the positions then
            # use less of their bits; their rounding is measured like the rest)
            scales = peak(vecs, 1)
            scales[:kn] = np.maximum(scales[:kn], peak(nfit, 1))
        # the targets are stored in the file's vertex order (sparse indices must increase)
        ids = np.arange(a, b) if order is None else order[a:b]
        perm = np.argsort(ids, kind="stable")
        flat = None if order is None else (3 * perm[:, None] + np.arange(3)).reshape(-1)
        names, scale = choose(vecs, amplitude, d3 * diag[key], mode, scales)
        w = (coef * scale).astype(np.float32)
        # positions and normals are stored as two tasks of ``inner`` (a task's row loop runs
        # while the other's numpy calls have let go of the GIL), into this thread's buffers
        jobs = [functools.partial(store, vecs, names, scale, scratch.take("dequantised", vecs.shape), flat)]
        if nfit is not None:
            jobs.append(functools.partial(normal_store, nfit, scale, peak(w, 0),
                                          scratch.take("normals", (len(vecs), nfit.shape[1])), flat))
        (stored, deq), *stored_n = inner(lambda job: job(), jobs)
        ntargets = nstored = nnames = None
        if stored_n:
            nstored, ntargets, nnames = stored_n[0]
        e, ne = _measure(pos_r, nrm_r, base_frame, kept, times, spans, w, deq,
                         None if nrm_r is None else (ntargets if ntargets is not None
                                                     else np.zeros((0, n_r * 3), np.float32)), diag[key], inner,
                         scratch)
        part = RegionTargets(None if n_r == v else ids[perm], n_r, stored, names,
                             None if nrm is None else (nstored or []), nnames or [],
                             _bounds(stored + list(nstored or []), n_r < v))
        return BuiltRegion(part, w, e, ne)

    return region


def _bounds(targets: list, sparse: bool) -> list:
    """Each target's accessor (min, max) lists (None for an empty one); a sparse target's
    include the zeros it does not list."""
    out: list = []
    for t in targets:
        if t is None:
            out.append(None)
            continue
        lo, hi = column_bounds(t)
        if sparse:
            zero = 0 if t.dtype.kind in "iu" else 0.0
            lo, hi = [min(x, zero) for x in lo], [max(x, zero) for x in hi]
        out.append((lo, hi))
    return out


def _assemble(data, kept, times, spans, orders: dict, built: dict) -> CompactPlan:
    """The build's result from its regions (``built``: {key: [:class:`BuiltRegion`]},
    ``orders``: {key: vertex order or None})."""
    prims, worst, worst_n = {}, 0.0, 0.0
    base_frame = kept[0]
    for key, (pos, nrm) in data.items():
        regions_, order, v = built[key], orders[key], pos.shape[1]
        parts = tuple(r.targets for r in regions_)
        weights = [r.weights for r in regions_]
        err = max([r.error for r in regions_], default=0.0)
        nerr = max([r.normal_error for r in regions_], default=0.0)
        worst, worst_n = max(worst, err), max(worst_n, nerr)
        back = slice(None) if order is None else np.argsort(order)
        prims[key] = PrimitivePlan(pos[base_frame][back], None if nrm is None else nrm[base_frame][back], v, parts,
                                   sum(len(p.targets) for p in parts),
                                   np.hstack(weights) if weights else np.zeros((len(kept), 0), np.float32), err, nerr)
    size = 4 * len(kept)
    for c in prims.values():
        size += c.weights.size * 4
        for p in c.regions:
            size += _region_bytes(p.vertices, c.vertices, p.encodings, p.normal_encodings)
    return CompactPlan(prims, kept, times, spans, worst, worst_n, any(nrm is not None for _, nrm in data.values()),
                       size)

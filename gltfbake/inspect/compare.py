"""Compare two bakes: an NPZ against an NPZ, or against a glTF/GLB evaluated at the NPZ's times
(a gltfbake morph replay is matched to the source primitives it names in its mesh extras).

Every NPZ gltfbake writes is read: one clip (``times`` and ``{key}/...`` members) or several
(``--all-animations``: ``{clip}/times`` and ``{clip}/{key}/...``).  A clip is compared with the
same clip of the other side: the clip the NPZ's manifest records (by its index and name) for a
source, the animation of that name in a replay, the member of that name in an NPZ of several.

Errors are position differences relative to the bounding-box diagonal of the first bake's
primitive, over every frame and vertex: the maximum (with where it happens) and the RMS.  A
position that is not finite (NaN, inf) on either side is a mismatch, never a pass.  Vertices are
paired by index, or (``match``) by where they are at the first frame and how they move, for files
whose vertices a compressor welded and reordered.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from ..defaults import COMPARE_TOLERANCE, FIRST_CLIP, MAX_OUTPUT_GB
from ..errors import GltfError, UsageError
from ..formats.npz_reader import UNRECORDED, Clip, check_members, load_npz, read_npz, select_clip  # noqa: F401

MATCHES = ("index", "auto", "nearest")
TRAJECTORY_FRAMES = 32  # frames that tell apart vertices that start at one place
MAX_PAIRS = 20_000_000  # candidate vertex pairs within the tolerance of each other, at most


@dataclass
class PrimDiff:
    key: str
    max_rel: float | None  # over the vertices finite on both sides (None: there are none)
    rms_rel: float | None
    frame: int
    vertex: int
    time: float
    a: list
    b: list
    diagonal: float
    vertex_b: int | None = None  # the second's vertex paired with ``vertex`` (None: the same index)
    non_finite: dict = field(default_factory=lambda: {"first": 0, "second": 0})  # positions [F, V] not finite
    first_non_finite: dict | None = None  # {"frame", "vertex", "time", "a", "b"} of the first one

    def ok(self, tolerance: float) -> bool:
        return not any(self.non_finite.values()) and self.max_rel is not None and self.max_rel <= tolerance


@dataclass
class Report:
    primitives: list = field(default_factory=list)  # PrimDiff
    problems: list = field(default_factory=list)  # what cannot be compared (missing keys, shapes, times)
    pairing: dict = field(default_factory=dict)  # key -> the second's vertex for each of the first's (matched)
    notes: list = field(default_factory=list)  # what was paired other than by its key

    @property
    def max_rel(self) -> float | None:
        """The largest error over the vertices compared (None: nothing was compared)."""
        return max((p.max_rel for p in self.primitives if p.max_rel is not None), default=None)

    @property
    def non_finite(self) -> int:
        return sum(sum(p.non_finite.values()) for p in self.primitives)

    def ok(self, tolerance: float) -> bool:
        return not self.problems and bool(self.primitives) and all(p.ok(tolerance) for p in self.primitives)

    def worst(self) -> PrimDiff | None:
        return max(self.primitives, key=lambda p: -1.0 if p.max_rel is None else p.max_rel, default=None)

    def extend(self, other: "Report") -> None:
        self.primitives += other.primitives
        self.problems += other.problems
        self.pairing.update(other.pairing)

    def as_dict(self, tolerance: float) -> dict:
        return {"ok": self.ok(tolerance), "tolerance": tolerance, "max_rel": self.max_rel,
                "non_finite": self.non_finite, "problems": self.problems, "notes": self.notes,
                "primitives": [p.__dict__ for p in self.primitives]}


# -- reading NPZ bakes -----------------------------------------------------------------------------

# -- the other side: an NPZ, a source or a replay ------------------------------------------------

def bake_positions(asset, animation, times, settings: dict, max_output_gb: float):
    """The one place compare bakes: the command line's own entry (options -> Bake), at ``times``
    (None: the clip's fps grid), as ``settings`` (the manifest's space, skinning, scene) say."""
    from ..api import bake
    from ..engine.options import BakeOptions

    skinning = "dqs" if str(settings.get("skinning", "")).startswith("dqs") else "lbs"
    space = settings["space"] if settings.get("space") in ("world", "local") else "world"
    scene = settings.get("scene") if isinstance(settings.get("scene"), int) else None
    opts = BakeOptions(animation=animation, times=None if times is None else tuple(float(t) for t in times), normals=False,
                       max_output_gb=max_output_gb, skinning=skinning, space=space, scene=scene)
    return bake(asset, opts).result()


def is_replay(asset) -> bool:
    extras = asset.gltf.asset.get("extras") if isinstance(asset.gltf.asset, dict) else None
    return isinstance(extras, dict) and isinstance(extras.get("gltfbake"), dict)


def _clip_list(asset) -> str:
    names = [a.name for a in (asset.gltf.animations or [])]
    return "its clips: " + (", ".join(repr(n) if n else f"#{i}" for i, n in enumerate(names)) or "none")


def source_animation(asset, clip: Clip, override, first: str):
    """The animation of ``asset`` to evaluate for ``clip`` of ``first``: ``override`` (``-a``), or
    the clip ``first`` records (the animation of that name in a replay).  A clip that is not
    there is a usage error."""
    anims = asset.gltf.animations or []
    names = [a.name for a in anims]
    try:
        if override is not None and clip.label is None:
            return asset.animation_index(override)
        if is_replay(asset):
            if not anims:  # a replay of one frame: its meshes hold that frame (of the clip it records)
                return _one_frame(asset, clip, first)
            if clip.name in names:
                return names.index(clip.name)
            if clip.name is None and len(anims) == 1:
                return 0
            raise UsageError(f"{asset.name} has no clip named {clip.name!r} (the clip {first} holds); "
                             f"{_clip_list(asset)}")
        rec = clip.animation
        if rec is UNRECORDED:  # an NPZ not made by gltfbake: a label names the clip, else the first
            return asset.animation_index(clip.label) if clip.label is not None else FIRST_CLIP
        if rec is None:
            return None
        assert isinstance(rec, dict)  # read_clip keeps a dict, None or UNRECORDED
        index, name = rec.get("index"), rec.get("name")
        if isinstance(index, int) and 0 <= index < len(anims) and names[index] == name:
            return index
        if name is not None and name in names:
            return names.index(name)
    except GltfError as exc:
        raise UsageError(str(exc)) from None
    assert isinstance(rec, dict)  # every other way out of the try returned or raised
    raise UsageError(f"{first} holds clip {clip.name!r} (animation {rec.get('index')}); {asset.name} has no such "
                     f"clip; {_clip_list(asset)}")


def _one_frame(asset, clip: Clip, first: str) -> None:
    """None (the rest pose: the meshes, which hold the replay's one frame), where ``asset``, a
    gltfbake glTF without animations, is a replay of one frame of ``clip``'s clip (it records
    which); a VAT's mesh (it records no clip) or a frame of another clip is a usage error."""
    record = asset.gltf.asset["extras"]["gltfbake"]  # (is_replay: a dict)
    clips = record.get("clips") if record.get("frames") == 1 else None
    recorded = [c.get("name") for c in clips if isinstance(c, dict)] if isinstance(clips, list) else []
    if clip.name is None or clip.name in recorded:
        return None
    holds = f"it holds one frame of clip {recorded[0]!r}" if recorded else "its clips: none"
    raise UsageError(f"{asset.name} has no clip named {clip.name!r} (the clip {first} holds); {holds}")


def source_clip(asset, clip: Clip, override, first: str, max_output_gb: float) -> Clip:
    """``asset`` baked at ``clip``'s times, keyed as the source it was made from (a replay's
    meshes name their source primitives)."""
    result = bake_positions(asset, source_animation(asset, clip, override, first), clip.times, clip.settings,
                            max_output_gb)
    prims, tris, info = {}, {}, {}
    for key, bp in result.primitives.items():
        extras = asset.gltf.meshes[bp.mesh].extras or {}
        source = (extras.get("gltfbake") or {}).get("source") if isinstance(extras, dict) else None
        prims[source or key], tris[source or key], info[source or key] = bp.positions, bp.indices, bp.info
    return Clip(clip.label, result.times, prims, clip.animation, tris, info=info)


def load_any(path, times=None, animation=FIRST_CLIP) -> tuple[np.ndarray, dict]:
    """(times, {key: positions}) from an NPZ, or from a glTF/GLB baked at ``times``."""
    path = os.fspath(path)
    if path.lower().endswith(".npz"):
        return load_npz(path)
    from ..api import load

    asset = load(path)
    override = None if animation is FIRST_CLIP else animation
    clip = source_clip(asset, Clip(None, times, {}), override, "", MAX_OUTPUT_GB)
    return clip.times, clip.positions


def pair_clips(first: list, second: list, animation, names=("the first", "the second")) -> tuple:
    """([(clip of the first, clip of the second)], problems) for two NPZs: one clip against the
    same clip of the other, all clips when both hold several (one side's clips are a problem)."""
    a = [select_clip(first, animation, names[0])] if animation is not None and first[0].label is not None else first
    b = [select_clip(second, animation, names[1])] if animation is not None and second[0].label is not None else second
    if len(a) == 1 and len(b) == 1:
        return [(a[0], b[0])], []
    if len(a) == 1 or len(b) == 1:
        one, many, swap = (a[0], b, False) if len(a) == 1 else (b[0], a, True)
        other = select_clip(many, one.name, names[0] if swap else names[1])
        return [(other, one) if swap else (one, other)], []
    by_name = {c.name: c for c in b}
    pairs = [(c, by_name[c.name]) for c in a if c.name in by_name]
    problems = [f"clip {c.name}: only in {names[0]}" for c in a if c.name not in by_name]
    problems += [f"clip {c.name}: only in {names[1]}" for c in b if c.name not in {x.name for x in a}]
    return pairs, problems


def compare_files(first, second, animation=None, match: str = "index", tolerance: float = COMPARE_TOLERANCE,
                  max_output_gb: float = MAX_OUTPUT_GB, asset=None) -> tuple:
    """(:class:`Report`, [(clip of ``first``, clip of ``second``)]) of the NPZ ``first`` against
    ``second`` (an NPZ, or a glTF/GLB evaluated at each clip's times, loaded once: ``asset``
    where the caller has loaded it already); ``animation``
    (``-a``): the one clip to compare of a side holding several, the clip of a source to
    evaluate."""
    first, second = os.fspath(first), os.fspath(second)
    clips = read_npz(first, max_output_gb)
    left = max_output_gb - sum(_held(c) for c in clips) / 2**30  # one limit for all that compare holds
    if second.lower().endswith(".npz"):
        others = read_npz(second, max(left, 1e-9))
        if animation is not None and clips[0].label is None and others[0].label is None:
            raise UsageError("-a/--animation selects a clip of a bake of several clips or of a glTF/GLB; "
                             f"{os.path.basename(first)} and {os.path.basename(second)} hold one clip each")
        pairs, problems = pair_clips(clips, others, animation, (os.path.basename(first), os.path.basename(second)))
    else:
        from ..api import load

        asset = asset if asset is not None else load(second)
        if animation is not None and clips[0].label is not None:
            clips = [select_clip(clips, animation, os.path.basename(first))]
        pairs, problems = [], []
        for c in clips:
            pairs.append((c, source_clip(asset, c, animation, os.path.basename(first), max(left, 1e-9))))
            left -= _held(pairs[-1][1]) / 2**30
    rep = Report(problems=list(problems))
    for a, b in pairs:
        prefix = "" if a.label is None else f"{a.label}/"
        if match != "index":
            rep.notes += _pair_primitives(a, b, prefix)
        rep.extend(diff(a.times, a.positions, b.times, b.positions, match, tolerance, prefix))
    return rep, pairs


def _held(clip: Clip) -> int:
    return sum(p.nbytes for p in clip.positions.values()) + sum(np.asarray(t).nbytes for t in clip.triangles.values())


def _info(clip: Clip, key: str, name: str):
    """A field of a primitive's description: a manifest's dict, or the bake's own record."""
    i = clip.info.get(key)
    return i.get(name) if isinstance(i, dict) else getattr(i, name, None)


def _pair_primitives(a: Clip, b: Clip, prefix: str) -> list:
    """Give primitives of ``b`` whose key ``a`` lacks the key of ``a``'s primitive they are
    (a file rewritten by gltfpack renumbers its nodes): by node name and primitive index, by
    mesh name and primitive index where those are unique, else the one left on each side.
    Returns a note per pair."""
    notes = []
    for field_name in ("node_name", "mesh_name", None):
        only_a, only_b = sorted(set(a.positions) - set(b.positions)), sorted(set(b.positions) - set(a.positions))
        if not only_a or not only_b:
            break
        if field_name is None:
            pairs = [(only_a[0], only_b[0])] if len(only_a) == len(only_b) == 1 else []
        else:
            def name(clip, k, field_name=field_name):
                value = _info(clip, k, field_name)
                return (value, _info(clip, k, "primitive")) if value else None

            na, nb = [name(a, k) for k in only_a], [name(b, k) for k in only_b]
            pairs = [(ka, only_b[nb.index(x)]) for ka, x in zip(only_a, na)
                     if x is not None and na.count(x) == 1 and nb.count(x) == 1]
        for ka, kb in pairs:
            b.positions[ka] = b.positions.pop(kb)
            if kb in b.triangles:
                b.triangles[ka] = b.triangles.pop(kb)
            how = f"by its {field_name.replace('_', ' ')}" if field_name else "the one left on each side"
            notes.append(f"{prefix}{ka}: paired with {kb} of the second ({how})")
    return notes


# -- the differences -------------------------------------------------------------------------------

def diff(times_a, a: dict, times_b, b: dict, match: str = "index", tolerance: float = COMPARE_TOLERANCE,
         prefix: str = "") -> Report:
    """The :class:`Report` of positions ``a`` against ``b`` ({key: [F, V, 3]}).  ``match``:
    pair vertices by index, by where they are and how they move (nearest), or by index where
    the shapes agree (auto); ``prefix`` goes before every key (a clip's label)."""
    if match not in MATCHES:
        raise ValueError(f"match must be one of {', '.join(MATCHES)}, not {match!r}")
    rep = Report()
    if len(times_a) != len(times_b):
        rep.problems.append(f"{prefix}times differ: {len(times_a)} vs {len(times_b)} samples")
        return rep
    off = np.flatnonzero(~np.isclose(times_a, times_b, rtol=0, atol=1e-6))
    if off.size:  # (as many samples, at other times: "5 vs 5 samples" said nothing)
        k = int(off[0])
        rep.problems.append(f"{prefix}times differ from sample {k} on ({off.size} of {len(times_a)}): "
                            f"{float(times_a[k]):.9g} s vs {float(times_b[k]):.9g} s")
        return rep
    rep.problems += [f"{prefix}{key}: only in the first" for key in sorted(set(a) - set(b))]
    rep.problems += [f"{prefix}{key}: only in the second" for key in sorted(set(b) - set(a))]
    for key in sorted(set(a) & set(b)):
        pa, pb = a[key], b[key]
        if match == "index" or (match == "auto" and pa.shape == pb.shape):
            if pa.shape != pb.shape:
                rep.problems.append(f"{prefix}{key}: shapes differ, {pa.shape} vs {pb.shape} (--match auto pairs "
                                    "vertices by position)")
                continue
            rep.primitives.append(_diff_one(prefix + key, times_a, pa, pb))
        else:
            p, problems, rep.pairing[prefix + key] = _diff_matched(prefix + key, times_a, pa, pb, tolerance)
            rep.primitives.append(p)
            rep.problems += problems
    return rep


def diagonal(p) -> float:
    """The bounding-box diagonal of the finite positions of ``p`` [F, V, 3] (0 if none)."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    step = max(1, (8 << 20) // max(1, p.shape[1] * 24))
    for s in range(0, len(p), step):
        c = p[s:s + step]
        if not c.size:
            continue
        # per axis: a strided reduction over one component is many times faster than min(axis=(0, 1))
        c_lo = np.array([c[..., i].min() for i in range(3)], np.float64)
        c_hi = np.array([c[..., i].max() for i in range(3)], np.float64)
        if not (np.isfinite(c_lo).all() and np.isfinite(c_hi).all()):  # (rare) leave the non-finite rows out
            c = np.asarray(c, np.float64).reshape(-1, 3)
            c = c[np.isfinite(c).all(1)]
            if not len(c):
                continue
            c_lo, c_hi = c.min(0), c.max(0)
        lo, hi = np.minimum(lo, c_lo), np.maximum(hi, c_hi)
    return float(np.linalg.norm(hi - lo)) if np.all(hi >= lo) else 0.0


def _chunk_errors(ca, cb, paired):
    """(distances [f, V] with -1 where not compared, the compared mask or None for all, the
    finite masks of ``ca`` and ``cb`` or None when all are finite) of one chunk."""
    with np.errstate(invalid="ignore", over="ignore"):
        d = ca - cb
        sq = np.einsum("fvi,fvi->fv", d, d)
    if paired is None and np.isfinite(sq).all():  # the usual case: one pass, no masks
        return np.sqrt(sq), None, None, None
    fa, fb = np.isfinite(ca).all(-1), np.isfinite(cb).all(-1)
    good = fa & fb if paired is None else fa & fb & paired
    return np.where(good, np.sqrt(np.where(good, sq, 0.0)), -1.0), good, fa, fb


def _diff_one(key, times, pa, pb, order=None, diag=None) -> PrimDiff:
    """Errors of one primitive [F, V, 3], in float64 a chunk of frames at a time (the float64
    copies of whole bakes would double what compare holds).  ``order``: the vertex of ``pb``
    paired with each of ``pa``'s (-1: none; those are left out).  A position that is not finite
    on either side is counted, and left out of the maximum and RMS."""
    diag = (diagonal(pa) or diagonal(pb)) if diag is None else diag  # (pa's, unless none of it is finite)
    scale = diag if diag > 0 else 1.0
    worst, where, total, good_n, first_bad = -1.0, (0, 0), 0.0, 0, None
    bad = {"first": 0, "second": 0}
    paired = None if order is None else order >= 0
    step = max(1, (8 << 20) // max(1, pa.shape[1] * 24, pb.shape[1] * 12))
    for s in range(0, len(pa), step):
        ca = np.asarray(pa[s:s + step], np.float64)
        raw_b = np.asarray(pb[s:s + step], np.float64)
        cb = raw_b if order is None else raw_b[:, np.maximum(order, 0)]
        err, good, fa, fb = _chunk_errors(ca, cb, paired)
        if good is None:
            total += float(np.sum(np.square(err)))
            good_n += err.size
        else:
            bad["first"] += int((~fa).sum())
            bad["second"] += int((~(fb if order is None else np.isfinite(raw_b).all(-1))).sum())
            if first_bad is None and not (fa & fb).all():
                f, v = (int(i) for i in np.unravel_index(int(np.argmin(fa & fb)), fa.shape))
                first_bad = {"frame": s + f, "vertex": v, "time": float(times[s + f]), "a": ca[f, v].tolist(),
                             "b": cb[f, v].tolist()}
            total += float(np.sum(np.square(err[good])))
            good_n += int(good.sum())
        if err.size and err.max() > worst:
            worst = float(err.max())
            f, v = (int(i) for i in np.unravel_index(int(np.argmax(err)), err.shape))
            where = (s + f, v)
    f, v = where
    n = pa.shape[0] * pa.shape[1]
    vb = None if order is None else int(order[v]) if n else None
    a_, b_ = (pa[f, v].tolist(), pb[f, vb if vb is not None and vb >= 0 else v].tolist()) if n and pb.size else ([], [])
    return PrimDiff(key, worst / scale if good_n else None, math.sqrt(total / good_n) / scale if good_n else None,
                    f, v, float(times[f]) if len(times) else 0.0, a_, b_, diag, vb, bad, first_bad)


# -- vertices paired by where they are and how they move -----------------------------------------

_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], np.int64)


def _candidates(qa: np.ndarray, qb: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(ia, ib): every pair of a point of ``qa`` [Na, 3] and one of ``qb`` [Nb, 3] within
    ``radius`` of each other, found through a grid of cells ``radius`` wide (each point's 27
    neighbouring cells hold every point within ``radius``), sorted and searched, not a tree."""
    lo = np.minimum(qa.min(0), qb.min(0))
    extent = float(np.max(np.maximum(qa.max(0), qb.max(0)) - lo))
    cell = max(radius, extent / 2**20, 1e-300)  # at most 2**20 cells an axis: keys fit in int64
    ca, cb = (np.floor((q - lo) / cell).astype(np.int64) + 1 for q in (qa, qb))
    n = int(max(ca.max(), cb.max())) + 2

    def key(c):
        return (c[:, 0] * n + c[:, 1]) * n + c[:, 2]

    order = np.argsort(key(cb), kind="stable")
    cells, first, per_cell = np.unique(key(cb)[order], return_index=True, return_counts=True)
    # A neighbouring cell's key is the point's key plus a constant, so the points sorted once by
    # key stay sorted for every offset (sorted queries search many times faster).
    by_key = np.argsort(key(ca), kind="stable")
    sorted_a = key(ca)[by_key]
    ia_all, ib_all, count = [], [], 0
    for off in _OFFSETS:
        k = sorted_a + int((off[0] * n + off[1]) * n + off[2])
        at = np.minimum(np.searchsorted(cells, k), len(cells) - 1)
        hits = np.where(cells[at] == k, per_cell[at], 0)
        count += int(hits.sum())
        if count > MAX_PAIRS:
            raise UsageError(f"too many vertices lie within the tolerance of each other to pair them (over "
                             f"{MAX_PAIRS:,} pairs): use --match index or a smaller --tolerance")
        ia = np.repeat(by_key, hits)
        ib = order[np.repeat(first[at] - np.cumsum(hits) + hits, hits) + np.arange(int(hits.sum()))]
        near = np.sum(np.square(qa[ia] - qb[ib]), axis=1) <= radius * radius
        ia_all.append(ia[near])
        ib_all.append(ib[near])
    return np.concatenate(ia_all), np.concatenate(ib_all)


def match_vertices(pa, pb, radius: float) -> np.ndarray:
    """For each vertex of ``pa`` [F, Va, 3], the vertex of ``pb`` [F, Vb, 3] within ``radius``
    of it at the first frame whose trajectory is closest (summed squared distance over up to
    TRAJECTORY_FRAMES frames spread over the bake); -1 where none is within ``radius`` (or
    either position is not finite)."""
    out = np.full(pa.shape[1], -1, np.int64)
    if not len(pa) or not pa.shape[1] or not pb.shape[1]:
        return out
    qa, qb = np.asarray(pa[0], np.float64), np.asarray(pb[0], np.float64)
    oka, okb = np.flatnonzero(np.isfinite(qa).all(1)), np.flatnonzero(np.isfinite(qb).all(1))
    if not len(oka) or not len(okb):
        return out
    ia, ib = _candidates(qa[oka], qb[okb], radius)
    ia, ib = oka[ia], okb[ib]
    frames = np.unique(np.round(np.linspace(0, len(pa) - 1, min(len(pa), TRAJECTORY_FRAMES))).astype(np.int64))
    # each vertex's trajectory as one row [V, S * 3]: the pairs gather whole rows
    ta, tb = (np.asarray(p[frames], np.float64).transpose(1, 0, 2).reshape(p.shape[1], -1) for p in (pa, pb))
    cost = np.empty(len(ia))
    step = max(1, (8 << 20) // (len(frames) * 24))
    for s in range(0, len(ia), step):
        with np.errstate(invalid="ignore", over="ignore"):
            d = np.square(ta[ia[s:s + step]] - tb[ib[s:s + step]]).sum(axis=1)
        cost[s:s + step] = np.where(np.isfinite(d), d, np.inf)
    best = np.lexsort((ib, cost, ia))  # per vertex of pa the cheapest (ties: the lower vertex of pb)
    first = np.ones(len(best), bool)
    first[1:] = ia[best][1:] != ia[best][:-1]
    out[ia[best][first]] = ib[best][first]
    return out


def _unmatched(order: np.ndarray, which: str, other: str, positions) -> str | None:
    missing = np.flatnonzero(order < 0)
    if not len(missing):
        return None
    v = int(missing[0])
    return (f"{len(missing)} of {len(order)} vertices of {which} have no vertex of {other} within the tolerance at "
            f"the first frame (first: vertex {v} at {_v(np.asarray(positions[0, v], np.float64))})")


def _diff_matched(key, times, pa, pb, tolerance) -> tuple:
    """A :class:`PrimDiff` of vertices paired by :func:`match_vertices` both ways (the worse
    of the two directions is reported), and what could not be paired."""
    diag = diagonal(pa) or diagonal(pb)
    radius = max(tolerance, 1e-7) * (diag if diag > 0 else 1.0)
    forward, backward = match_vertices(pa, pb, radius), match_vertices(pb, pa, radius)
    p = _diff_one(key, times, pa, pb, forward, diag)
    back = _diff_one(key, times, pb, pa, backward, diag)
    if back.max_rel is not None and (p.max_rel is None or back.max_rel > p.max_rel):
        assert back.vertex_b is not None  # paired by ``backward`` and there are vertices (max_rel is set)
        p.max_rel, p.frame, p.time = back.max_rel, back.frame, back.time
        p.vertex, p.vertex_b, p.a, p.b = back.vertex_b, back.vertex, back.b, back.a
    if back.rms_rel is not None and (p.rms_rel is None or back.rms_rel > p.rms_rel):
        p.rms_rel = back.rms_rel
    problems = [f"{key}: {m}" for m in (_unmatched(forward, "the first", "the second", pa),
                                        _unmatched(backward, "the second", "the first", pb)) if m]
    return p, problems, forward


# -- reports ----------------------------------------------------------------------------------------

def _prim_line(p: PrimDiff, tolerance: float) -> str:
    mark = "ok  " if p.ok(tolerance) else "FAIL"
    where = "" if p.vertex_b is None or p.vertex_b == p.vertex else f" (vertex {p.vertex_b} of the second)"
    text = f"{mark} {p.key}: "
    bad = {k: n for k, n in p.non_finite.items() if n}
    if bad:
        fb = p.first_non_finite
        assert fb is not None  # _diff_one records the first position it counts as not finite
        text += ("not finite: " + " and ".join(f"{n} position{'s' * (n > 1)} of the {k}" for k, n in bad.items()) +
                 " (first at frame "
                 f"{fb['frame']} (t = {fb['time']:.6g} s), vertex {fb['vertex']}: {_v(fb['a'])} vs {_v(fb['b'])}); ")
        if p.max_rel is None:
            return text + "no vertex is finite on both sides"
        text += "where both are finite: "
    return text + (f"max {p.max_rel:.3g}, rms {p.rms_rel:.3g} of the diagonal ({p.diagonal:.4g}); worst at frame "
                   f"{p.frame} (t = {p.time:.6g} s), vertex {p.vertex}{where}: {_v(p.a)} vs {_v(p.b)}")


def format_report(rep: Report, tolerance: float, name_a="A", name_b="B") -> str:
    lines = [f"note {m}" for m in rep.notes] + [_prim_line(p, tolerance) for p in rep.primitives]
    lines += [f"FAIL {m}" for m in rep.problems]
    if not rep.primitives:
        lines.append(f"{name_a} vs {name_b}: NOT comparable")
        return "\n".join(lines)
    verdict = "within" if rep.ok(tolerance) else "NOT within"
    notes = [f"max {rep.max_rel:.3g}" if rep.max_rel is not None else "no position finite on both sides"]
    if rep.non_finite:
        notes.append(f"{rep.non_finite} position{'s' * (rep.non_finite > 1)} not finite")
    if rep.problems:
        notes.append(f"{len(rep.problems)} problem{'s' if len(rep.problems) > 1 else ''}")
    lines.append(f"{name_a} vs {name_b}: {verdict} {tolerance:g} of the diagonal ({'; '.join(notes)})")
    return "\n".join(lines)


def _v(x) -> str:
    return "(" + ", ".join(f"{c:.6g}" for c in x) + ")"


def _finite(x):
    """``x`` with every float that JSON cannot hold (NaN, inf) as None."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def to_json(rep: Report, tolerance: float) -> str:
    """The report as JSON (strict: a position that is not finite is null, and counted in
    ``non_finite``)."""
    return json.dumps(_finite(rep.as_dict(tolerance)), indent=1, sort_keys=True, allow_nan=False)


# -- pictures (compare --plot, the pytest plugin) --------------------------------------------------

def _badness(p: PrimDiff) -> tuple:
    return (sum(p.non_finite.values()) > 0, -1.0 if p.max_rel is None else p.max_rel)


def plottable(rep: Report, pairs: list) -> tuple[Clip, Clip, dict] | str:
    """(clip of the first, clip of the second, {key: pairing or None}) to draw, the clip
    holding the worst primitive; or a sentence saying why there is nothing to draw."""
    if not rep.primitives:
        return "nothing comparable to draw" + (f": {rep.problems[0]}" if rep.problems else "")
    worst = max(rep.primitives, key=_badness)
    for a, b in pairs:
        prefix = "" if a.label is None else f"{a.label}/"
        keys = [p.key[len(prefix):] for p in rep.primitives
                if p.key.startswith(prefix) and p.key[len(prefix):] in a.positions]
        if worst.key[len(prefix):] not in keys:
            continue
        for k in keys:
            order = rep.pairing.get(prefix + k)
            tris = a.triangles.get(k, b.triangles.get(k) if order is None else None)
            if tris is None:
                return f"{prefix}{k} has no indices member to draw it with"
            tris = np.asarray(tris, np.int64)
            if tris.ndim != 2 or tris.shape[1:] != (3,) or (tris.size and (tris.min() < 0 or
                                                                            tris.max() >= a.positions[k].shape[1])):
                return f"{prefix}{k}/indices name vertices it does not have"
            a.triangles[k] = tris
        return a, b, {k: rep.pairing.get(prefix + k) for k in keys}
    return "nothing comparable to draw"


def _drawable(pa, pb, order, diag: float) -> tuple:
    """(positions [F, V, 3] to draw, error [F, V] relative to ``diag``) of one primitive: a
    vertex not finite on one side is drawn where the other has it, and, like a vertex that has
    no pair, coloured as the worst error (it is a mismatch); where neither is finite, at the
    centre of the finite ones."""
    a = np.asarray(pa, np.float64)
    b = np.asarray(pb if order is None else np.asarray(pb)[:, np.maximum(order, 0)], np.float64)
    # [F, V] arrays (asarray: numpy's stubs allow .all() a scalar, which it is only without an axis)
    fa, fb = np.asarray(np.isfinite(a).all(-1)), np.asarray(np.isfinite(b).all(-1))
    with np.errstate(invalid="ignore", over="ignore"):
        rel = np.linalg.norm(np.where((fa & fb)[..., None], a - b, 0.0), axis=-1) / (diag if diag > 0 else 1.0)
    ok = fa & fb & (True if order is None else (order >= 0)[None, :])
    top = float(rel[ok].max()) if ok.any() else 0.0
    rel = np.where(ok, rel, top if top > 0 else 1.0)
    centre = a[fa].mean(0) if fa.any() else b[fb].mean(0) if fb.any() else np.zeros(3)
    pos = np.where(fa[..., None], a, np.where(fb[..., None], b, centre))
    return pos, rel


def visible_view(frames, rel: dict, per_frame: np.ndarray, size: int = 256) -> str:
    """The view (front, side, top) whose drawing of the worst frame shows the largest error: the
    first that shows at least 95% of it, else the one that shows the most (a vertex hidden
    behind the mesh shows nothing)."""
    from ..render.raster import VIEWS, Camera, rasterize

    f = int(np.argmax(per_frame))
    keys = list(rel)
    top = max(float(rel[k][f].max(initial=0.0)) for k in keys) or 1.0
    points = np.concatenate([frames.positions[k][f] for k in keys])
    offsets = np.cumsum([0] + [frames.positions[k].shape[1] for k in keys])
    tris = np.concatenate([frames.triangles[k] + o for k, o in zip(keys, offsets)])
    shade = np.concatenate([rel[k][f] for k in keys]) / top * 255.0
    corners = np.zeros((len(tris), 3, 3))
    corners[:, :, 0] = shade[tris]  # the error, interpolated across each triangle as the picture colours it
    shown = {}
    for view in VIEWS:
        image, _ = rasterize(Camera(frames.bounds(), size, size, view).project(points), tris, corners, size, size,
                             (0, 0, 0))
        shown[view] = int(image[..., 0].max())
        if shown[view] >= 0.95 * 255:
            return view
    return max(VIEWS, key=lambda v: shown[v])


def difference_picture(a: Clip, b: Clip, keys: dict, path, view: str = "auto", title: str = "") -> str:
    """Write ``path`` (PNG): the error map of ``a`` against ``b`` over ``keys`` ({key: the
    second's vertex for each of the first's, or None for the same index}), as ``compare
    --plot`` draws it, from ``view`` (auto: one that shows the worst vertex); returns the view."""
    from ..render.preview import Frames, error_map

    positions, rel = {}, {}
    for k, order in keys.items():
        positions[k], rel[k] = _drawable(a.positions[k], b.positions[k], order, diagonal(a.positions[k]))
    per_frame = np.max([r.max(axis=1, initial=0.0) for r in rel.values()], axis=0)
    frames = Frames(a.times, positions, {k: np.asarray(a.triangles[k], np.int64) for k in keys})
    if view == "auto":
        view = visible_view(frames, rel, per_frame)
    error_map(frames, rel, per_frame, path, view=view, title=f"{title}  ({view} view)" if title else f"{view} view")
    return view

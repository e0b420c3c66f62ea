"""glTF / GLB output that replays the bake as a standard skin (``replay="skin"``): at most four
influences per vertex, which every engine's linear blend skinning plays.

Per group of primitives moved by the same joints (one source skin in world space; a rigid
primitive is one joint, its node): a root node holding one node per source joint, whose TRS is
animated at the baked times (one animation per clip; LINEAR, or STEP), and one skin over them
with the source's inverse bind matrices.  Per primitive: one mesh at a root node with that skin,
POSITION/NORMAL the rest pose, JOINTS_0 (unsigned byte, or short past 256 joints) and WEIGHTS_0
(float, summing to one), and the attributes, indices and materials the morph replay carries over.
The weights are solved by :mod:`gltfbake.compact.skinfit` against the joint matrices the file's
own float32 keys make, and the error is measured the same way at every baked frame and vertex.

With ``bones`` N, the joints are N new rigid bones per primitive instead (each primitive its own
skin, identity inverse binds), fitted to the baked frames by :mod:`gltfbake.compact.ssdr`; their
weights are then solved and measured as above.
"""
from __future__ import annotations

import time

import numpy as np

from .. import __version__
from ..compact import skinfit
from ..engine.frames import Skeleton
from ..errors import ParameterError, UsageError
from ..gltf.builder import GltfBuilder
from ..gltf.spec import ARRAY_BUFFER
from . import SkinReport
from .gltf import Materials, check_times, clip_name, exact_size, replay_mesh, still_channel


def _clips(bakes) -> list:
    return bakes if isinstance(bakes, list) else [(None, bakes)]


def _tracks(bakes, skeletons: dict, groups: dict) -> dict:
    """{group: (translations [F, J, 3], rotations [F, J, 4], scales [F, J, 3]) float32} of every
    clip's frames one after the other: each joint's transform in the bake's space as TRS."""
    parts: dict = {g: [] for g in groups}
    for _, bake in bakes:
        step = max(1, bake.chunk_frames())
        for s in range(0, len(bake.times), step):  # one evaluation of the chunk for every group
            with np.errstate(over="ignore", invalid="ignore"):  # (a transform past range is refused below, in one line)
                worlds = bake.joint_worlds(s, min(len(bake.times), s + step))
            for g, keys in groups.items():
                parts[g].append(worlds[keys[0]])
    out = {}
    for g, got in parts.items():
        worlds = np.concatenate(got)
        _check_storable(bakes, skeletons[groups[g][0]], worlds)
        t, q, sc = skinfit.trs(worlds)
        out[g] = (t, skinfit.continuous(q).astype(np.float32), sc)
    return out


def _check_storable(bakes, skeleton, worlds) -> None:
    """Refuse joint transforms [F, J, 4, 4] a glTF node cannot hold (not finite, or past
    float32), naming the first such joint and time: JSON has no Infinity and NaN."""
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~(np.isfinite(worlds) & (np.abs(worlds) <= np.finfo(np.float32).max)).all(axis=(2, 3))
    if bad.any():
        f, j = (int(i[0]) for i in np.nonzero(bad))
        times = np.concatenate([bk.times for _, bk in bakes])
        node = int(skeleton.joint_nodes[j])
        raise bakes[0][1].input.error(f"joint {skeleton.names[j]!r} has a transform at {times[f]:g} s that is not finite "
                                      "or past float32's range: a skinned replay cannot store it", f"/nodes/{node}")


MAX_BONES = 1024  # a decomposition's bones per primitive at most (JOINTS_0 as unsigned short)


def check_bones(bones) -> None:
    if bones is not None and not (isinstance(bones, (int, np.integer)) and not isinstance(bones, bool)
                                  and 1 <= bones <= MAX_BONES):
        raise ParameterError("{bones} must be a whole number of bones from 1 to {most}, not {value!r}", "bones",
                             most=MAX_BONES, value=bones)


def _gathered(bakes) -> dict:
    """{key: (positions [F, V, 3] float32, normals or None)} of every clip's frames one after
    the other (normals of the primitives with vertex normals)."""
    total = sum(len(bk.times) for _, bk in bakes)
    first = bakes[0][1]
    out = {pr.key: (np.empty((total, pr.geom.vertex_count, 3), np.float32),
                    np.empty((total, pr.geom.vertex_count, 3), np.float32) if first.normals and not pr.flat else None)
           for pr in first.prims}

    def keep(off, pr, sl, fr):
        pos, nrm = out[pr.key]
        pos[sl] = fr[0]
        if nrm is not None:
            nrm[sl] = fr[1]

    _passes(bakes, keep)
    return out


def _decomposed(bakes, bones: int) -> tuple[dict, dict, dict]:
    """(skeletons, groups, tracks) of N new rigid bones per primitive (:mod:`gltfbake.compact.ssdr`):
    each primitive its own skin, the bones' transforms its joints' and the bones that alone move
    each vertex best its candidates (ranked)."""
    from ..compact import ssdr

    positions = _gathered(bakes)
    skeletons, groups, tracks = {}, {}, {}
    for key, source in bakes[0][1].skeletons().items():
        pos, nrm = positions.pop(key)
        d = ssdr.decompose(pos, source.rest, bones, normals=nrm, rest_normals=source.rest_normals)
        b, c = d.transforms.shape[1], d.candidates.shape[1]
        group = ("bones", key)
        skeletons[key] = Skeleton(group, np.arange(b), tuple(f"bone{i}" for i in range(b)), np.tile(np.eye(4), (b, 1, 1)),
                                  d.candidates, np.tile(np.arange(c, 0, -1, dtype=np.float64), (len(d.candidates), 1)),
                                  source.rest, source.rest_normals)
        groups[group] = [key]
        t, q, sc = skinfit.trs(d.transforms)
        tracks[group] = (t, skinfit.continuous(q).astype(np.float32), sc)
    return skeletons, groups, tracks


def _passes(bakes, each) -> None:
    """Call ``each(offset, primitive, joint slice, frames)`` for every chunk of every clip's frames."""
    offset = 0
    for _, bake in bakes:
        for s, e, frames in bake.chunks(bake.chunk_frames()):
            for pr in bake.prims:
                each(offset, pr, slice(offset + s, offset + e), frames[pr.key])
        offset += len(bake.times)


def fit(bakes, skeletons: dict, groups: dict, play: dict) -> tuple[dict, dict]:
    """({key: (joints [V, 4], weights [V, 4])}, {key: :class:`~gltfbake.compact.skinfit.Measure`}):
    the weights solved over every baked frame, then measured at every frame and vertex."""
    group_of = {k: g for g, keys in groups.items() for k in keys}
    eqs = {}
    for key, sk in skeletons.items():
        cand, valid = skinfit.candidates(sk.joints, sk.weights)
        eqs[key] = skinfit.NormalEquations(_stored(sk.rest), cand, valid)
    _passes(bakes, lambda off, pr, sl, fr: eqs[pr.key].add(play[group_of[pr.key]][sl], fr[0]))
    fits, measures = {}, {}
    for key, sk in skeletons.items():
        joints, weights = eqs[key].solve()
        fits[key] = (joints, weights)
        normals = None if sk.rest_normals is None else _stored(sk.rest_normals)
        measures[key] = skinfit.Measure(_stored(sk.rest), normals, joints, skinfit.stored_weights(weights),
                                        threads=bakes[0][1].threads)
    eqs.clear()  # (the Gram matrices are the fit's largest arrays)

    def measure(off, pr, sl, fr):
        measures[pr.key].add(play[group_of[pr.key]][sl], fr[0], None if pr.flat else fr[1])

    _passes(bakes, measure)
    return fits, measures


def _stored(a: np.ndarray) -> np.ndarray:
    """``a`` as the file stores it (float32), in float64."""
    return np.asarray(a, np.float32).astype(np.float64)


def _skeleton_nodes(b: GltfBuilder, sk, track) -> tuple[int, list]:
    """(root node, joint nodes) of one group: its joints under one root, at their first pose."""
    t, q, s = (a[0] for a in track)
    joints = [b.node(name=sk.names[j], translation=t[j].tolist(), rotation=q[j].tolist(), scale=s[j].tolist())
              for j in range(len(sk.joint_nodes))]
    root = b.node(root=True, name="skeleton", children=joints)
    return root, joints


def _animations(b: GltfBuilder, bakes, groups: dict, tracks: dict, nodes: dict, interpolation: str) -> None:
    """One animation per clip: each joint's translation, rotation and scale at the clip's times
    (a channel whose every key in every clip is the node's own value is left out; a clip in
    which nothing moves keeps one such channel, so that it is still there, by its name).  A
    bake of one frame has none, as the morph replay."""
    if sum(len(bk.times) for _, bk in bakes) <= 1:
        return
    offset = 0
    for label, bake in bakes:
        f = len(bake.times)
        times = None
        samplers, channels = [], []
        for g in groups:
            for path, values in zip(("translation", "rotation", "scale"), tracks[g]):
                moving = np.any(values != values[:1], axis=(0, 2))
                for j in np.flatnonzero(moving):
                    if times is None:
                        times = b.accessor(np.asarray(bake.times, np.float32), minmax=True)
                    samplers.append({"input": times, "output": b.accessor(np.ascontiguousarray(values[offset:offset + f, j])),
                                     "interpolation": interpolation.upper()})
                    channels.append({"sampler": len(samplers) - 1, "target": {"node": nodes[g][j], "path": path}})
        if not samplers and groups:
            g = next(iter(groups))
            samplers, channels = still_channel(b, bake.times, tracks[g][0][offset:offset + f, 0], nodes[g][0],
                                               interpolation)
        offset += f
        b.add("animations", {"name": clip_name(label, bake), "samplers": samplers, "channels": channels})


def _report(skeletons, groups, measures, tolerance, exact, seconds, bones) -> SkinReport:
    errors = {k: m.max_error for k, m in measures.items()}
    angles = [m.max_angle for m in measures.values() if m.nrm is not None]
    rms = max((m.rms_error for m in measures.values()), default=0.0)
    return SkinReport(fit="refit" if bones is None else "decomposition", bones=bones, tolerance=tolerance,
                      skins=len(groups),
                      joints={k: len(sk.joint_nodes) for k, sk in skeletons.items()},
                      max_position_error=max(errors.values(), default=0.0), rms_position_error=rms,
                      max_normal_error_degrees=max(angles) if angles else None, errors=errors, exact_bytes=exact,
                      fit_seconds=seconds)


def check_tolerance(tolerance) -> None:
    if tolerance is not None and not (isinstance(tolerance, (int, float)) and np.isfinite(tolerance) and tolerance > 0):
        raise ParameterError("{tolerance} must be a positive fraction of the diagonal, not {value}", "tolerance",
                             value=tolerance)


def build_skin_document(bakes, tolerance: float | None = None, interpolation: str = "linear",
                        normals: bool = True, bones: int | None = None) -> tuple[GltfBuilder, SkinReport]:
    """The skinned replay of ``bakes`` (a Bake, or [(label, Bake)] of one asset): the builder and
    the fit's report.  On the source's joints, or (``bones``) on that many new bones per
    primitive; with ``tolerance``, a fit whose measured error is larger is refused."""
    bakes = _clips(bakes)
    if interpolation not in ("linear", "step"):
        raise UsageError(f"interpolation must be linear or step, not {interpolation!r}")
    check_tolerance(tolerance)
    check_bones(bones)
    check_times(bakes)
    start = time.perf_counter()
    if bones is None:
        skeletons = bakes[0][1].skeletons()
        groups: dict = {}
        for key, sk in skeletons.items():
            groups.setdefault(sk.group, []).append(key)
        tracks = _tracks(bakes, skeletons, groups)
    else:
        skeletons, groups, tracks = _decomposed(bakes, bones)
    play = {}
    for g, keys in groups.items():
        t, q, s = tracks[g]
        play[g] = skinfit.playback_matrices(t, q, s, skeletons[keys[0]].inverse_binds)
    fits, measures = fit(bakes, skeletons, groups, play)
    seconds = time.perf_counter() - start
    worst = max(m.max_error for m in measures.values())
    if tolerance is not None and worst > tolerance:
        on = "the source's joints" if bones is None else f"{bones} bone{'s' if bones != 1 else ''}"
        raise ParameterError("the skinned replay on {on} reaches {reached:.3g} of the diagonal at worst, more than "
                             "{tolerance} {value:g}: raise it%s, or drop it to write the best fit with its error "
                             "reported" % (", or more {bones}" if bones is not None else
                                           ", or give {bones} N (new bones for what the joints cannot carry, such as "
                                           "morph targets)"), "tolerance",
                             on=on, reached=worst, value=tolerance)
    report = _report(skeletons, groups, measures, tolerance, exact_size(bakes, interpolation, normals), seconds, bones)
    return _document(bakes, skeletons, groups, tracks, fits, interpolation, report), report


def _document(bakes, skeletons, groups, tracks, fits, interpolation, report) -> GltfBuilder:
    first = bakes[0][1]
    source = first.input
    b = GltfBuilder(generator=f"gltfbake {__version__}")
    mats = Materials(source, b)
    skins, nodes = {}, {}
    for g, keys in groups.items():
        sk = skeletons[keys[0]]
        root, nodes[g] = _skeleton_nodes(b, sk, tracks[g])
        skins[g] = b.add("skins", {"joints": nodes[g], "skeleton": root,
                                   "inverseBindMatrices": b.accessor(np.asarray(sk.inverse_binds, np.float32))})
    for pr in first.prims:
        sk = skeletons[pr.key]
        joints, weights = fits[pr.key]
        jtype = np.uint8 if len(sk.joint_nodes) <= 256 else np.uint16
        attrs = {"JOINTS_0": b.accessor(joints.astype(jtype), type="VEC4", target=ARRAY_BUFFER, minmax=False),
                 "WEIGHTS_0": b.accessor(skinfit.stored_weights(weights), target=ARRAY_BUFFER, minmax=False)}
        base = (np.asarray(sk.rest, np.float32), None if sk.rest_normals is None else np.asarray(sk.rest_normals, np.float32))
        node = replay_mesh(b, mats, pr, base, [], [], morph=False, attributes=attrs)
        b.gltf["nodes"][node]["skin"] = skins[sk.group]
    _animations(b, bakes, groups, tracks, nodes, interpolation)
    used = sorted(mats.extensions & source.extensions_used)
    if used:
        b.gltf["extensionsUsed"] = used
    b.gltf["asset"]["extras"] = {"gltfbake": {"input": source.name, "space": first.space,
                                              "frames": sum(len(bk.times) for _, bk in bakes), "skin": report.to_json(),
                                              **({"skinning": "dqs"} if first.skinning == "dqs" else {}),
                                              "clips": [{"name": clip_name(label, bk), "times_rule": bk.rule,
                                                         "frames": len(bk.times)} for label, bk in bakes]}}
    return b

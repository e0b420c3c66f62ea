"""Animation clips: channels and samplers read from the document, and evaluated at many times
at once (one ``searchsorted`` per channel, every interpolation vectorised over the sample times)."""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..gltf.model import POINTER
from ..gltf.spec import BYTE, FLOAT, SHORT, UNSIGNED_BYTE, UNSIGNED_SHORT, component_name
from .transforms import normalize, slerp

PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")


@dataclass
class Sampler:
    """Key times [n] (seconds; glTF says strictly increasing, :func:`locate` plays the files
    that are not) and values [n, c]; CUBICSPLINE keeps its in-tangents, values and out-tangents
    as ``values[n, 3, c]``."""

    times: np.ndarray
    values: np.ndarray
    interpolation: str = "LINEAR"

    def evaluate(self, t: np.ndarray, rotation: bool = False) -> np.ndarray:
        """Values [F, c] at times ``t`` [F]; outside the key range the first/last key holds."""
        keys = self.times
        t = np.asarray(t, np.float64)
        n = len(keys)
        cubic = self.interpolation == "CUBICSPLINE"
        vals = self.values[:, 1] if cubic else self.values
        if n == 1:
            out = np.broadcast_to(vals[0], (len(t),) + vals.shape[1:]).copy()
            return normalize(out) if rotation else out
        i, u = locate(keys, t)
        dt = keys[i + 1] - keys[i]
        if self.interpolation == "STEP":
            out = np.where((u < 1.0)[:, None], vals[i], vals[i + 1])
        elif self.interpolation == "LINEAR":
            if rotation:
                return slerp(vals[i], vals[i + 1], u)
            # (1 - u) a + u b, not a + u (b - a): exact at both ends of the interval
            out = (1.0 - u)[:, None] * vals[i] + u[:, None] * vals[i + 1]
        else:
            # glTF Appendix C: Hermite spline, tangents scaled by the key interval.
            u2, u3 = u * u, u * u * u
            h00 = 2 * u3 - 3 * u2 + 1
            h10 = u3 - 2 * u2 + u
            h01 = -2 * u3 + 3 * u2
            h11 = u3 - u2
            b_k = self.values[i, 2]
            a_k1 = self.values[i + 1, 0]
            out = (h00[:, None] * vals[i] + (h10 * dt)[:, None] * b_k
                   + h01[:, None] * vals[i + 1] + (h11 * dt)[:, None] * a_k1)
        return normalize(out) if rotation else out


def locate(keys: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The key interval ``i`` [F] and the fraction ``u`` [F] of the way from key i to key i+1 at
    each time, as three.js finds them: the interval with keys[i] <= t < keys[i+1], so among keys
    at equal times the last one holds from that time on (the first is the value reached just
    before it); where times go back, the first such interval in file order (three.js's search,
    played forward); before the first key the first holds, past the rest the last."""
    n = len(keys)
    if np.all(keys[1:] >= keys[:-1]):
        i = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, n - 2)
        hold = t >= keys[i + 1]  # also where keys i and i+1 are equal (the last key's time)
    else:
        i, hold = _first_intervals(keys, t)
    dt = keys[i + 1] - keys[i]
    u = np.divide(t - keys[i], dt, out=np.zeros_like(t), where=dt > 0)
    u = np.where(hold, 1.0, np.clip(u, 0.0, 1.0))
    return i, u


def _first_intervals(keys: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For keys whose times go back: the first i with keys[i] <= t < keys[i+1] (interval 0 at
    its start before the first key; the last interval at its end where none holds t)."""
    n, i, hold = len(keys), np.empty(len(t), np.intp), np.empty(len(t), bool)
    step = max(1, 2**22 // n)  # a [times, keys] mask per block, whatever the clip's length
    for a in range(0, len(t), step):
        tt = t[a:a + step, None]
        inside = (keys[:-1] <= tt) & (tt < keys[1:])
        found = inside.any(axis=1)
        before = tt[:, 0] < keys[0]
        i[a:a + step] = np.where(found & ~before, np.argmax(inside, axis=1), np.where(before, 0, n - 2))
        hold[a:a + step] = ~found & ~before
    return i, hold


@dataclass
class Channel:
    node: int
    path: str  # translation | rotation | scale | weights
    sampler: Sampler
    pointer: str = ""  # the channel's own JSON pointer, for messages
    target_pointer: str | None = None  # KHR_animation_pointer's target, when the channel uses one


@dataclass
class Clip:
    index: int | None
    name: str | None
    channels: list[Channel] = field(default_factory=list)
    ignored: list = field(default_factory=list)  # KHR_animation_pointer targets a bake does not move

    @property
    def start(self) -> float:
        return min((float(c.sampler.times[0]) for c in self.channels), default=0.0)

    @property
    def end(self) -> float:
        """The last key time over all channels: the clip's end, in absolute clip time (glTF has
        no clip start, so this is also what exporters and viewers call its duration)."""
        return max((float(c.sampler.times[-1]) for c in self.channels), default=0.0)

    def sampled(self, times: np.ndarray, nodes=None) -> "Samples":
        """Every node channel (translation, rotation, scale) evaluated at ``times``; with
        ``nodes`` (a set), only theirs.  Channels that share a sampler share its evaluation."""
        out, done = {}, {}
        for ch in self.channels:
            if ch.path == "weights" or (nodes is not None and ch.node not in nodes):
                continue
            key = (id(ch.sampler), ch.path == "rotation")
            if key not in done:
                done[key] = ch.sampler.evaluate(times, rotation=key[1])
            out[ch.node, ch.path] = done[key]
        return Samples(out)

    def key_times(self) -> np.ndarray:
        """The union of every channel's key times, sorted."""
        if not self.channels:
            return np.zeros(1)
        return np.unique(np.concatenate([c.sampler.times for c in self.channels]))


@dataclass
class Samples:
    """A clip's node channels sampled at a run of times: {(node, path): values [F, width]}.
    Sampled once for a whole bake and sliced per chunk, a clip with very many channels costs
    one evaluation per channel, not one per channel and chunk."""

    values: dict

    @property
    def nodes(self) -> set:
        return {node for node, _ in self.values}

    def frames(self, start: int, stop: int) -> "Samples":
        return Samples({k: v[start:stop] for k, v in self.values.items()})


def read_clip(doc, accessors, index: int) -> Clip:
    """Read animation ``index`` with every check the evaluation relies on."""
    gltf = doc.gltf
    anims = gltf.animations or []
    anim = anims[index]
    aptr = f"/animations/{index}"
    nodes = gltf.nodes or []
    cache: dict = {}  # sampler index: read; (index, path): shaped for a path
    clip = Clip(index=index, name=anim.name)
    seen: dict = {}
    mesh_channels: list = []
    for ci, ch in enumerate(anim.channels or []):
        cptr = f"{aptr}/channels/{ci}"
        target = ch.target
        if target is None:
            raise doc.error("channel has no target", cptr)
        path, node = target.path, target.node
        if path == "pointer":
            resolved = _pointer_target(doc, target.pointer, f"{cptr}/target/extensions/{POINTER}/pointer")
            if resolved is None:  # a material, camera, light...: nothing a bake moves
                clip.ignored.append(target.pointer)
                continue
            kind, index, path = resolved
            if kind == "meshes":
                mesh_channels.append((index, ci, cptr))
                continue
            node = index
        elif path not in ("translation", "rotation", "scale", "weights"):
            raise doc.error(f"unknown target path {path!r}", cptr + "/target/path")
        if node is None:
            continue  # the spec lets extensions target other objects; nothing to bake here
        if not isinstance(node, int) or not 0 <= node < len(nodes):
            raise doc.error(f"node {node!r} does not exist ({len(nodes)} nodes)", cptr + "/target/node")
        if (node, path) in seen:
            raise doc.error(f"channel {seen[(node, path)]} already animates node {node} {path}", cptr + "/target")
        seen[(node, path)] = ci
        clip.channels.append(Channel(node, path, _channel_sampler(doc, accessors, anim, ch, path, cache, aptr, cptr),
                                     cptr, target.pointer if target.path == "pointer" else None))
    _mesh_weight_channels(doc, accessors, anim, clip, mesh_channels, seen, cache, aptr)
    _warn_unordered(doc, cache, aptr)
    if clip.ignored:
        doc.warn(f"{len(clip.ignored)} {POINTER} channel(s) animate what a bake does not move "
                 f"({', '.join(sorted(set(clip.ignored))[:3])}{', ...' if len(set(clip.ignored)) > 3 else ''}); ignored",
                 aptr)
    return clip


def _warn_unordered(doc, samplers: dict, aptr: str) -> None:
    """One warning per clip for key times that do not strictly increase (glTF's MUST, which
    exporters break and viewers play: :func:`locate` says how).  ``samplers``: the clip's samplers
    as read, {index: sampler} (its (index, path) entries, the same samplers shaped for a
    channel, are not looked at twice)."""
    steps = {si: np.diff(samplers[si].times) for si in sorted(k for k in samplers if isinstance(k, int))}
    bad = [si for si, d in steps.items() if np.any(d <= 0)]
    if not bad:
        return
    kinds = [w for w, on in (("equal", any(np.any(steps[si] == 0) for si in bad)),
                             ("decreasing", any(np.any(steps[si] < 0) for si in bad))) if on]
    si = bad[0]
    k, times = int(np.argmax(steps[si] <= 0)), samplers[si].times
    doc.warn(f"{len(bad)} sampler(s) have key times that do not strictly increase ({' and '.join(kinds)}; first "
             f"{aptr}/samplers/{si}/input key {k + 1} at {times[k + 1]:.9g} s after {times[k]:.9g} s); played as "
             "three.js plays them: the last of equal keys holds from their time on, and where times go back, "
             "the first pair of keys around a time in file order", aptr)


_INDEX = re.compile(r"(0|[1-9][0-9]*)\Z")  # RFC 6901: ASCII digits, no leading zeros (str.isdigit takes more)
_ARRAYS = frozenset({"accessors", "animations", "buffers", "bufferViews", "cameras", "images", "materials",
                     "meshes", "nodes", "samplers", "scenes", "skins", "textures"})
# what KHR_animation_pointer may animate on a node or mesh; the rest of them is extensions
_ANIMATABLE = {"nodes": ("translation", "rotation", "scale", "weights"), "meshes": ("weights",)}


def _mesh_weight_channels(doc, accessors, anim, clip, mesh_channels, seen, cache, aptr) -> None:
    """/meshes/M/weights animates every instance of mesh M whose node has no weights channel of
    its own (the nodes of each mesh found in one pass over the nodes, not one per channel)."""
    if not mesh_channels:
        return
    instances: dict = {}
    for n, nd in enumerate(doc.gltf.nodes or []):
        instances.setdefault(nd.mesh, []).append(n)
    first: dict = {}
    for mesh, ci, cptr in mesh_channels:
        if mesh in first:
            raise doc.error(f"channel {first[mesh]} already animates mesh {mesh} weights", cptr + "/target")
        first[mesh] = ci
        sampler = _channel_sampler(doc, accessors, anim, anim.channels[ci], "weights", cache, aptr, cptr)
        for n in instances.get(mesh, ()):
            if (n, "weights") not in seen:
                seen[(n, "weights")] = ci
                clip.channels.append(Channel(n, "weights", sampler, cptr, f"/meshes/{mesh}/weights"))


def _pointer_target(doc, pointer, ptr: str):
    """("nodes", n, path) or ("meshes", m, "weights") for the pointers a bake evaluates; None
    for any other property (materials, cameras, lights, ...)."""
    if not isinstance(pointer, str) or not pointer.startswith("/"):
        raise doc.error(f"must be a JSON pointer string, not {pointer!r:.60}", ptr)
    tokens = pointer.split("/")
    if len(tokens) < 3 or tokens[1] not in _ARRAYS:
        return None
    if not _INDEX.match(tokens[2]):
        raise doc.error(f"{pointer!r:.80} indexes {tokens[1]} with {tokens[2]!r:.20}, not a JSON pointer index "
                        "(ASCII digits without leading zeros)", ptr)
    kind, index, rest = tokens[1], int(tokens[2]), "/".join(tokens[3:])
    if kind not in _ANIMATABLE or rest.startswith("extensions/"):
        return None
    count = len(getattr(doc.gltf, kind) or [])
    if index >= count:
        raise doc.error(f"{pointer} names {kind[:-1]} {index}, which does not exist ({count} {kind})", ptr)
    if rest not in _ANIMATABLE[kind]:
        raise doc.error(f"{pointer!r:.80} names no property KHR_animation_pointer animates on a {kind[:-1]} "
                        f"({', '.join(_ANIMATABLE[kind])} or its extensions)", ptr)
    return kind, index, rest


def _channel_sampler(doc, accessors, anim, ch, path: str, cache: dict, aptr: str, cptr: str) -> Sampler:
    """The channel's sampler read, shaped and checked for ``path``."""
    samplers = anim.samplers or []
    si = ch.sampler
    if not isinstance(si, int) or not 0 <= si < len(samplers):
        raise doc.error(f"sampler {si!r} does not exist ({len(samplers)} samplers)", cptr + "/sampler")
    if (si, path) in cache:  # shaped and checked for this path already (channels may share a sampler)
        return cache[si, path]
    if si not in cache:
        cache[si] = _read_sampler(doc, accessors, samplers[si], f"{aptr}/samplers/{si}")
    cache[si, path] = sampler = _shaped(doc, cache[si], path, f"{aptr}/samplers/{si}")
    return sampler


def _shaped(doc, sampler: Sampler, path: str, sptr: str) -> Sampler:
    if path == "weights":
        sampler = _reshape_weights(doc, sampler, sptr)
    else:
        width = PATH_WIDTH[path]
        n = len(sampler.times)
        per_key = 3 if sampler.interpolation == "CUBICSPLINE" else 1
        if sampler.values.shape != (n * per_key, width):
            raise doc.error(f"{path} needs {n * per_key} {width}-component outputs for {n} keys, "
                            f"sampler has {sampler.values.shape[0]} of {sampler.values.shape[1]}",
                            f"{sptr}/output")
        if per_key == 3:
            sampler = Sampler(sampler.times, sampler.values.reshape(n, 3, width), sampler.interpolation)
        if path == "rotation":
            keys = sampler.values[:, 1] if per_key == 3 else sampler.values
            norms = np.linalg.norm(keys, axis=-1)
            if np.any(norms < 1e-6):
                raise doc.error(f"rotation key {int(np.argmax(norms < 1e-6))} is a zero quaternion",
                                f"{sptr}/output")
    return sampler


def _read_sampler(doc, accessors, s, sptr: str) -> Sampler:
    interp = s.interpolation or "LINEAR"
    if interp not in INTERPOLATIONS:
        raise doc.error(f"unknown interpolation {interp!r}", sptr + "/interpolation")
    if s.input is None or s.output is None:
        raise doc.error("sampler needs both input and output", sptr)
    imeta = accessors.meta(s.input, sptr + "/input")
    if imeta.type != "SCALAR" or imeta.componentType != FLOAT:
        raise doc.error(f"input accessor {s.input} must be SCALAR float, is {imeta.type} of {component_name(imeta.componentType)}",
                        sptr + "/input")
    times = accessors.floats(s.input, sptr + "/input")[:, 0]
    if not np.all(np.isfinite(times)):
        raise doc.error(f"input accessor {s.input} has non-finite key times", sptr + "/input")
    if times[0] < 0:
        raise doc.error(f"key times of accessor {s.input} must not be negative (first key {times[0]:.9g})",
                        sptr + "/input")
    ometa = accessors.meta(s.output, sptr + "/output")
    if ometa.componentType != FLOAT and not (ometa.normalized and ometa.componentType in (BYTE, UNSIGNED_BYTE, SHORT,
                                                                                         UNSIGNED_SHORT)):
        raise doc.error(f"output accessor {s.output} must be float or normalized integer", sptr + "/output")
    values = accessors.floats(s.output, sptr + "/output")
    if not np.all(np.isfinite(values)):
        raise doc.error(f"output accessor {s.output} has non-finite values", sptr + "/output")
    n = len(times)
    per_key = 3 if interp == "CUBICSPLINE" else 1
    if interp == "CUBICSPLINE" and n < 2:
        raise doc.error("CUBICSPLINE needs at least 2 keys", sptr + "/input")
    if len(values) % (n * per_key):
        raise doc.error(f"output has {len(values)} elements, not a multiple of {n} keys"
                        + (" x 3 (CUBICSPLINE)" if per_key == 3 else ""), sptr + "/output")
    return Sampler(times, values, interp)


def _reshape_weights(doc, sampler: Sampler, sptr: str) -> Sampler:
    """Morph weights come as n*K scalars (x3 for CUBICSPLINE); give them shape [n, K]."""
    n = len(sampler.times)
    per_key = 3 if sampler.interpolation == "CUBICSPLINE" else 1
    flat = sampler.values.reshape(-1)
    k = flat.size // (n * per_key)
    if k * n * per_key != flat.size or k == 0:
        raise doc.error(f"weights output has {flat.size} values, not a multiple of {n} keys", sptr + "/output")
    values = flat.reshape(n, 3, k) if per_key == 3 else flat.reshape(n, k)
    return Sampler(sampler.times, values, sampler.interpolation)

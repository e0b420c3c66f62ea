"""glTF / GLB output that replays the bake with morph targets, in any viewer, with no skinning.

Per baked primitive: one mesh at a root node with identity transform; base POSITION/NORMAL =
the first frame; one morph target per frame holding the deltas from the base; one animation
whose ``weights`` channels switch the targets one-hot at the baked times, LINEAR between
consecutive frames (STEP with ``interpolation="step"``).  TEXCOORD_n, COLOR_n, indices and
materials (with their textures and images, embedded) are carried over.  A target whose deltas
are all exactly zero is an accessor with no data (zeros, by the spec); one with few moving
vertices is sparse where that is smaller.
"""
from __future__ import annotations

import json
import os
from typing import TYPE_CHECKING

import numpy as np

from .. import __version__
from ..gltf.builder import GltfBuilder
from ..gltf.spec import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT
from . import CompactReport, TargetAccessors, WriteReport, collector_paused
from ..io.atomic import atomic_file, pending_path
from ..errors import GltfError, UsageError
from ..gltf.source import MATERIAL_VALUES, Input
from ..skin import kernel

if TYPE_CHECKING:  # the compact planner is imported when a compact replay is asked for
    from ..compact.plan import CompactPlan, RegionTargets


def _delta_accessor(b: GltfBuilder, d: np.ndarray) -> tuple[int, str]:
    """The smallest exact encoding of one target's deltas [V, 3] float32."""
    v = len(d)
    moving = np.flatnonzero((d[:, 0] != 0) | (d[:, 1] != 0) | (d[:, 2] != 0))
    if len(moving) == 0:
        acc = {"componentType": FLOAT, "count": v, "type": "VEC3", "min": [0.0, 0.0, 0.0], "max": [0.0, 0.0, 0.0]}
        b.gltf["accessors"].append(acc)
        return len(b.gltf["accessors"]) - 1, "empty"
    if len(moving) * 16 < v * 12:  # index (4 bytes) + value (12) per moving vertex vs dense
        return b.sparse_accessor(v, moving, d[moving]), "sparse"
    return b.accessor(d, target=ARRAY_BUFFER), "dense"


_BLOCK_TARGETS_BELOW = 256 << 10  # bytes a target: smaller ones are written a chunk's block at a time
_ROWS_AT_ONCE = 1 << 20  # vertices of targets analysed at once: temporaries of 12 MB, below glibc's
# 32 MB mmap threshold, so reused from the heap chunk after chunk rather than fresh pages each time


class DeltaOverflow(ValueError):
    """A target's offsets past float32's range; ``row`` the first such row of its chunk."""

    def __init__(self, row: int):
        super().__init__(row)
        self.row = row


class _Deltas:
    """A chunk's targets ``d`` [f, V, 3] float32 made into accessors one by one (:meth:`accessor`
    of frame k is :func:`_delta_accessor` of ``d[k]``), with the per-frame work done for the
    whole chunk at once (which vertices move, the bounds): a many-primitive replay writes an
    accessor per primitive and frame.  The same accessors and bytes; a frame with a -0.0 in it
    takes the one-target path (which of two equal zeros a reduction returns may depend on its
    order)."""

    def __init__(self, d: np.ndarray, stats: tuple | None = None):
        """``stats``: :func:`gltfbake.skin.kernel.delta_stats` of ``d``'s rows, where the C module
        made them (no NaN in them); else they are found here with numpy."""
        self.d = d
        f, v = d.shape[:2]
        self.moving: np.ndarray | None = None  # (from the stats: found for a sparse target when it is made)
        if stats is not None:
            counts, lo, hi, flags = stats
            self.counts, self.odd = counts.tolist(), (flags != 0).tolist()
        else:
            self.moving = np.empty((f, v), bool)
            step = max(1, _ROWS_AT_ONCE // max(1, v))
            parts = [self._rows(d[i:i + step], self.moving[i:i + step]) for i in range(0, f, step)]
            self.counts = [n for p in parts for n in p[0]]
            self.odd = [o for p in parts for o in p[1]]
            lo, hi = np.concatenate([p[2] for p in parts]), np.concatenate([p[3] for p in parts])
        # the targets from ``block_from`` on are dense, with no -0.0 and finite bounds: they are one
        # block of accessors (GltfBuilder.dense_block)
        clean = ((np.asarray(self.counts, np.int64) * 16 >= v * 12) & ~np.asarray(self.odd, bool)
                 & np.isfinite(lo).all(axis=1) & np.isfinite(hi).all(axis=1))
        self.all_dense = d.dtype == np.float32 and d.flags.c_contiguous and all(n * 16 >= v * 12 for n in self.counts)
        blockable = d.dtype == np.float32 and d.flags.c_contiguous
        unclean = np.flatnonzero(~clean)
        self.block_from = (int(unclean[-1]) + 1 if len(unclean) else 0) if blockable else f
        self.bounds = lo, hi  # [n, 3] arrays (as lists for the accessors made one by one)
        self._lists: tuple | None = None
        # finite frames whose offsets from the base do not fit float32 (a vertex at -3e38 then
        # +3e38): no accessor can hold them, and glTF's JSON no infinite bound
        bad = np.flatnonzero(~(np.isfinite(lo).all(axis=1) & np.isfinite(hi).all(axis=1)))
        if len(bad):
            raise DeltaOverflow(int(bad[0]))

    @staticmethod
    def _rows(d: np.ndarray, moving: np.ndarray) -> tuple:
        """(moving counts, -0.0 flags, lows, highs) of some rows of ``d``, their moving vertices
        into ``moving``; from one transposed copy (numpy reduces a contiguous last axis fastest)."""
        f = len(d)
        # over every vertex: the zeros a sparse accessor leaves out count, as they do for it
        cols = np.ascontiguousarray(d.transpose(0, 2, 1))  # [f, 3, V]
        nonzero = cols != 0
        np.logical_or(nonzero[:, 0], nonzero[:, 1], out=moving)
        moving |= nonzero[:, 2]
        if d.dtype == np.float32:  # -0.0 is the one float32 of the sign bit alone
            odd = np.any(cols.reshape(f, -1).view(np.int32) == np.int32(-2**31), axis=1)
        else:
            odd = np.any(~nonzero.reshape(f, -1) & np.signbit(cols.reshape(f, -1)), axis=1)
        return np.count_nonzero(moving, axis=1).tolist(), odd.tolist(), cols.min(axis=2), cols.max(axis=2)

    def accessor(self, b: GltfBuilder, k: int) -> tuple[int, str]:
        d, v, n = self.d, self.d.shape[1], self.counts[k]
        if self._lists is None:
            self._lists = self.bounds[0].tolist(), self.bounds[1].tolist()
        lo, hi = self._lists
        if self.odd[k]:
            return _delta_accessor(b, d[k])
        if n == 0:
            acc = {"componentType": FLOAT, "count": v, "type": "VEC3", "min": [0.0, 0.0, 0.0], "max": [0.0, 0.0, 0.0]}
            b.gltf["accessors"].append(acc)
            return len(b.gltf["accessors"]) - 1, "empty"
        if n * 16 < v * 12:
            moving = self.moving[k] if self.moving is not None else (d[k] != 0).any(axis=1)
            idx = np.flatnonzero(moving)
            return b.sparse_accessor(v, idx, d[k, idx], bounds=(lo[k], hi[k])), "sparse"
        # dense: the frame's rows as they are (the builder's own: no one writes into them after);
        # a chunk with sparse frames copies its dense ones, so that it is not kept whole for them
        data = d[k] if self.all_dense else d[k].copy()
        acc = {"bufferView": b.view(data, ARRAY_BUFFER), "componentType": FLOAT, "count": v, "type": "VEC3",
               "min": lo[k], "max": hi[k]}
        b.gltf["accessors"].append(acc)
        return len(b.gltf["accessors"]) - 1, "dense"


def _subtract(pos: np.ndarray, base: np.ndarray, out: np.ndarray) -> tuple | None:
    """``out[:] = pos - base``, and :func:`gltfbake.skin.kernel.delta_stats` of ``out``'s rows in
    the same pass where the C module runs (None: numpy did the subtraction; so does a row with a
    NaN, whose stats :class:`_Deltas` finds with numpy)."""
    stats = kernel.delta_stats(pos, base, out)
    if stats is None:
        with np.errstate(over="ignore"):  # an offset past float32 is refused in one line (DeltaOverflow)
            np.subtract(pos, base, out=out)
    return None if stats is None or np.any(stats[3] & 2) else stats


def _interleaved(b: GltfBuilder, pos: np.ndarray, p0: np.ndarray, nrm: np.ndarray | None, n0, d=None) -> list:
    """[((position accessor, kind), normal accessor or None)] of a chunk's targets, the deltas of
    ``pos`` [f, V, 3] from ``p0`` (and of ``nrm`` from ``n0``, if given) side by side in one [f, 1
    or 2, V, 3] array (positions, then normals, of each frame: the order of their accessors):
    ``d`` if given (kept by the builder), else a new one."""
    f, c = len(pos), 1 if nrm is None else 2
    if d is None or d.shape != (f, c, *pos.shape[1:]):
        d = np.empty((f, c, *pos.shape[1:]), np.float32)
    parts = [_subtract(pos, p0, d[:, 0])] + ([] if nrm is None else [_subtract(nrm, n0, d[:, 1])])
    stats = None if any(p is None for p in parts) else tuple(np.stack(x, axis=1).reshape(f * c, *x[0].shape[1:])
                                                              for x in zip(*parts))
    try:
        rows = _Deltas(d.reshape(f * c, *d.shape[2:]), stats)
    except DeltaOverflow as e:  # rows are (frame, kind) pairs: the frame's
        raise DeltaOverflow(e.row // c) from None
    # the targets before the block one by one (the first chunk's frame 0, the base: an empty
    # target), then the block: the accessors and bytes the one-by-one path makes for them too
    r = rows.block_from
    made = [rows.accessor(b, i) for i in range(r)]
    if r < f * c:
        first = b.dense_block(rows.d[r:], rows.bounds[0][r:], rows.bounds[1][r:], encode=kernel.native("bounds_json"))
        made += [(first + i, "dense") for i in range(f * c - r)]
    return [(made[k * c], made[k * c + 1][0] if c == 2 else None) for k in range(f)]


def _one_by_one(b: GltfBuilder, pos: np.ndarray, p0: np.ndarray, nrm: np.ndarray | None, n0) -> list:
    """:func:`_interleaved`'s accessors of a chunk's position and normal targets held apart, each
    target its own view (of the deltas, where all of them are dense)."""
    def deltas(x, x0):
        d = np.empty(x.shape, np.result_type(x, x0))
        return _Deltas(d, _subtract(x, x0, d))

    p, n = deltas(pos, p0), None if nrm is None else deltas(nrm, n0)
    return [(p.accessor(b, k), None if n is None else n.accessor(b, k)[0]) for k in range(len(pos))]


def _drop_invalid(source: Input, mat: dict, ptr: str) -> None:
    """Remove (with a warning) the material values glTF does not allow, so the replay validates."""
    for path, ok in MATERIAL_VALUES.items():
        *parents, key = path.split("/")
        node: object = mat
        for p in parents:
            node = node.get(p) if isinstance(node, dict) else None
        if isinstance(node, dict) and key in node and not ok(node[key]):
            source.warn(f"{key} {node[key]!r:.40} is not a valid glTF value; left out (its default applies)",
                        f"{ptr}/{path}")
            del node[key]
    for path in ("pbrMetallicRoughness", "extensions", "extras"):
        if path in mat and not isinstance(mat[path], dict):
            source.warn(f"{path} must be an object; left out", f"{ptr}/{path}")
            del mat[path]


_SAMPLER_VALUES = {"magFilter": (9728, 9729), "minFilter": (9728, 9729, 9984, 9985, 9986, 9987),
                   "wrapS": (33071, 33648, 10497), "wrapT": (33071, 33648, 10497)}


class Materials:
    """Copies source materials (and the textures, samplers and images they use) on first use.
    A texture reference that cannot be carried over (a bad index, a missing image file) is
    dropped from the material with a warning: the geometry is what a bake is for."""

    def __init__(self, source: Input, b: GltfBuilder):
        self.source, self.b = source, b
        self.map: dict = {}
        self.tex: dict = {}
        self.img: dict = {}
        self.smp: dict = {}
        self.extensions: set = set()

    def material(self, index):
        if index is None:
            return None
        if index not in self.map:
            mat = self.source.material_json(index)
            if mat is None:
                self.source.warn("material is not an object; written as the default material", f"/materials/{index}")
                mat = {}
            _drop_invalid(self.source, mat, f"/materials/{index}")
            self._remap_textures(mat, f"/materials/{index}")
            self.map[index] = self.b.add("materials", mat)
        return self.map[index]

    def _remap_textures(self, node, ptr):
        if isinstance(node, dict):
            for k, v in list(node.items()):
                if k == "extensions" and isinstance(v, dict):
                    self.extensions.update(v)
                if isinstance(v, dict) and k.endswith("Texture") and "index" in v:
                    new = self.texture(v["index"], f"{ptr}/{k}/index")
                    if new is None:
                        del node[k]
                        continue
                    v["index"] = new
                self._remap_textures(v, f"{ptr}/{k}")
        elif isinstance(node, list):
            for i, v in enumerate(node):
                self._remap_textures(v, f"{ptr}/{i}")

    def texture(self, index, ptr):
        """The output index of source texture ``index``, or None (warned) if it cannot be copied."""
        key = index if isinstance(index, int) else repr(index)
        if key not in self.tex:
            self.tex[key] = self._copy_texture(index, ptr)
        return self.tex[key]

    def _copy_texture(self, index, ptr):
        found = self.source.texture_image(index, ptr)
        if found is None:
            return None
        data, mime, source = found
        src = self.source.texture_json(index)
        src["source"] = self.image(source, data, mime)
        s = src.pop("sampler", None)
        sampler = self.source.sampler_json(s)
        if sampler is not None:
            if s not in self.smp:
                self.smp[s] = self.b.add("samplers", self._sampler(s, sampler))
            src["sampler"] = self.smp[s]
        elif s is not None:
            self.source.warn(f"sampler {s!r} does not exist; the texture uses the default sampler",
                             f"/textures/{index}/sampler")
        for name, ext in list((src.get("extensions") or {}).items()):
            self.extensions.add(name)
            if isinstance(ext, dict) and "source" in ext:
                try:
                    data, mime = self.source.image_bytes(ext["source"])
                except GltfError as exc:
                    self.source.warn(f"{exc.message}; extension {name} dropped from the texture",
                                     f"/textures/{index}/extensions/{name}/source")
                    del src["extensions"][name]
                    continue
                ext["source"] = self.image(ext["source"], data, mime)
        return self.b.add("textures", src)

    def _sampler(self, index, sampler: dict) -> dict:
        """A copy of a source sampler without the enum values glTF does not define (warned)."""
        out = dict(sampler)
        for key, allowed in _SAMPLER_VALUES.items():
            if key in out and out[key] not in allowed:
                self.source.warn(f"{key} {out[key]!r} is not a glTF value; left out (the viewer's default)",
                                 f"/samplers/{index}/{key}")
                del out[key]
        return out

    def image(self, index, data, mime):
        if index not in self.img:
            entry = {"bufferView": self.b.view(data), "mimeType": mime}
            name = self.source.image_name(index)
            if name:
                entry["name"] = name
            self.img[index] = self.b.add("images", entry)
        return self.img[index]


def clip_name(label, bake) -> str:
    """The replay animation's name: the clip's label (several clips), else the clip's own name."""
    clip = bake.clip
    return label or (clip.name if clip is not None and clip.name else "bake" if clip is None else
                     f"animation{clip.index}")


def check_times(bakes) -> None:
    for _, bake in bakes:
        with np.errstate(over="ignore"):
            keys = np.asarray(bake.times, np.float32)
        if not np.all(np.isfinite(keys)):
            raise UsageError("glTF animation keys are float32; a time past 3.4e38 s does not fit")
        if len(keys) > 1 and np.any(np.diff(keys) <= 0):
            raise UsageError("glTF output needs increasing, distinct times (its animation keys, float32); "
                             "sort --times")


class _Pages:
    """Each chunk's arrays of side-by-side deltas (:func:`_interleaved`), {key: [f, 1 or 2, V, 3]
    float32}, made for the next chunk on a thread of their own, whose fresh pages are faulted
    in there (the C module's ``touch``, without the GIL) while the writer fills this chunk's: the
    replay keeps every chunk's deltas until it writes, so each chunk is fresh memory, and
    faulting it in was a quarter of the writer's thread.  Without the C module the arrays are
    made where they are taken (as before)."""

    def __init__(self, shapes: dict, chunks: int):
        self.shapes, self.left, self.touch = shapes, chunks, kernel.native("touch")
        self.pool, self.next = None, None
        if self.touch is not None and shapes and chunks > 1:
            from concurrent.futures import ThreadPoolExecutor

            self.pool = ThreadPoolExecutor(1, thread_name_prefix="gltfbake-pages")
            self.next = self.pool.submit(self._make)

    def _make(self) -> dict:
        out = {key: np.empty(shape, np.float32) for key, shape in self.shapes.items()}
        for a in out.values():
            self.touch(a)
        return out

    def take(self) -> dict:
        """The arrays of the next chunk (one set a chunk: they become the buffer's)."""
        self.left -= 1
        if self.next is None:
            return self._make() if self.touch is not None else {k: np.empty(s, np.float32) for k, s in self.shapes.items()}
        out = self.next.result()
        self.next = self.pool.submit(self._make) if self.left > 0 and self.pool is not None else None
        return out

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True)


def _small_shapes(bake, normals: bool, frames: int) -> dict:
    """{key: [frames, 1 or 2, V, 3]} of the primitives whose targets go side by side (small ones)."""
    return {pr.key: (frames, 2 if normals and bake.normals and not pr.flat else 1, pr.geom.vertex_count, 3)
            for pr in bake.prims if pr.geom.vertex_count * 12 < _BLOCK_TARGETS_BELOW}


def _targets(b: GltfBuilder, bakes, normals: bool):
    """Every frame of every clip as a morph target per primitive: ({key: (base positions, base
    normals or None)}, {key: [target]}, {accessor kind: count} of the position targets).  Frames
    are evaluated a chunk at a time; only their deltas are kept (in the buffer)."""
    stats = {"empty": 0, "sparse": 0, "dense": 0}
    base: dict = {}
    targets: dict = {pr.key: [] for pr in bakes[0][1].prims}
    for _, bake in bakes:
        n = bake.chunk_frames()
        pages = _Pages(_small_shapes(bake, normals, min(n, len(bake.times))), -(-len(bake.times) // n))
        try:
            for s, e, frames in bake.chunks(n, ahead=True):
                scratch = pages.take()
                for pr in bake.prims:
                    try:
                        _primitive_chunk(b, pr, frames[pr.key], e - s, normals, base, scratch.get(pr.key), stats,
                                         targets[pr.key])
                    except DeltaOverflow as err:
                        raise bake.input.error(f"{pr.key}: its offsets from the first frame at t = "
                                               f"{bake.times[s + err.row]:g} s are past float32's range: no morph "
                                               "target can hold them") from None
        finally:
            pages.close()
    return base, targets, stats


def _primitive_chunk(b: GltfBuilder, pr, frames, f: int, normals: bool, base: dict, d, stats: dict,
                     targets: list) -> None:
    """One primitive's targets of a chunk of ``f`` frames, appended to ``targets`` (``d``: the
    chunk's array for its side-by-side deltas, from :class:`_Pages`, or None)."""
    pos, nrm = frames
    write_normals = normals and nrm is not None and not pr.flat  # no NORMAL: viewers shade flat
    if pr.key not in base:
        base[pr.key] = (pos[0].copy(), nrm[0].copy() if write_normals else None)
    p0, n0 = base[pr.key]
    args = pos[:f], p0, nrm[:f] if write_normals else None, n0
    if pos.shape[1] * 12 >= _BLOCK_TARGETS_BELOW:  # large targets: an accessor each costs little
        made = _one_by_one(b, *args)
    else:  # each frame's position and normal deltas side by side: their accessors' order
        made = _interleaved(b, *args, d=None if d is None else d[:f])
    for (acc, kind), normal in made:
        stats[kind] += 1
        target = {"POSITION": acc}
        if normal is not None:
            target["NORMAL"] = normal
        targets.append(target)


def replay_mesh(b: GltfBuilder, mats: Materials, pr, base, targets, names, morph: bool | None = None,
          attributes: dict | None = None) -> int:
    """The replay mesh of one primitive (base frame, targets, attributes carried over, and
    ``attributes``: {semantic: accessor} of the writer's own); returns the index of the root
    node that holds it."""
    source = mats.source
    geom = pr.geom
    p0, n0 = base
    attrs = {"POSITION": b.accessor(p0, target=ARRAY_BUFFER)}
    if n0 is not None:
        attrs["NORMAL"] = b.accessor(n0, target=ARRAY_BUFFER, minmax=False)
    for sem, arr in source.attributes(geom.mesh, geom.primitive).items():
        attrs[sem] = b.accessor(arr, target=ARRAY_BUFFER, minmax=False)
    attrs.update(attributes or {})
    idx_dtype = np.uint16 if geom.vertex_count < 65535 else np.uint32
    prim = {"attributes": attrs, "mode": 4,
            "indices": b.accessor(geom.triangles.reshape(-1).astype(idx_dtype), target=ELEMENT_ARRAY_BUFFER,
                                  minmax=False)}
    morph = len(names) > 1 if morph is None else morph
    if morph:
        prim["targets"] = targets
    m = source.material_index(geom.mesh, geom.primitive)
    if m is not None:
        prim["material"] = mats.material(m)
    mesh = {"name": pr.info.mesh_name or pr.key, "primitives": [prim],
            "extras": {"gltfbake": {"source": pr.key, "node": pr.inst.node, "mesh": pr.inst.mesh,
                                    "primitive": pr.info.primitive}}}
    if morph:
        mesh["weights"] = [0.0] * len(names)
        mesh["extras"]["targetNames"] = names
    return b.node(root=True, name=pr.info.node_name or pr.key, mesh=b.add("meshes", mesh))


def _animations(b: GltfBuilder, bakes, mesh_nodes, total: int, interpolation: str) -> None:
    """One animation per clip, whose weights switch that clip's targets one-hot at its times."""
    offset = 0
    for label, bake in bakes:
        f = len(bake.times)
        onehot = np.zeros((f, total), np.float32)  # at this clip's k-th time exactly its k-th target shows
        onehot[np.arange(f), offset + np.arange(f)] = 1.0
        offset += f
        sampler = {"input": b.accessor(np.asarray(bake.times, np.float32), minmax=True),
                   "output": b.accessor(onehot.reshape(-1)), "interpolation": interpolation.upper()}
        b.add("animations", {"name": clip_name(label, bake), "samplers": [sampler],
                             "channels": [{"sampler": 0, "target": {"node": n, "path": "weights"}}
                                          for n in mesh_nodes]})


def build_document(bakes, interpolation: str = "linear", normals: bool = True) -> tuple[GltfBuilder, TargetAccessors]:
    """The builder holding the morph-target replay of ``bakes``: a Bake, or [(label, Bake)] of
    one asset (``--all-animations``), whose frames all become targets of the same meshes and
    whose clips each get an animation over their own targets; and how its position targets
    are stored."""
    if not isinstance(bakes, list):
        bakes = [(None, bakes)]
    if interpolation not in ("linear", "step"):
        raise UsageError(f"interpolation must be linear or step, not {interpolation!r}")
    check_times(bakes)
    first = bakes[0][1]
    source = first.input
    b = GltfBuilder(generator=f"gltfbake {__version__}")
    mats = Materials(source, b)
    total = sum(len(bk.times) for _, bk in bakes)
    names = [(f"{label}/" if label else "") + f"frame{k:04d}" for label, bk in bakes for k in range(len(bk.times))]
    with collector_paused():
        base, targets, stats = _targets(b, bakes, normals)
    mesh_nodes = [replay_mesh(b, mats, pr, base[pr.key], targets[pr.key], names) for pr in first.prims]
    if total > 1:
        _animations(b, bakes, mesh_nodes, total, interpolation)
    used = sorted(mats.extensions & source.extensions_used)
    if used:
        b.gltf["extensionsUsed"] = used
    b.gltf["asset"]["extras"] = {"gltfbake": {"input": source.name, "space": first.space, "frames": total,
                                              **({"skinning": "dqs"} if first.skinning == "dqs" else {}),
                                              "clips": [{"name": clip_name(label, bk), "times_rule": bk.rule,
                                                         "frames": len(bk.times)}
                                                        for label, bk in bakes]}}
    return b, TargetAccessors(**stats)


def _region_targets(b: GltfBuilder, region: RegionTargets, vertices: int, targets: list, counts: dict) -> bool:
    """Append one region's morph targets to ``targets``: dense accessors for a region of every
    vertex, else sparse ones over the region's vertices (one index view shared by all of them);
    True if any is quantised.  ``counts``: {encoding: position targets}, counted on."""
    quantised = False
    idx = region.indices
    shared = b.sparse_indices(idx, vertices) if idx is not None and region.targets else None

    bounds = region.bounds or [None] * (len(region.targets) + len(region.normal_targets or []))

    def accessor(t, enc, minmax, lohi):
        if shared is None:
            return b.accessor(t, normalized=enc != "float", target=ARRAY_BUFFER, minmax=minmax,
                              bounds=lohi if minmax else None)
        return b.sparse_accessor(vertices, shared, t, normalized=enc != "float", bounds=lohi)

    for k, t in enumerate(region.targets):
        enc = region.encodings[k]
        quantised |= enc != "float"
        counts[enc] = counts.get(enc, 0) + 1
        target = {"POSITION": accessor(t, enc, True, bounds[k])}
        if region.normal_targets is not None:
            nt = region.normal_targets[k]
            nenc = region.normal_encodings[k]
            quantised |= nenc in ("int8", "int16")
            if nt is None:  # deltas left out: an accessor with no data is zeros (the spec)
                b.gltf["accessors"].append({"componentType": FLOAT, "count": int(vertices), "type": "VEC3"})
                target["NORMAL"] = len(b.gltf["accessors"]) - 1
            else:
                target["NORMAL"] = accessor(nt, nenc, False, bounds[len(region.targets) + k])
        targets.append(target)
    return quantised


def _compact_meshes(b: GltfBuilder, mats: Materials, prims, p: CompactPlan, basis) -> tuple[list, bool, dict]:
    """The compact replay's mesh of each primitive: (their root nodes, whether any target is
    quantised, {encoding: position targets})."""
    nodes, quantised = [], False
    counts: dict = {}
    for pr in prims:
        c = p.prims[pr.key]
        targets: list = []
        names: list = []
        for ri, region in enumerate(c.regions):
            quantised |= _region_targets(b, region, c.vertices, targets, counts)
            prefix = f"region{ri:02d}/" if len(c.regions) > 1 else ""
            names += [prefix + (f"basis{k:03d}" if basis != "frames" else f"kept{k:04d}")
                      for k in range(len(region.targets))]
        nodes.append(replay_mesh(b, mats, pr, (c.base_positions, c.base_normals), targets, names, morph=bool(targets)))
    return nodes, quantised, dict(sorted(counts.items()))


def still_channel(b: GltfBuilder, times, translations, node: int, interpolation: str) -> tuple[list, list]:
    """([sampler], [channel]) of a clip in which nothing moves, so that it is kept, by its name
    and over ``times``, as the exact replay keeps it: ``node`` held at ``translations`` [n, 3]."""
    sampler = {"input": b.accessor(np.asarray(times, np.float32), minmax=True),
               "output": b.accessor(np.ascontiguousarray(translations, np.float32)),
               "interpolation": interpolation.upper()}
    return [sampler], [{"sampler": 0, "target": {"node": node, "path": "translation"}}]


def _compact_animations(b: GltfBuilder, bakes, nodes: list, p: CompactPlan) -> None:
    """One animation per clip: each primitive's weights at the clip's kept frames."""
    prims = bakes[0][1].prims
    for ci, (label, bake) in enumerate(bakes):
        s, e = p.spans[ci]
        ks = [i for i, k in enumerate(p.kept) if s <= k < e]
        key_times = None
        samplers, channels = [], []
        for n, pr in zip(nodes, prims):
            w = p.prims[pr.key].weights
            if w.shape[1] == 0:
                continue
            if key_times is None:  # (made where a sampler uses it: an accessor nothing uses is noise)
                key_times = b.accessor(np.asarray(p.times[[p.kept[i] for i in ks]], np.float32), minmax=True)
            samplers.append({"input": key_times, "output": b.accessor(w[ks].reshape(-1)), "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": n, "path": "weights"}})
        if not samplers and len(p.times) > 1 and nodes:
            ends = np.unique(np.asarray(bake.times, np.float32)[[0, -1]])
            samplers, channels = still_channel(b, ends, np.zeros((len(ends), 3), np.float32), nodes[0], "linear")
        if samplers:
            b.add("animations", {"name": clip_name(label, bake), "samplers": samplers, "channels": channels})


def build_compact_document(bakes, tolerance: float, basis="auto", normals: bool = True
                           ) -> tuple[GltfBuilder, CompactReport]:
    """The compact replay of ``bakes`` within ``tolerance`` (see :mod:`.compact`): the builder and
    a report of what it kept and measured (with the exact replay's size, built to measure it)."""
    from ..compact.plan import plan

    if not isinstance(bakes, list):
        bakes = [(None, bakes)]
    check_times(bakes)
    first = bakes[0][1]
    source = first.input
    p = plan(bakes, tolerance, basis, normals)
    b = GltfBuilder(generator=f"gltfbake {__version__}")
    mats = Materials(source, b)
    nodes, quantised, counts = _compact_meshes(b, mats, first.prims, p, basis)
    _compact_animations(b, bakes, nodes, p)
    used = set(mats.extensions & source.extensions_used)
    if quantised:
        used.add("KHR_mesh_quantization")
        b.gltf["extensionsRequired"] = ["KHR_mesh_quantization"]
    if used:
        b.gltf["extensionsUsed"] = sorted(used)
    report = CompactReport(
        tolerance=tolerance, basis=basis, frames_baked=int(len(p.times)), frames_kept=len(p.kept),
        targets={pr.key: p.prims[pr.key].targets for pr in first.prims},
        regions={pr.key: len(p.prims[pr.key].regions) for pr in first.prims}, quantised=quantised,
        position_targets=counts, normal_targets=_normal_counts(p, first.prims), max_position_error=p.max_error,
        max_normal_error_degrees=p.max_normal_error if p.normals else None,
        exact_bytes=exact_size(bakes, "linear", normals))
    b.gltf["asset"]["extras"] = {"gltfbake": {"input": source.name, "space": first.space,
                                              "frames": int(len(p.times)), "compact": report.to_json(),
                                              **({"skinning": "dqs"} if first.skinning == "dqs" else {}),
                                              "clips": [{"name": clip_name(label, bk), "times_rule": bk.rule,
                                                         "frames": len(bk.times)} for label, bk in bakes]}}
    return b, report


def _normal_counts(p: CompactPlan, prims) -> dict:
    out: dict = {}
    for pr in prims:
        for region in p.prims[pr.key].regions:
            for n in region.normal_encodings:
                out[n] = out.get(n, 0) + 1
    return dict(sorted(out.items()))


EXACT_SIZE_LIMIT = 20_000_000  # vertex-frames up to which the exact replay is built to report its size


def exact_size(bakes, interpolation, normals) -> int | None:
    """The exact replay's size in bytes (built in memory, not written), or None past the limit."""
    items = bakes if isinstance(bakes, list) else [(None, bakes)]
    work = sum(len(bk.times) * sum(pr.geom.vertex_count for pr in bk.prims) for _, bk in items)
    if work > EXACT_SIZE_LIMIT:
        return None
    b, _ = build_document(bakes, interpolation, normals)
    return len(b.glb_bytes())


def write_glb(bakes, path, interpolation: str = "linear", normals: bool = True, tolerance: float | None = None,
              basis="auto", replay: str = "morph", bones: int | None = None) -> WriteReport:
    """The replay as one binary .glb."""
    return write_gltf(bakes, path, binary=True, interpolation=interpolation, normals=normals, tolerance=tolerance,
                      basis=basis, replay=replay, bones=bones)


def write_gltf(bakes, path, binary: bool = False, interpolation: str = "linear", normals: bool = True,
               tolerance: float | None = None, basis="auto", replay: str = "morph", bones: int | None = None
               ) -> WriteReport:
    """The replay as a .gltf with its .bin beside it (``binary``: as one .glb); with
    ``tolerance``, the compact replay (:func:`build_compact_document`); with ``replay="skin"``,
    the skinned replay (:func:`gltfbake.formats.skin.build_skin_document`: on the source's joints,
    or on ``bones`` new bones per primitive; within ``tolerance`` if given)."""
    compact, accessors, skin = None, None, None
    if replay not in ("morph", "skin"):
        raise UsageError(f"replay must be 'morph' or 'skin', not {replay!r}")
    if bones is not None and replay != "skin":
        raise UsageError("bones does nothing without replay='skin': it is the skin decomposition's bone count")
    if replay == "skin":
        from .skin import build_skin_document

        b, skin = build_skin_document(bakes, tolerance, interpolation, normals, bones)
    elif tolerance is None:
        b, accessors = build_document(bakes, interpolation, normals)
    else:
        if interpolation != "linear":
            raise UsageError("a compact replay (--tolerance) interpolates linearly between its kept frames; "
                             "drop --interpolation step")
        b, compact = build_compact_document(bakes, tolerance, basis, normals)
    total_frames = sum(len(bk.times) for _, bk in (bakes if isinstance(bakes, list) else [(None, bakes)]))
    path = os.fspath(path)
    if binary:
        with atomic_file(path) as fh:
            b.write_glb(fh)
        files = [path]
    else:
        bin_name = os.path.splitext(os.path.basename(path))[0] + ".bin"
        bin_path = os.path.join(os.path.dirname(path), bin_name)  # beside it, named as the output was
        with atomic_file(bin_path) as fh:
            b.write_binary(fh)
        with atomic_file(path, "w") as fh:
            json.dump(b.document(bin_name), fh, indent=1, sort_keys=True, allow_nan=False)
            fh.write("\n")
        files = [path, bin_path]
    return WriteReport(files, sum(os.path.getsize(pending_path(p)) for p in files), total_frames, compact=compact,
                       accessors=accessors, skin=skin)

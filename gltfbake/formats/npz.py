"""NPZ output: one ``.npy`` member per array, in a fixed order with fixed timestamps so that the
same bake gives the same bytes (``numpy.savez`` stamps the current time into every member).

Layout (kept stable; tools and tests read it; with ``--all-animations`` every member but the
manifest sits under ``{clip}/``):
``times`` float64 [F]; per primitive ``{key}/positions`` float32 [F, V, 3], ``{key}/normals``
float32 [F, V, 3] (or, for a primitive without NORMAL, whose normals are flat, ``{key}/face_normals``
float32 [F, T, 3]), ``{key}/indices`` uint32 [T, 3]; ``manifest`` a JSON string (0-d unicode array,
so ``np.load`` needs no pickle).
"""
from __future__ import annotations

import io
import json
import os
import zipfile

import numpy as np

from ..engine.result import BakeResult
from . import WriteReport
from ..io.atomic import atomic_file, pending_path
from ..io.zipstore import StoredZipWriter

_EPOCH = (1980, 1, 1, 0, 0, 0)


class _Frames:
    """A member filled from a :class:`~gltfbake.engine.bake.Bake` chunk by chunk: the positions
    (``which`` 0) or normals (1) of primitive ``key``."""

    def __init__(self, bake, key: str, which: int, shape):
        self.bake, self.key, self.which, self.shape = bake, key, which, shape


def _members(item, normals: bool = True, prefix: str = ""):
    """(name, array or _Frames) in file order: a BakeResult's arrays as they are, a Bake's frames
    as they are evaluated."""
    yield prefix + "times", np.asarray(item.times, np.float64)
    if not isinstance(item, BakeResult):  # a Bake: its frames are evaluated as they are written
        for pr in item.prims:
            shape = (len(item.times), pr.geom.vertex_count, 3)
            yield f"{prefix}{pr.key}/positions", _Frames(item, pr.key, 0, shape)
            if normals and item.normals:
                if pr.flat:
                    yield (f"{prefix}{pr.key}/face_normals",
                           _Frames(item, pr.key, 1, (len(item.times), len(pr.geom.triangles), 3)))
                else:
                    yield f"{prefix}{pr.key}/normals", _Frames(item, pr.key, 1, shape)
            yield f"{prefix}{pr.key}/indices", np.asarray(pr.geom.triangles, np.uint32)
        return
    for key, bp in item.primitives.items():
        yield f"{prefix}{key}/positions", bp.positions
        if normals and bp.normals is not None:
            yield f"{prefix}{key}/normals", bp.normals
        if normals and bp.face_normals is not None:
            yield f"{prefix}{key}/face_normals", bp.face_normals
        yield f"{prefix}{key}/indices", np.asarray(bp.indices, np.uint32)


def _all_members(results, normals):
    """``results``: a BakeResult or Bake, or [(clip label, either)] grouped under ``{label}/``."""
    if not isinstance(results, list):
        yield from _members(results, normals)
        yield "manifest", np.array(json.dumps(results.manifest, sort_keys=True, indent=1))
        return
    for label, r in results:
        yield from _members(r, normals, f"{label}/")
    manifest = {"generator": "gltfbake", "clips": [label for label, _ in results],
                "manifests": {label: r.manifest for label, r in results}}
    yield "manifest", np.array(json.dumps(manifest, sort_keys=True, indent=1))


def _npy_header(shape, dtype) -> bytes:
    """The .npy header numpy itself would write for a C-ordered array (format 1.0: every header
    here is short)."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                                               "fortran_order": False, "shape": tuple(shape)})
    return buf.getvalue()


def write_npz(result, path, compress: bool = False, normals: bool = True) -> WriteReport:
    """``result``: a BakeResult, or a Bake whose frames are evaluated chunk by chunk while they
    are written (memory: two chunks, not the bake), or a list of (label, either) for clips.
    Returns a :class:`~gltfbake.formats.WriteReport`."""
    _write_npz(result, path, compress, normals)
    frames = sum(len(r.times) for _, r in result) if isinstance(result, list) else len(result.times)
    return WriteReport([os.fspath(path)], os.path.getsize(pending_path(path)), frames)


def _write_npz(result, path, compress: bool, normals: bool) -> None:
    if compress:  # zipfile deflates whole arrays: a Bake is evaluated first
        def in_memory(r):
            return r.result() if hasattr(r, "prims") else r

        result = [(label, in_memory(r)) for label, r in result] if isinstance(result, list) else in_memory(result)
        with atomic_file(path) as f, zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
            for name, arr in _all_members(result, normals):
                info = zipfile.ZipInfo(name + ".npy", date_time=_EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                with zf.open(info, "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)
        return
    with atomic_file(path) as f:
        z = StoredZipWriter(f)
        try:
            streamed: dict = {}  # bake -> {key: [positions member, normals member]}
            for name, src in _all_members(result, normals):
                if isinstance(src, _Frames):
                    head = _npy_header(src.shape, np.float32)
                    m = z.reserve(name + ".npy", len(head) + int(np.prod(src.shape)) * 4)
                    m.append(head)
                    streamed.setdefault(src.bake, {}).setdefault(src.key, [None, None])[src.which] = m
                    continue
                arr = np.ascontiguousarray(src)
                body = arr.reshape(-1).view(np.uint8) if arr.dtype.kind != "U" and arr.size else arr.tobytes()
                z.add(name + ".npy", [_npy_header(arr.shape, arr.dtype), body])
            for bake, members in streamed.items():
                _stream(bake, members)
            z.close()
        finally:
            z.shutdown()


def _stream(bake, members: dict) -> None:
    """Evaluate ``bake`` chunk by chunk into two sets of buffers: one is filled by the kernel
    while the other is written (and its CRC computed) on a thread."""
    from concurrent.futures import ThreadPoolExecutor

    f = len(bake.times)
    n = bake.chunk_frames(at_most=-(-f // 2))  # two chunks at least where it can, so that writing overlaps
    sets = [bake.buffers(n), bake.buffers(n)] if f > n else [bake.buffers(f)]

    def put(frames, count):
        for key, (mp, mn) in members.items():
            mp.append(frames[key][0][:count])
            if mn is not None:
                mn.append(frames[key][1][:count])
        for mp, mn in members.values():  # the buffers are free again once their CRCs are done
            mp.sync()
            if mn is not None:
                mn.sync()

    with ThreadPoolExecutor(1) as writer:
        pending = None
        for i, (s, e) in enumerate(bake.spans(n)):
            frames = bake.frames(s, e, into=sets[i % len(sets)])
            if pending is not None:
                pending.result()  # the other set's write: done before that set is refilled
            pending = writer.submit(put, frames, e - s)
        if pending is not None:
            pending.result()


def save(result, path, compress: bool = False) -> WriteReport:
    """Write a bake as NPZ: ``gltfbake.save``.

    Parameters
    ----------
    result : BakeResult or Bake
        What to write (a Bake is streamed, a chunk of frames at a time).
    path : str or os.PathLike
        The ``.npz`` file (another name is refused, as ``gltfbake.write`` and the command line
        refuse a name that does not fit its format; ``gltfbake.write`` writes every format).
    compress : bool
        Deflate the members (smaller, slower).

    Returns
    -------
    gltfbake.formats.WriteReport
        The file written, its bytes and frames."""
    from ..errors import UsageError
    from . import guarded

    with guarded(result) as outputs:
        outputs.claim(path)  # (the input refused first: "refusing to write" says more than the name)
        if not os.fspath(path).lower().endswith(".npz"):  # (s.glb held an NPZ that no glTF reader opens)
            raise UsageError(f"gltfbake.save writes NPZ: name the output .npz, not {os.fspath(path)!r} "
                             "(gltfbake.write writes the other formats)")
        return write_npz(result, path, compress=compress, normals=True)

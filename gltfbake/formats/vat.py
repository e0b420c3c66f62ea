"""Vertex animation textures (``--format vat -o DIR``): the bake as images a vertex shader plays.

Per baked primitive ``NAME`` (its name by :func:`gltfbake.io.names.primitive_names`, the rule every
format names primitives by; ``vat.json`` gives each one's ``name`` and ``key``) the folder holds

- ``NAME.position.exr`` (``float16``/``float32``: absolute positions, RGB = xyz, half or float) or
  ``NAME.position.png`` (``png16``: 16-bit RGB, positions remapped to the primitive's bounding box
  over the whole bake: ``p = min + size * value / 65535``);
- ``NAME.normal.png``: 16-bit RGB unit normals remapped to [0, 1] (``n = 2 * value / 65535 - 1``),
  absent for a primitive without NORMAL (its shading is flat: derive it in the shader);

and, once, ``mesh.glb`` (every primitive at its first baked frame, with its materials as in the
replay and ``TEXCOORD_1`` = each vertex's texel centre at frame 0, or the first TEXCOORD_n the
source leaves free; a primitive without TEXCOORD_0 gets the same coordinates there too, as glTF
wants its texture coordinate sets numbered from 0) and ``vat.json`` (frames, fps, times, sizes, layout, bounds, encodings, the
errors measured).

Layout: one texel per vertex, vertex ``v`` of frame ``f`` at column ``v % width`` and row
``f * rows_per_frame + v // width``; row 0 is the image's first (top) row, as glTF and three.js
(``flipY = false``) address it: the frame-0 texel centre is ``u = (x + 0.5) / width``,
``v = (y + 0.5) / height``, and frame ``f`` is at ``v + f * rows_per_frame / height``.  Texels
past the last vertex of a frame are zero.  ``width`` is ``vat_width``, by default the smallest
power of two that holds a frame's vertices, at most 8192 (more vertices wrap onto more rows).

Errors, per component: float32 exact; float16 within ``|x| * 2**-11`` (its relative half-step;
positions are absolute, so a primitive far from the origin loses precision: use png16 or
float32 there); png16 within ``size / 131070`` per axis (a vector within diagonal / 65535);
normals within 1 / 65535 per component (a few thousandths of a degree; measured and reported).
Memory: a chunk of the bake's frames and of the textures' rows at a time (the bake is walked
chunk by chunk, twice for png16: its bounds first; each chunk's rows are encoded and
compressed on the kernel's pool, a texture a task, and appended to their files: a PNG's
deflate stream, ISA-L's where ``isal`` is installed, or an EXR's ZIP blocks, which OpenEXR
compresses a piece at a time with the bytes of the image written whole, see
:mod:`gltfbake.io.exr`).  The textures' uncompressed size (:func:`texture_bytes`) is counted
in the bake's ``max_output_bytes`` before it is evaluated.
"""
from __future__ import annotations

import contextlib
import errno
import functools
import json
import os
from typing import Any

import numpy as np

from ..errors import ParameterError, warn
from ..gltf.spec import ARRAY_BUFFER
from ..io.exr import ExrWriter
from ..io.png import PngWriter

ENCODINGS = ("float16", "float32", "png16")
MAX_WIDTH = 8192
HALF_MAX = 65504.0
TALL = 16384  # texture rows past which many engines refuse an image


def _openexr():
    try:
        import OpenEXR
    except ImportError:
        raise ParameterError('{vat_encoding} float16/float32 writes OpenEXR: pip install "gltfbake[vat]" '
                             "(or use {vat_encoding} png16)", "vat_encoding") from None
    return OpenEXR


def layout(vertices: int, frames: int, width: int | None = None) -> dict:
    """Texture layout of ``vertices`` x ``frames``: width, rows_per_frame and height."""
    if width is None:
        width = min(MAX_WIDTH, 1 << max(0, int(vertices - 1).bit_length()))
    rows = max(1, -(-vertices // width))
    return {"width": int(width), "rows_per_frame": int(rows), "height": int(rows * frames)}


def texel_coords(vertices: int, lay: dict) -> np.ndarray:
    """[V, 2] float32: each vertex's frame-0 texel centre in glTF texture coordinates."""
    v = np.arange(vertices)
    return np.stack([(v % lay["width"] + 0.5) / lay["width"],
                     (v // lay["width"] + 0.5) / lay["height"]], axis=1).astype(np.float32)


BLOCK = 1 << 20  # vertex-frames encoded at a time: the temporaries stay small and warm


def encode_rows(values: np.ndarray, out: np.ndarray, encode, error) -> float:
    """Encode ``values`` [f, V, 3] into the first ``V`` texels of each frame's rows of ``out``
    [f, rows_per_frame * width, 3] (the texels past them are left as they are: zero), a block of
    frames at a time: ``encode(block)`` gives (texels, what a reader decodes from them),
    ``error(decoded, block)`` the largest error of a block; returns the largest."""
    f, v, _ = values.shape
    worst = 0.0
    step = max(1, BLOCK // max(1, v))
    for s in range(0, f, step):
        block = values[s:s + step]
        texels, decoded = encode(block)
        out[s:s + step, :v] = texels
        worst = max(worst, error(decoded, block))
    return worst


def encode_image(values: np.ndarray, lay: dict, dtype, encode, error) -> tuple[np.ndarray, float]:
    """The [height, width, 3] texture of ``values`` [F, V, 3] in layout ``lay`` (texels past the
    last vertex zero) and its largest error (see :func:`encode_rows`)."""
    img = np.zeros((values.shape[0], lay["rows_per_frame"] * lay["width"], 3), dtype)
    worst = encode_rows(values, img, encode, error)
    return img.reshape(lay["height"], lay["width"], 3), worst


def decoded_table(lo: np.ndarray, size: np.ndarray) -> np.ndarray:
    """[3, 65536] float32: what a png16 texel value decodes to on each axis, ``lo + size * (q /
    65535)`` as float32, each of the 65,536 values computed once as that formula computes it
    (an axis at a time: numpy's loops over a broadcast last axis of 3 are slow)."""
    v = np.arange(65536) / 65535.0
    lo, size = np.asarray(lo, np.float64), np.asarray(size, np.float64)
    return np.stack([(lo[k] + size[k] * v).astype(np.float32) for k in range(3)])


def encode_positions(p: np.ndarray, encoding: str, lo: np.ndarray, size: np.ndarray, table=None):
    """(texel values, what a reader decodes from them) for positions [..., 3]; ``table``: the
    png16 :func:`decoded_table` of ``lo`` and ``size``, if made already.  png16 is computed in
    float64, ``rint((p - lo) * (65535 / size))``, with ``lo`` and the scale repeated along the
    rows (numpy's loops over a last axis of 3, which broadcasting [3] makes, are slow)."""
    if encoding == "float32":
        return p, p
    if encoding == "float16":
        with np.errstate(over="ignore"):  # past float16's range: refused once the bake's reach is known
            h = p.astype(np.float16)
        return h, h.astype(np.float32)
    scale = np.where(size > 0, 65535.0 / np.where(size > 0, size, 1.0), 0.0)
    rows = p.reshape(-1, 3 * p.shape[-2] if p.ndim > 1 and p.shape[-2] else 3)  # (a view: the bake's chunk)
    t = rows - np.tile(np.asarray(lo, np.float64), rows.shape[1] // 3)  # float64, then in place
    t *= np.tile(scale, rows.shape[1] // 3)
    np.rint(t, out=t)
    np.clip(t, 0, 65535, out=t)
    q = t.astype(np.uint16).reshape(p.shape)
    table = decoded_table(lo, size) if table is None else table
    decoded = np.empty(p.shape, np.float32)
    for k in range(3):
        np.take(table[k], q[..., k], out=decoded[..., k])
    return q, decoded


def encode_normals(n: np.ndarray):
    q = np.clip(np.rint((n.astype(np.float64) * 0.5 + 0.5) * 65535.0), 0, 65535).astype(np.uint16)
    return q, (q * (2.0 / 65535.0) - 1.0).astype(np.float32)


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance between points ``a`` and ``b`` [..., 3] float32, computed in float64
    (the differences of float32s are exact there).  Float32 finds the few that can be largest
    first (its squared distances are within a relative 1e-6 of float64's: the largest is among
    those within 1e-5 of float32's largest), and only those are measured in float64: the same
    figure as measuring every one, for a fraction of the work."""
    a, b = a.reshape(-1, 3), b.reshape(-1, 3)
    with np.errstate(invalid="ignore", over="ignore"):  # inf past float16's range: refused after the bake
        d = a - b
        s = np.einsum("ij,ij->i", d, d)
        top = s.max(initial=0.0)
        pick: Any = np.flatnonzero(s >= top * (1 - 1e-5))
        if not 1e-30 < top < np.inf:  # all equal (then nothing is measured), or float32's squares underflow or
            pick = slice(None) if not top == 0 or np.any(d) else slice(0)  # overflow: every one
        return float(np.sqrt(np.square(a[pick].astype(np.float64) - b[pick]).sum(-1).max(initial=0.0)))


def _squared_chords32(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(squared chords between ``a`` and ``b`` [N, 3] float32 as unit vectors, the smaller of
    their squared lengths), in float32, a component at a time (numpy's loops over a last axis
    of 3 are slow).  Each unit vector is within 5e-7 of float64's, so each chord within 1.1e-6."""
    ax, ay, az, bx, by, bz = a[:, 0], a[:, 1], a[:, 2], b[:, 0], b[:, 1], b[:, 2]
    sa = ax * ax
    sa += ay * ay
    sa += az * az
    sb = bx * bx
    sb += by * by
    sb += bz * bz
    ra, rb = 1 / np.sqrt(np.maximum(sa, 1e-30)), 1 / np.sqrt(np.maximum(sb, 1e-30))
    c = np.zeros(len(a), np.float32)
    for u, v in ((ax, bx), (ay, by), (az, bz)):
        d = u * ra
        d -= v * rb
        c += d * d
    return c, np.minimum(sa, sb)


def _angle_degrees(a: np.ndarray, b: np.ndarray) -> float:
    """The largest angle between directions ``a`` and ``b`` [..., 3] (2 asin of half the chord
    between them as unit vectors, in float64).  Float32 finds the few that can be largest first
    (:func:`_squared_chords32`: the largest is among those within 4e-6 of float32's largest
    chord), and only those, and directions too short for float32's squares, are measured in
    float64: the same figure as measuring every one, for a fraction of the work."""
    a, b = a.reshape(-1, 3), b.reshape(-1, 3)
    with np.errstate(invalid="ignore", over="ignore", under="ignore", divide="ignore"):
        c, short = _squared_chords32(a, b)
        top = c.max(initial=0.0)
        pick = (np.flatnonzero((c >= max(0.0, float(np.sqrt(top)) - 4e-6) ** 2) | (short < 1e-20))
                if np.isfinite(top) else slice(None))
    a, b = a[pick].astype(np.float64), b[pick]
    na = a / np.maximum(np.sqrt(np.square(a).sum(-1, keepdims=True)), 1e-30)
    nb = b / np.maximum(np.sqrt(np.square(b.astype(np.float64)).sum(-1, keepdims=True)), 1e-30)
    chord = np.sqrt(np.square(na - nb).sum(-1).max(initial=0.0))
    return float(np.degrees(2 * np.arcsin(min(1.0, chord / 2))))


@contextlib.contextmanager
def _exr_errors():
    """OpenEXR reports a failure as a RuntimeError: it becomes the OSError every other write
    gives, so the transaction reports it as one line naming the output (exit 3) and removes the
    temporaries (a full disk is the file's own write's OSError)."""
    try:
        yield
    except RuntimeError as exc:
        text = str(exc)
        if "No space left on device" in text:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)) from None
        raise OSError(errno.EIO, f"OpenEXR could not write it ({text.splitlines()[0][:200] if text else 'no reason'})"
                      ) from None


TEXEL_BYTES = {"float16": 2, "float32": 4, "png16": 2}  # per channel of a position texture


class _Texture:
    """One texture filled a chunk of frames at a time (:meth:`add`): its rows are encoded into
    a buffer of one chunk and handed to the file's writer as they come, a PNG's deflated into
    one stream (:class:`~gltfbake.io.png.PngWriter`), an EXR's in pieces of whole ZIP blocks
    (:class:`~gltfbake.io.exr.ExrWriter`: the bytes of OpenEXR writing the image whole)."""

    def __init__(self, path: str, lay: dict, dtype, chunk: int, encode, error):
        self.path, self.lay, self.encode, self.error = path, lay, encode, error
        self.worst = 0.0
        texels = lay["rows_per_frame"] * lay["width"]
        frames = lay["height"] // lay["rows_per_frame"]
        self.buf = np.zeros((min(chunk, frames), texels, 3), dtype)  # padding stays zero
        self.fh = open(path, "wb")
        self.writer: Any
        if path.endswith(".png"):
            # one row a frame: the row above is the same vertices a frame earlier (Up filter)
            self.writer = PngWriter(self.fh, lay["width"], lay["height"], up=lay["rows_per_frame"] == 1)
        else:  # a piece's blocks on one thread: the textures are the pool's tasks
            self.writer = ExrWriter(_openexr(), self.fh, lay["width"], lay["height"], dtype, threads=0)

    def add(self, start: int, values: np.ndarray) -> None:
        """Encode frames ``start:start + len(values)`` (``values`` [f, V, 3])."""
        out = self.buf[:len(values)]
        self.worst = max(self.worst, encode_rows(values, out, self.encode, self.error))
        with _exr_errors():
            self.writer.write(out.reshape(-1, self.lay["width"], 3))

    def close(self) -> None:
        with self.fh, _exr_errors():
            self.writer.close()

    def abandon(self) -> None:
        self.fh.close()


def chunk_frames(bake, lays: dict, normals: bool, vat_encoding: str = "png16") -> int:
    """Frames a chunk of the bake's textures takes: the bake's own chunk (:meth:`chunk_frames`),
    fewer where the encoded rows of a chunk (padded to the width) would hold more than
    :data:`~gltfbake.engine.frames.CHUNK_BYTES`."""
    from ..engine.frames import CHUNK_BYTES

    row_bytes = sum(lay["rows_per_frame"] * lay["width"] * 3 * (TEXEL_BYTES[vat_encoding] + 2 * (normals and not pr.flat))
                    for pr, lay in ((pr, lays[pr.key]) for pr in bake.prims))
    return bake.chunk_frames(at_most=max(1, CHUNK_BYTES // max(1, row_bytes)))


def texture_bytes(bake, vat_width: int | None, vat_encoding: str, normals: bool = True) -> int:
    """The textures of ``bake`` uncompressed (padded width x rows x 3 channels): what the
    folder holds at most before compression (writing them holds a chunk of rows at a time)."""
    frames = len(bake.times)
    total = 0
    for pr in bake.prims:
        lay = layout(pr.geom.vertex_count, frames, vat_width)
        texels = lay["height"] * lay["width"] * 3
        total += texels * TEXEL_BYTES[vat_encoding] + (texels * 2 if normals and bake.normals and not pr.flat else 0)
    return total


def check_texture_bytes(bake, vat_width: int | None, vat_encoding: str, normals: bool = True) -> None:
    """Refuse, before the bake is evaluated, textures larger than the bake's
    ``max_output_bytes`` (``--max-output-gb``) uncompressed."""
    limit = bake.max_output_bytes
    if limit is None:
        return
    total = texture_bytes(bake, vat_width, vat_encoding, normals)
    if total > limit:
        raise ParameterError("the VAT textures would hold {total:.1f} GiB uncompressed ({frames} frames); the limit "
                             "is {limit:.3g} GiB ({max_output_gb}): fewer frames or a narrower {vat_width}",
                             "max_output_gb", total=total / 2**30, frames=len(bake.times), limit=limit / 2**30)


def _texcoord_sets(source, geom) -> tuple[str, bool]:
    """(the set the texel coordinates go in: TEXCOORD_1, or the first the source leaves free
    above it; whether the source has a TEXCOORD_0)."""
    used = set(source.attributes(geom.mesh, geom.primitive, prefixes=("TEXCOORD_",)))
    n = 1
    while f"TEXCOORD_{n}" in used:
        n += 1
    return f"TEXCOORD_{n}", "TEXCOORD_0" in used


def _check_options(vat_width, vat_encoding) -> None:
    """Before the bake: a bad value, or a missing extra, costs nothing."""
    if vat_encoding not in ENCODINGS:
        raise ParameterError("{vat_encoding} must be one of {known}, not {value!r}", "vat_encoding",
                             known=", ".join(ENCODINGS), value=vat_encoding)
    if vat_width is not None and not 1 <= vat_width <= 16384:
        raise ParameterError("{vat_width} must be between 1 and 16384, not {value}", "vat_width", value=vat_width)
    if vat_encoding != "png16":
        _openexr()


class _Bounds:
    """Each primitive's bounding box over the bake (float32 min and max, the largest |x|),
    gathered a chunk at a time, and its first frame (for ``mesh.glb``)."""

    def __init__(self, prims):
        self.lo = {pr.key: np.full(3, np.inf, np.float32) for pr in prims}
        self.hi = {pr.key: np.full(3, -np.inf, np.float32) for pr in prims}
        self.first: dict = {}

    def add(self, start: int, chunk: dict, normals: bool, flats: set) -> None:
        for key, (p, n) in chunk.items():
            if p.size:  # an axis at a time (strided): numpy's reductions over a last axis of 3 are slow
                np.minimum(self.lo[key], [p[..., k].min() for k in range(3)], out=self.lo[key])
                np.maximum(self.hi[key], [p[..., k].max() for k in range(3)], out=self.hi[key])
            if start == 0:
                self.first[key] = (p[0].copy(), n[0].copy() if normals and n is not None and key not in flats
                                   else None)

    def of(self, bake, pr, vat_encoding: str) -> tuple[np.ndarray, np.ndarray]:
        """(min, size) float32 [3], refused where the encoding (float16) or float32 (the
        extent) cannot hold them."""
        lo, hi = self.lo[pr.key], self.hi[pr.key]
        if not np.all(np.isfinite(lo)):  # no vertices (or no frames)
            return np.zeros(3, np.float32), np.zeros(3, np.float32)
        with np.errstate(over="ignore"):  # an overflow is refused below, in one line
            size = hi - lo
        reach = float(max(np.abs(lo).max(), np.abs(hi).max()))
        if vat_encoding == "float16" and reach > HALF_MAX:
            raise ParameterError("{key}: positions reach {reach:.6g}, past float16's {most:g}; use {vat_encoding} "
                                 "float32 or png16", "vat_encoding", key=pr.key, reach=reach, most=HALF_MAX)
        if not np.all(np.isfinite(size)):  # finite positions whose extent float32 cannot hold
            span = ", ".join(f"{a:.6g}..{b:.6g}" for a, b in zip(lo.tolist(), hi.tolist()))
            raise bake.input.error(f"{pr.key}: its bounding box ({span}) is wider than float32 holds; "
                                   "vat.json's bounds.size cannot be written")
        return lo.copy(), size


def write_vat(bake, folder, vat_width: int | None = None, vat_encoding: str = "png16",
              normals: bool = True) -> int:
    """Write the textures, ``mesh.glb`` and ``vat.json`` of ``bake`` into ``folder`` (the
    transaction's temporary folder); returns the number of frames.  The bake is walked a chunk
    of frames at a time, each chunk's textures encoded and compressed on the kernel's pool, a
    texture a task; twice for png16, whose texels are remapped to the bounds over the whole
    bake: its bounds and normal textures first, then its positions alone."""
    from .. import __version__
    from ..skin import kernel

    _check_options(vat_width, vat_encoding)
    frames = len(bake.times)
    check_texture_bytes(bake, vat_width, vat_encoding, normals)
    names = _names(bake)
    lays = {pr.key: layout(pr.geom.vertex_count, frames, vat_width) for pr in bake.prims}
    for pr in bake.prims:
        if lays[pr.key]["height"] > TALL:
            warn(f"{pr.key}: its textures are {lays[pr.key]['height']} rows tall; many engines take at most {TALL} "
                 "(fewer frames or more texels per row)", None, bake.input.label)
    threads = kernel.default_threads() if getattr(bake, "threads", None) is None else bake.threads
    normals = normals and bake.normals
    step = chunk_frames(bake, lays, normals, vat_encoding)
    bounds = _Bounds(bake.prims)
    textures: dict = {}
    try:
        for pr in bake.prims:  # [position, normal]: a normal texture needs nothing of the bounds
            textures[pr.key] = [None, _normal_texture(pr, names[pr.key], lays[pr.key], folder, step, normals)]
        if vat_encoding == "png16":  # the bounds (and the normals) first; then the positions alone
            _fill(bake, textures, step, bounds, normals, threads, report=False)
            _position_textures(bake, textures, names, lays, vat_encoding, folder, step, bounds)
            _fill(bake, textures, step, None, False, threads)
        else:
            _position_textures(bake, textures, names, lays, vat_encoding, folder, step, None)
            _fill(bake, textures, step, bounds, normals, threads)
        for pr in bake.prims:  # refused (float16's range, float32's extent) before anything more is written
            bounds.of(bake, pr, vat_encoding)
        for texs in textures.values():
            for tex in texs:
                if tex is not None:
                    tex.close()
    finally:
        for texs in textures.values():
            for tex in texs:
                if tex is not None:
                    tex.abandon()
    entries = [_entry(bake, pr, names[pr.key], lays[pr.key], vat_encoding, textures[pr.key], bounds)
               for pr in bake.prims]
    _write_mesh(bake, folder, entries, lays, bounds)
    with open(os.path.join(folder, "vat.json"), "w") as text:
        json.dump(_vat_document(bake, vat_encoding, entries, __version__), text, indent=1, allow_nan=False)
        text.write("\n")
    return frames


def _chunks(bake, step: int, normals: bool, report: bool):
    """(start, stop, chunk) over the bake (:meth:`chunks`); ``report``: its progress reported
    (the last walk of the bake: a progress bar goes to its end once)."""
    if report:
        yield from bake.chunks(step, normals=normals)
        return
    f = len(bake.times)
    into = bake.buffers(min(step, f))
    for s in range(0, f, step):
        yield s, min(f, s + step), bake.frames(s, min(f, s + step), into=into, normals=normals)


def _fill(bake, textures: dict, step: int, bounds, normals: bool, threads: int, report: bool = True) -> None:
    """Walk the bake a chunk at a time into ``textures`` ({key: [position, normal]}, None where
    not written in this walk), each texture's rows a task on the kernel's pool (a texture is one
    stream, fed in frame order: the bytes do not depend on the threads); gather ``bounds`` too,
    if given.  ``normals``: evaluate them (False: positions only); ``report``: see :func:`_chunks`."""
    from ..skin import kernel

    flats = {pr.key for pr in bake.prims if pr.flat}
    for s, _, chunk in _chunks(bake, step, normals, report):
        if bounds is not None:
            bounds.add(s, chunk, normals, flats)
        tasks = [(tex, s, values) for key, (p, n) in chunk.items()
                 for tex, values in zip(textures[key], (p, n)) if tex is not None and values is not None]
        tasks.sort(key=lambda t: -t[2].size)  # the largest first: the pool's two threads end together
        kernel.map_tasks(lambda task: task[0].add(task[1], task[2]), tasks, threads)


def _names(bake) -> dict:
    from ..io.names import primitive_names

    return primitive_names(bake.prims)


def _position_textures(bake, textures: dict, names: dict, lays: dict, vat_encoding: str, folder: str, step: int,
                       known) -> None:
    """Open each primitive's position texture (``known``: the bounds png16 remaps to)."""
    dtype = {"float16": np.float16, "float32": np.float32, "png16": np.uint16}[vat_encoding]
    for pr in bake.prims:
        if known is not None:
            lo, size = known.of(bake, pr, vat_encoding)
            lo64, size64 = lo.astype(np.float64), size.astype(np.float64)
        else:
            lo64 = size64 = np.zeros(3)  # (only png16 remaps to the bounds)
        file = f"{names[pr.key]}.position.{'png' if vat_encoding == 'png16' else 'exr'}"
        textures[pr.key][0] = _Texture(os.path.join(folder, file), lays[pr.key], dtype, step,
                                       functools.partial(encode_positions, encoding=vat_encoding, lo=lo64, size=size64,
                                                         table=decoded_table(lo64, size64) if known is not None else None),
                                       _distance)


def _normal_texture(pr, name: str, lay: dict, folder: str, step: int, normals: bool):
    """A primitive's normal texture, open for its rows (None: flat, or without normals)."""
    if not normals or pr.flat:
        return None
    return _Texture(os.path.join(folder, f"{name}.normal.png"), lay, np.uint16, step, encode_normals, _angle_degrees)


def _entry(bake, pr, name: str, lay: dict, vat_encoding: str, textures, bounds) -> dict:
    """A primitive's ``vat.json`` entry, its errors as measured."""
    pos, nrm = textures
    lo, size = bounds.of(bake, pr, vat_encoding)
    err = pos.worst
    diag = float(np.linalg.norm(size.astype(np.float64)))
    entry = {"key": pr.key, "name": name, "node": pr.inst.node, "mesh": pr.inst.mesh, "primitive": pr.info.primitive,
             "vertices": int(pr.geom.vertex_count), **lay, "position_texture": os.path.basename(pos.path),
             "bounds": {"min": [float(x) for x in lo], "size": [float(x) for x in size]},
             "max_position_error": err, "max_position_error_of_diagonal": err / diag if diag > 0 else 0.0}
    if nrm is not None:
        entry["max_normal_error_degrees"] = nrm.worst
    entry["normal_texture"] = None if nrm is None else os.path.basename(nrm.path)
    return entry


def _write_mesh(bake, folder: str, entries: list, lays: dict, bounds) -> None:
    """``mesh.glb``: every primitive at its first frame, its texel coordinates in a TEXCOORD set."""
    from .. import __version__
    from ..gltf.builder import GltfBuilder
    from .gltf import Materials, replay_mesh

    b = GltfBuilder(generator=f"gltfbake {__version__}")
    mats = Materials(bake.input, b)
    for pr, entry in zip(bake.prims, entries):
        texcoord, has_uv0 = _texcoord_sets(bake.input, pr.geom)
        entry["texcoord"] = texcoord
        uv = b.accessor(texel_coords(pr.geom.vertex_count, lays[pr.key]), target=ARRAY_BUFFER, minmax=False)
        # glTF wants TEXCOORD_n contiguous from 0: without a TEXCOORD_0 of its own the primitive
        # gets the texel coordinates there too, so that shaders find them in TEXCOORD_1 always
        extra = {texcoord: uv, **({"TEXCOORD_0": uv} if texcoord == "TEXCOORD_1" and not has_uv0
                                  else {})}
        entry["glb_node"] = replay_mesh(b, mats, pr, bounds.first[pr.key], [], [], morph=False, attributes=extra)
    used = sorted(mats.extensions & bake.input.extensions_used)
    if used:
        b.gltf["extensionsUsed"] = used
    b.gltf["asset"]["extras"] = {"gltfbake": {"input": bake.input.name, "vat": "vat.json"}}
    with open(os.path.join(folder, "mesh.glb"), "wb") as fh:
        b.write_glb(fh)


def _vat_document(bake, vat_encoding: str, entries: list, version: str) -> dict:
    """``vat.json``: the frames, their times and how to decode each primitive's textures."""
    return {"generator": f"gltfbake {version}", "input": bake.input.name, "frames": len(bake.times),
            "fps": float(bake.fps), "times": [float(t) for t in bake.times], "times_rule": bake.rule,
            "space": bake.space, "encoding": vat_encoding,
            "position_encoding": {"float16": "OpenEXR half RGB, absolute positions",
                                  "float32": "OpenEXR float RGB, absolute positions",
                                  "png16": "16-bit PNG RGB, p = bounds.min + bounds.size * value / 65535"}[vat_encoding],
            "normal_encoding": "16-bit PNG RGB, n = 2 * value / 65535 - 1 (normalise in the shader)",
            "layout": "vertex v of frame f: column v % width, row f * rows_per_frame + v // width; row 0 is the "
                      "image's top row (glTF/three.js v = (row + 0.5) / height)",
            "mesh": "mesh.glb", "primitives": entries}

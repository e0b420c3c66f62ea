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
Memory: the whole bake (the textures are written whole), and one primitive's textures twice
over (:func:`texture_bytes`): counted in the bake's ``max_output_bytes`` before it is evaluated.
"""
from __future__ import annotations

import functools
import json
import os

import numpy as np

from ..errors import ParameterError, warn
from ..gltf.spec import ARRAY_BUFFER
from ..io.png import ROWS_PER_BLOCK, write_png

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


def encode_image(values: np.ndarray, lay: dict, dtype, encode, error) -> tuple[np.ndarray, float]:
    """The [height, width, 3] texture of ``values`` [F, V, 3] in layout ``lay`` (texels past the
    last vertex zero), a block of frames at a time: ``encode(block)`` gives (texels, what a reader
    decodes from them), ``error(decoded, block)`` the largest error of a block."""
    f, v, _ = values.shape
    img = np.zeros((f, lay["rows_per_frame"] * lay["width"], 3), dtype)
    worst = 0.0
    step = max(1, BLOCK // max(1, v))
    for s in range(0, f, step):
        block = values[s:s + step]
        texels, decoded = encode(block)
        img[s:s + step, :v] = texels
        worst = max(worst, error(decoded, block))
    return img.reshape(lay["height"], lay["width"], 3), worst


def encode_positions(p: np.ndarray, encoding: str, lo: np.ndarray, size: np.ndarray):
    """(texel values, what a reader decodes from them) for positions [..., 3]."""
    if encoding == "float32":
        return p, p
    if encoding == "float16":
        h = p.astype(np.float16)
        return h, h.astype(np.float32)
    scale = np.where(size > 0, 65535.0 / np.where(size > 0, size, 1.0), 0.0)
    q = np.clip(np.rint((p - lo) * scale), 0, 65535).astype(np.uint16)
    return q, (lo + size * (q / 65535.0)).astype(np.float32)


def encode_normals(n: np.ndarray):
    q = np.clip(np.rint((n.astype(np.float64) * 0.5 + 0.5) * 65535.0), 0, 65535).astype(np.uint16)
    return q, (q * (2.0 / 65535.0) - 1.0).astype(np.float32)


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.square(a.astype(np.float64) - b).sum(-1).max(initial=0.0)))


def _angle_degrees(a: np.ndarray, b: np.ndarray) -> float:
    """The largest angle between directions ``a`` and ``b`` [..., 3] (2 asin of half the chord)."""
    a = a.astype(np.float64)
    na = a / np.maximum(np.sqrt(np.square(a).sum(-1, keepdims=True)), 1e-30)
    nb = b / np.maximum(np.sqrt(np.square(b.astype(np.float64)).sum(-1, keepdims=True)), 1e-30)
    chord = np.sqrt(np.square(na - nb).sum(-1).max(initial=0.0))
    return float(np.degrees(2 * np.arcsin(min(1.0, chord / 2))))


def _write_exr(path: str, image: np.ndarray) -> None:
    """Write ``image`` as an OpenEXR file.  OpenEXR reports a failed write (a full disk) as a
    RuntimeError: it becomes the OSError every other write gives, so the transaction reports it
    as one line naming the output (exit 3) and removes the temporaries."""
    import errno

    openexr = _openexr()
    header = {"compression": openexr.ZIP_COMPRESSION, "type": openexr.scanlineimage}
    try:
        with openexr.File(header, {"RGB": np.ascontiguousarray(image)}) as f:
            f.write(path)
    except RuntimeError as exc:
        text = str(exc)
        if "No space left on device" in text:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)) from None
        raise OSError(errno.EIO, f"OpenEXR could not write it ({text.splitlines()[0][:200] if text else 'no reason'})"
                      ) from None


def _write_image(path: str, image: np.ndarray) -> None:
    if path.endswith(".png"):
        with open(path, "wb") as fh:
            write_png(fh, image)
    else:
        _write_exr(path, image)


def _write_images(images: list) -> None:
    """Write [(path, image)], two at a time: deflate releases the GIL, and compressing is most of
    a large texture's cost."""
    if len(images) == 1:
        _write_image(*images[0])
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        for f in [pool.submit(_write_image, p, img) for p, img in images]:
            f.result()


PRIMITIVES_AT_ONCE = 2  # primitives whose textures are encoded and written at once (on two threads)
TEXEL_BYTES = {"float16": 2, "float32": 4, "png16": 2}  # per channel of a position texture


def texture_bytes(bake, vat_width: int | None, vat_encoding: str, normals: bool = True) -> int:
    """The most that writing ``bake``'s textures holds at once beyond the bake: the textures of
    the two largest primitives (two are encoded at once, see :func:`write_vat`; padded width x
    rows x 3 channels), and as many bytes again for their encoders (each makes a byte-swapped or
    framed copy; a primitive's two textures are encoded together)."""
    frames = len(bake.times)
    each = []
    for pr in bake.prims:
        lay = layout(pr.geom.vertex_count, frames, vat_width)
        texels = lay["height"] * lay["width"] * 3
        size = texels * TEXEL_BYTES[vat_encoding] + (texels * 2 if normals and bake.normals and not pr.flat else 0)
        framing = 2 * 2 * ROWS_PER_BLOCK * (1 + lay["width"] * 3 * 4)  # a PNG block, framed and as bytes, per thread
        each.append(2 * size + framing)
    return sum(sorted(each)[-PRIMITIVES_AT_ONCE:])


def check_texture_bytes(bake, vat_width: int | None, vat_encoding: str, normals: bool = True) -> None:
    """Refuse, before the bake is evaluated, textures that with the bake would exceed the bake's
    ``max_output_bytes`` (``--max-output-gb``)."""
    limit = bake.max_output_bytes
    if limit is None:
        return
    total = len(bake.times) * bake.frame_bytes + texture_bytes(bake, vat_width, vat_encoding, normals)
    if total > limit:
        raise ParameterError("the VAT textures would hold {total:.1f} GiB with the bake ({frames} frames); the limit is "
                             "{limit:.3g} GiB ({max_output_gb}): fewer frames or a narrower {vat_width}", "max_output_gb",
                             total=total / 2**30, frames=len(bake.times), limit=limit / 2**30)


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


def write_vat(bake, folder, vat_width: int | None = None, vat_encoding: str = "png16",
              normals: bool = True) -> int:
    """Write the textures, ``mesh.glb`` and ``vat.json`` of ``bake`` into ``folder`` (the
    transaction's temporary folder); returns the number of frames."""
    from .. import __version__
    from ..gltf.builder import GltfBuilder
    from ..io.names import primitive_names
    from .gltf import Materials, replay_mesh

    _check_options(vat_width, vat_encoding)
    frames = len(bake.times)
    check_texture_bytes(bake, vat_width, vat_encoding, normals)
    baked = bake.result().primitives  # the whole bake, as the textures are written whole
    b = GltfBuilder(generator=f"gltfbake {__version__}")
    mats = Materials(bake.input, b)
    names = primitive_names(bake.prims)
    lays = {pr.key: layout(pr.geom.vertex_count, frames, vat_width) for pr in bake.prims}
    for pr in bake.prims:
        if lays[pr.key]["height"] > TALL:
            warn(f"{pr.key}: its textures are {lays[pr.key]['height']} rows tall; many engines take at most {TALL} "
                 "(fewer frames or more texels per row)", None, bake.input.label)

    def textures(pr) -> dict:
        p, n = baked[pr.key].positions, baked[pr.key].normals if normals else None
        return _primitive_textures(bake, pr, names[pr.key], p, n, lays[pr.key], vat_encoding, folder)

    # primitives two at a time: one's encoding (numpy, which lets go of the GIL) beside the
    # other's deflate, where many small primitives each had encoded, then compressed, alone
    if len(bake.prims) > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(PRIMITIVES_AT_ONCE) as pool:
            made = list(pool.map(textures, bake.prims))
    else:
        made = [textures(pr) for pr in bake.prims]
    entries = []
    for pr, entry in zip(bake.prims, made):
        p, n = baked[pr.key].positions, baked[pr.key].normals if normals else None
        lay = lays[pr.key]
        texcoord, has_uv0 = _texcoord_sets(bake.input, pr.geom)
        entry["texcoord"] = texcoord
        uv = b.accessor(texel_coords(pr.geom.vertex_count, lay), target=ARRAY_BUFFER, minmax=False)
        # glTF wants TEXCOORD_n contiguous from 0: without a TEXCOORD_0 of its own the primitive
        # gets the texel coordinates there too, so that shaders find them in TEXCOORD_1 always
        extra = {texcoord: uv, **({"TEXCOORD_0": uv} if texcoord == "TEXCOORD_1" and not has_uv0
                                  else {})}
        entry["glb_node"] = replay_mesh(b, mats, pr, (p[0], None if n is None else n[0]), [], [], morph=False,
                                        attributes=extra)
        entries.append(entry)
    used = sorted(mats.extensions & bake.input.extensions_used)
    if used:
        b.gltf["extensionsUsed"] = used
    b.gltf["asset"]["extras"] = {"gltfbake": {"input": bake.input.name, "vat": "vat.json"}}
    with open(os.path.join(folder, "mesh.glb"), "wb") as fh:
        b.write_glb(fh)
    with open(os.path.join(folder, "vat.json"), "w") as text:
        json.dump(_vat_document(bake, vat_encoding, entries, __version__), text, indent=1, allow_nan=False)
        text.write("\n")
    return frames


def _bounds(bake, pr, flat: np.ndarray, vat_encoding: str) -> tuple[np.ndarray, np.ndarray]:
    """(min, size) float32 [3] of a primitive's positions over the bake, refused where the
    encoding (float16) or float32 (the extent) cannot hold them."""
    lo = flat.min(0) if len(flat) else np.zeros(3, np.float32)
    with np.errstate(over="ignore"):  # an overflow is refused below, in one line
        size = (flat.max(0) - lo) if len(flat) else np.zeros(3, np.float32)
    if vat_encoding == "float16" and len(flat) and float(np.abs(flat).max()) > HALF_MAX:
        raise ParameterError("{key}: positions reach {reach:.6g}, past float16's {most:g}; use {vat_encoding} "
                             "float32 or png16", "vat_encoding", key=pr.key, reach=float(np.abs(flat).max()),
                             most=HALF_MAX)
    if not np.all(np.isfinite(size)):  # finite positions whose extent float32 cannot hold
        span = ", ".join(f"{a:.6g}..{b:.6g}" for a, b in zip(lo.tolist(), flat.max(0).tolist()))
        raise bake.input.error(f"{pr.key}: its bounding box ({span}) is wider than float32 holds; "
                                   "vat.json's bounds.size cannot be written")
    return lo, size


def _primitive_textures(bake, pr, name: str, p, n, lay: dict, vat_encoding: str, folder: str) -> dict:
    """Write one primitive's position (and normal) textures; returns its ``vat.json`` entry.
    ``p``, ``n``: its positions and normals [F, V, 3] (``n`` None: no normal texture)."""
    lo, size = _bounds(bake, pr, p.reshape(-1, 3), vat_encoding)
    lo64, size64 = lo.astype(np.float64), size.astype(np.float64)
    dtype = {"float16": np.float16, "float32": np.float32, "png16": np.uint16}[vat_encoding]
    image, err = encode_image(p, lay, dtype, functools.partial(encode_positions, encoding=vat_encoding, lo=lo64,
                                                               size=size64), _distance)
    diag = float(np.linalg.norm(size64))
    position_file = f"{name}.position.{'png' if vat_encoding == 'png16' else 'exr'}"
    entry = {"key": pr.key, "name": name, "node": pr.inst.node, "mesh": pr.inst.mesh, "primitive": pr.info.primitive,
             "vertices": int(pr.geom.vertex_count), **lay, "position_texture": position_file,
             "bounds": {"min": [float(x) for x in lo], "size": [float(x) for x in size]},
             "max_position_error": err, "max_position_error_of_diagonal": err / diag if diag > 0 else 0.0}
    images = [(os.path.join(folder, position_file), image)]
    if n is not None:
        nimage, entry["max_normal_error_degrees"] = encode_image(n, lay, np.uint16, encode_normals, _angle_degrees)
        images.append((os.path.join(folder, f"{name}.normal.png"), nimage))
    entry["normal_texture"] = None if n is None else f"{name}.normal.png"
    _write_images(images)
    return entry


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

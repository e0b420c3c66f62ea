"""Read vertex animation textures back (``--format vat``, layout in :mod:`gltfbake.formats.vat`)
the way a vertex shader does: each vertex's frame-0 texel centre, offset by the frame's rows,
read at the nearest texel, then remapped as ``vat.json`` says.

    >>> vat = gltfbake.inspect.vat.decode("out/")
    >>> vat["times"]                                # [F] seconds
    >>> vat["primitives"]["node0_mesh0_prim0"]      # {"positions": [F, V, 3], "normals": [F, V, 3] or None}
"""
from __future__ import annotations

import json
import os

import numpy as np

from ..errors import GltfError
from ..io.png import read_png
from ..formats.vat import texel_coords


def _read_exr(path: str) -> np.ndarray:
    try:
        import OpenEXR
    except ImportError:
        raise GltfError('reading OpenEXR textures needs OpenEXR: pip install "gltfbake[vat]"', None, path) from None
    try:
        with OpenEXR.File(path) as f:
            channels = f.channels()
            rgb = channels.get("RGB")
            if rgb is None:
                rgb = np.stack([channels[c].pixels for c in "RGB"], axis=-1)
            else:
                rgb = rgb.pixels
    except (OSError, RuntimeError, KeyError) as exc:
        raise GltfError(f"not a readable RGB OpenEXR image ({exc})", None, path) from None
    return np.asarray(rgb, np.float32)


def _sample(image: np.ndarray, entry: dict, frames: int, path: str) -> np.ndarray:
    """[F, V, 3] texels the shader reads: frame f of vertex v at uv(v) + (0, f * rows / height)."""
    w, h, rows = entry["width"], entry["height"], entry["rows_per_frame"]
    if image.shape[:2] != (h, w):
        raise GltfError(f"image is {image.shape[1]} x {image.shape[0]}, vat.json says {w} x {h}", None, path)
    uv = texel_coords(entry["vertices"], entry).astype(np.float64)
    f = np.arange(frames)[:, None]
    x = np.floor(uv[None, :, 0] * w).astype(np.int64)
    y = np.floor((uv[None, :, 1] + f * rows / h) * h).astype(np.int64)
    return image[np.clip(y, 0, h - 1), np.clip(x, 0, w - 1)]


def decode(folder) -> dict:
    """The baked times and, per primitive key, the positions and normals [F, V, 3] (float32) the
    textures in ``folder`` (the one holding ``vat.json``) give a shader."""
    folder = os.fspath(folder)
    meta_path = os.path.join(folder, "vat.json")
    try:
        with open(meta_path) as fh:
            meta = json.load(fh)
        frames, encoding = int(meta["frames"]), meta["encoding"]
        entries = list(meta["primitives"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise GltfError(f"not a gltfbake VAT description ({exc})", None, meta_path) from None
    out = {}
    for e in entries:
        path = os.path.join(folder, e["position_texture"])
        if encoding == "png16":
            q = _sample(read_png(path), e, frames, path).astype(np.float64)
            lo, size = np.asarray(e["bounds"]["min"]), np.asarray(e["bounds"]["size"])
            pos = (lo + size * (q / 65535.0)).astype(np.float32)
        else:
            pos = _sample(_read_exr(path), e, frames, path)
        nrm = None
        if e.get("normal_texture"):
            npath = os.path.join(folder, e["normal_texture"])
            nrm = (_sample(read_png(npath), e, frames, npath) * (2.0 / 65535.0) - 1.0).astype(np.float32)
        out[e["key"]] = {"positions": pos, "normals": nrm}
    return {"times": np.asarray(meta["times"], np.float64), "fps": meta.get("fps"), "primitives": out}

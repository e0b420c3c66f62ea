"""What writers carry over from the source asset: extra vertex attributes, materials, images."""
from __future__ import annotations

import numpy as np

from ..document import read_uri


def prim_attributes(asset, mesh: int, primitive: int) -> dict:
    return dict(asset.doc.raw["meshes"][mesh]["primitives"][primitive].get("attributes") or {})


def extra_attributes(asset, mesh: int, primitive: int, prefixes=("TEXCOORD_", "COLOR_")) -> dict:
    """{semantic: float32 array} for the source's TEXCOORD_n / COLOR_n (normalized ints decoded)."""
    out = {}
    attrs = prim_attributes(asset, mesh, primitive)
    for sem in sorted(attrs):
        if sem.startswith(prefixes):
            ptr = f"/meshes/{mesh}/primitives/{primitive}/attributes/{sem}"
            out[sem] = asset.accessors.floats(attrs[sem], ptr).astype(np.float32)
    return out


def material_index(asset, mesh: int, primitive: int):
    m = asset.doc.raw["meshes"][mesh]["primitives"][primitive].get("material")
    mats = asset.doc.raw.get("materials") or []
    return m if isinstance(m, int) and 0 <= m < len(mats) else None


def image_bytes(asset, index: int) -> tuple[bytes, str]:
    """The bytes and MIME type of image ``index`` (from a data: URI, a file beside the input, or
    a buffer view)."""
    doc = asset.doc
    img = (doc.raw.get("images") or [])[index]
    ptr = f"/images/{index}"
    if img.get("bufferView") is not None:
        bv = doc.raw["bufferViews"][img["bufferView"]]
        data = doc.buffer_checked(bv["buffer"], ptr + "/bufferView")
        off = bv.get("byteOffset", 0)
        data = bytes(data[off:off + bv["byteLength"]])
    else:
        data = read_uri(doc, img.get("uri"), ptr + "/uri")
    mime = img.get("mimeType") or sniff_mime(data)
    return data, mime


def sniff_mime(data: bytes) -> str:
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "image/webp"
    return "application/octet-stream"


MIME_EXT = {"image/png": ".png", "image/jpeg": ".jpg", "image/webp": ".webp", "image/ktx2": ".ktx2"}

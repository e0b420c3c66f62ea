"""What writers carry over from the source asset: extra vertex attributes, materials, images."""
from __future__ import annotations

import math
import re

import numpy as np

from .document import read_uri
from ..errors import GltfError
from .spec import BYTE, FLOAT, SHORT, UNSIGNED_BYTE, UNSIGNED_SHORT


def extra_attributes(asset, mesh: int, primitive: int, prefixes=("TEXCOORD_", "COLOR_")) -> dict:
    """{semantic: float32 array} for the source's TEXCOORD_n / COLOR_n (normalized ints decoded):
    only the sets glTF allows, renumbered from 0 (see :func:`carried_sets`)."""
    out = {}
    attrs = asset.gltf.meshes[mesh].primitives[primitive].attributes
    for sem, src in carried_sets(asset, mesh, primitive).items():
        if sem.startswith(prefixes):
            ptr = f"/meshes/{mesh}/primitives/{primitive}/attributes/{src}"
            out[sem] = asset.accessors.floats(attrs[src], ptr).astype(np.float32)
    return out


_SET_NAME = re.compile(r"(TEXCOORD|COLOR)_(0|[1-9][0-9]*)\Z")  # ASCII digits, no leading zeros
_SPEC_FORMATS = {(FLOAT, False), (UNSIGNED_BYTE, True), (UNSIGNED_SHORT, True)}
# what KHR_mesh_quantization adds for TEXCOORD_n (not for COLOR_n)
_QUANTISED = {(BYTE, True), (BYTE, False), (UNSIGNED_BYTE, False), (SHORT, True), (SHORT, False),
              (UNSIGNED_SHORT, False)}


def carried_sets(asset, mesh: int, primitive: int) -> dict:
    """{semantic written: semantic in the source} of the TEXCOORD_n / COLOR_n sets a writer
    copies.  A set whose name, type, component type or count glTF does not allow is left out with
    a warning naming it (copied, it would make the output invalid); the rest are renumbered from
    0 in their source order, as glTF wants each kind's sets continuous.  Checked once per
    primitive (the writers ask several times)."""
    key = (mesh, primitive)
    if key in asset.carried:
        return asset.carried[key]
    attrs = asset.gltf.meshes[mesh].primitives[primitive].attributes
    base = f"/meshes/{mesh}/primitives/{primitive}/attributes"
    quantised = "KHR_mesh_quantization" in asset.gltf.extensionsUsed
    sets: dict = {}
    for sem in sorted(attrs):
        if not sem.startswith(("TEXCOORD_", "COLOR_")):
            continue
        name = _SET_NAME.match(sem)
        problem = (f"{sem} is not a set name glTF allows (TEXCOORD_n or COLOR_n)" if name is None
                   else _set_problem(asset, attrs, sem, name.group(1), f"{base}/{sem}", quantised))
        if problem:
            asset.doc.warn(f"{problem}; not copied", f"{base}/{sem}")
        else:
            assert name is not None  # (a name that does not match is a problem, warned above)
            sets.setdefault(name.group(1), []).append((int(name.group(2)), sem))
    out = {f"{kind}_{n}": src for kind in sorted(sets) for n, (_, src) in enumerate(sorted(sets[kind]))}
    asset.carried[key] = out
    return out


def _set_problem(asset, attrs, sem: str, kind: str, ptr: str, quantised: bool) -> str | None:
    acc = asset.accessors.meta(attrs[sem], ptr)
    types = ("VEC2",) if kind == "TEXCOORD" else ("VEC3", "VEC4")
    formats = _SPEC_FORMATS | (_QUANTISED if quantised and kind == "TEXCOORD" else set())
    if acc.type not in types:
        return f"{sem} is {acc.type}; glTF wants {' or '.join(types)}"
    if (acc.componentType, bool(acc.normalized)) not in formats:
        return (f"{sem} has componentType {acc.componentType}{' normalized' if acc.normalized else ''}, "
                f"which glTF does not allow for {kind}_n")
    count = asset.accessors.meta(attrs.get("POSITION"), f"{ptr.rsplit('/', 1)[0]}/POSITION").count
    if acc.count != count:
        return f"{sem} has {acc.count} elements, POSITION has {count}"
    return None


def texcoords_flipped(asset, mesh: int, primitive: int):
    """TEXCOORD_0 [V, 2] with V flipped (1 - v): glTF's UV origin is top-left, OBJ's and USD's
    bottom-left.  None where the primitive has none."""
    uv = extra_attributes(asset, mesh, primitive, ("TEXCOORD_0",)).get("TEXCOORD_0")
    return None if uv is None else np.stack([uv[:, 0], 1.0 - uv[:, 1]], 1)


def material_index(asset, mesh: int, primitive: int):
    m = asset.gltf.meshes[mesh].primitives[primitive].material
    if m is not None and not 0 <= m < len(asset.gltf.materials):
        asset.doc.warn(f"material {m} does not exist; written without a material",
                       f"/meshes/{mesh}/primitives/{primitive}/material")
        return None
    return m


def image_bytes(asset, index) -> tuple[bytes, str]:
    """The bytes and MIME type of image ``index`` (from a data: URI, a file beside the input, or
    a buffer view), every reference checked: :class:`~gltfbake.errors.GltfError` otherwise."""
    doc = asset.doc
    images = doc.gltf.images
    if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(images):
        raise doc.error(f"image {index!r} does not exist ({len(images)} images)")
    img = images[index]
    ptr = f"/images/{index}"
    if img.json is None:
        raise doc.error("image must be an object", ptr)
    if img.get("bufferView") is not None:
        # the accessors' own reading of a view: one set of checks and messages, meshopt decoded
        data = bytes(asset.accessors.view_bytes(img.get("bufferView"), ptr + "/bufferView")[1])
    elif img.get("uri") is not None:
        data = read_uri(doc, img.get("uri"), ptr + "/uri")
    else:
        raise doc.error("image has neither uri nor bufferView", ptr)
    mime = img.get("mimeType")
    return data, mime if isinstance(mime, str) and mime else sniff_mime(data)


def texture_image(asset, texture, pointer: str):
    """(bytes, MIME type, image index) of a texture's image, or None with a warning naming what
    is wrong (a texture that cannot be carried over does not stop a geometry bake; --strict
    makes it an error)."""
    doc = asset.doc
    textures = doc.gltf.textures
    try:
        if not isinstance(texture, int) or isinstance(texture, bool) or not 0 <= texture < len(textures):
            raise doc.error(f"texture {texture!r} does not exist ({len(textures)} textures)", pointer)
        source = textures[texture].get("source")
        if source is None:
            raise doc.error("texture has no source image", f"/textures/{texture}")
        data, mime = image_bytes(asset, source)
        return data, mime, source
    except GltfError as exc:
        doc.warn(f"{exc.message}; written without this texture", exc.pointer or pointer)
        return None


def sniff_mime(data: bytes) -> str:
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "image/webp"
    return "application/octet-stream"


MIME_EXT = {"image/png": ".png", "image/jpeg": ".jpg", "image/webp": ".webp", "image/ktx2": ".ktx2"}


def _numbers(v, n: int, lo: float | None = None, hi: float | None = None) -> bool:
    """``v`` is n finite numbers (n = 1: a bare number), each within [lo, hi] where given."""
    items = v if n > 1 and isinstance(v, list) else [v] if n == 1 and not isinstance(v, list) else None
    return (items is not None and len(items) == n
            and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                    and (lo is None or c >= lo) and (hi is None or c <= hi) for c in items))


# material fields a viewer reads, and what glTF allows in them (the writers copy the others as they are)
MATERIAL_VALUES = {
    "pbrMetallicRoughness/baseColorFactor": lambda v: _numbers(v, 4, 0.0, 1.0),
    "pbrMetallicRoughness/metallicFactor": lambda v: _numbers(v, 1, 0.0, 1.0),
    "pbrMetallicRoughness/roughnessFactor": lambda v: _numbers(v, 1, 0.0, 1.0),
    "emissiveFactor": lambda v: _numbers(v, 3, 0.0, 1.0),
    "alphaMode": lambda v: v in ("OPAQUE", "MASK", "BLEND"),
    "alphaCutoff": lambda v: _numbers(v, 1, 0.0),
    "doubleSided": lambda v: isinstance(v, bool),
    "name": lambda v: isinstance(v, str),
}


def base_color(asset, material: int) -> tuple[tuple, object]:
    """(RGBA factor, base-colour texture index or None) of a material, with what is malformed
    replaced by glTF's defaults (warned)."""
    doc = asset.doc
    pbr = doc.gltf.materials[material].get("pbrMetallicRoughness")
    pbr = pbr if isinstance(pbr, dict) else {}
    factor = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
    if not _numbers(factor, 4):  # any finite colour can go to an MTL or USD file (glTF's range is not needed)
        doc.warn("baseColorFactor must be 4 finite numbers; white is written",
                 f"/materials/{material}/pbrMetallicRoughness/baseColorFactor")
        factor = [1.0, 1.0, 1.0, 1.0]
    tex = pbr.get("baseColorTexture")
    return tuple(float(c) for c in factor), (tex.get("index") if isinstance(tex, dict) else None)

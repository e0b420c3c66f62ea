"""The source file as a writer may read it: :class:`Input`, its name and warnings, the extra
vertex sets (TEXCOORD_n, COLOR_n) writers carry over, its materials, textures, samplers and
images.  Writers see the input only through it (never the document or the asset), so what they
may copy, and how each malformed reference is warned about, is decided here once."""
from __future__ import annotations

import copy
import math
import re

import numpy as np

from .document import read_uri
from ..errors import GltfError
from .spec import BYTE, FLOAT, SHORT, UNSIGNED_BYTE, UNSIGNED_SHORT

_SET_NAME = re.compile(r"(TEXCOORD|COLOR)_(0|[1-9][0-9]*)\Z")  # ASCII digits, no leading zeros
_SPEC_FORMATS = {(FLOAT, False), (UNSIGNED_BYTE, True), (UNSIGNED_SHORT, True)}
# what KHR_mesh_quantization adds for TEXCOORD_n (not for COLOR_n)
_QUANTISED = {(BYTE, True), (BYTE, False), (UNSIGNED_BYTE, False), (SHORT, True), (SHORT, False),
              (UNSIGNED_SHORT, False)}


class Input:
    """What writers read of the source file (one per asset: ``Asset.input``, also a bake's
    ``input``).  ``name``: the file's name as given; ``label``: how its messages name it."""

    def __init__(self, doc, accessors):
        self._doc, self._accessors = doc, accessors
        self._gltf = doc.gltf
        self._carried: dict = {}  # (mesh, primitive): checked once, the writers ask several times

    @property
    def name(self) -> str:
        return self._doc.name

    @property
    def label(self):
        return self._doc.label

    def referenced_files(self) -> list:
        """Real paths of the file and every buffer and image it names: what no output may overwrite."""
        return self._doc.referenced_files()

    def warn(self, message: str, pointer: str | None = None) -> None:
        self._doc.warn(message, pointer)

    def error(self, message: str, pointer: str | None = None) -> GltfError:
        return self._doc.error(message, pointer)

    @property
    def extensions_used(self) -> set:
        return set(self._gltf.extensionsUsed)

    # -- vertex sets -----------------------------------------------------------------------------

    def attributes(self, mesh: int, primitive: int, prefixes=("TEXCOORD_", "COLOR_")) -> dict:
        """{semantic: float32 array} for the source's TEXCOORD_n / COLOR_n (normalized ints
        decoded): only the sets glTF allows, renumbered from 0 (see :meth:`carried_sets`)."""
        out = {}
        attrs = self._gltf.meshes[mesh].primitives[primitive].attributes
        for sem, src in self.carried_sets(mesh, primitive).items():
            if sem.startswith(prefixes):
                ptr = f"/meshes/{mesh}/primitives/{primitive}/attributes/{src}"
                out[sem] = self._accessors.floats(attrs[src], ptr).astype(np.float32)
        return out

    def carried_sets(self, mesh: int, primitive: int) -> dict:
        """{semantic written: semantic in the source} of the TEXCOORD_n / COLOR_n sets a writer
        copies.  A set whose name, type, component type or count glTF does not allow is left out
        with a warning naming it (copied, it would make the output invalid); the rest are
        renumbered from 0 in their source order, as glTF wants each kind's sets continuous."""
        key = (mesh, primitive)
        if key in self._carried:
            return self._carried[key]
        attrs = self._gltf.meshes[mesh].primitives[primitive].attributes
        base = f"/meshes/{mesh}/primitives/{primitive}/attributes"
        quantised = "KHR_mesh_quantization" in self._gltf.extensionsUsed
        sets: dict = {}
        for sem in sorted(attrs):
            if not sem.startswith(("TEXCOORD_", "COLOR_")):
                continue
            name = _SET_NAME.match(sem)
            problem = (f"{sem} is not a set name glTF allows (TEXCOORD_n or COLOR_n)" if name is None
                       else self._set_problem(attrs, sem, name.group(1), f"{base}/{sem}", quantised))
            if problem:
                self.warn(f"{problem}; not copied", f"{base}/{sem}")
            else:
                assert name is not None  # (a name that does not match is a problem, warned above)
                sets.setdefault(name.group(1), []).append((int(name.group(2)), sem))
        out = {f"{kind}_{n}": src for kind in sorted(sets) for n, (_, src) in enumerate(sorted(sets[kind]))}
        self._carried[key] = out
        return out

    def _set_problem(self, attrs, sem: str, kind: str, ptr: str, quantised: bool) -> str | None:
        acc = self._accessors.meta(attrs[sem], ptr)
        types = ("VEC2",) if kind == "TEXCOORD" else ("VEC3", "VEC4")
        formats = _SPEC_FORMATS | (_QUANTISED if quantised and kind == "TEXCOORD" else set())
        if acc.type not in types:
            return f"{sem} is {acc.type}; glTF wants {' or '.join(types)}"
        if (acc.componentType, bool(acc.normalized)) not in formats:
            return (f"{sem} has componentType {acc.componentType}{' normalized' if acc.normalized else ''}, "
                    f"which glTF does not allow for {kind}_n")
        count = self._accessors.meta(attrs.get("POSITION"), f"{ptr.rsplit('/', 1)[0]}/POSITION").count
        if acc.count != count:
            return f"{sem} has {acc.count} elements, POSITION has {count}"
        return None

    def texcoords_flipped(self, mesh: int, primitive: int):
        """TEXCOORD_0 [V, 2] with V flipped (1 - v): glTF's UV origin is top-left, OBJ's and
        USD's bottom-left.  None where the primitive has none."""
        uv = self.attributes(mesh, primitive, ("TEXCOORD_0",)).get("TEXCOORD_0")
        return None if uv is None else np.stack([uv[:, 0], 1.0 - uv[:, 1]], 1)

    # -- materials, textures, samplers, images ---------------------------------------------------

    def material_index(self, mesh: int, primitive: int):
        """The primitive's material index, or None (none, or one that does not exist: warned)."""
        m = self._gltf.meshes[mesh].primitives[primitive].material
        if m is not None and not 0 <= m < len(self._gltf.materials):
            self.warn(f"material {m} does not exist; written without a material",
                      f"/meshes/{mesh}/primitives/{primitive}/material")
            return None
        return m

    def material_name(self, index: int):
        return self._gltf.materials[index].name

    def material_json(self, index: int):
        """A copy of material ``index``'s JSON object (None where it is not an object)."""
        return copy.deepcopy(self._gltf.materials[index].json)

    def base_color(self, material: int) -> tuple[tuple, object]:
        """(RGBA factor, base-colour texture index or None) of a material, with what is
        malformed replaced by glTF's defaults (warned)."""
        pbr = self._gltf.materials[material].get("pbrMetallicRoughness")
        pbr = pbr if isinstance(pbr, dict) else {}
        factor = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
        if not _numbers(factor, 4):  # any finite colour can go to an MTL or USD file (glTF's range is not needed)
            self.warn("baseColorFactor must be 4 finite numbers; white is written",
                      f"/materials/{material}/pbrMetallicRoughness/baseColorFactor")
            factor = [1.0, 1.0, 1.0, 1.0]
        tex = pbr.get("baseColorTexture")
        return tuple(float(c) for c in factor), (tex.get("index") if isinstance(tex, dict) else None)

    def texture_json(self, index: int) -> dict:
        """A copy of texture ``index``'s JSON object (an index :meth:`texture_image` accepted)."""
        return copy.deepcopy(self._gltf.textures[index].json)

    def sampler_json(self, index):
        """Sampler ``index``'s JSON object, or None where there is no such sampler object."""
        samplers = self._gltf.samplers
        if isinstance(index, int) and not isinstance(index, bool) and 0 <= index < len(samplers):
            return samplers[index].json
        return None

    def image_name(self, index: int):
        return self._gltf.images[index].name

    def image_bytes(self, index) -> tuple[bytes, str]:
        """The bytes and MIME type of image ``index`` (from a data: URI, a file beside the
        input, or a buffer view), every reference checked: :class:`~gltfbake.errors.GltfError`
        otherwise."""
        doc = self._doc
        images = doc.gltf.images
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(images):
            raise doc.error(f"image {index!r} does not exist ({len(images)} images)")
        img = images[index]
        ptr = f"/images/{index}"
        if img.json is None:
            raise doc.error("image must be an object", ptr)
        if img.get("bufferView") is not None:
            # the accessors' own reading of a view: one set of checks and messages, meshopt decoded
            data = bytes(self._accessors.view_bytes(img.get("bufferView"), ptr + "/bufferView")[1])
        elif img.get("uri") is not None:
            data = read_uri(doc, img.get("uri"), ptr + "/uri")
        else:
            raise doc.error("image has neither uri nor bufferView", ptr)
        mime = img.get("mimeType")
        return data, mime if isinstance(mime, str) and mime else sniff_mime(data)

    def texture_image(self, texture, pointer: str):
        """(bytes, MIME type, image index) of a texture's image, or None with a warning naming
        what is wrong (a texture that cannot be carried over does not stop a geometry bake;
        --strict makes it an error)."""
        doc = self._doc
        textures = doc.gltf.textures
        try:
            if not isinstance(texture, int) or isinstance(texture, bool) or not 0 <= texture < len(textures):
                raise doc.error(f"texture {texture!r} does not exist ({len(textures)} textures)", pointer)
            source = textures[texture].get("source")
            if source is None:
                raise doc.error("texture has no source image", f"/textures/{texture}")
            data, mime = self.image_bytes(source)
            return data, mime, source
        except GltfError as exc:
            # (a warning, or under --strict the error: words that hold whether the output is written or not)
            doc.warn(f"{exc.message}; the output cannot carry this texture", exc.pointer or pointer)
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

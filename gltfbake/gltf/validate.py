"""Structural checks on the JSON, before it becomes the typed model (:mod:`gltfbake.gltf.model`).

A wrongly typed field must be one line naming the element, not a Python exception deep in the
bake; this walks the parts of the document a bake uses and names the element instead.
Only types and shapes are checked here; references and data are checked where they are used.
"""
from __future__ import annotations

from ..errors import GltfError

INT, NUM, STR, BOOL, DICT, LIST = "integer", "number", "string", "boolean", "object", "array"

# field -> expected kind, for the objects of each top-level array.  Only what a bake reads:
# metadata it does not use (min/max, names, extras) is tolerated whatever it holds.  Nested objects are listed
# with a dotted path ("sparse.indices") and arrays of integers as ("array", INT).
_SCHEMA = {
    "accessors": {"bufferView": INT, "byteOffset": INT, "componentType": INT, "normalized": BOOL,
                  "count": INT, "type": STR, "sparse": DICT},
    "bufferViews": {"buffer": INT, "byteOffset": INT, "byteLength": INT, "byteStride": INT, "target": INT},
    "buffers": {"uri": STR, "byteLength": INT},
    "meshes": {"primitives": (LIST, DICT), "weights": (LIST, NUM)},
    "nodes": {"camera": INT, "children": (LIST, INT), "skin": INT, "matrix": (LIST, NUM), "mesh": INT,
              "rotation": (LIST, NUM), "scale": (LIST, NUM), "translation": (LIST, NUM),
              "weights": (LIST, NUM)},
    "skins": {"inverseBindMatrices": INT, "skeleton": INT, "joints": (LIST, INT)},
    "animations": {"channels": (LIST, DICT), "samplers": (LIST, DICT)},
    "scenes": {"nodes": (LIST, INT)},
}
_NESTED = {
    ("meshes", "primitives"): {"attributes": DICT, "indices": INT, "material": INT, "mode": INT,
                               "targets": (LIST, DICT)},
    ("animations", "channels"): {"sampler": INT, "target": DICT},
    ("animations", "samplers"): {"input": INT, "interpolation": STR, "output": INT},
}
_SPARSE = {"count": INT, "indices": DICT, "values": DICT}
_SPARSE_INDICES = {"bufferView": INT, "byteOffset": INT, "componentType": INT}
_SPARSE_VALUES = {"bufferView": INT, "byteOffset": INT}
_TARGET = {"node": INT, "path": STR}


def _is(kind, value) -> bool:
    if kind == INT:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == NUM:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == STR:
        return isinstance(value, str)
    if kind == BOOL:
        return isinstance(value, bool)
    if kind == DICT:
        return isinstance(value, dict)
    return False


def _check_object(obj, spec, pointer, name):
    if not isinstance(obj, dict):
        raise GltfError(f"must be an object, not {type(obj).__name__}", pointer, name)
    for key, kind in spec.items():
        if key not in obj:
            continue
        value = obj[key]
        ptr = f"{pointer}/{key}"
        if isinstance(kind, tuple):
            if not isinstance(value, list):
                raise GltfError(f"must be an array, not {value!r:.60}", ptr, name)
            for i, item in enumerate(value):
                if not _is(kind[1], item):
                    raise GltfError(f"must be an array of {kind[1]}s; item {i} is {item!r:.60}", f"{ptr}/{i}", name)
        elif not _is(kind, value):
            raise GltfError(f"must be {'an' if kind[0] in 'aeiou' else 'a'} {kind}, not {value!r:.60}", ptr, name)


def check_schema(raw: dict, name: str) -> None:
    """Raise :class:`GltfError` at the first wrongly typed field that a bake would read."""
    asset = raw.get("asset")
    if not isinstance(asset, dict):
        raise GltfError("the required 'asset' object is missing", "/asset", name)
    version = asset.get("version")
    if not isinstance(version, str) or not version.startswith("2"):
        raise GltfError(f"glTF version {version!r} is not supported (only 2.x)", "/asset/version", name)
    if "scene" in raw and not _is(INT, raw["scene"]):
        raise GltfError(f"must be an integer, not {raw['scene']!r:.60}", "/scene", name)
    for top in ("extensionsRequired", "extensionsUsed"):
        if top in raw and not (isinstance(raw[top], list) and all(isinstance(e, str) for e in raw[top])):
            raise GltfError("must be an array of strings", f"/{top}", name)
    for top in ("materials", "textures", "images", "samplers"):  # their items: checked by the writers that copy them
        if top in raw and not isinstance(raw[top], list):
            raise GltfError(f"must be an array, not {type(raw[top]).__name__}", f"/{top}", name)
    for top, spec in _SCHEMA.items():
        items = raw.get(top)
        if items is None:
            continue
        if not isinstance(items, list):
            raise GltfError(f"must be an array, not {type(items).__name__}", f"/{top}", name)
        for i, obj in enumerate(items):
            ptr = f"/{top}/{i}"
            _check_object(obj, spec, ptr, name)
            for (parent, key), sub in _NESTED.items():
                if parent == top:
                    for j, child in enumerate(obj.get(key) or []):
                        _check_object(child, sub, f"{ptr}/{key}/{j}", name)
            if top == "accessors" and "sparse" in obj:
                sp = obj["sparse"]
                _check_object(sp, _SPARSE, f"{ptr}/sparse", name)
                for key, sub in (("indices", _SPARSE_INDICES), ("values", _SPARSE_VALUES)):
                    if key not in sp:
                        raise GltfError(f"sparse accessor has no '{key}'", f"{ptr}/sparse", name)
                    _check_object(sp[key], sub, f"{ptr}/sparse/{key}", name)
            if top == "animations":
                for j, ch in enumerate(obj.get("channels") or []):
                    if "target" in ch:
                        _check_object(ch["target"], _TARGET, f"{ptr}/channels/{j}/target", name)
            if top == "meshes":
                for j, prim in enumerate(obj.get("primitives") or []):
                    for k, attrs in [("attributes", prim.get("attributes") or {})] + [
                        (f"targets/{t}", tg) for t, tg in enumerate(prim.get("targets") or [])
                    ]:
                        for sem, acc in attrs.items():
                            if not _is(INT, acc):
                                raise GltfError(f"must be an accessor index, not {acc!r:.60}",
                                                f"{ptr}/primitives/{j}/{k}/{sem}", name)

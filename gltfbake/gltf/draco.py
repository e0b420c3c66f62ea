"""Primitives compressed with KHR_draco_mesh_compression, decoded by Google's Draco library
through DracoPy (the ``[draco]`` extra: the reference decoder, which dequantises as Draco
defines it).

The decoded arrays stand in for the accessors the primitive names (attributes through the
extension's ``attributes`` map of Draco unique ids, indices from Draco's faces), so they go
through the same checks as uncompressed data.  Vertex order is Draco's decoded order, as the
extension specifies; attributes the extension does not list are read from their accessors.
"""
from __future__ import annotations

import numpy as np

from .accessors import COMPONENT_DTYPES, TYPE_SIZES
from .spec import component_name


def _dracopy(doc, ptr):
    try:
        import DracoPy
    except ImportError:
        raise doc.error('Draco-compressed primitives need DracoPy: pip install "gltfbake[draco]"', ptr) from None
    return DracoPy


def _as_accessor(doc, accessors, index, values: np.ndarray, ptr: str) -> np.ndarray:
    acc = accessors.meta(index, ptr)
    dtype, width = COMPONENT_DTYPES[acc.componentType], TYPE_SIZES[acc.type]
    values = np.asarray(values)
    if values.ndim == 1:
        values = values[:, None]
    # More rows than declared is what some exporters write (the Khronos Draco samples of
    # CesiumMan, Monster...): viewers use the decoded count, and so does the bake (decode_primitive warns)
    if values.shape[1:] != (width,) or values.shape[0] < acc.count:
        raise doc.error(f"Draco decoded {values.shape[0]} x {values.shape[1]} values, accessor {index} declares "
                        f"{acc.count} x {width}", ptr)
    if dtype.kind == "f":
        out = values.astype(np.float32)
        if not np.all(np.isfinite(out)):
            raise doc.error("Draco decoded non-finite values", ptr)
        return out
    info = np.iinfo(dtype)
    if values.dtype.kind == "f" and not np.array_equal(values, np.round(values)):
        raise doc.error(f"Draco decoded fractional values for a {component_name(acc.componentType)} accessor", ptr)
    if values.size and (values.min() < info.min or values.max() > info.max):
        raise doc.error(f"Draco decoded values outside {component_name(acc.componentType)}'s range", ptr)
    return values.astype(dtype)


def _check_header(doc, data, ptr: str) -> None:
    """Refuse, from the stream's header and before decoding it, what is not a Draco triangle mesh:
    a point cloud of a few hundred bytes can decode to hundreds of millions of points."""
    head = bytes(data[:8])
    if head[:5] != b"DRACO":
        raise doc.error("the Draco stream cannot be decoded (its buffer view has no DRACO header)", ptr)
    if len(head) < 8 or head[7] != 1:  # the header's encoder type: 0 point cloud, 1 triangular mesh
        kind = "a point cloud" if head[7:8] == b"\0" else f"encoder type {head[7:8].hex() or 'missing'}"
        raise doc.error(f"the Draco stream is {kind}, not a triangle mesh (only triangle meshes are decoded)", ptr)


def decode_primitive(doc, accessors, mesh: int, index: int, prim) -> None:
    """Decode the Draco data of ``/meshes/mesh/primitives/index`` into ``accessors``."""
    ptr = f"/meshes/{mesh}/primitives/{index}/extensions/KHR_draco_mesh_compression"
    ext = prim.draco
    if not isinstance(ext, dict) or not isinstance(ext.get("attributes"), dict):
        raise doc.error("must be an object with bufferView and attributes", ptr)
    view = ext.get("bufferView")
    if not isinstance(view, int) or isinstance(view, bool):
        raise doc.error(f"bufferView must be an index, not {view!r}", ptr + "/bufferView")
    draco = _dracopy(doc, ptr)
    _, data = accessors.view_bytes(view, ptr + "/bufferView")
    _check_header(doc, data, ptr)
    try:
        decoded = draco.decode(bytes(data))
    except Exception as exc:  # DracoPy raises its own types (FileTypeException, ValueError, ...)
        raise doc.error(f"the Draco stream cannot be decoded ({type(exc).__name__}: {exc})", ptr) from None
    if prim.mode not in (4, None) or not hasattr(decoded, "faces"):
        raise doc.error("only triangle meshes are decoded from Draco (this stream is a point cloud or the "
                        "primitive's mode is not TRIANGLES)", ptr)
    for sem, uid in ext["attributes"].items():
        aptr = f"{ptr}/attributes/{sem}"
        if sem not in prim.attributes:
            raise doc.error(f"names {sem}, which the primitive's attributes do not have", aptr)
        attr = decoded.get_attribute_by_unique_id(uid) if isinstance(uid, int) else None
        if attr is None:
            raise doc.error(f"the Draco stream has no attribute with unique id {uid!r}", aptr)
        values = _as_accessor(doc, accessors, prim.attributes[sem], attr["data"], aptr)
        accessors.provide(prim.attributes[sem], values)
        declared = accessors.meta(prim.attributes[sem], aptr).count
        if sem == "POSITION" and len(values) > declared:
            doc.warn(f"the Draco stream decodes to {len(values)} vertices, accessor {prim.attributes[sem]} declares "
                     f"{declared}; the decoded count is used (as three.js does)", aptr)
    if prim.indices is not None:
        faces = _as_accessor(doc, accessors, prim.indices, np.asarray(decoded.faces).reshape(-1), ptr)
        accessors.provide(prim.indices, faces)
        declared = accessors.meta(prim.indices, ptr).count
        if len(faces) > declared:
            doc.warn(f"the Draco stream decodes to {len(faces)} indices, accessor {prim.indices} declares {declared}; "
                     "the decoded count is used (as three.js does)", ptr)

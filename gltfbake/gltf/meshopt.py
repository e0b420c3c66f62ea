"""Buffer views compressed with EXT_meshopt_compression / KHR_meshopt_compression (gltfpack,
glTF-Transform's ``meshopt``), decoded by meshoptimizer's reference C decoders.

The decoders come from the ``meshoptimizer`` package on PyPI (the ``[meshopt]`` extra), called
through ctypes with buffers sized here: its Python layer allocates ``count`` elements where the
decoder writes ``count * byteStride`` bytes (a heap overflow) and mistypes 16-bit indices, so
only its compiled library is used.  The C decoders check their input and return an error for a
corrupt stream; they never read or write past the sizes given.
"""
from __future__ import annotations

import ctypes
import functools
import os

import numpy as np

MODES = ("ATTRIBUTES", "TRIANGLES", "INDICES")
FILTERS = ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL")


class MeshoptMissing(ImportError):
    pass


def _library_file() -> str:
    """The compiled meshoptimizer library the ``meshoptimizer`` package ships (found as a file
    beside the package, not through its private loader module)."""
    import glob
    import importlib.machinery
    import importlib.util

    try:
        spec = importlib.util.find_spec("meshoptimizer")
    except (ImportError, ValueError):  # (ValueError: sys.modules holds None for it)
        spec = None
    folders = list(spec.submodule_search_locations or []) if spec is not None else []
    for folder in folders:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            found = sorted(glob.glob(os.path.join(folder, f"_meshoptimizer*{suffix}")))
            if found:
                return found[0]
    raise MeshoptMissing('meshopt-compressed files need meshoptimizer: pip install "gltfbake[meshopt]"')


@functools.lru_cache(maxsize=1)
def _lib():
    lib = ctypes.CDLL(_library_file())  # a handle of our own: our argument types, not the wrapper's
    vp, sz, u8 = ctypes.c_void_p, ctypes.c_size_t, ctypes.POINTER(ctypes.c_ubyte)
    for name in ("meshopt_decodeVertexBuffer", "meshopt_decodeIndexBuffer", "meshopt_decodeIndexSequence"):
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = [vp, sz, sz, u8, sz], ctypes.c_int
    for name in ("meshopt_decodeFilterOct", "meshopt_decodeFilterQuat", "meshopt_decodeFilterExp"):
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = [vp, sz, sz], None
    return lib


def check(ext: dict, byte_length) -> str | None:
    """What is wrong with a compression object for a view of ``byte_length`` bytes (or None)."""
    mode, flt = ext.get("mode"), ext.get("filter", "NONE")
    for key in ("buffer", "byteLength", "count", "byteStride"):
        v = ext.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v < (0 if key == "buffer" else 1):
            return f"{key} must be a positive integer, not {v!r}"
    count, stride = int(ext["count"]), int(ext["byteStride"])
    off = ext.get("byteOffset", 0)
    if not isinstance(off, int) or isinstance(off, bool) or off < 0:
        return f"byteOffset must be a non-negative integer, not {off!r}"
    if mode not in MODES:
        return f"mode must be one of {', '.join(MODES)}, not {mode!r}"
    if flt == "COLOR":
        return "filter COLOR (KHR_meshopt_compression) is not decoded by gltfbake yet"
    if flt not in FILTERS:
        return f"filter must be one of {', '.join(FILTERS)}, not {flt!r}"
    if count * stride != byte_length:
        return f"count x byteStride = {count * stride} bytes, the bufferView's byteLength is {byte_length}"
    if mode == "ATTRIBUTES" and (stride % 4 or stride > 256):
        return f"ATTRIBUTES need a byteStride that is a multiple of 4 up to 256, not {stride}"
    if mode != "ATTRIBUTES" and stride not in (2, 4):
        return f"{mode} need a byteStride of 2 or 4, not {stride}"
    if mode == "TRIANGLES" and count % 3:
        return f"TRIANGLES need a count that is a multiple of 3, not {count}"
    if flt != "NONE" and mode != "ATTRIBUTES":
        return f"filter {flt} applies to ATTRIBUTES only"
    if (flt == "OCTAHEDRAL" and stride not in (4, 8)) or (flt == "QUATERNION" and stride != 8):
        return f"filter {flt} cannot have byteStride {stride}"
    return None


def decode(ext: dict, source: memoryview) -> np.ndarray | str:
    """The bufferView's bytes from its compressed ``source``; a string says why it failed."""
    lib = _lib()
    count, stride, mode = ext["count"], ext["byteStride"], ext["mode"]
    out = np.zeros(count * stride, np.uint8)
    src = np.frombuffer(source, np.uint8)
    src_ptr = src.ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte))
    fn = {"ATTRIBUTES": lib.meshopt_decodeVertexBuffer, "TRIANGLES": lib.meshopt_decodeIndexBuffer,
          "INDICES": lib.meshopt_decodeIndexSequence}[mode]
    rc = fn(out.ctypes.data, count, stride, src_ptr, len(src))
    if rc != 0:
        return f"the compressed {mode.lower()} stream is corrupt (meshoptimizer's decoder returned {rc})"
    flt = ext.get("filter", "NONE")
    if flt != "NONE":
        {"OCTAHEDRAL": lib.meshopt_decodeFilterOct, "QUATERNION": lib.meshopt_decodeFilterQuat,
         "EXPONENTIAL": lib.meshopt_decodeFilterExp}[flt](out.ctypes.data, count, stride)
    return out  # (not a bytes copy: that doubled the peak)


def decoded_bytes(gltf, primitives) -> int:
    """Bytes the compressed buffer views that the accessors of ``primitives`` ((mesh, primitive)
    pairs) read decode to, each view once: what a bake allocates for them before any check of
    the accessors that read them (a 3-vertex accessor may name a view of gigabytes)."""
    views = set()
    for m, p in primitives:
        prim = gltf.meshes[m].primitives[p]
        accs = [*prim.attributes.values(), prim.indices, *(a for t in prim.targets for a in t.values())]
        for a in accs:
            if isinstance(a, int) and 0 <= a < len(gltf.accessors):
                v = gltf.accessors[a].bufferView
                if isinstance(v, int) and 0 <= v < len(gltf.bufferViews) and gltf.bufferViews[v].compression_name:
                    views.add(v)
    lengths = (gltf.bufferViews[v].byteLength for v in views)
    return sum(n for n in lengths if isinstance(n, int) and not isinstance(n, bool) and n > 0)

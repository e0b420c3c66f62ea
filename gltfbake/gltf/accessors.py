"""Decode glTF accessors into numpy arrays: every component type, normalized integers,
byteStride, matrix column padding and sparse substitution, each checked against its buffer view
before a byte is copied."""
from __future__ import annotations

import numpy as np

from .spec import BYTE, FLOAT, SHORT, UNSIGNED_BYTE, UNSIGNED_INT, UNSIGNED_SHORT, component_name

COMPONENT_DTYPES: dict[int, np.dtype] = {
    BYTE: np.dtype("<i1"),
    UNSIGNED_BYTE: np.dtype("<u1"),
    SHORT: np.dtype("<i2"),
    UNSIGNED_SHORT: np.dtype("<u2"),
    UNSIGNED_INT: np.dtype("<u4"),
    FLOAT: np.dtype("<f4"),
}
TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
# Decoded arrays larger than this are refused before allocation (a corrupt count, not a real mesh).
MAX_ACCESSOR_BYTES = 1 << 32


def _norm_scale(dtype: np.dtype) -> float:
    return float(np.iinfo(dtype).max)


class Accessors:
    """Decoded accessors of one document, cached by index.

    ``get(i)`` returns the raw component values (float32 / integer dtype) shaped ``[count, n]``;
    ``floats(i)`` returns float64 with ``normalized`` integers mapped to [0, 1] / [-1, 1].
    """

    def __init__(self, doc):
        self.doc = doc
        self._cache: dict[int, np.ndarray] = {}
        self._decoded: dict[int, np.ndarray] = {}  # meshopt-compressed buffer views, decoded once

    def meta(self, index, pointer: str):
        accs = self.doc.gltf.accessors or []
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(accs):
            raise self.doc.error(f"accessor {index!r} does not exist ({len(accs)} accessors)", pointer)
        acc = accs[index]
        ptr = f"/accessors/{index}"
        if acc.componentType not in COMPONENT_DTYPES:
            raise self.doc.error(f"unknown componentType {acc.componentType!r}", ptr + "/componentType")
        if acc.type not in TYPE_SIZES:
            raise self.doc.error(f"unknown type {acc.type!r}", ptr + "/type")
        if not isinstance(acc.count, int) or acc.count < 1:
            raise self.doc.error(f"count must be a positive integer, not {acc.count!r}", ptr + "/count")
        return acc

    def get(self, index: int, pointer: str = "") -> np.ndarray:
        if index in self._cache:
            return self._cache[index]
        acc = self.meta(index, pointer)
        arr = self._decode(index, acc)
        arr.setflags(write=False)
        self._cache[index] = arr
        return arr

    def provide(self, index: int, values: np.ndarray) -> None:
        """Stand ``values`` (shaped and typed as accessor ``index`` declares) in for the
        accessor's data: what a compressed primitive decodes to."""
        values.setflags(write=False)
        self._cache[index] = values

    def count(self, index: int, pointer: str = "") -> int:
        """The elements accessor ``index`` holds: what was decoded for it (a Draco stream may
        hold more than the accessor declares), else its declared count."""
        return len(self._cache[index]) if index in self._cache else self.meta(index, pointer).count

    def floats(self, index: int, pointer: str = "") -> np.ndarray:
        acc = self.meta(index, pointer)
        arr = self.get(index, pointer)
        if arr.dtype.kind == "f":
            return arr.astype(np.float64)
        if acc.normalized:
            scale = _norm_scale(arr.dtype)
            out = arr.astype(np.float64) / scale
            if arr.dtype.kind == "i":
                np.maximum(out, -1.0, out=out)  # the spec's max(c / 127, -1) rule
            return out
        return arr.astype(np.float64)

    # -- decoding ----------------------------------------------------------------------------

    def _decode(self, index: int, acc) -> np.ndarray:
        ptr = f"/accessors/{index}"
        dtype = COMPONENT_DTYPES[acc.componentType]
        ncomp = TYPE_SIZES[acc.type]
        count = int(acc.count)
        if count * ncomp * max(dtype.itemsize, 8) > MAX_ACCESSOR_BYTES:
            raise self.doc.error(f"count {count} is too large to be real ({count * ncomp} components)", ptr + "/count")
        if acc.bufferView is not None:
            base = self._read_view(acc.bufferView, acc.byteOffset or 0, count, dtype, acc.type, ptr)
        else:
            base = np.zeros((count, ncomp), dtype)  # the spec's zeros (gltfbake writes these for still frames)
        if acc.sparse is not None:
            base = self._apply_sparse(acc, base, dtype, ptr)
        return base

    def view_bytes(self, view_index, pointer):
        views = self.doc.gltf.bufferViews or []
        if not isinstance(view_index, int) or isinstance(view_index, bool) or not 0 <= view_index < len(views):
            raise self.doc.error(f"bufferView {view_index!r} does not exist ({len(views)} buffer views)", pointer)
        view = views[view_index]
        vptr = f"/bufferViews/{view_index}"
        length = view.byteLength
        if not isinstance(length, int) or length < 1:
            raise self.doc.error(f"byteLength must be a positive integer, not {length!r}", vptr + "/byteLength")
        if view.compression is not None:
            return view, self._decompressed(view_index, view, vptr).data  # (a memoryview of the array)
        data = self.doc.buffer_checked(view.buffer, vptr + "/buffer")
        off = view.byteOffset or 0
        if off < 0 or off + length > len(data):
            raise self.doc.error(
                f"bytes {off}..{off + length} are outside buffer {view.buffer} ({len(data)} bytes)", vptr + "/byteLength"
            )
        return view, memoryview(data)[off : off + length]

    def _decompressed(self, index: int, view, vptr: str) -> np.ndarray:
        """The bytes (uint8) of a meshopt-compressed buffer view (its own buffer is a fallback, never read)."""
        if index in self._decoded:
            return self._decoded[index]
        from . import meshopt

        ptr = f"{vptr}/extensions/{view.compression_name}"
        ext = view.compression
        if not isinstance(ext, dict):
            raise self.doc.error("must be an object", ptr)
        problem = meshopt.check(ext, view.byteLength)
        if problem:
            raise self.doc.error(problem, ptr)
        if view.byteLength > MAX_ACCESSOR_BYTES:
            raise self.doc.error(f"byteLength {view.byteLength} is too large to be real", vptr + "/byteLength")
        data = self.doc.buffer_checked(ext["buffer"], ptr + "/buffer")
        off = ext.get("byteOffset", 0)
        if off + ext["byteLength"] > len(data):
            raise self.doc.error(f"bytes {off}..{off + ext['byteLength']} are outside buffer {ext['buffer']} "
                                 f"({len(data)} bytes)", ptr + "/byteLength")
        try:
            out = meshopt.decode(ext, memoryview(data)[off:off + ext["byteLength"]])
        except meshopt.MeshoptMissing as exc:
            raise self.doc.error(str(exc), ptr) from None
        if isinstance(out, str):
            raise self.doc.error(out, ptr)
        self._decoded[index] = out
        return out

    def _read_view(self, view_index, offset, count, dtype, type_, ptr) -> np.ndarray:
        view, mem = self.view_bytes(view_index, ptr + "/bufferView")
        ncomp = TYPE_SIZES[type_]
        csize = dtype.itemsize
        # Matrix columns start on 4-byte boundaries (MAT2/MAT3 with 1- or 2-byte components).
        if type_ in ("MAT2", "MAT3", "MAT4"):
            rows = {"MAT2": 2, "MAT3": 3, "MAT4": 4}[type_]
            col_bytes = (rows * csize + 3) & ~3
            elem = col_bytes * rows
        else:
            rows, col_bytes, elem = None, None, ncomp * csize
        stride = view.byteStride or elem
        if view.byteStride is not None and (view.byteStride < elem or view.byteStride > 252 or view.byteStride % 4):
            raise self.doc.error(
                f"byteStride {view.byteStride} is invalid for {type_} of {csize}-byte components ({elem} bytes)",
                f"/bufferViews/{view_index}/byteStride",
            )
        if offset < 0 or offset % csize:
            raise self.doc.error(f"byteOffset {offset} is not a multiple of the component size {csize}", ptr + "/byteOffset")
        need = offset + stride * (count - 1) + elem
        if need > len(mem):
            raise self.doc.error(
                f"{count} elements of {elem} bytes (stride {stride}) from offset {offset} need {need} bytes, "
                f"bufferView {view_index} has {len(mem)}",
                ptr + "/count",
            )
        raw = np.frombuffer(mem, np.uint8)
        rows_u8 = np.lib.stride_tricks.as_strided(raw[offset:], shape=(count, elem), strides=(stride, 1))
        if rows is not None and col_bytes is not None and col_bytes != rows * csize:
            rows_u8 = rows_u8.reshape(count, rows, col_bytes)[:, :, : rows * csize].reshape(count, rows * rows * csize)
        return np.ascontiguousarray(rows_u8).view(dtype).reshape(count, ncomp)

    def _apply_sparse(self, acc, base, dtype, ptr):
        sp = acc.sparse
        sptr = ptr + "/sparse"
        n = sp.count
        if not isinstance(n, int) or n < 1 or n > acc.count:
            raise self.doc.error(f"sparse count {n!r} must be between 1 and the accessor count {acc.count}", sptr + "/count")
        idt = COMPONENT_DTYPES.get(sp.indices.componentType)
        if sp.indices.componentType not in (UNSIGNED_BYTE, UNSIGNED_SHORT, UNSIGNED_INT):
            raise self.doc.error(f"sparse indices componentType {component_name(sp.indices.componentType)} must be "
                                 "UNSIGNED_BYTE, UNSIGNED_SHORT or UNSIGNED_INT",
                                 sptr + "/indices/componentType")
        idx = self._read_view(sp.indices.bufferView, sp.indices.byteOffset or 0, n, idt, "SCALAR", sptr + "/indices")[:, 0]
        vals = self._read_view(sp.values.bufferView, sp.values.byteOffset or 0, n, dtype, acc.type, sptr + "/values")
        if n > 1 and np.any(np.diff(idx.astype(np.int64)) <= 0):
            raise self.doc.error("sparse indices must strictly increase", sptr + "/indices")
        if idx.max() >= acc.count:
            raise self.doc.error(f"sparse index {int(idx.max())} is not below the accessor count {acc.count}", sptr + "/indices")
        out = np.array(base, copy=True)
        out[idx.astype(np.intp)] = vals
        return out

"""Build small glTF 2.0 documents from numpy arrays (samples, tests, benchmarks, writers).

    b = GltfBuilder()
    pos = b.accessor(points, target=ARRAY_BUFFER)      # float32 VEC3, with min/max
    b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": pos}}]})
    b.save("out.glb")                                    # or .gltf (one .bin beside it / data: URI)

Accessor type and component type follow the array's shape and dtype unless given.  Every
buffer view is 4-byte aligned (and the element stride is a multiple of 4 for vertex
attributes), so the output is clean for the Khronos glTF-Validator.

An entry of ``gltf["accessors"]`` or ``gltf["bufferViews"]`` (:data:`ENCODED`) may be a ``str``: that entry
already encoded as compact JSON (:meth:`GltfBuilder.dense_block` makes them, an accessor and a
view per row of a block, for replays with an accessor per primitive and frame).
:meth:`GltfBuilder.document` gives them as dicts; the GLB writer copies their text.
"""
from __future__ import annotations

import base64
import itertools
import json
import os
import struct

from typing import Any

import numpy as np

from ..io.zipstore import byte_view
from .spec import (ARRAY_BUFFER, BYTE, CHUNK_BIN, CHUNK_JSON, ELEMENT_ARRAY_BUFFER, FLOAT, GLB_MAGIC,  # noqa: F401  (re-exported)
                   SHORT, UNSIGNED_BYTE, UNSIGNED_INT, UNSIGNED_SHORT)

_DTYPE_COMPONENT = {np.dtype("int8"): BYTE, np.dtype("uint8"): UNSIGNED_BYTE, np.dtype("int16"): SHORT,
                    np.dtype("uint16"): UNSIGNED_SHORT, np.dtype("uint32"): UNSIGNED_INT, np.dtype("float32"): FLOAT}
_TYPE_BY_WIDTH = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


class GltfBuilder:
    def __init__(self, generator: str = "gltfbake"):
        self.gltf: dict[str, Any] = {"asset": {"version": "2.0", "generator": generator}, "scene": 0,
                     "scenes": [{"nodes": []}], "nodes": [], "meshes": [], "accessors": [],
                     "bufferViews": [], "buffers": []}
        # The binary buffer as a list of parts: appending never copies what is already there,
        # and writers stream the parts to the file (a baked GLB is as large as the bake).
        self._parts: list = []
        self._size = 0

    # -- binary data ----------------------------------------------------------------------------

    @property
    def binary(self) -> bytearray:
        """The whole binary buffer as one (mutable) bytearray."""
        if len(self._parts) != 1 or not isinstance(self._parts[0], bytearray):
            self._parts = [bytearray(b"".join(self._parts))]
        return self._parts[0]

    def write_binary(self, fh, pad: bool = False) -> None:
        for part in self._parts:
            fh.write(part)
        if pad:
            fh.write(b"\0" * (-self._size % 4))

    def view(self, data, target: int | None = None, stride: int | None = None) -> int:
        """Append ``data`` (bytes or a C-contiguous array, which must not change afterwards)."""
        data = byte_view(data)
        if self._size % 4:
            self._parts.append(b"\0" * (-self._size % 4))
            self._size += -self._size % 4
        bv = {"buffer": 0, "byteOffset": self._size, "byteLength": len(data)}
        if stride is not None:
            bv["byteStride"] = stride
        if target is not None:
            bv["target"] = target
        self._parts.append(data)
        self._size += len(data)
        self.gltf["bufferViews"].append(bv)
        return len(self.gltf["bufferViews"]) - 1

    def accessor(self, array, type: str | None = None, normalized: bool = False, target: int | None = None,
                 minmax: bool | None = None, dtype=None, bounds: tuple | None = None) -> int:
        """Append ``array`` ([count] or [count, width]; MAT4 as [count, 4, 4] row-major).
        ``bounds``: its (min, max) lists where the caller has them (:func:`column_bounds`'s)."""
        a = np.asarray(array)
        if dtype is not None:
            a = a.astype(dtype)
        elif a.dtype.kind == "f":
            a = a.astype(np.float32)
        if a.ndim == 3:  # matrices: glTF stores them column-major
            a = np.ascontiguousarray(np.swapaxes(a, 1, 2)).reshape(len(a), -1)
        if a.ndim == 1:
            a = a.reshape(-1, 1)
        type = type or _TYPE_BY_WIDTH[a.shape[1]]
        comp = _DTYPE_COMPONENT[a.dtype]
        stride = None
        data = np.array(a, dtype=a.dtype.newbyteorder("<"), order="C", copy=True)  # the buffer's own copy
        elem = a.shape[1] * a.dtype.itemsize
        if target == ARRAY_BUFFER and elem % 4:
            # Vertex attributes need 4-byte aligned elements: pad each row, declare the stride.
            stride = (elem + 3) & ~3
            padded = np.zeros((len(a), stride), np.uint8)
            padded[:, :elem] = data.view(np.uint8).reshape(len(a), elem)
            raw = padded
        else:
            raw = data
        acc = {"bufferView": self.view(raw, target, stride), "componentType": comp, "count": int(len(a)), "type": type}
        if normalized:
            acc["normalized"] = True
        if minmax if minmax is not None else (target == ARRAY_BUFFER or type == "SCALAR" and comp == FLOAT):
            acc["min"], acc["max"] = column_bounds(a) if bounds is None else bounds
        self.gltf["accessors"].append(acc)
        return len(self.gltf["accessors"]) - 1

    def dense_block(self, data: np.ndarray, lo, hi, target: int | None = ARRAY_BUFFER, encode=None) -> int:
        """Append the rows of ``data`` [n, count, width] (float32, C-contiguous, little-endian)
        as n accessors, each with its own view, laid end to end in
        one part of the buffer: what n :meth:`accessor` calls with ``bounds=(lo[i], hi[i])``
        (finite float32 values, [n, width] arrays or lists) would make, kept as their JSON text.
        ``encode``: a function that makes those texts at once, ``encode(lo, hi, first view, a, b,
        c, d)`` = ``[a + str(first + i) + b + repr-list(hi[i]) + c + repr-list(lo[i]) + d]`` (the
        C module's ``bounds_json``), else they are made here.  Returns the first accessor's
        index (the others follow it)."""
        n, count, width = data.shape
        row = count * width * 4
        if data.dtype != np.dtype("<f4") or not data.flags.c_contiguous:
            raise ValueError("dense_block takes C-contiguous little-endian float32 rows")
        if self._size % 4:
            self._parts.append(b"\0" * (-self._size % 4))
            self._size += -self._size % 4
        views, accessors = self.gltf["bufferViews"], self.gltf["accessors"]
        v0, a0, offset = len(views), len(accessors), self._size
        self._parts.append(data.reshape(-1).view(np.uint8))  # (a buffer like the others)
        self._size += n * row
        tail = "" if target is None else f',"target":{int(target)}'
        view_text = '{"buffer":0,"byteLength":%d,"byteOffset":%%d%s}' % (row, tail)
        views.extend([view_text % o for o in range(offset, offset + n * row, row)])
        if encode is not None:
            accessors.extend(encode(np.asarray(lo, np.float32), np.asarray(hi, np.float32), v0, '{"bufferView":',
                                    f',"componentType":{FLOAT},"count":{count},"max":', ',"min":',
                                    f',"type":"{_TYPE_BY_WIDTH[width]}"}}'))
            return a0
        lo, hi = (x.tolist() if isinstance(x, np.ndarray) else x for x in (lo, hi))
        floats = ",".join(["%r"] * width)
        acc_text = ('{"bufferView":%%d,"componentType":%d,"count":%d,"max":[%s],"min":[%s],"type":"%s"}'
                    % (FLOAT, count, floats, floats, _TYPE_BY_WIDTH[width]))
        accessors.extend([acc_text % (v, *top, *bottom) for v, top, bottom in zip(range(v0, v0 + n), hi, lo)])
        return a0

    def sparse_indices(self, indices, count: int) -> tuple[int, int]:
        """A view of increasing vertex ``indices`` (all below ``count``) in the smallest index
        type, for sparse accessors to share: (buffer view, componentType)."""
        dtype = sparse_index_type(count)
        return self.view(np.asarray(indices).astype(dtype.newbyteorder("<")).tobytes()), _DTYPE_COMPONENT[dtype]

    def sparse_accessor(self, count: int, indices, values, base: int | None = None, type: str | None = None,
                        normalized: bool = False, bounds: tuple | None = None) -> int:
        """A sparse accessor of ``count`` elements: ``values`` at ``indices`` over zeros (or
        over buffer view ``base``).  ``indices``: an array (stored as UNSIGNED_INT) or a
        (view, componentType) from :meth:`sparse_indices`; 8- and 16-bit integer ``values`` keep their type
        (``normalized`` for KHR_mesh_quantization).  ``bounds``: the accessor's (min, max) lists
        (the zeros it does not list included) where the caller has them."""
        if isinstance(indices, tuple):
            view, comp_i = indices
            n = len(values)
        else:
            idx = np.asarray(indices, np.uint32)
            view, comp_i, n = self.view(idx.astype("<u4").tobytes()), UNSIGNED_INT, len(idx)
        vals = np.asarray(values)
        keep = vals.dtype in (np.dtype(np.int8), np.dtype(np.uint8), np.dtype(np.int16), np.dtype(np.uint16))
        vals = (vals if keep else vals.astype(np.float32)).reshape(n, -1)
        acc = {"componentType": _DTYPE_COMPONENT[vals.dtype], "count": int(count),
               "type": type or _TYPE_BY_WIDTH[vals.shape[1]],
               "sparse": {"count": int(n), "indices": {"bufferView": view, "componentType": comp_i},
                          "values": {"bufferView": self.view(np.ascontiguousarray(vals, vals.dtype.newbyteorder("<")))}}}
        if normalized:
            acc["normalized"] = True
        if base is None and bounds is not None:
            acc["min"], acc["max"] = bounds
        elif base is None:
            lo, hi = column_bounds(vals)
            if n < count:  # the elements not listed are zeros
                zero = 0 if vals.dtype.kind in "iu" else 0.0
                lo, hi = [min(v, zero) for v in lo], [max(v, zero) for v in hi]
            acc["min"], acc["max"] = lo, hi
        else:
            acc["bufferView"] = base
        self.gltf["accessors"].append(acc)
        return len(self.gltf["accessors"]) - 1

    # -- document -------------------------------------------------------------------------------

    def node(self, root: bool = False, **fields) -> int:
        self.gltf["nodes"].append({k: v for k, v in fields.items() if v is not None})
        i = len(self.gltf["nodes"]) - 1
        if root:
            self.gltf["scenes"][0]["nodes"].append(i)
        return i

    def clip(self, name: str | None, channels) -> int:
        """An animation from (node, path, key times, values, interpolation) tuples, one sampler each."""
        samplers, chans = [], []
        for node, path, times, values, interp in channels:
            samplers.append({"input": self.accessor(np.asarray(times, np.float32), minmax=True),
                             "output": self.accessor(np.asarray(values, np.float32)), "interpolation": interp})
            chans.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})
        anim: dict[str, Any] = {"samplers": samplers, "channels": chans}
        if name:
            anim["name"] = name
        return self.add("animations", anim)

    def add(self, kind: str, obj: dict) -> int:
        self.gltf.setdefault(kind, []).append(obj)
        return len(self.gltf[kind]) - 1

    def document(self, uri: str | None = None) -> dict:
        """The JSON document: a shallow copy of :attr:`gltf` (its parts are shared, not copied:
        a replay's document holds an accessor per frame, and a deep copy cost as much as
        encoding it) without empty arrays, with the buffer."""
        doc = {k: _parsed(v) if k in ENCODED else v for k, v in self.gltf.items()
               if not (isinstance(v, list) and not v)}  # the spec wants no empty arrays
        self._add_buffer(doc, uri)
        return doc

    def _add_buffer(self, doc: dict, uri: str | None) -> None:
        if self._size:
            buf: dict[str, Any] = {"byteLength": self._size}
            if uri is not None:
                buf["uri"] = uri
            doc["buffers"] = [buf]

    def write_glb(self, fh) -> None:
        doc = {k: v for k, v in self.gltf.items() if not (isinstance(v, list) and not v)}
        self._add_buffer(doc, None)
        js = compact_json(doc).encode()
        js += b" " * (-len(js) % 4)
        bin_len = self._size + (-self._size % 4)
        total = 12 + 8 + len(js) + (8 + bin_len if self._size else 0)
        fh.write(struct.pack("<4sII", GLB_MAGIC, 2, total) + struct.pack("<II", len(js), CHUNK_JSON) + js)
        if self._size:
            fh.write(struct.pack("<II", bin_len, CHUNK_BIN))
            self.write_binary(fh, pad=True)

    def glb_bytes(self) -> bytes:
        import io

        buf = io.BytesIO()
        self.write_glb(buf)
        return buf.getvalue()

    def save(self, path, embed: bool = False) -> list:
        """Write ``.glb``, or ``.gltf`` with a ``.bin`` beside it (``embed``: a data: URI).
        Returns the files written."""
        path = os.fspath(path)
        if path.endswith(".glb"):
            with open(path, "wb") as f:
                self.write_glb(f)
            return [path]
        written = [path]
        if embed:
            uri = "data:application/octet-stream;base64," + base64.b64encode(bytes(self.binary)).decode()
        else:
            uri = os.path.splitext(os.path.basename(path))[0] + ".bin"
            with open(os.path.join(os.path.dirname(path), uri), "wb") as f:
                self.write_binary(f)
            written.append(os.path.join(os.path.dirname(path), uri))
        with open(path, "w", encoding="utf-8") as f:
            json.dump(self.document(uri), f, indent=1, sort_keys=True, allow_nan=False)
            f.write("\n")
        return written


ENCODED = ("accessors", "bufferViews")  # the lists whose entries may be pre-encoded (str)


def _parsed(entries):
    """A document list with its pre-encoded entries (``str``) as dicts."""
    if not isinstance(entries, list) or not any(type(e) is str for e in entries):
        return entries
    return [json.loads(e) if type(e) is str else e for e in entries]


def compact_json(doc: dict) -> str:
    """``json.dumps(doc, separators=(",", ":"), sort_keys=True, allow_nan=False)`` of a document whose
    :data:`ENCODED` lists may hold pre-encoded entries (``str``), copied as they are."""
    def dumps(v):
        return json.dumps(v, separators=(",", ":"), sort_keys=True, allow_nan=False)  # (JSON has no NaN)

    def text(k, v):
        if k not in ENCODED or not isinstance(v, list) or not any(type(e) is str for e in v):
            return dumps(v)
        runs = [",".join(run) if done else dumps(list(run))[1:-1]
                for done, run in itertools.groupby(v, key=lambda e: type(e) is str)]
        return "[" + ",".join(runs) + "]"

    return "{" + ",".join(f"{dumps(k)}:{text(k, doc[k])}" for k in sorted(doc)) + "}"


def sparse_index_type(count: int) -> np.dtype:
    """The smallest unsigned type of indices into ``count`` elements."""
    return np.dtype(np.uint16) if count <= 65536 else np.dtype(np.uint32)


def column_bounds(a: np.ndarray) -> tuple[list, list]:
    """Per-column min and max of [count, n] (column by column: numpy's axis-0 reduction of a
    narrow array is ten times slower)."""
    cols = [a[:, i] for i in range(a.shape[1])]
    return [_num(c.min()) for c in cols], [_num(c.max()) for c in cols]


def _num(v):
    return int(v) if isinstance(v, (np.integer, int)) else float(v)

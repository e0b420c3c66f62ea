"""NPZ output: one ``.npy`` member per array, in a fixed order with fixed timestamps so that the
same bake gives the same bytes (``numpy.savez`` stamps the current time into every member).

Layout (kept stable; tools and tests read it; with ``--all-animations`` every member but the
manifest sits under ``{clip}/``):
``times`` float64 [F]; per primitive ``{key}/positions`` float32 [F, V, 3], ``{key}/normals``
float32 [F, V, 3], ``{key}/indices`` uint32 [T, 3]; ``manifest`` a JSON string (0-d unicode array,
so ``np.load`` needs no pickle).
"""
from __future__ import annotations

import io
import json
import zipfile

import numpy as np

from .atomic import atomic_file
from .zipstore import StoredZipWriter

_EPOCH = (1980, 1, 1, 0, 0, 0)


def _members(result, normals: bool = True, prefix: str = ""):
    yield prefix + "times", np.asarray(result.times, np.float64)
    for key, bp in result.primitives.items():
        yield f"{prefix}{key}/positions", bp.positions
        if normals and bp.normals is not None:
            yield f"{prefix}{key}/normals", bp.normals
        yield f"{prefix}{key}/indices", np.asarray(bp.indices, np.uint32)


def _all_members(results, normals):
    """``results``: a BakeResult, or [(clip label, BakeResult)] grouped under ``{label}/``."""
    if not isinstance(results, list):
        yield from _members(results, normals)
        yield "manifest", np.array(json.dumps(results.manifest, sort_keys=True, indent=1))
        return
    for label, r in results:
        yield from _members(r, normals, f"{label}/")
    manifest = {"generator": "gltfbake", "clips": [label for label, _ in results],
                "manifests": {label: r.manifest for label, r in results}}
    yield "manifest", np.array(json.dumps(manifest, sort_keys=True, indent=1))


def _npy_header(arr: np.ndarray) -> bytes:
    """The .npy header numpy itself would write (format 1.0: every header here is short)."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, np.lib.format.header_data_from_array_1_0(arr))
    return buf.getvalue()


def write_npz(result, path, compress: bool = False, normals: bool = True) -> None:
    if compress:
        with atomic_file(path) as f, zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
            for name, arr in _all_members(result, normals):
                info = zipfile.ZipInfo(name + ".npy", date_time=_EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                with zf.open(info, "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)
        return
    with atomic_file(path) as f:
        z = StoredZipWriter(f)
        for name, arr in _all_members(result, normals):
            arr = np.ascontiguousarray(arr)
            body = arr.reshape(-1).view(np.uint8) if arr.dtype.kind != "U" and arr.size else arr.tobytes()
            z.add(name + ".npy", [_npy_header(arr), body])
        z.close()

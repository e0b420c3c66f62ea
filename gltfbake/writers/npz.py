"""NPZ output: one ``.npy`` member per array, written into a zip with fixed timestamps so that
the same bake gives the same bytes (``numpy.savez`` stamps the current time into every member).

Layout (kept stable; tools and tests read it):
``times`` float64 [F]; per primitive ``{key}/positions`` float32 [F, V, 3], ``{key}/normals``
float32 [F, V, 3], ``{key}/indices`` uint32 [T, 3]; ``manifest`` a JSON string (0-d unicode array,
so ``np.load`` needs no pickle).
"""
from __future__ import annotations

import json
import zipfile

import numpy as np

from .atomic import atomic_file

_EPOCH = (1980, 1, 1, 0, 0, 0)


def _members(result, normals: bool = True):
    yield "times", np.asarray(result.times, np.float64)
    for key, bp in result.primitives.items():
        yield f"{key}/positions", bp.positions
        if normals and bp.normals is not None:
            yield f"{key}/normals", bp.normals
        yield f"{key}/indices", np.asarray(bp.indices, np.uint32)
    yield "manifest", np.array(json.dumps(result.manifest, sort_keys=True, indent=1))


def write_npz(result, path, compress: bool = False, normals: bool = True) -> None:
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with atomic_file(path) as f, zipfile.ZipFile(f, "w", compression=method, allowZip64=True) as zf:
        for name, arr in _members(result, normals):
            info = zipfile.ZipInfo(name + ".npy", date_time=_EPOCH)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)

"""Compare two bakes: an NPZ against an NPZ, or against a glTF/GLB evaluated at the NPZ's times
(a gltfbake morph replay is matched to the source primitives it names in its mesh extras).

Errors are position differences relative to the bounding-box diagonal of the first bake's
primitive, over every frame and vertex: the maximum (with where it happens) and the RMS.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from .defaults import FIRST_CLIP
from .errors import GltfError


@dataclass
class PrimDiff:
    key: str
    max_rel: float
    rms_rel: float
    frame: int
    vertex: int
    time: float
    a: list
    b: list
    diagonal: float


@dataclass
class Report:
    primitives: list = field(default_factory=list)  # PrimDiff
    problems: list = field(default_factory=list)  # what cannot be compared (missing keys, shapes, times)

    @property
    def max_rel(self) -> float:
        return max((p.max_rel for p in self.primitives), default=0.0)

    def ok(self, tolerance: float) -> bool:
        return not self.problems and self.max_rel <= tolerance

    def worst(self) -> PrimDiff | None:
        return max(self.primitives, key=lambda p: p.max_rel, default=None)

    def as_dict(self, tolerance: float) -> dict:
        return {"ok": self.ok(tolerance), "tolerance": tolerance, "max_rel": self.max_rel, "problems": self.problems,
                "primitives": [p.__dict__ for p in self.primitives]}


def _check_members(zf, name: str) -> None:
    """Refuse, before any array is read, a member whose .npy header claims more data than the
    archive holds for it (a hostile or truncated file must not make numpy allocate its claim)."""
    import zipfile

    for info in zf.infolist():
        if not info.filename.endswith(".npy"):
            continue
        if info.compress_type == zipfile.ZIP_DEFLATED and info.file_size > 1100 * max(info.compress_size, 1):
            raise GltfError(f"member {info.filename} claims {info.file_size} bytes from {info.compress_size}, more "
                            "than deflate can hold", None, name)
        with zf.open(info) as f:
            major, _ = np.lib.format.read_magic(f)
            read = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
            shape, _, dtype = read(f)
            head = f.tell()
        if dtype.hasobject:
            raise GltfError(f"member {info.filename} holds Python objects", None, name)
        need = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if head + need != info.file_size:
            raise GltfError(f"member {info.filename} declares shape {shape} ({need} bytes), it holds "
                            f"{info.file_size - head}", None, name)


def load_npz(path) -> tuple[np.ndarray, dict]:
    """(times, {key: positions}) of a gltfbake NPZ (single clip), checked: times 1-D finite
    floats, positions float arrays [F, V, 3] with F = len(times)."""
    import zipfile

    from .files import open_regular

    name = os.path.basename(os.fspath(path))
    try:
        os.close(open_regular(path))
        with zipfile.ZipFile(path) as zf:
            _check_members(zf, name)
        with np.load(path, allow_pickle=False) as d:
            if "times" not in d.files:
                raise GltfError("not a single-clip gltfbake NPZ (no 'times' member)", None, name)
            times = d["times"]
            if times.ndim != 1 or times.dtype.kind != "f" or not np.all(np.isfinite(times)):
                raise GltfError(f"'times' must be a 1-D array of finite floats, is {times.dtype} {times.shape}",
                                None, name)
            prims = {}
            for f in d.files:
                if f.endswith("/positions"):
                    p = d[f]
                    if p.ndim != 3 or p.shape[2] != 3 or p.dtype.kind != "f" or len(p) != len(times):
                        raise GltfError(f"'{f}' must be floats [{len(times)}, V, 3] (one row per time), is "
                                        f"{p.dtype} {p.shape}", None, name)
                    prims[f[: -len("/positions")]] = p
            return times, prims
    except GltfError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, NotImplementedError) as exc:
        raise GltfError(f"cannot read NPZ: {getattr(exc, 'strerror', None) or exc}", None, name) from None


def load_any(path, times=None, animation=FIRST_CLIP) -> tuple[np.ndarray, dict]:
    """(times, {key: positions}) from an NPZ, or from a glTF/GLB baked at ``times``."""
    path = os.fspath(path)
    if path.lower().endswith(".npz"):
        return load_npz(path)
    from .api import bake, load

    asset = load(path)
    result = bake(asset, animation=animation, times=times, normals=False).result()
    prims = {}
    for key, bp in result.primitives.items():
        extras = asset.gltf.meshes[bp.mesh].extras or {}
        source = (extras.get("gltfbake") or {}).get("source") if isinstance(extras, dict) else None
        prims[source or key] = bp.positions
    return result.times, prims


def diff(times_a, a: dict, times_b, b: dict) -> Report:
    rep = Report()
    if len(times_a) != len(times_b) or not np.allclose(times_a, times_b, rtol=0, atol=1e-6):
        rep.problems.append(f"times differ: {len(times_a)} vs {len(times_b)} samples")
        return rep
    for key in sorted(set(a) - set(b)):
        rep.problems.append(f"{key}: only in the first")
    for key in sorted(set(b) - set(a)):
        rep.problems.append(f"{key}: only in the second")
    for key in sorted(set(a) & set(b)):
        pa, pb = a[key], b[key]
        if pa.shape != pb.shape:
            rep.problems.append(f"{key}: shapes differ, {pa.shape} vs {pb.shape}")
            continue
        rep.primitives.append(_diff_one(key, times_a, pa, pb))
    return rep


def _diff_one(key, times, pa, pb) -> PrimDiff:
    """Errors of one primitive [F, V, 3], in float64 a chunk of frames at a time (the float64
    copies of whole bakes would double what compare holds)."""
    flat = pa.reshape(-1, 3)
    diag = float(np.linalg.norm(flat.max(0).astype(np.float64) - flat.min(0))) if flat.size else 0.0
    scale = diag if diag > 0 else 1.0
    worst, where, total = -1.0, (0, 0), 0.0
    step = max(1, (8 << 20) // max(1, pa.shape[1] * 24))
    for s in range(0, len(pa), step):
        err = np.linalg.norm(np.asarray(pa[s:s + step], np.float64) - pb[s:s + step], axis=-1)
        total += float(np.sum(err ** 2))
        if err.size and err.max() > worst:
            worst = float(err.max())
            f, v = (int(i) for i in np.unravel_index(int(np.argmax(err)), err.shape))
            where = (s + f, v)
    f, v = where
    n = pa.shape[0] * pa.shape[1]
    a_, b_ = (pa[f, v].tolist(), pb[f, v].tolist()) if n else ([], [])
    return PrimDiff(key, max(worst, 0.0) / scale, float(np.sqrt(total / n)) / scale if n else 0.0, f, v,
                    float(times[f]) if len(times) else 0.0, a_, b_, diag)


def format_report(rep: Report, tolerance: float, name_a="A", name_b="B") -> str:
    lines = []
    for p in rep.primitives:
        mark = "ok  " if p.max_rel <= tolerance else "FAIL"
        lines.append(f"{mark} {p.key}: max {p.max_rel:.3g}, rms {p.rms_rel:.3g} of the diagonal ({p.diagonal:.4g}); "
                     f"worst at frame {p.frame} (t = {p.time:.6g} s), vertex {p.vertex}: "
                     f"{_v(p.a)} vs {_v(p.b)}")
    lines += [f"FAIL {m}" for m in rep.problems]
    verdict = "within" if rep.ok(tolerance) else "NOT within"
    lines.append(f"{name_a} vs {name_b}: {verdict} {tolerance:g} of the diagonal (max {rep.max_rel:.3g})")
    return "\n".join(lines)


def _v(x) -> str:
    return "(" + ", ".join(f"{c:.6g}" for c in x) + ")"


def to_json(rep: Report, tolerance: float) -> str:
    return json.dumps(rep.as_dict(tolerance), indent=1, sort_keys=True)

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


def load_npz(path) -> tuple[np.ndarray, dict]:
    """(times, {key: positions}) of a gltfbake NPZ (single clip)."""
    try:
        with np.load(path, allow_pickle=False) as d:
            if "times" not in d.files:
                raise GltfError("not a single-clip gltfbake NPZ (no 'times' member)", None, os.path.basename(path))
            prims = {f[: -len("/positions")]: d[f] for f in d.files if f.endswith("/positions")}
            return d["times"], prims
    except (OSError, ValueError) as exc:
        raise GltfError(f"cannot read NPZ: {exc}", None, os.path.basename(os.fspath(path))) from None


def load_any(path, times=None, animation="default") -> tuple[np.ndarray, dict]:
    """(times, {key: positions}) from an NPZ, or from a glTF/GLB baked at ``times``."""
    path = os.fspath(path)
    if path.lower().endswith(".npz"):
        return load_npz(path)
    from .asset import load

    asset = load(path)
    result = asset.bake(animation=animation, times=times, normals=False)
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
        pa, pb = np.asarray(a[key], np.float64), np.asarray(b[key], np.float64)
        if pa.shape != pb.shape:
            rep.problems.append(f"{key}: shapes differ, {pa.shape} vs {pb.shape}")
            continue
        flat = pa.reshape(-1, 3)
        diag = float(np.linalg.norm(flat.max(0) - flat.min(0))) if flat.size else 0.0
        scale = diag if diag > 0 else 1.0
        err = np.linalg.norm(pa - pb, axis=-1)
        f, v = np.unravel_index(int(np.argmax(err)), err.shape) if err.size else (0, 0)
        rep.primitives.append(PrimDiff(key, float(err.max(initial=0.0)) / scale,
                                       float(np.sqrt(np.mean(err ** 2))) / scale if err.size else 0.0,
                                       int(f), int(v), float(times_a[f]), pa[f, v].tolist(), pb[f, v].tolist(), diag))
    return rep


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

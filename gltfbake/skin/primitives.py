"""Mesh primitives: positions, normals, triangles, morph targets and skin influences, read and
checked once per (mesh, primitive) and shared by every node that instances the mesh."""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..gltf.spec import (BYTE, FLOAT, MODE_NAMES, SHORT, TRIANGLE_FAN, TRIANGLE_STRIP, TRIANGLES, UNSIGNED_BYTE,
                         UNSIGNED_INT, UNSIGNED_SHORT, component_name)


_SET = re.compile(r"^(JOINTS|WEIGHTS)_(\d+)$")


@dataclass
class Geometry:
    """What one glTF primitive contributes to a bake, in its mesh's own space."""

    mesh: int
    primitive: int
    positions: np.ndarray  # [V, 3] float64
    normals: np.ndarray | None  # [V, 3] or None: flat normals are computed after deformation
    triangles: np.ndarray  # [T, 3] uint32
    morph_positions: np.ndarray | None = None  # [K, V, 3] deltas
    morph_normals: np.ndarray | None = None  # [K, V, 3] deltas (zeros where a target has none)
    joints: np.ndarray | None = None  # [V, I] joint slots (indices into skin.joints), all sets
    weights: np.ndarray | None = None  # [V, I] float64

    @property
    def vertex_count(self) -> int:
        return len(self.positions)

    @property
    def target_count(self) -> int:
        return 0 if self.morph_positions is None else len(self.morph_positions)


def triangles_from(mode: int, idx: np.ndarray) -> np.ndarray:
    """Triangle list [T, 3] from an index list in TRIANGLES, TRIANGLE_STRIP or TRIANGLE_FAN mode
    (the glTF 2.0 spec's formulas for strip winding and fan order)."""
    n = len(idx)
    if mode == TRIANGLES:
        return idx[: n - n % 3].reshape(-1, 3)
    if n < 3:
        return np.zeros((0, 3), idx.dtype)
    i = np.arange(n - 2)
    if mode == TRIANGLE_STRIP:
        odd = i % 2
        return np.stack([idx[i], idx[i + 1 + odd], idx[i + 2 - odd]], axis=1)
    return np.stack([idx[i + 1], idx[i + 2], np.full_like(idx[i], idx[0])], axis=1)


def _check_attr(doc, acc_meta, sem, allowed, ptr):
    types, comps = allowed
    if acc_meta.type not in types:
        raise doc.error(f"{sem} must be {' or '.join(types)}, accessor is {acc_meta.type}", ptr)
    ok = any(c == acc_meta.componentType and (norm is None or bool(acc_meta.normalized) == norm)
             for c, norm in comps)
    if not ok:
        raise doc.error(f"{sem} cannot use componentType {component_name(acc_meta.componentType)}"
                        f"{' (normalized)' if acc_meta.normalized else ''}", ptr)


# (componentType, normalized: True, False or None for either), as the spec and KHR_mesh_quantization allow
_QUANT = [(FLOAT, False), (BYTE, None), (UNSIGNED_BYTE, None), (SHORT, None), (UNSIGNED_SHORT, None)]
_QUANT_NORM = [(FLOAT, False), (BYTE, True), (SHORT, True)]
_WEIGHT_TYPES = [(FLOAT, False), (UNSIGNED_BYTE, True), (UNSIGNED_SHORT, True)]
_JOINT_TYPES = [(UNSIGNED_BYTE, False), (UNSIGNED_SHORT, False)]
_INDEX_TYPES = [(UNSIGNED_BYTE, False), (UNSIGNED_SHORT, False), (UNSIGNED_INT, False)]


@dataclass(frozen=True)
class Declared:
    """What a primitive's accessors declare, known before any of its data is decoded."""

    vertices: int
    triangles: int
    targets: int
    influences: int

    def static_bytes(self) -> int:
        """Bytes the decoded primitive holds (float64 positions, normals and morph deltas,
        influences, triangles) besides the frames."""
        return self.vertices * (48 + 48 * self.targets + 16 * self.influences) + self.triangles * 24


def declared(doc, accessors, mesh_index: int, prim_index: int) -> Declared | None:
    """The sizes a triangle primitive declares (None for what :func:`read_geometry` skips)."""
    prim = doc.gltf.meshes[mesh_index].primitives[prim_index]
    attrs = prim.attributes
    if prim.mode not in (TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN) or "POSITION" not in attrs:
        return None
    ptr = f"/meshes/{mesh_index}/primitives/{prim_index}"
    v = accessors.meta(attrs["POSITION"], ptr + "/attributes/POSITION").count
    n = accessors.meta(prim.indices, ptr + "/indices").count if prim.indices is not None else v
    tris = n // 3 if prim.mode == TRIANGLES else max(n - 2, 0)
    sets = sum(1 for sem in attrs if _SET.match(sem) and sem.startswith("JOINTS"))
    return Declared(v, tris, len(prim.targets), 4 * sets)


def read_geometry(doc, accessors, mesh_index: int, prim_index: int) -> Geometry | None:
    """Read a primitive; ``None`` (with a warning) for points, lines and primitives without POSITION."""
    mesh = doc.gltf.meshes[mesh_index]
    prim = mesh.primitives[prim_index]
    ptr = f"/meshes/{mesh_index}/primitives/{prim_index}"
    mode = prim.mode
    if mode not in MODE_NAMES:
        raise doc.error(f"unknown primitive mode {mode!r}", ptr + "/mode")
    if mode not in (TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN):
        doc.warn(f"{MODE_NAMES[mode]} primitive skipped (only triangles are baked)", ptr + "/mode")
        return None
    attrs = prim.attributes
    if "POSITION" not in attrs:
        doc.warn("primitive has no POSITION and is skipped", ptr + "/attributes")
        return None
    aptr = ptr + "/attributes"
    if prim.draco is not None:
        from ..gltf.draco import decode_primitive

        decode_primitive(doc, accessors, mesh_index, prim_index, prim)

    pos_meta = accessors.meta(attrs["POSITION"], aptr + "/POSITION")
    _check_attr(doc, pos_meta, "POSITION", (("VEC3",), _QUANT), aptr + "/POSITION")
    count = accessors.count(attrs["POSITION"], aptr + "/POSITION")
    for sem, acc in sorted(attrs.items()):
        m = accessors.count(acc, f"{aptr}/{sem}")
        if m != count:
            raise doc.error(f"{sem} has {m} elements, POSITION has {count}", f"{aptr}/{sem}")
    positions = accessors.floats(attrs["POSITION"], aptr + "/POSITION")
    if not np.all(np.isfinite(positions)):
        raise doc.error("POSITION has non-finite values", aptr + "/POSITION")

    normals = None
    if "NORMAL" in attrs:
        _check_attr(doc, accessors.meta(attrs["NORMAL"], aptr + "/NORMAL"), "NORMAL", (("VEC3",), _QUANT_NORM),
                    aptr + "/NORMAL")
        normals = accessors.floats(attrs["NORMAL"], aptr + "/NORMAL")

    if prim.indices is not None:
        iptr = ptr + "/indices"
        im = accessors.meta(prim.indices, iptr)
        _check_attr(doc, im, "indices", (("SCALAR",), _INDEX_TYPES), iptr)
        idx = accessors.get(prim.indices, iptr)[:, 0].astype(np.uint32, copy=False)
        if idx.size and int(idx.max()) >= count:
            bad = int(np.argmax(idx >= count))
            raise doc.error(f"index {bad} is {int(idx[bad])}, not below the vertex count {count}",
                            f"/accessors/{prim.indices}")
    else:
        idx = np.arange(count, dtype=np.uint32)
    if mode == TRIANGLES and len(idx) % 3 and prim.indices is not None:
        # (unindexed, every vertex is still baked; only an explicit index list loses data)
        doc.warn(f"{len(idx)} indices are not a whole number of triangles; the last {len(idx) % 3} are ignored",
                 ptr + "/indices")
    triangles = np.ascontiguousarray(triangles_from(mode, idx), dtype=np.uint32)

    geom = Geometry(mesh_index, prim_index, positions, normals, triangles)
    _read_targets(doc, accessors, prim, geom, ptr, mesh)
    _read_influences(doc, accessors, attrs, geom, aptr)
    return geom


def _read_targets(doc, accessors, prim, geom, ptr, mesh):
    targets = prim.targets
    if not targets:
        return
    v = geom.vertex_count
    k = len(targets)
    dpos = np.zeros((k, v, 3))
    dnrm = np.zeros((k, v, 3)) if geom.normals is not None else None
    for t, target in enumerate(targets):
        tptr = f"{ptr}/targets/{t}"
        for sem, dest in (("POSITION", dpos), ("NORMAL", dnrm)):
            acc = target.get(sem)
            if acc is None or dest is None:
                continue
            m = accessors.meta(acc, f"{tptr}/{sem}")
            _check_attr(doc, m, f"morph target {sem}", (("VEC3",), _QUANT), f"{tptr}/{sem}")
            if m.count != v:
                raise doc.error(f"morph target {sem} has {m.count} elements, POSITION has {v}", f"{tptr}/{sem}")
            dest[t] = accessors.floats(acc, f"{tptr}/{sem}")
    geom.morph_positions = dpos
    geom.morph_normals = dnrm
    mesh_weights = mesh.weights
    if mesh_weights is not None and len(mesh_weights) != k:
        raise doc.error(f"mesh has {len(mesh_weights)} default weights, its primitive {geom.primitive} has {k} targets",
                        f"/meshes/{geom.mesh}/weights")


def _read_influences(doc, accessors, attrs, geom, aptr):
    sets: dict[int, dict[str, int]] = {}  # set n -> {"JOINTS"/"WEIGHTS": accessor}
    for sem in attrs:
        m = _SET.match(sem)
        if m:
            sets.setdefault(int(m.group(2)), {})[m.group(1)] = attrs[sem]
    if not sets:
        return
    joints, weights = [], []
    for n in sorted(sets):
        pair = sets[n]
        if "JOINTS" not in pair or "WEIGHTS" not in pair:
            missing = "WEIGHTS" if "JOINTS" in pair else "JOINTS"
            raise doc.error(f"{missing}_{n} is missing beside its pair", aptr)
        jp, wp = f"{aptr}/JOINTS_{n}", f"{aptr}/WEIGHTS_{n}"
        _check_attr(doc, accessors.meta(pair["JOINTS"], jp), f"JOINTS_{n}", (("VEC4",), _JOINT_TYPES), jp)
        _check_attr(doc, accessors.meta(pair["WEIGHTS"], wp), f"WEIGHTS_{n}", (("VEC4",), _WEIGHT_TYPES), wp)
        joints.append(accessors.get(pair["JOINTS"], jp).astype(np.intp))
        w = accessors.floats(pair["WEIGHTS"], wp)
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise doc.error("weights must be finite and non-negative", wp)
        weights.append(w)
    geom.joints = np.concatenate(joints, axis=1)
    geom.weights = np.concatenate(weights, axis=1)


def primitive_compression(gltf, mesh: int, primitive: int) -> str | None:
    """The compression a primitive's data comes from: ``KHR_draco_mesh_compression``, the
    meshopt extension of its buffer views, or None (for manifests and ``info``)."""
    prim = gltf.meshes[mesh].primitives[primitive]
    if prim.draco is not None:
        return "KHR_draco_mesh_compression"
    accs = list(prim.attributes.values()) + [prim.indices] + [a for t in prim.targets for a in t.values()]
    names = set()
    for a in accs:
        if isinstance(a, int) and 0 <= a < len(gltf.accessors):
            v = gltf.accessors[a].bufferView
            if isinstance(v, int) and 0 <= v < len(gltf.bufferViews) and gltf.bufferViews[v].compression_name:
                names.add(gltf.bufferViews[v].compression_name)
    return ", ".join(sorted(names)) or None

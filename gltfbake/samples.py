"""Small rigged samples built from first principles (used by ``samples/build_samples.py``,
the tests and the benchmark).  Each function returns a :class:`GltfBuilder`."""
from __future__ import annotations

import math

from typing import Any

import numpy as np

from .gltf.builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder


def quat_axis_angle(axis, degrees) -> np.ndarray:
    """Quaternions (x, y, z, w) for rotations of ``degrees`` (array) about ``axis``."""
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    half = np.radians(np.asarray(degrees, np.float64)) / 2
    return np.concatenate([np.sin(half)[..., None] * axis, np.cos(half)[..., None]], axis=-1)


def _grid_triangles(nx: int, ny: int, offset: int = 0) -> np.ndarray:
    """Triangles of an (nx+1) x (ny+1) vertex grid laid out row by row along x."""
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    a = offset + j * (nx + 1) + i
    b, c, d = a + 1, a + nx + 1, a + nx + 2
    return np.stack([np.stack([a, b, d], -1), np.stack([a, d, c], -1)], -2).reshape(-1, 3)


def _ramp(x, centre, half_width):
    return np.clip((x - (centre - half_width)) / (2 * half_width), 0.0, 1.0)


def _skinned_mesh(b: GltfBuilder, name, pos, nrm, tri, joints, weights, joint_nodes, joint_x) -> int:
    """A one-primitive mesh skinned to joints standing at x = ``joint_x`` in the bind pose
    (their offset matrices translate by -x), at a new root node ``{name}_mesh``."""
    ibm = np.tile(np.eye(4), (len(joint_nodes), 1, 1))
    ibm[:, 0, 3] = 0.0 - np.asarray(joint_x, np.float64)  # offset matrix: mesh space -> joint space (no -0.0)
    prim = {"attributes": {"POSITION": b.accessor(pos, target=ARRAY_BUFFER),
                           "NORMAL": b.accessor(nrm, target=ARRAY_BUFFER),
                           "JOINTS_0": b.accessor(joints, target=ARRAY_BUFFER),
                           "WEIGHTS_0": b.accessor(weights, target=ARRAY_BUFFER)},
            "indices": b.accessor(tri.reshape(-1).astype(np.uint16), target=ELEMENT_ARRAY_BUFFER, minmax=False)}
    mesh = b.add("meshes", {"name": name, "primitives": [prim]})
    skin = b.add("skins", {"name": name, "joints": list(joint_nodes), "skeleton": joint_nodes[0],
                           "inverseBindMatrices": b.accessor(ibm, type="MAT4")})
    return b.node(root=True, name=f"{name}_mesh", mesh=mesh, skin=skin)


def arm2d(segments: int = 30, blend: float = 0.2) -> GltfBuilder:
    """The classic 2-D arm of skinning lectures: shoulder, elbow and wrist joints 1 unit apart
    along +x, a flat strip from x = 0 to 3 skinned with weights that blend linearly over
    ``blend`` either side of the elbow (x = 1) and wrist (x = 2).

    Clips: ``bend`` (elbow 0 -> 90 degrees, LINEAR on uneven keys; shoulder 0 -> 30; wrist
    STEP -45 at 0.5 s) and ``wave`` (elbow CUBICSPLINE on non-uniform keys)."""
    b = GltfBuilder()
    nx, ny = segments, 2
    xs = np.linspace(0.0, 3.0, nx + 1)
    ys = np.linspace(-0.15, 0.15, ny + 1)
    gx, gy = np.meshgrid(xs, ys, indexing="xy")
    pos = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], -1)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    tri = _grid_triangles(nx, ny)
    x = pos[:, 0]
    r1, r2 = _ramp(x, 1.0, blend), _ramp(x, 2.0, blend)
    w = np.stack([1 - r1, r1 - r2, r2, np.zeros_like(x)], -1)
    # glTF wants joint 0 in every slot that has no weight
    joints = np.where(w > 0, np.array([0, 1, 2, 0], np.uint8), 0).astype(np.uint8)

    shoulder = b.node(root=True, name="shoulder", children=[1])
    elbow = b.node(name="elbow", translation=[1.0, 0.0, 0.0], children=[2])
    wrist = b.node(name="wrist", translation=[1.0, 0.0, 0.0])
    _skinned_mesh(b, "arm", pos, nrm, tri, joints, w, [shoulder, elbow, wrist], [0.0, 1.0, 2.0])
    z = [0, 0, 1]
    b.clip("bend", [
        (elbow, "rotation", [0.0, 0.4, 1.0], quat_axis_angle(z, [0, 45, 90]), "LINEAR"),
        (shoulder, "rotation", [0.0, 1.0], quat_axis_angle(z, [0, 30]), "LINEAR"),
        (wrist, "rotation", [0.0, 0.5], quat_axis_angle(z, [0, -45]), "STEP"),
    ])
    kt = np.array([0.0, 0.3, 1.1, 2.0])
    vals = quat_axis_angle(z, [0, 60, -30, 0])
    tangents = np.zeros_like(vals)
    tangents[1] = quat_axis_angle(z, 90) - quat_axis_angle(z, 0)  # some motion through the key
    cubic = np.stack([tangents, vals, tangents], 1).reshape(-1, 4)  # in-tangent, value, out-tangent
    b.clip("wave", [(elbow, "rotation", kt, cubic, "CUBICSPLINE")])
    return b


def twist_bar(segments: int = 20, side: float = 0.2) -> GltfBuilder:
    """A square bar along +x from 0 to 2 with a root joint at 0 and a tip joint at 1, weights
    blending from x = 0.5 to 1.5.  Clip ``twist`` turns the tip about the bar's axis to 180
    degrees: linear blend skinning collapses the middle (the candy-wrapper artifact)."""
    b = GltfBuilder()
    xs = np.linspace(0.0, 2.0, segments + 1)
    h = side / 2
    # Four sides, each its own strip of vertices so that each keeps its face normal.
    sides = [((0, 1, 0), (0, h, -h), (0, h, h)), ((0, 0, 1), (0, h, h), (0, -h, h)),
             ((0, -1, 0), (0, -h, h), (0, -h, -h)), ((0, 0, -1), (0, -h, -h), (0, h, -h))]
    pos: Any = []
    nrm: Any = []
    tris: Any = []
    for normal, a, c in sides:
        off = sum(len(p) for p in pos)
        p = np.concatenate([xs[:, None] * [1, 0, 0] + a, xs[:, None] * [1, 0, 0] + c])
        pos.append(p)
        nrm.append(np.tile(normal, (len(p), 1)))
        tris.append(_grid_triangles(segments, 1, off)[:, ::-1])  # counter-clockwise seen from outside
    pos = np.concatenate(pos).astype(np.float64)
    nrm = np.concatenate(nrm).astype(np.float64)
    tri = np.concatenate(tris)
    r = _ramp(pos[:, 0], 1.0, 0.5)
    w = np.stack([1 - r, r, np.zeros_like(r), np.zeros_like(r)], -1)
    joints = np.where(w > 0, np.array([0, 1, 0, 0], np.uint8), 0).astype(np.uint8)
    root = b.node(root=True, name="root", children=[1])
    tip = b.node(name="tip", translation=[1.0, 0.0, 0.0])
    _skinned_mesh(b, "bar", pos, nrm, tri, joints, w, [root, tip], [0.0, 1.0])
    b.clip("twist", [(tip, "rotation", [0.0, 0.5, 1.0], quat_axis_angle([1, 0, 0], [0, 90, 180]), "LINEAR")])
    return b


def scalable_rig(vertices: int = 100_000, joints: int = 64, influences: int = 4, duration: float = 10.0,
                 keys: int = 40, seed: int = 0) -> GltfBuilder:
    """A benchmark rig: a square grid of about ``vertices`` vertices with normals, skinned to a
    binary tree of ``joints`` joints (``influences`` weights per vertex), and one clip of
    ``duration`` seconds whose every joint has ``keys`` rotation keys at random, non-uniform
    times (plus root translation keys).  Deterministic for a given ``seed``."""
    rng = np.random.default_rng(seed)
    b = GltfBuilder()
    n = max(2, int(round(math.sqrt(vertices))))
    g = np.linspace(-1.0, 1.0, n)
    gx, gy = np.meshgrid(g, g, indexing="xy")
    pos = np.stack([gx.ravel(), gy.ravel(), 0.1 * np.sin(3 * gx.ravel()) * np.cos(2 * gy.ravel())], -1)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    tri = _grid_triangles(n - 1, n - 1)

    world = _joint_tree(b, rng, joints, 0.3)
    # The nearest joint (in x, y) carries the most weight; the others are random neighbours.
    d = np.linalg.norm(pos[:, None, :2] - world[None, :, :2], axis=-1)
    near = np.argsort(d, axis=1)[:, :influences]
    w = rng.uniform(0.1, 1.0, (len(pos), influences))
    w[:, 0] += 2.0
    w /= w.sum(1, keepdims=True)
    ibm = np.tile(np.eye(4), (joints, 1, 1))
    ibm[:, :3, 3] = -world
    attrs = {"POSITION": b.accessor(pos, target=ARRAY_BUFFER), "NORMAL": b.accessor(nrm, target=ARRAY_BUFFER)}
    for s in range(0, influences, 4):
        jj = np.zeros((len(pos), 4), np.uint16)
        ww = np.zeros((len(pos), 4), np.float32)
        m = min(4, influences - s)
        jj[:, :m] = near[:, s:s + m]
        ww[:, :m] = w[:, s:s + m]
        attrs[f"JOINTS_{s // 4}"] = b.accessor(jj, target=ARRAY_BUFFER)
        attrs[f"WEIGHTS_{s // 4}"] = b.accessor(ww, target=ARRAY_BUFFER)
    idx_dtype = np.uint16 if len(pos) < 65536 else np.uint32
    prim = {"attributes": attrs,
            "indices": b.accessor(tri.reshape(-1).astype(idx_dtype), target=ELEMENT_ARRAY_BUFFER, minmax=False)}
    mesh = b.add("meshes", {"name": "grid", "primitives": [prim]})
    skin = b.add("skins", {"joints": list(range(joints)), "inverseBindMatrices": b.accessor(ibm, type="MAT4")})
    b.node(root=True, name="grid_mesh", mesh=mesh, skin=skin)
    channels = []
    for i in range(joints):
        t = np.sort(rng.uniform(0, duration, keys - 2))
        t = np.concatenate([[0.0], t, [duration]])
        axis = rng.normal(size=3)
        channels.append((i, "rotation", t, quat_axis_angle(axis, rng.uniform(-40, 40, keys)), "LINEAR"))
    t = np.linspace(0, duration, keys) ** 1.5 / duration ** 0.5  # uneven spacing
    channels.append((0, "translation", t, rng.uniform(-0.5, 0.5, (keys, 3)), "LINEAR"))
    b.clip("bench", channels)
    return b


def _joint_tree(b: GltfBuilder, rng, joints: int, spread: float) -> np.ndarray:
    """``joints`` nodes in a binary tree (node i is joint i), random offsets; their bind-pose
    world positions [J, 3]."""
    parents = [-1] + [(i - 1) // 2 for i in range(1, joints)]
    offsets = rng.uniform(-spread, spread, (joints, 3))
    offsets[0] = 0.0
    world = np.zeros((joints, 3))
    for i in range(1, joints):
        world[i] = world[parents[i]] + offsets[i]
    children = [[c for c in range(joints) if parents[c] == i] for i in range(joints)]
    for i in range(joints):
        b.node(root=(i == 0), name=f"joint{i}", translation=offsets[i].tolist(), children=children[i] or None)
    return world


def _patch(rng, vertices: int, centre) -> tuple:
    """A curved grid patch of about ``vertices`` vertices around ``centre``: positions, normals
    (of the flat grid: good enough for a benchmark) and triangles."""
    nx = max(1, int(round(math.sqrt(vertices))) - 1)
    ny = max(1, -(-vertices // (nx + 1)) - 1)
    u, v = np.meshgrid(np.linspace(-1.0, 1.0, nx + 1), np.linspace(-1.0, 1.0, ny + 1), indexing="xy")
    size = rng.uniform(0.1, 0.4)
    pos = np.stack([u.ravel() * size, v.ravel() * size, 0.05 * np.sin(3 * u.ravel()) * np.cos(2 * v.ravel())], -1)
    pos += centre
    nrm = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    return pos, nrm, _grid_triangles(nx, ny)


def _skin_attributes(b: GltfBuilder, rng, pos, world) -> dict:
    """JOINTS_0/WEIGHTS_0 of 4 influences: the nearest joint the most, three near ones beside."""
    d = np.linalg.norm(pos[:, None, :] - world[None, :, :], axis=-1)
    near = np.argsort(d, axis=1)[:, :4].astype(np.uint16)
    w = rng.uniform(0.1, 1.0, (len(pos), 4))
    w[:, 0] += 2.0
    w = (w / w.sum(1, keepdims=True)).astype(np.float32)
    return {"JOINTS_0": b.accessor(near, target=ARRAY_BUFFER), "WEIGHTS_0": b.accessor(w, target=ARRAY_BUFFER)}


def many_primitives(primitives: int = 60, joints: int = 60, vertices: tuple = (100, 2000), duration: float = 33.3,
                    per_mesh: int = 2, keys: int = 40, seed: int = 0) -> GltfBuilder:
    """A many-primitive benchmark character, shaped like real assets (Khronos's BrainStem: 59
    primitives, 1,048 frames): ``primitives`` primitives whose vertex counts are spread
    log-uniformly over ``vertices`` (min, max), each a curved patch with normals around a random
    joint, ``per_mesh`` to a mesh, every mesh node bound to one skin of ``joints`` joints in a
    binary tree (4 influences: the nearest joints); one clip of ``duration`` seconds whose every
    joint has ``keys`` rotation keys at random, non-uniform times (and root translation keys).
    Deterministic for a given ``seed``."""
    rng = np.random.default_rng(seed)
    b = GltfBuilder()
    world = _joint_tree(b, rng, joints, 0.3)
    counts = np.exp(rng.uniform(np.log(vertices[0]), np.log(vertices[1]), primitives)).astype(int)
    ibm = np.tile(np.eye(4), (joints, 1, 1))
    ibm[:, :3, 3] = -world
    skin = b.add("skins", {"joints": list(range(joints)), "inverseBindMatrices": b.accessor(ibm, type="MAT4")})
    prims = []
    for n in counts:
        pos, nrm, tri = _patch(rng, int(n), world[rng.integers(joints)])
        attrs = {"POSITION": b.accessor(pos, target=ARRAY_BUFFER), "NORMAL": b.accessor(nrm, target=ARRAY_BUFFER),
                 **_skin_attributes(b, rng, pos, world)}
        idx = tri.reshape(-1).astype(np.uint16 if len(pos) < 65536 else np.uint32)
        prims.append({"attributes": attrs, "indices": b.accessor(idx, target=ELEMENT_ARRAY_BUFFER, minmax=False)})
    for m in range(0, primitives, per_mesh):
        mesh = b.add("meshes", {"name": f"part{m // per_mesh}", "primitives": prims[m:m + per_mesh]})
        b.node(root=True, name=f"part{m // per_mesh}_mesh", mesh=mesh, skin=skin)
    channels = []
    for i in range(joints):
        t = np.concatenate([[0.0], np.sort(rng.uniform(0, duration, keys - 2)), [duration]])
        channels.append((i, "rotation", t, quat_axis_angle(rng.normal(size=3), rng.uniform(-40, 40, keys)), "LINEAR"))
    t = np.linspace(0, duration, keys) ** 1.5 / duration ** 0.5
    channels.append((0, "translation", t, rng.uniform(-0.5, 0.5, (keys, 3)), "LINEAR"))
    b.clip("bench", channels)
    return b

"""A rig with everything at once, checked against three.js (an independent implementation):
30 joints, two clips (LINEAR, STEP and CUBICSPLINE channels; scale keys; root motion), a
two-primitive skinned mesh with 8 influences (JOINTS_1/WEIGHTS_1) and animated morph targets,
and a rigid mesh instanced by two nodes."""
import os

import numpy as np
import pytest

import gltfbake
from gltfbake.gltf.builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfBuilder
from gltfbake.samples import quat_axis_angle
from shared import reader, shared_dir
from tools import three_bake_dir


def build_rig(path, seed=3):
    rng = np.random.default_rng(seed)
    b = GltfBuilder()
    nj = 30
    parents = [-1] + [int(rng.integers(0, i)) for i in range(1, nj)]
    offsets = rng.uniform(-0.4, 0.4, (nj, 3))
    offsets[0] = [0, 0, 0]
    rest_q = quat_axis_angle(rng.normal(size=3), rng.uniform(-20, 20))
    world = np.zeros((nj, 3))
    for i in range(1, nj):
        world[i] = world[parents[i]] + offsets[i]  # joints' rest rotations are identity but the root's
    children = [[c for c in range(nj) if parents[c] == i] for i in range(nj)]
    for i in range(nj):
        b.node(root=(i == 0), name=f"j{i}", translation=offsets[i].tolist(), children=children[i] or None,
               rotation=rest_q.tolist() if i == 0 else None)
    ibm = np.tile(np.eye(4), (nj, 1, 1))
    # world rest matrices: the root's rotation applies to everything below it
    from gltfbake.evaluate.transforms import quat_to_matrix3

    r0 = quat_to_matrix3(rest_q)
    for i in range(nj):
        m = np.eye(4)
        m[:3, :3] = r0
        m[:3, 3] = r0 @ world[i]
        ibm[i] = np.linalg.inv(m)
    skin = b.add("skins", {"joints": list(range(nj)), "inverseBindMatrices": b.accessor(ibm, type="MAT4")})

    prims = []
    for p in range(2):
        n = 300
        pos = rng.uniform(-1, 1, (n, 3)) + [p * 0.5, 0, 0]
        nrm = rng.normal(size=(n, 3))
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        tri = rng.integers(0, n, (200, 3)).astype(np.uint16)
        d = np.linalg.norm(pos[:, None] - (r0 @ world.T).T[None], axis=-1)
        near = np.argsort(d, axis=1)[:, :8]
        w = rng.uniform(0.05, 1.0, (n, 8))
        w /= w.sum(1, keepdims=True)
        w = w.astype(np.float32)
        w[:, 0] += 1.0 - w.sum(1)  # exactly 1 in float32 (three.js hand-skins with the raw weights)
        attrs = {"POSITION": b.accessor(pos, target=ARRAY_BUFFER), "NORMAL": b.accessor(nrm, target=ARRAY_BUFFER)}
        for s in range(2):
            attrs[f"JOINTS_{s}"] = b.accessor(near[:, 4 * s:4 * s + 4].astype(np.uint8), target=ARRAY_BUFFER)
            attrs[f"WEIGHTS_{s}"] = b.accessor(w[:, 4 * s:4 * s + 4], target=ARRAY_BUFFER)
        targets = [{"POSITION": b.accessor(rng.normal(scale=0.05, size=(n, 3)), target=ARRAY_BUFFER)} for _ in range(2)]
        prims.append({"attributes": attrs, "targets": targets,
                      "indices": b.accessor(tri.reshape(-1), target=ELEMENT_ARRAY_BUFFER, minmax=False)})
    body_mesh = b.add("meshes", {"primitives": prims, "weights": [0.2, 0.0]})
    body = b.node(root=True, name="body", mesh=body_mesh, skin=skin)

    box = rng.uniform(-0.2, 0.2, (8, 3))
    box_mesh = b.add("meshes", {"primitives": [{"attributes": {"POSITION": b.accessor(box, target=ARRAY_BUFFER)},
                                                "indices": b.accessor(np.array([0, 1, 2, 2, 3, 4, 5, 6, 7], np.uint16),
                                                                      target=ELEMENT_ARRAY_BUFFER, minmax=False)}]})
    prop_a = b.node(name="propA", mesh=box_mesh, translation=[0.0, 0.3, 0.0])
    b.gltf["nodes"][5].setdefault("children", []).append(prop_a)  # carried by joint 5
    prop_b = b.node(root=True, name="propB", mesh=box_mesh, translation=[2.0, 0.0, 0.0])

    def keys(n, dur):
        return np.concatenate([[0.0], np.sort(rng.uniform(0, dur, n - 2)), [dur]])

    walk = []
    for j in range(1, nj):
        walk.append((j, "rotation", keys(7, 1.2), quat_axis_angle(rng.normal(size=3), rng.uniform(-35, 35, 7)), "LINEAR"))
    walk.append((0, "translation", keys(5, 1.2), rng.uniform(-0.5, 0.5, (5, 3)) + [[0, 0, z] for z in range(5)], "LINEAR"))
    walk.append((body, "weights", keys(4, 1.2), rng.uniform(0, 1, (4, 2)).reshape(-1), "LINEAR"))
    b.clip("walk", walk)

    hop = []
    for j in range(1, nj, 2):
        t = keys(5, 0.9)
        q = quat_axis_angle(rng.normal(size=3), rng.uniform(-30, 30, 5))
        tan = rng.normal(scale=0.3, size=(5, 4))
        hop.append((j, "rotation", t, np.stack([tan, q, tan], 1).reshape(-1, 4), "CUBICSPLINE"))
    hop.append((3, "scale", [0.0, 0.3, 0.6], [[1, 1, 1], [1.4, 0.8, 1.0], [1, 1, 1]], "STEP"))
    t = keys(4, 0.9)
    tr = rng.uniform(-1, 1, (4, 3))
    hop.append((prop_b, "translation", t, np.stack([tr * 0.5, tr, -tr * 0.5], 1).reshape(-1, 3), "CUBICSPLINE"))
    hop.append((prop_b, "scale", [0.0, 0.45], [[1, 1, 1], [2, 2, 2]], "STEP"))
    b.clip("hop", hop)
    b.save(path)
    return path


@pytest.mark.skipif(not shared_dir(), reason="../shared (the three.js reference baker) is not beside this clone")
@pytest.mark.parametrize("clip", ["walk", "hop"])
def test_complex_rig_matches_threejs(tmp_path, clip):
    src = build_rig(tmp_path / "rig.glb")
    asset = gltfbake.load(src)
    res = gltfbake.bake(asset, animation=clip, fps=30).result()
    assert len(res.primitives) == 4  # two skinned primitives, the prop at two nodes
    import subprocess

    folder = three_bake_dir()
    out = tmp_path / "three"
    index = asset.animation_names.index(clip)
    subprocess.run(["node", os.path.join(folder, "bake.mjs"), str(src), "--fps", "30", "--animation", str(index),
                    "--all-influences", "--no-normals", "--quiet", "--out", str(out)], check=True, capture_output=True)
    rr = reader(folder)
    read_manifest, read_ref = rr.read_manifest, rr.read_ref

    ref = read_ref(str(out))
    assert set(ref) == set(res.primitives)
    np.testing.assert_allclose(read_manifest(str(out))["times"], res.times, atol=1e-9)
    for key, r in ref.items():
        p = r["positions"]
        diag = float(np.linalg.norm(p.reshape(-1, 3).max(0) - p.reshape(-1, 3).min(0)))
        err = np.abs(res[key].positions - p).max() / diag
        assert err < 1e-4, (key, err)

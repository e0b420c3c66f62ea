"""Dual-quaternion skinning against Pixar's implementation: UsdSkel.SkinPoints and
UsdSkel.SkinNormals with the dualQuaternion method, fed the same joint matrices and influences,
on the samples, the shared assets and rigs built here (joint scale keys, shear, three influence
sets, a pivot that matters, a reflection); and the lecture's point, the candy wrapper, measured."""
import os

import numpy as np
import pytest

import gltfbake
from gltfbake import Bake
from gltfbake.gltf.builder import ARRAY_BUFFER, GltfBuilder
from gltfbake.samples import quat_axis_angle
from shared import ARM_GLB, TWIST, asset_file, diag, shared_dir
from shared import invoke as cli

pxr = pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core; the test extra has it)")
from pxr import Gf, UsdSkel, Vt  # noqa: E402


def usd_reference(bake: Bake, key: str):
    """Positions and normals [F, V, 3] that UsdSkel's dual-quaternion skinning gives for the bake's
    joint matrices (USD multiplies row vectors: a column-vector matrix M is passed as M^T, the
    normal matrix A^-T as A^-1)."""
    from gltfbake.skin import skinning

    asset = bake.asset
    pr = next(p for p in bake.prims if p.key == key)
    hier = asset.hierarchy
    world = hier.world_matrices(hier.local_matrices(bake.times, bake.clip))
    joint_nodes, ibm, joints, weights = asset.skin_inputs(asset.gltf.nodes[pr.inst.node].skin, pr.inst, pr.primitive)
    mats = skinning.joint_matrices(world, joint_nodes, ibm)
    n_inf = joints.shape[1]
    jidx = Vt.IntArray([int(j) for j in joints.ravel()])
    jw = Vt.FloatArray([float(w) for w in weights.ravel()])
    pos, nrm = [], []
    for f in range(len(bake.times)):
        xf = Vt.Matrix4dArray([Gf.Matrix4d(m.T.tolist()) for m in mats[f]])
        pts = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(pr.geom.positions, np.float32))
        assert UsdSkel.SkinPoints(UsdSkel.Tokens.dualQuaternion, Gf.Matrix4d(1), xf, jidx, jw, n_inf, pts)
        pos.append(np.array(pts))
        if pr.geom.normals is not None:
            nx = Vt.Matrix3dArray([Gf.Matrix3d(np.linalg.inv(m[:3, :3]).tolist()) for m in mats[f]])
            ns = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(pr.geom.normals, np.float32))
            assert UsdSkel.SkinNormals(UsdSkel.Tokens.dualQuaternion, Gf.Matrix3d(1), nx, jidx, jw, n_inf, ns)
            nrm.append(np.array(ns))
    return np.array(pos), (np.array(nrm) if nrm else None)


def angles(a, b):
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


def check(path, animation=0, times=None, normal_deg=0.1, fps=15):
    asset = gltfbake.load(path)
    bake = Bake(asset, animation=animation, times=times, fps=fps, skinning="dqs")
    res = bake.result()
    worst = {}
    for pr in bake.prims:
        if not pr.info.skinned:
            continue
        ref_p, ref_n = usd_reference(bake, pr.key)
        got = res[pr.key]
        err = np.abs(got.positions - ref_p).max() / diag(ref_p)
        assert err < 1e-5, (pr.key, err)
        worst[pr.key] = err
        if ref_n is not None:
            assert angles(got.normals, ref_n).max() < normal_deg, pr.key
    assert worst, "nothing skinned"
    return worst


@pytest.mark.parametrize("path,clip", [(ARM_GLB, "bend"), (ARM_GLB, "wave"), (TWIST, "twist")])
def test_samples_match_usdskel(path, clip):
    check(path, clip)


@pytest.mark.parametrize("name,clips", [("Fox", (0, 1, 2)), ("quad_skin", (None,)), ("SimpleSkin", (0,))])
def test_shared_assets_match_usdskel(name, clips):
    if not shared_dir():
        pytest.skip("../shared (the third-party assets) is not beside this clone")
    for clip in clips:
        check(asset_file(name), clip)


def _chain(b, scale_keys=None, rotations=None):
    """Three joints along +x; the root scales non-uniformly (joint matrices below it shear when the
    child turns), the middle one turns about z."""
    root = b.node(root=True, name="root", children=[1])
    mid = b.node(name="mid", translation=[1.0, 0, 0], children=[2])
    tip = b.node(name="tip", translation=[1.0, 0, 0])
    channels = []
    if scale_keys is not None:
        channels.append((root, "scale", [0.0, 1.0], scale_keys, "LINEAR"))
    if rotations is not None:
        channels.append((mid, "rotation", [0.0, 1.0], rotations, "LINEAR"))
    b.clip("move", channels)
    return [root, mid, tip]


def _strip(b, joint_nodes, weights_fn, n=24):
    x = np.linspace(0, 3, n)
    pos = np.concatenate([np.stack([x, np.full(n, y), np.zeros(n)], 1) for y in (-0.2, 0.2)]).astype(np.float32)
    nrm = np.tile([0.0, 0.0, 1.0], (2 * n, 1)).astype(np.float32)
    tri = np.array([[i, i + 1, n + i] for i in range(n - 1)] + [[i + 1, n + i + 1, n + i] for i in range(n - 1)],
                   np.uint16)
    joints, weights = weights_fn(pos[:, 0])
    ibm = np.stack([np.linalg.inv(np.array([[1, 0, 0, k], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float)).T
                    for k in range(len(joint_nodes))]).astype(np.float32)
    prim = {"attributes": {"POSITION": b.accessor(pos, target=ARRAY_BUFFER),
                           "NORMAL": b.accessor(nrm, target=ARRAY_BUFFER, minmax=False),
                           "JOINTS_0": b.accessor(joints[:, :4].astype(np.uint8), target=ARRAY_BUFFER, minmax=False),
                           "WEIGHTS_0": b.accessor(weights[:, :4].astype(np.float32), target=ARRAY_BUFFER,
                                                   minmax=False)},
            "indices": b.accessor(tri.reshape(-1), minmax=False)}
    if joints.shape[1] > 4:
        prim["attributes"]["JOINTS_1"] = b.accessor(joints[:, 4:8].astype(np.uint8), target=ARRAY_BUFFER,
                                                    minmax=False)
        prim["attributes"]["WEIGHTS_1"] = b.accessor(weights[:, 4:8].astype(np.float32), target=ARRAY_BUFFER,
                                                     minmax=False)
    skin = b.add("skins", {"joints": joint_nodes, "inverseBindMatrices": b.accessor(ibm.reshape(-1, 16),
                                                                                  type="MAT4", minmax=False)})
    b.node(root=True, mesh=b.add("meshes", {"primitives": [prim]}), skin=skin)


def _three_way(x):
    w = np.stack([np.clip(1.5 - x, 0, 1), np.clip(1 - abs(x - 1.5), 0, 1), np.clip(x - 1.5, 0, 1)], 1) + 0.05
    w /= w.sum(1, keepdims=True)
    joints = np.tile([0, 1, 2, 0], (len(x), 1))
    return joints, np.concatenate([w, np.zeros((len(x), 1))], 1)


def test_many_primitives_of_one_skin_match_usdskel_at_any_thread_count(tmp_path):
    """A bake's primitives of one skin are skinned together (one decomposition of the joint
    matrices, every primitive's sign table in one, a small group's tasks handed to the pool in
    runs): each primitive is still UsdSkel's, and the bytes do not depend on the threads."""
    from gltfbake.samples import many_primitives

    path = tmp_path / "many.glb"
    many_primitives(primitives=8, joints=12, vertices=(20, 2000), duration=1.0, keys=6).save(path)
    assert len(check(path, fps=30)) == 8  # (31 frames: enough vertex-frames for the pool)
    asset = gltfbake.load(path)
    one, two = (Bake(asset, fps=30, skinning="dqs", threads=t).result() for t in (1, 2))
    for key, prim in one.primitives.items():
        assert prim.positions.tobytes() == two[key].positions.tobytes(), key
        assert prim.normals.tobytes() == two[key].normals.tobytes(), key


def test_joint_scale_keys_and_shear_match_usdskel(tmp_path):
    b = GltfBuilder()
    nodes = _chain(b, scale_keys=[[1, 1, 1], [1.5, 0.6, 1.2]], rotations=quat_axis_angle([0, 0, 1], [0, 70]))
    _strip(b, nodes, _three_way)
    b.save(tmp_path / "shear.glb")
    check(tmp_path / "shear.glb", normal_deg=1.0)  # sheared joints: UsdSkel orthonormalises iteratively


def test_the_reference_quaternion_is_the_largest_influence(tmp_path, monkeypatch):
    """Three influences whose rotations are 0, 170 and 340 degrees about z: aligning the third to
    the first or to the second gives different blends, so UsdSkel's choice (the largest weight)
    shows.  The middle joint carries the most weight here."""
    b = GltfBuilder()
    root = b.node(root=True, name="a", children=[1, 2])
    j1 = b.node(name="b")
    j2 = b.node(name="c")
    b.clip("spin", [(j1, "rotation", [0.0, 1.0], quat_axis_angle([0, 0, 1], [0, 170]), "LINEAR"),
                    (j2, "rotation", [0.0, 1.0], quat_axis_angle([0, 0, 1], [0, 340]), "LINEAR")])

    def weights(x):
        w = np.tile([0.3, 0.45, 0.25, 0.0], (len(x), 1))
        return np.tile([0, 1, 2, 0], (len(x), 1)), w

    _strip(b, [root, j1, j2], weights)
    b.save(tmp_path / "pivot.glb")
    check(tmp_path / "pivot.glb", times=[0.0, 0.5, 1.0])
    # and the choice matters: with the first slot as the reference, UsdSkel disagrees
    from gltfbake.skin import dqs

    monkeypatch.setattr(dqs, "reference_slots", lambda w: np.zeros(len(w), np.intp))
    bake = Bake(gltfbake.load(tmp_path / "pivot.glb"), times=[1.0], skinning="dqs")
    ref, _ = usd_reference(bake, "node3_mesh0_prim0")
    assert np.abs(bake.result()["node3_mesh0_prim0"].positions - ref).max() / diag(ref) > 1e-2


def test_two_influence_sets_and_single_influences_equal_lbs(tmp_path):
    b = GltfBuilder()
    nodes = _chain(b, rotations=quat_axis_angle([1, 0, 0], [0, 120]))

    def weights(x):
        rigid = x < 1.0  # one influence: exactly the LBS result, to rounding
        j = np.tile([0, 1, 2, 0, 1, 2, 0, 0], (len(x), 1))
        w = np.where(rigid[:, None], [1, 0, 0, 0, 0, 0, 0, 0], [0.2, 0.2, 0.1, 0, 0.1, 0.2, 0.2, 0])
        return j, w.astype(float)

    _strip(b, nodes, weights)
    b.save(tmp_path / "sets.glb")
    check(tmp_path / "sets.glb")
    asset = gltfbake.load(tmp_path / "sets.glb")
    lbs = gltfbake.bake(asset, fps=10).result()["node3_mesh0_prim0"].positions
    dq = gltfbake.bake(asset, fps=10, skinning="dqs").result()["node3_mesh0_prim0"].positions
    rigid = asset.geometry(0, 0).positions[:, 0] < 1.0
    np.testing.assert_allclose(dq[:, rigid], lbs[:, rigid], atol=1e-6)


def test_a_reflecting_joint_falls_back_to_lbs_with_a_warning(tmp_path):
    b = GltfBuilder()
    nodes = _chain(b, scale_keys=[[1, 1, 1], [-1, 1, 1]], rotations=quat_axis_angle([0, 0, 1], [0, 40]))
    _strip(b, nodes, _three_way)
    b.save(tmp_path / "mirror.glb")
    asset = gltfbake.load(tmp_path / "mirror.glb")
    with pytest.warns(gltfbake.GltfWarning, match="reflection"):
        dq = gltfbake.bake(asset, times=[1.0], skinning="dqs").result()["node3_mesh0_prim0"].positions
    lbs = gltfbake.bake(asset, times=[1.0]).result()["node3_mesh0_prim0"].positions
    np.testing.assert_allclose(dq, lbs, atol=1e-6)  # every vertex here has a reflecting joint at t = 1


def mid_radius(positions, x=1.0):
    """Mean distance from the bar's axis of the vertices nearest its middle cross-section."""
    near = np.abs(positions[0, :, 0] - x) < 1e-3
    p = positions[:, near]
    return np.sqrt(p[..., 1] ** 2 + p[..., 2] ** 2).mean(axis=1)


def test_dqs_keeps_the_twisted_bars_radius_where_lbs_collapses_it(tmp_path):
    asset = gltfbake.load(TWIST)
    lbs = gltfbake.bake(asset, fps=10).result()["node2_mesh0_prim0"].positions
    dq = gltfbake.bake(asset, fps=10, skinning="dqs").result()["node2_mesh0_prim0"].positions
    rest = mid_radius(lbs[:1])[0]
    assert mid_radius(lbs)[-1] < 0.5 * rest  # the candy wrapper: LBS loses more than half at 180 degrees
    np.testing.assert_allclose(mid_radius(dq), rest, rtol=0.01)


def test_the_command_line_records_the_method(tmp_path):
    r = cli("bake", TWIST, "-o", tmp_path / "d.npz", "--skinning", "dqs", "-q")
    assert r.returncode == 0, r.stderr
    import json

    with np.load(tmp_path / "d.npz") as d:
        assert json.loads(d["manifest"].item())["skinning"].startswith("dqs")
    r = cli("bake", TWIST, "-o", tmp_path / "d.glb", "--skinning", "dqs", "-q")
    from pygltflib import GLTF2

    assert GLTF2.load(str(tmp_path / "d.glb")).asset.extras["gltfbake"]["skinning"] == "dqs"
    assert os.path.getsize(tmp_path / "d.glb") > 0


@pytest.mark.parametrize("case", ["rest", "morphed-scaled", "many"])
def test_the_c_epilogue_writes_the_numpy_paths_bytes(tmp_path, monkeypatch, case):
    from gltfbake.skin import kernel

    if kernel.NATIVE is None:
        pytest.skip("the optional C epilogue (gltfbake/skin/_interleave.c) is not built here")
    if case == "rest":
        path = TWIST
    elif case == "many":  # groups of a few to several hundred vertices (runs of 256), scattered rows
        from gltfbake.samples import many_primitives

        path = tmp_path / "many.glb"
        many_primitives(primitives=6, joints=10, vertices=(20, 1500), duration=1.0, keys=5).save(path)
    else:
        b = GltfBuilder()
        nodes = _chain(b, scale_keys=[[1, 1, 1], [1.5, 0.6, 1.2]], rotations=quat_axis_angle([0, 0, 1], [0, 70]))
        _strip(b, nodes, _three_way)
        b.save(tmp_path / "s.glb")
        path = tmp_path / "s.glb"
    native = gltfbake.bake(gltfbake.load(path), fps=20, skinning="dqs").result()
    monkeypatch.setenv("GLTFBAKE_KERNEL", "numpy")
    plain = gltfbake.bake(gltfbake.load(path), fps=20, skinning="dqs").result()
    for key, p in native.primitives.items():
        assert np.array_equal(p.positions, plain[key].positions)
        assert np.array_equal(p.normals, plain[key].normals)

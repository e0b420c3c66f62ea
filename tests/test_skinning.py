"""Skinning, morphing and placement (world space, or the mesh node's local space) against positions
computed by hand."""
import numpy as np
import pytest

import gltfbake

from gltfbake.gltf.builder import ARRAY_BUFFER, GltfBuilder
from gltfbake.samples import quat_axis_angle

Z = [0, 0, 1]


def rot_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def skinned(b, pos, joints, weights, joint_nodes, ibm=None, normals=None, mesh_node_fields=None, extra_sets=()):
    attrs = {"POSITION": b.accessor(np.asarray(pos, float), target=ARRAY_BUFFER),
             "JOINTS_0": b.accessor(np.asarray(joints, np.uint8), target=ARRAY_BUFFER),
             "WEIGHTS_0": b.accessor(np.asarray(weights, np.float32), target=ARRAY_BUFFER)}
    for n, (j, w) in enumerate(extra_sets, start=1):
        attrs[f"JOINTS_{n}"] = b.accessor(np.asarray(j, np.uint8), target=ARRAY_BUFFER)
        attrs[f"WEIGHTS_{n}"] = w if isinstance(w, int) else b.accessor(np.asarray(w, np.float32), target=ARRAY_BUFFER)
    if normals is not None:
        attrs["NORMAL"] = b.accessor(np.asarray(normals, float), target=ARRAY_BUFFER)
    mesh = b.add("meshes", {"primitives": [{"attributes": attrs}]})
    skin = {"joints": list(joint_nodes)}
    if ibm is not None:
        skin["inverseBindMatrices"] = b.accessor(np.asarray(ibm, float), type="MAT4")
    s = b.add("skins", skin)
    return b.node(root=True, mesh=mesh, skin=s, **(mesh_node_fields or {}))


def translate(x, y=0.0, z=0.0):
    m = np.eye(4)
    m[:3, 3] = [x, y, z]
    return m


def test_two_joint_bend_at_known_angles(build):
    """Root joint turned 30 degrees, child (elbow, 1 unit along x) bending 0 -> 90 degrees.
    The skinned mesh's node has its own translation, which the spec says to ignore."""
    b = GltfBuilder()
    root = b.node(root=True, rotation=quat_axis_angle(Z, 30).tolist(), children=[1])
    elbow = b.node(translation=[1.0, 0.0, 0.0])
    pos = [[0.5, 0, 0], [2.0, 0, 0], [1.0, 0.1, 0]]
    skinned(b, pos, [[0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]], [[1, 0, 0, 0], [1, 0, 0, 0], [0.5, 0.5, 0, 0]],
            [root, elbow], ibm=[np.eye(4), translate(-1)], normals=[[0, 1, 0]] * 3,
            mesh_node_fields={"translation": [10.0, 0.0, 0.0]})
    b.clip("clip", [(elbow, "rotation", [0, 1], quat_axis_angle(Z, [0, 90]), "LINEAR")])
    res = gltfbake.bake(build(b), times=[0.0, 0.5, 1.0]).result()
    (prim,) = res.primitives.values()
    for f, theta in enumerate([0.0, 45.0, 90.0]):
        r0, r01 = rot_z(30), rot_z(30 + theta)
        e = r0 @ [1, 0, 0]  # the elbow in world space
        expected = np.array([
            r0 @ [0.5, 0, 0],
            e + r01 @ [1.0, 0, 0],
            0.5 * (r0 @ [1.0, 0.1, 0]) + 0.5 * (e + r01 @ [0, 0.1, 0]),
        ])
        np.testing.assert_allclose(prim.positions[f], expected, atol=1e-6)
        np.testing.assert_allclose(prim.normals[f, 1], r01 @ [0, 1, 0], atol=1e-6)


def test_inverse_bind_defaults_to_identity(build):
    b = GltfBuilder()
    j = b.node(root=True, translation=[1.0, 2.0, 3.0])
    skinned(b, [[0, 0, 0], [1, 1, 1]], [[0] * 4] * 2, [[1, 0, 0, 0]] * 2, [j])
    (prim,) = gltfbake.bake(build(b), animation=None).result().primitives.values()
    np.testing.assert_allclose(prim.positions[0], [[1, 2, 3], [2, 3, 4]], atol=1e-6)


def test_eight_influences_use_both_sets(build):
    """JOINTS_1/WEIGHTS_1 count: eight joints translated by 1..8 along x, equal weights."""
    b = GltfBuilder()
    joints = [b.node(root=True, translation=[float(i + 1), 0.0, 0.0]) for i in range(8)]
    w = [[0.125] * 4]
    skinned(b, [[0, 0, 0]], [[0, 1, 2, 3]], w, joints, extra_sets=[([[4, 5, 6, 7]], w)])
    (prim,) = gltfbake.bake(build(b), animation=None).result().primitives.values()
    np.testing.assert_allclose(prim.positions[0, 0], [np.mean(np.arange(1, 9)), 0, 0], atol=1e-6)
    assert prim.info.influences == 8


def test_normalized_integer_weights(build):
    b = GltfBuilder()
    j0 = b.node(root=True)
    j1 = b.node(root=True, translation=[0.0, 255.0, 0.0])
    attrs = {"POSITION": b.accessor(np.zeros((2, 3)), target=ARRAY_BUFFER),
             "JOINTS_0": b.accessor(np.array([[0, 1, 0, 0]] * 2, np.uint8), target=ARRAY_BUFFER),
             "WEIGHTS_0": b.accessor(np.array([[128, 127, 0, 0], [0, 255, 0, 0]], np.uint8), normalized=True,
                                     target=ARRAY_BUFFER)}
    m = b.add("meshes", {"primitives": [{"attributes": attrs}]})
    s = b.add("skins", {"joints": [j0, j1]})
    b.node(root=True, mesh=m, skin=s)
    (prim,) = gltfbake.bake(build(b), animation=None).result().primitives.values()
    np.testing.assert_allclose(prim.positions[0, :, 1], [127.0, 255.0], atol=1e-4)


def test_weights_that_do_not_sum_to_one_are_renormalised_with_a_warning(build):
    import gltfbake

    b = GltfBuilder()
    j0 = b.node(root=True)
    j1 = b.node(root=True, translation=[0.0, 4.0, 0.0])
    skinned(b, [[0, 0, 0]], [[0, 1, 0, 0]], [[0.25, 0.25, 0, 0]], [j0, j1])
    with pytest.warns(gltfbake.GltfWarning, match="do not sum to 1"):
        (prim,) = gltfbake.bake(build(b), animation=None).result().primitives.values()
    np.testing.assert_allclose(prim.positions[0, 0], [0, 2, 0], atol=1e-6)


def test_normals_use_the_inverse_transpose(build):
    """A joint scaled 2x along x: a 45-degree normal leans towards y (N = M^-T n)."""
    b = GltfBuilder()
    j = b.node(root=True, scale=[2.0, 1.0, 1.0])
    n = np.array([[1.0, 1.0, 0.0]]) / np.sqrt(2)
    skinned(b, [[1, 1, 0]], [[0] * 4], [[1, 0, 0, 0]], [j], normals=n)
    (prim,) = gltfbake.bake(build(b), animation=None).result().primitives.values()
    expected = np.array([0.5, 1.0, 0.0]) / np.linalg.norm([0.5, 1.0, 0.0])
    np.testing.assert_allclose(prim.normals[0, 0], expected, atol=1e-6)
    np.testing.assert_allclose(prim.positions[0, 0], [2, 1, 0], atol=1e-6)


def test_rigid_meshes_follow_their_node_and_instances_are_baked_separately(build):
    b = GltfBuilder()
    pos = b.accessor(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), target=ARRAY_BUFFER)
    m = b.add("meshes", {"primitives": [{"attributes": {"POSITION": pos}}]})
    parent = b.node(root=True, translation=[0.0, 0.0, 5.0], children=[1, 2])
    b.node(mesh=m, translation=[1.0, 0.0, 0.0])
    b.node(mesh=m, scale=[2.0, 2.0, 2.0])
    b.clip("clip", [(parent, "translation", [0, 2], [[0, 0, 5], [0, 0, 7]], "LINEAR")])
    res = gltfbake.bake(build(b), times=[1.0]).result()
    assert sorted(res.primitives) == ["node1_mesh0_prim0", "node2_mesh0_prim0"]
    np.testing.assert_allclose(res["node1_mesh0_prim0"].positions[0], [[1, 0, 6], [2, 0, 6], [1, 1, 6]], atol=1e-6)
    np.testing.assert_allclose(res["node2_mesh0_prim0"].positions[0], [[0, 0, 6], [2, 0, 6], [0, 2, 6]], atol=1e-6)
    # no NORMAL: flat normals of the (counter-clockwise) triangle
    np.testing.assert_allclose(res["node1_mesh0_prim0"].face_normals[0], [[0, 0, 1]], atol=1e-6)


def _morph_asset(b, node_weights=None, mesh_weights=None):
    pos = b.accessor(np.zeros((3, 3)), target=ARRAY_BUFFER)
    t0 = b.accessor(np.array([[1.0, 0, 0]] * 3), target=ARRAY_BUFFER)
    t1 = b.accessor(np.array([[0, 1.0, 0]] * 3), target=ARRAY_BUFFER)
    mesh = {"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": t0}, {"POSITION": t1}]}]}
    if mesh_weights is not None:
        mesh["weights"] = mesh_weights
    m = b.add("meshes", mesh)
    return b.node(root=True, mesh=m, weights=node_weights)


def test_morph_weight_precedence(build):
    b = GltfBuilder()
    _morph_asset(b, mesh_weights=[0.5, 0.25])
    p = gltfbake.bake(build(b, "a.glb"), animation=None).result()["node0_mesh0_prim0"].positions
    np.testing.assert_allclose(p[0, 0], [0.5, 0.25, 0])
    b = GltfBuilder()
    node = _morph_asset(b, node_weights=[0.1, 0.2], mesh_weights=[0.5, 0.25])
    p = gltfbake.bake(build(b, "b.glb"), animation=None).result()["node0_mesh0_prim0"].positions
    np.testing.assert_allclose(p[0, 0], [0.1, 0.2, 0], atol=1e-7)
    b.clip("clip", [(node, "weights", [0, 1], [0, 0, 1, 0.5], "LINEAR")])
    p = gltfbake.bake(build(b, "c.glb"), times=[0.5]).result()["node0_mesh0_prim0"].positions
    np.testing.assert_allclose(p[0, 0], [0.5, 0.25, 0], atol=1e-7)


def test_morph_is_applied_before_skinning(build):
    """A target moving the vertex 1 unit along x, under a joint rotated 90 degrees: the delta
    turns with the joint (morph first), so the vertex ends at (0, 1 + 1)."""
    b = GltfBuilder()
    j = b.node(root=True, rotation=quat_axis_angle(Z, 90).tolist())
    attrs = {"POSITION": b.accessor(np.array([[1.0, 0, 0]]), target=ARRAY_BUFFER),
             "JOINTS_0": b.accessor(np.zeros((1, 4), np.uint8), target=ARRAY_BUFFER),
             "WEIGHTS_0": b.accessor(np.array([[1.0, 0, 0, 0]]), target=ARRAY_BUFFER)}
    tgt = b.accessor(np.array([[1.0, 0, 0]]), target=ARRAY_BUFFER)
    m = b.add("meshes", {"weights": [1.0], "primitives": [{"attributes": attrs, "targets": [{"POSITION": tgt}]}]})
    s = b.add("skins", {"joints": [j]})
    b.node(root=True, mesh=m, skin=s)
    p = gltfbake.bake(build(b), animation=None).result()["node1_mesh0_prim0"].positions
    np.testing.assert_allclose(p[0, 0], [0, 2, 0], atol=1e-6)


def test_sample_arm_tip_matches_forward_kinematics(build):
    """The bundled arm: shoulder 30, elbow +90, wrist -45 (STEP) at t = 1."""
    import os

    import gltfbake

    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    res = gltfbake.bake(gltfbake.load(os.path.join(here, "samples", "arm2d.gltf")), animation="bend", times=[1.0]).result()
    tip = res["node3_mesh0_prim0"].positions[0, 61]  # (3, 0, 0) in the bind pose
    a = np.radians
    expected = (np.array([np.cos(a(30)), np.sin(a(30))]) + [np.cos(a(120)), np.sin(a(120))]
                + [np.cos(a(75)), np.sin(a(75))])
    np.testing.assert_allclose(tip[:2], expected, atol=1e-6)


def test_flat_normals_of_a_mirrored_node_keep_facing_out(build):
    """glTF: a negative determinant makes a primitive's triangles clockwise; flat normals of the
    placed triangles then point the way the authored ones did, mirrored."""
    b = GltfBuilder()
    pos = b.accessor(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), target=ARRAY_BUFFER)
    m = b.add("meshes", {"primitives": [{"attributes": {"POSITION": pos}}]})
    b.node(root=True, mesh=m, scale=[1.0, 1.0, -1.0])  # mirror in z: +z face normal -> -z
    n = gltfbake.bake(build(b), animation=None).result()["node0_mesh0_prim0"].face_normals[0]
    np.testing.assert_allclose(n, [[0, 0, -1]], atol=1e-7)


def test_cubicspline_morph_weights(build):
    b = GltfBuilder()
    node = _morph_asset(b)
    vals = np.zeros((2, 3, 2), np.float32)  # [key, (in, value, out), target]
    vals[1, 1] = [1.0, 0.5]
    samplers = [{"input": b.accessor(np.array([0.0, 2.0], np.float32), minmax=True),
                 "output": b.accessor(vals.reshape(-1)), "interpolation": "CUBICSPLINE"}]
    b.add("animations", {"samplers": samplers, "channels": [{"sampler": 0, "target": {"node": node, "path": "weights"}}]})
    p = gltfbake.bake(build(b), times=[1.0, 2.0]).result()["node0_mesh0_prim0"].positions
    # zero tangents: h01(0.5) = 0.5 at mid-interval
    np.testing.assert_allclose(p[:, 0], [[0.5, 0.25, 0], [1.0, 0.5, 0]], atol=1e-7)


def test_local_space_is_the_mesh_nodes_frame(tmp_path):
    from gltfbake.samples import arm2d

    b = arm2d(segments=2)
    b.gltf["nodes"][3]["translation"] = [10.0, 0.0, 0.0]  # the skinned mesh's node (ignored in world space)
    b.save(tmp_path / "moved.glb")
    asset = gltfbake.load(tmp_path / "moved.glb")
    world = gltfbake.bake(asset, times=[0.6]).result()
    local = gltfbake.bake(asset, times=[0.6], space="local").result()
    (k,) = world.primitives
    np.testing.assert_allclose(local[k].positions, world[k].positions - [10, 0, 0], atol=1e-5)
    np.testing.assert_allclose(local[k].normals, world[k].normals, atol=1e-6)
    assert local.manifest["space"] == "local"


def test_local_space_of_a_collapsed_node_is_an_error_not_a_crash(tmp_path):
    from gltfbake.samples import arm2d

    b = arm2d(segments=2)
    b.gltf["nodes"][3]["scale"] = [0.0, 1.0, 1.0]
    b.save(tmp_path / "flat.glb")
    with pytest.raises(gltfbake.GltfError, match="/nodes/3: node 3's world matrix is singular"):
        gltfbake.bake(gltfbake.load(tmp_path / "flat.glb"), times=[0.0], space="local").result()

"""KHR_animation_pointer, EXT_mesh_gpu_instancing and --scene, against the core-path
bakes of the same assets and hand-computed transforms (scipy's Rotation)."""
import json
import os
import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shared import ARM_GLB, asset_file, read_gltf, shared_dir, write_gltf
from shared import invoke as cli
from shared import run  # a child process: its timeout bounds bakes that once took minutes

from gltfbake.gltf.builder import ARRAY_BUFFER, GltfBuilder

POINTER = "KHR_animation_pointer"


def as_pointers(doc, mesh_weights=False):
    """Every channel rewritten to KHR_animation_pointer; with ``mesh_weights``, a node's weights
    channel targets its mesh's weights instead (the same numbers for a mesh used once)."""
    for anim in doc.get("animations", []):
        for ch in anim["channels"]:
            t = ch["target"]
            node, path = t.pop("node"), t["path"]
            where = f"/nodes/{node}/{path}"
            if path == "weights" and mesh_weights:
                where = f"/meshes/{doc['nodes'][node]['mesh']}/weights"
            t["path"] = "pointer"
            t["extensions"] = {POINTER: {"pointer": where}}
    doc["extensionsUsed"] = sorted(set(doc.get("extensionsUsed", [])) | {POINTER})
    return doc


def pointer_sources():
    out = [("arm", ARM_GLB)]
    if shared_dir():
        out += [(n, asset_file(n)) for n in ("Fox", "character", "AnimatedMorphCube", "BoxAnimated", "SimpleSkin")]
    return out


@pytest.mark.parametrize("name,src", pointer_sources(), ids=[s[0] for s in pointer_sources()])
@pytest.mark.parametrize("mesh_weights", [False, True], ids=["node-pointers", "mesh-weights"])
def test_pointer_channels_bake_byte_for_byte_like_the_core_paths(tmp_path, name, src, mesh_weights):
    orig, ptr = tmp_path / "orig", tmp_path / "pointer"
    shutil.copytree(os.path.dirname(src), orig)
    shutil.copytree(os.path.dirname(src), ptr)
    base = os.path.basename(src)
    doc, binary = read_gltf(src)
    write_gltf(ptr / base, as_pointers(doc, mesh_weights), binary)
    clips = len(doc.get("animations", []))
    for clip in range(clips):
        a = cli("bake", orig / base, "-o", tmp_path / "a.npz", "-a", clip, "--fps", 10)
        b = cli("bake", ptr / base, "-o", tmp_path / "b.npz", "-a", clip, "--fps", 10)
        assert a.returncode == 0 and b.returncode == 0, b.stderr
        assert b.stderr.replace("b.npz", "a.npz") == a.stderr  # no warning about the pointers
        assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes(), f"clip {clip}"


def test_pointers_to_other_properties_are_reported_and_ignored(tmp_path):
    doc, binary = read_gltf(ARM_GLB)
    anim = doc["animations"][0]
    anim["channels"].append({"sampler": 0, "target": {"path": "pointer", "extensions": {
        POINTER: {"pointer": "/materials/0/pbrMetallicRoughness/roughnessFactor"}}}})
    doc["extensionsUsed"] = [POINTER]
    write_gltf(tmp_path / "m.glb", doc, binary)
    r = cli("bake", tmp_path / "m.glb", "-o", tmp_path / "m.npz", "-a", 0, "--fps", 10)
    assert r.returncode == 0, r.stderr
    warnings = [line for line in r.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "/materials/0/pbrMetallicRoughness/roughnessFactor" in warnings[0], r.stderr
    assert cli("bake", ARM_GLB, "-o", tmp_path / "ref.npz", "-a", 0, "--fps", 10).returncode == 0
    with np.load(tmp_path / "m.npz") as m, np.load(tmp_path / "ref.npz") as ref:
        for k in ref.files:
            if k != "manifest":
                np.testing.assert_array_equal(m[k], ref[k])
    info = cli("info", tmp_path / "m.glb")
    assert "roughnessFactor" in info.stdout, info.stdout


@pytest.mark.parametrize("pointer,word", [("/nodes/99/rotation", "does not exist"), (7, "JSON pointer")])
def test_bad_pointers_are_one_line_errors(tmp_path, pointer, word):
    r = _bake_with_pointer(tmp_path, pointer)
    assert f"/animations/0/channels/0/target/extensions/{POINTER}/pointer" in r.stderr and word in r.stderr


def _bake_with_pointer(tmp_path, pointer):
    """The arm baked with its first channel's target as ``pointer``: one error line, exit 1."""
    doc, binary = read_gltf(ARM_GLB)
    as_pointers(doc)
    doc["animations"][0]["channels"][0]["target"]["extensions"][POINTER]["pointer"] = pointer
    write_gltf(tmp_path / "bad.glb", doc, binary)
    r = cli("bake", tmp_path / "bad.glb", "-o", tmp_path / "o.npz", "-a", 0)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    return r


# -- EXT_mesh_gpu_instancing ---------------------------------------------------------------------
TRI = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
INST_T = np.array([[0, 0, 0], [5, 0, 0], [0, 5, 2]], np.float32)
INST_R = Rotation.from_euler("xyz", [[0, 0, 0], [0, 0, 90], [30, 40, 50]], degrees=True)
INST_S = np.array([[1, 1, 1], [2, 2, 2], [1, 3, 0.5]], np.float32)
NODE_T = np.array([1.0, 2.0, 3.0])


def instanced_asset(path, skinned=False):
    """One triangle at a node translated by NODE_T and turning about y over one second (a
    rotation channel), with three GPU instances."""
    b = GltfBuilder()
    prim = {"attributes": {"POSITION": b.accessor(TRI, target=ARRAY_BUFFER)}}
    b.gltf["meshes"].append({"primitives": [prim]})
    ext = {"attributes": {"TRANSLATION": b.accessor(INST_T), "ROTATION": b.accessor(INST_R.as_quat().astype(np.float32)),
                          "SCALE": b.accessor(INST_S)}}
    node = b.node(root=True, mesh=0, translation=NODE_T.tolist(), extensions={"EXT_mesh_gpu_instancing": ext})
    turn = Rotation.from_euler("y", [[0], [90]], degrees=True).as_quat().astype(np.float32)
    b.clip("turn", [(node, "rotation", [0.0, 1.0], turn, "LINEAR")])
    b.gltf["extensionsUsed"] = ["EXT_mesh_gpu_instancing"]
    b.save(path)


def test_each_gpu_instance_is_baked_in_its_node_frame(tmp_path):
    instanced_asset(tmp_path / "inst.glb")
    times = [0.0, 0.25, 1.0]
    r = cli("bake", tmp_path / "inst.glb", "-o", tmp_path / "inst.npz", "--times", ",".join(map(str, times)))
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "inst.npz") as d:
        man = json.loads(d["manifest"].item())
        assert sorted(man["primitives"]) == [f"node0_mesh0_prim0_inst{i}" for i in range(3)]
        for i in range(3):
            assert man["primitives"][f"node0_mesh0_prim0_inst{i}"]["instance"] == i
            for f, t in enumerate(times):
                node_r = Rotation.from_euler("y", 90 * t, degrees=True)  # slerp between the keys
                local = INST_R[i].apply(TRI * INST_S[i]) + INST_T[i]
                expected = node_r.apply(local) + NODE_T
                np.testing.assert_allclose(d[f"node0_mesh0_prim0_inst{i}/positions"][f], expected, atol=2e-6)
    r = cli("bake", tmp_path / "inst.glb", "-o", tmp_path / "one.npz", "--times", "0.25", "--no-instances")
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "one.npz") as d:
        np.testing.assert_allclose(d["node0_mesh0_prim0/positions"][0],
                                   Rotation.from_euler("y", 22.5, degrees=True).apply(TRI) + NODE_T, atol=2e-6)
    r = cli("bake", tmp_path / "inst.glb", "-o", tmp_path / "loc.npz", "--times", "0.25", "--space", "local")
    with np.load(tmp_path / "loc.npz") as d:
        np.testing.assert_allclose(d["node0_mesh0_prim0_inst2/positions"][0], INST_R[2].apply(TRI * INST_S[2]) + INST_T[2],
                                   atol=2e-6)


def test_instance_attributes_are_checked(tmp_path):
    instanced_asset(tmp_path / "inst.glb")
    doc, binary = read_gltf(tmp_path / "inst.glb")
    ext = doc["nodes"][0]["extensions"]["EXT_mesh_gpu_instancing"]
    doc["accessors"][ext["attributes"]["SCALE"]]["count"] = 2
    write_gltf(tmp_path / "bad.glb", doc, binary)
    r = cli("bake", tmp_path / "bad.glb", "-o", tmp_path / "o.npz", "--frames", 2)
    assert r.returncode == 1 and "/nodes/0/extensions/EXT_mesh_gpu_instancing/attributes/SCALE" in r.stderr, r.stderr


# -- scenes --------------------------------------------------------------------------------------
def two_scenes(path):
    b = GltfBuilder()
    for k in range(2):
        b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": b.accessor(TRI * (k + 1),
                                                                                        target=ARRAY_BUFFER)}}]})
    b.node(root=True, mesh=0, name="first")
    b.node(mesh=1, name="second", translation=[0, 0, 7])
    b.gltf["scenes"].append({"nodes": [1], "name": "other"})
    b.save(path)


def test_scene_option_bakes_another_scene(tmp_path):
    two_scenes(tmp_path / "s.glb")
    r = cli("bake", tmp_path / "s.glb", "-o", tmp_path / "d.npz", "-a", "none")
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "d.npz") as d:
        assert [k for k in d.files if k.endswith("/positions")] == ["node0_mesh0_prim0/positions"]
    r = cli("bake", tmp_path / "s.glb", "-o", tmp_path / "s1.npz", "-a", "none", "--scene", 1)
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "s1.npz") as d:
        assert [k for k in d.files if k.endswith("/positions")] == ["node1_mesh1_prim0/positions"]
        np.testing.assert_array_equal(d["node1_mesh1_prim0/positions"][0], TRI * 2 + [0, 0, 7])
        assert json.loads(d["manifest"].item())["scene"] == 1
    r = cli("bake", tmp_path / "s.glb", "-o", tmp_path / "x.npz", "--scene", 5)
    assert r.returncode == 2 and "scene 5 does not exist" in r.stderr and "'other'" in r.stderr, r.stderr  # a usage error
    assert len(r.stderr.strip().splitlines()) == 1


def test_too_many_instances_are_refused_before_they_are_baked(tmp_path):
    from gltfbake.engine.asset import MAX_INSTANCES

    b = GltfBuilder()
    b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": b.accessor(TRI, target=ARRAY_BUFFER)}}]})
    ext = {"attributes": {"TRANSLATION": b.accessor(np.zeros((MAX_INSTANCES + 1, 3), np.float32))}}
    b.node(root=True, mesh=0, extensions={"EXT_mesh_gpu_instancing": ext})
    b.save(tmp_path / "many.glb")
    r = cli("bake", tmp_path / "many.glb", "-o", tmp_path / "m.npz")
    assert r.returncode == 1 and "--no-instances" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "m.npz").exists()
    assert cli("bake", tmp_path / "many.glb", "-o", tmp_path / "m.npz", "--no-instances").returncode == 0


def _nodes_sharing_instances(path, nodes: int, instances: int) -> None:
    """``nodes`` root nodes whose EXT_mesh_gpu_instancing all name one accessor of ``instances``
    zero translations (no buffer view: the file stays small whatever the count)."""
    b = GltfBuilder()
    b.gltf["meshes"].append({"primitives": [{"attributes": {"POSITION": b.accessor(TRI, target=ARRAY_BUFFER)}}]})
    b.gltf["accessors"].append({"componentType": 5126, "count": instances, "type": "VEC3"})
    shared = len(b.gltf["accessors"]) - 1
    for _ in range(nodes):
        b.node(root=True, mesh=0, extensions={"EXT_mesh_gpu_instancing": {"attributes": {"TRANSLATION": shared}}})
    b.save(path)


def test_instances_are_counted_over_the_scene_and_in_the_size_limit(tmp_path):
    """Each node stays under the per-node cap; their sum does not (or its fixed cost per
    instance passes --max-output-gb): refused in a second from the declared counts, where the
    whole bake took minutes.  The bound is the child's timeout."""
    from gltfbake.engine.asset import MAX_INSTANCES

    _nodes_sharing_instances(tmp_path / "many.glb", 11, MAX_INSTANCES // 10)
    assert os.path.getsize(tmp_path / "many.glb") < 2000
    r = run("bake", tmp_path / "many.glb", "-o", tmp_path / "m.npz", "--frames", 1, timeout=60)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "/nodes/10/extensions/EXT_mesh_gpu_instancing" in r.stderr and "110000 GPU instances" in r.stderr
    assert "--no-instances" in r.stderr
    # 60,000 instances of a triangle, one frame: 4 MB of vertices, about 1 GB in all
    _nodes_sharing_instances(tmp_path / "limit.glb", 10, 6000)
    r = run("bake", tmp_path / "limit.glb", "-o", tmp_path / "m.npz", "--frames", 1, "--max-output-gb", 0.5,
            timeout=60)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "GiB" in r.stderr and "--max-output-gb" in r.stderr
    assert sorted(os.listdir(tmp_path)) == ["limit.glb", "many.glb"]
    r = run("bake", tmp_path / "many.glb", "-o", tmp_path / "one.npz", "--no-instances", timeout=60)
    assert r.returncode == 0, r.stderr


def test_info_of_instancing_without_an_attributes_object(tmp_path):
    _nodes_sharing_instances(tmp_path / "a.glb", 1, 3)
    doc, blob = read_gltf(tmp_path / "a.glb")
    doc["nodes"][0]["extensions"]["EXT_mesh_gpu_instancing"] = {"attributes": 5}
    write_gltf(tmp_path / "bad.glb", doc, blob)
    r = run("info", tmp_path / "bad.glb", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["gpu_instancing"] == [{"node": 0, "name": None, "attributes": [], "instances": None}]
    r = run("bake", tmp_path / "bad.glb", "-o", tmp_path / "o.npz")
    assert r.returncode == 1 and "/nodes/0/extensions/EXT_mesh_gpu_instancing" in r.stderr


class _CountingList(list):
    """A list that counts the elements its iterations hand out (a scan of all nodes counts N)."""

    handed = 0

    def __iter__(self):
        for x in super().__iter__():
            _CountingList.handed += 1
            yield x


def _meshes_weighted_by_pointers(path, n: int, duplicate: bool = False) -> None:
    """``n`` nodes, each with its own one-target mesh, each mesh's weights animated by a
    /meshes/M/weights pointer channel (all sharing one sampler)."""
    b = GltfBuilder()
    pos = b.accessor(TRI, target=ARRAY_BUFFER)
    delta = b.accessor(np.array([[0, 0, 1]] * 3, np.float32), target=ARRAY_BUFFER)
    t, w = b.accessor(np.array([0.0, 1.0], np.float32), minmax=True), b.accessor(np.array([0.0, 1.0], np.float32))
    channels = []
    for _ in range(n):
        m = b.add("meshes", {"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": delta}]}],
                             "weights": [0.0]})
        b.node(root=True, mesh=m)
        channels.append({"sampler": 0, "target": {"path": "pointer",
                                                  "extensions": {POINTER: {"pointer": f"/meshes/{m}/weights"}}}})
    if duplicate:
        channels.append(dict(channels[0]))
    b.gltf["animations"] = [{"samplers": [{"input": t, "output": w}], "channels": channels}]
    b.gltf["extensionsUsed"] = [POINTER]
    b.save(path)


def test_mesh_weight_pointers_find_their_nodes_in_one_pass(tmp_path):
    """3,000 pointer channels on 3,000 meshes: the nodes are scanned once (9 million node visits
    before: one scan per channel), and every node still follows its mesh's weights."""
    import gltfbake

    n = 3000
    _meshes_weighted_by_pointers(tmp_path / "w.glb", n)
    asset = gltfbake.load(tmp_path / "w.glb")
    asset.gltf.nodes = _CountingList(asset.gltf.nodes)
    _CountingList.handed = 0
    clip = asset.clip(0)
    assert _CountingList.handed <= 2 * n, _CountingList.handed
    assert sorted(ch.node for ch in clip.channels) == list(range(n))
    assert {ch.path for ch in clip.channels} == {"weights"}
    from gltfbake.inspect.info import summarize

    fresh = gltfbake.load(tmp_path / "w.glb")  # info: each mesh's nodes and the clip, from one pass each
    fresh.gltf.nodes = _CountingList(fresh.gltf.nodes)
    _CountingList.handed = 0
    assert summarize(fresh)["meshes"][n - 1]["instanced_by"] == [n - 1]
    assert _CountingList.handed <= 6 * n, _CountingList.handed  # a few passes over the nodes, not one per mesh
    _meshes_weighted_by_pointers(tmp_path / "three.glb", 3)
    baked = gltfbake.bake(gltfbake.load(tmp_path / "three.glb"), times=[0.0, 0.5, 1.0]).result()
    for key in ("node0_mesh0_prim0", "node2_mesh2_prim0"):
        np.testing.assert_allclose(baked.primitives[key].positions[:, :, 2], [[0] * 3, [0.5] * 3, [1] * 3])


def test_a_second_channel_on_the_same_mesh_weights_is_refused(tmp_path):
    _meshes_weighted_by_pointers(tmp_path / "dup.glb", 2, duplicate=True)
    r = run("bake", tmp_path / "dup.glb", "-o", tmp_path / "o.npz")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "/animations/0/channels/2/target: channel 0 already animates mesh 0 weights" in r.stderr


@pytest.mark.parametrize("pointer", ["/nodes/00/rotation", "/nodes/\u0660/rotation", "/nodes/0/rotation\n",
                                     "/nodes/+0/rotation", "/meshes/01/weights", "/nodes/0/rotation/0"])
def test_pointers_must_be_exact(tmp_path, pointer):
    """RFC 6901 indexes are ASCII digits without leading zeros (str.isdigit and \\d take
    Arabic-Indic digits; $ matches before a final newline): all of these animated node 0."""
    r = _bake_with_pointer(tmp_path, pointer)
    assert f"/animations/0/channels/0/target/extensions/{POINTER}/pointer: {pointer!r}" in r.stderr, r.stderr
    assert not (tmp_path / "o.npz").exists()

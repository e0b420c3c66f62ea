"""The exact morph-target replay (GLB and glTF output): clean for the Khronos glTF-Validator and
played back by three.js at the baked times, read back equally by our reader, pygltflib and
trimesh, linear or held between frames as asked, empty and sparse targets where vertices do not
move, meshes named after the primitives they replay and a single clip's replay after its clip.
(The compact replay is tests/test_compact.py.)"""
import os

import numpy as np
import pytest

import gltfbake
from gltfbake import Bake
from gltfbake.formats import write
from shared import ARM, TIMES, asset_file, diag, read_gltf, shared_dir
from shared import invoke as cli
from tools import three_bake, validate


def _sources():
    out = [("arm", ARM, "bend")]
    if shared_dir():
        out += [("fox", asset_file("Fox"), "Walk"), ("character", asset_file("character"), "walk"),
                ("morphcube", asset_file("AnimatedMorphCube"), 0), ("box", asset_file("BoxAnimated"), 0)]
    return out


@pytest.mark.parametrize("name,src,anim", _sources(), ids=[s[0] for s in _sources()])
def test_glb_is_validator_clean_and_replays_in_threejs(tmp_path, name, src, anim):
    asset = gltfbake.load(src)
    job = Bake(asset, animation=anim, fps=30)
    ref = job.result()
    out = tmp_path / f"{name}.glb"
    info = write(job, out)
    (report,) = validate(out)
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]
    # three.js plays the morph animation back at the baked times
    t = ref.times[:: max(1, len(ref.times) // 8)]
    played = three_bake(out, tmp_path / "three", t, animation=0)
    doc = read_gltf(out)[0]
    for node_index, node in enumerate(doc["nodes"]):
        key = doc["meshes"][node["mesh"]]["extras"]["gltfbake"]["source"]
        got = played[f"node{node_index}_mesh{node['mesh']}_prim0"]
        want = ref[key].positions[:: max(1, len(ref.times) // 8)]
        err = np.abs(got - want).max() / diag(ref[key].positions)
        assert err < 1e-4, (key, err)
    assert info.bytes == os.path.getsize(out) and info.compact is None


def test_glb_round_trips_through_our_reader_pygltflib_and_trimesh(tmp_path):
    import pygltflib
    import trimesh

    job = Bake(gltfbake.load(ARM), animation="bend", times=TIMES)
    ref = job.result()
    out = tmp_path / "arm.glb"
    write(job, out)
    again = gltfbake.bake(gltfbake.load(out), times=TIMES).result()
    (key,) = ref.primitives
    (back,) = again.primitives.values()
    np.testing.assert_allclose(back.positions, ref[key].positions, atol=1e-6)
    np.testing.assert_array_equal(back.indices, ref[key].indices)
    g = pygltflib.GLTF2().load(str(out))
    assert len(g.meshes[0].primitives[0].targets) == len(TIMES)
    assert g.meshes[0].extras["targetNames"][:2] == ["frame0000", "frame0001"]
    scene = trimesh.load(str(out), force="scene", process=False)
    (mesh,) = scene.geometry.values()
    np.testing.assert_allclose(mesh.vertices, ref[key].positions[0], atol=1e-6)


def test_midway_between_frames_is_linear_or_held(tmp_path):
    job = Bake(gltfbake.load(ARM), animation="bend", times=[0.0, 0.5, 1.0])
    ref = job.result()
    (key,) = ref.primitives
    p = ref[key].positions
    for interp, expected in (("linear", 0.5 * (p[0] + p[1])), ("step", p[0])):
        out = tmp_path / f"{interp}.glb"
        write(job, out, interpolation=interp)
        got = gltfbake.bake(gltfbake.load(out), times=[0.25]).result()
        np.testing.assert_allclose(next(iter(got.primitives.values())).positions[0], expected, atol=1e-6)


def test_static_and_partly_moving_primitives_use_empty_and_sparse_targets(tmp_path):
    from gltfbake.gltf.builder import ARRAY_BUFFER, GltfBuilder
    from gltfbake.samples import quat_axis_angle

    b = GltfBuilder()
    grid = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0), [0.0]), -1).reshape(-1, 3)
    pos = b.accessor(grid, target=ARRAY_BUFFER)
    w = np.zeros((100, 4), np.float32)
    w[:, 0] = 1.0
    j = np.zeros((100, 4), np.uint8)
    j[1:6, 0] = 1  # five vertices (none at the pivot) follow the moving joint, the rest stay
    prim = {"attributes": {"POSITION": pos, "JOINTS_0": b.accessor(j, target=ARRAY_BUFFER),
                           "WEIGHTS_0": b.accessor(w, target=ARRAY_BUFFER)}}
    m = b.add("meshes", {"primitives": [prim]})
    still = b.node(root=True)
    moving = b.node(root=True)
    b.gltf["skins"] = [{"joints": [still, moving]}]
    b.node(root=True, mesh=m, skin=0)
    b.node(root=True, mesh=b.add("meshes", {"primitives": [{"attributes": {"POSITION": pos}}]}))  # rigid, static
    b.add("animations", {"samplers": [{"input": b.accessor(np.array([0, 1], np.float32)),
                                       "output": b.accessor(quat_axis_angle([0, 0, 1], [0, 90]))}],
                         "channels": [{"sampler": 0, "target": {"node": moving, "path": "rotation"}}]})
    b.save(tmp_path / "in.glb")
    info = write(Bake(gltfbake.load(tmp_path / "in.glb"), times=[0, 0.5, 1]), tmp_path / "out.glb")
    # frame 0 of both, and every frame of the static mesh, are empty; the moving frames sparse
    assert (info.accessors.empty, info.accessors.sparse, info.accessors.dense) == (4, 2, 0)
    doc = read_gltf(tmp_path / "out.glb")[0]
    t = doc["meshes"][0]["primitives"][0]["targets"]
    assert "bufferView" not in doc["accessors"][t[0]["POSITION"]] and "sparse" not in doc["accessors"][t[0]["POSITION"]]
    assert doc["accessors"][t[1]["POSITION"]]["sparse"]["count"] == 5
    (report,) = validate(tmp_path / "out.glb")
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]["messages"]


def test_single_clip_replay_names_its_clip(tmp_path):
    from pygltflib import GLTF2

    assert cli("bake", ARM, "-o", tmp_path / "r.glb", "-a", "wave", "--fps", 5).returncode == 0
    g = GLTF2.load(str(tmp_path / "r.glb"))
    assert g.asset.extras["gltfbake"]["clips"][0]["name"] == "wave" and g.animations[0].name == "wave"


def test_the_exact_replay_names_its_meshes_after_the_source(tmp_path):
    gltfbake.write(gltfbake.bake(ARM, animation="bend", times=[0, 1]), tmp_path / "b.glb")
    doc, _ = read_gltf(tmp_path / "b.glb")
    assert doc["meshes"][0]["extras"]["gltfbake"]["source"] == "node3_mesh0_prim0"


@pytest.mark.parametrize("rows", [None, 7 * 3025], ids=["whole", "by-7-rows"])
def test_a_replay_of_several_chunks_stores_each_frames_deltas_exactly(tmp_path, monkeypatch, rows):
    """Chunks after the first (every target dense) are written as blocks of accessors
    (GltfBuilder.dense_block): each target still holds exactly its frame's deltas from frame 0,
    with their bounds, and the JSON chunk is what json.dumps writes of that document, as the
    .gltf beside it has it; also where a chunk's targets are analysed a few rows at a time."""
    if rows is not None:
        monkeypatch.setattr("gltfbake.formats.gltf._ROWS_AT_ONCE", rows)
    import json
    import struct

    from gltfbake.samples import scalable_rig

    scalable_rig(vertices=3000, joints=12, influences=4, duration=1.0, keys=6).save(tmp_path / "rig.glb")
    asset = gltfbake.load(tmp_path / "rig.glb")
    times = np.linspace(0, 1, 31)
    ref = Bake(asset, times=times).result()
    monkeypatch.setattr("gltfbake.engine.frames.CHUNK_BYTES", 3025 * 24 * 4)  # chunks of 24 frames, the last short
    info = write(Bake(asset, times=times), tmp_path / "out.glb")
    write(Bake(asset, times=times), tmp_path / "out.gltf")
    assert (info.accessors.empty, info.accessors.dense) == (1, 30)
    doc, binary = read_gltf(tmp_path / "out.glb")
    raw = (tmp_path / "out.glb").read_bytes()
    (n,) = struct.unpack_from("<I", raw, 12)
    assert raw[20:20 + n].rstrip(b" ") == json.dumps(doc, separators=(",", ":"), sort_keys=True).encode()
    beside = json.loads((tmp_path / "out.gltf").read_text())
    assert beside["accessors"] == doc["accessors"] and beside["bufferViews"] == doc["bufferViews"]
    (key,) = ref.primitives
    prim = doc["meshes"][0]["primitives"][0]
    for k, target in enumerate(prim["targets"]):
        for sem, frames in (("POSITION", ref[key].positions), ("NORMAL", ref[key].normals)):
            acc = doc["accessors"][target[sem]]
            want = frames[k] - frames[0]
            if k == 0:
                assert "bufferView" not in acc
                continue
            view = doc["bufferViews"][acc["bufferView"]]
            got = np.frombuffer(binary, "<f4", acc["count"] * 3, view["byteOffset"]).reshape(-1, 3)
            np.testing.assert_array_equal(got, want)
            assert acc["min"] == want.min(axis=0).tolist() and acc["max"] == want.max(axis=0).tolist()
    (report,) = validate(tmp_path / "out.glb")
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]["messages"]


def test_chunks_ahead_are_the_chunks(monkeypatch):
    """FrameSource.chunks(ahead=True) (the next chunk baked on a thread) gives the same spans
    and frames as one chunk after the other, and reports progress as each is handed on."""
    monkeypatch.setattr("gltfbake.engine.frames.CHUNK_BYTES", 1)  # one group of frames per chunk
    seen = {}
    for ahead in (False, True):
        job = Bake(gltfbake.load(ARM), animation="bend", times=np.linspace(0, 1, 100))
        job.progress = lambda done, total, ahead=ahead: seen.setdefault(ahead, []).append((done, total))
        got = [(s, e, {k: (p[:e - s].copy(), n[:e - s].copy()) for k, (p, n) in frames.items()})
               for s, e, frames in job.chunks(job.chunk_frames(), ahead=ahead)]
        seen[ahead, "frames"] = got
    plain, ahead = seen[False, "frames"], seen[True, "frames"]
    assert len(plain) > 2 and [c[:2] for c in plain] == [c[:2] for c in ahead]
    for (_, _, a), (_, _, b) in zip(plain, ahead):
        for key in a:
            np.testing.assert_array_equal(a[key][0], b[key][0])
            np.testing.assert_array_equal(a[key][1], b[key][1])
    assert seen[False] == seen[True] and seen[True][-1] == (100, 100)


@pytest.mark.parametrize("kernel_env", ["", "numpy"])
def test_a_chunk_of_mixed_targets_is_the_targets_made_one_by_one(monkeypatch, kernel_env):
    """A chunk whose first targets are not dense (frame 0, the base: empty; a sparse frame; a
    -0.0) and whose others are: the leading ones are made one by one and the rest as one block
    of accessors, and the GLB is byte for byte the one target at a time path's (each target the
    smallest exact encoding of its deltas), with the C module and without."""
    from gltfbake.formats.gltf import _delta_accessor, _interleaved
    from gltfbake.gltf.builder import GltfBuilder

    monkeypatch.setenv("GLTFBAKE_KERNEL", kernel_env)
    rng = np.random.default_rng(8)
    f, v = 7, 50
    pos, nrm = rng.standard_normal((f, v, 3)).astype(np.float32), rng.standard_normal((f, v, 3)).astype(np.float32)
    pos[1, 5:], nrm[1] = pos[0, 5:], nrm[0]  # sparse positions, empty normals
    pos[2, 3, 1] = pos[0, 3, 1] = 0.0
    pos[2, 3, 1] = -0.0  # a -0.0 delta (0.0 - 0.0 is +0.0: -0.0 - 0.0 is -0.0)
    for tail in (slice(0, f), slice(3, f)):  # from frame 3 on every target is dense
        p, n = pos[tail], nrm[tail]
        one, block = GltfBuilder(), GltfBuilder()
        for k in range(len(p)):
            _delta_accessor(one, p[k] - pos[0])
            _delta_accessor(one, n[k] - nrm[0])
        _interleaved(block, p, pos[0], n, nrm[0])
        assert block.glb_bytes() == one.glb_bytes()

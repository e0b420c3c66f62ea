"""Writers: glTF/GLB morph replay (validator, three.js, trimesh, our reader), OBJ sequences
(trimesh), point caches (byte by byte); determinism and atomicity for all."""
import os
import struct

import numpy as np
import pytest

import gltfbake
from gltfbake import Bake
from gltfbake.formats import write
from shared import ARM, REPO, TIMES, asset_file, diag, invoke, outputs, read_gltf, shared_dir  # noqa: F401


def test_pc2_byte_by_byte(tmp_path):
    job = Bake(gltfbake.load(ARM), animation="bend", fps=24)  # 1 s at 24 fps: 25 samples on the grid
    ref = job.result()
    (key,) = ref.primitives
    write(job, tmp_path / "pc", format="pc2", frame_start=10)
    (name,) = [n for n in outputs(tmp_path / "pc") if n.endswith(".pc2")]
    data = open(tmp_path / "pc" / name, "rb").read()
    sig, version, points, start, rate, samples = struct.unpack_from("<12siiffi", data)
    assert (sig, version, points, start, rate, samples) == (b"POINTCACHE2\0", 1, 93, 10.0, 1.0, 25)
    body = np.frombuffer(data, "<f4", offset=32).reshape(samples, points, 3)
    np.testing.assert_array_equal(body, ref[key].positions)


def test_pc2_drops_an_off_grid_end_and_refuses_uneven_times(tmp_path):
    from gltfbake.errors import GltfWarning, UsageError

    job = Bake(gltfbake.load(ARM), animation="wave", fps=4.4)  # 2 s: 0, 1/4.4, ... 8/4.4, then 2.0
    with pytest.warns(GltfWarning, match="off the 4.4 fps grid"):
        write(job, tmp_path / "a", format="pc2")
    data = open(tmp_path / "a" / [n for n in outputs(tmp_path / "a") if n.endswith(".pc2")][0], "rb").read()
    assert struct.unpack_from("<i", data, 28)[0] == 9
    with pytest.raises(UsageError, match="evenly spaced"):
        write(Bake(gltfbake.load(ARM), times=[0, 0.1, 0.5]), tmp_path / "b", format="pc2")
    assert not os.path.exists(tmp_path / "b") or os.listdir(tmp_path / "b") == []


@pytest.mark.parametrize("fmt,name", [("glb", "o.glb"), ("gltf", "o.gltf"), ("obj", "o"), ("pc2", "o"), ("mdd", "o"), ("npz", "o.npz")])
def test_same_input_same_bytes(tmp_path, fmt, name):
    def run(folder):
        job = Bake(gltfbake.load(ARM), animation="bend", fps=10)
        write(job, tmp_path / folder / name, format=fmt)
        root = tmp_path / folder
        return {os.path.relpath(os.path.join(d, f), root): open(os.path.join(d, f), "rb").read()
                for d, _, fs in os.walk(root) for f in fs}

    os.makedirs(tmp_path / "a")
    os.makedirs(tmp_path / "b")
    a, b = run("a"), run("b")
    assert a == b and a


def test_failed_folder_write_leaves_nothing(tmp_path, monkeypatch):
    from gltfbake.formats import obj

    calls = []

    def boom(prefix, arr, *args, **kwargs):
        calls.append(1)
        if len(calls) > 3:
            raise RuntimeError("disk on fire")
        return ""

    monkeypatch.setattr(obj, "vertex_lines", boom)
    with pytest.raises(RuntimeError):
        write(Bake(gltfbake.load(ARM), times=TIMES), tmp_path / "out", format="obj")
    assert not os.path.exists(tmp_path / "out")  # not even an empty folder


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


def test_no_normals_everywhere(tmp_path):
    job = Bake(gltfbake.load(ARM), times=[0, 1], normals=False)
    write(job, tmp_path / "a.glb", normals=False)
    doc = read_gltf(tmp_path / "a.glb")[0]
    prim = doc["meshes"][0]["primitives"][0]
    assert "NORMAL" not in prim["attributes"] and all("NORMAL" not in t for t in prim["targets"])
    write(job, tmp_path / "a.npz")
    with np.load(tmp_path / "a.npz") as d:
        assert not any(f.endswith("normals") for f in d.files)


def test_local_space_of_a_collapsed_node_is_an_error_not_a_crash(tmp_path):
    from gltfbake.samples import arm2d

    b = arm2d(segments=2)
    b.gltf["nodes"][3]["scale"] = [0.0, 1.0, 1.0]
    b.save(tmp_path / "flat.glb")
    with pytest.raises(gltfbake.GltfError, match="/nodes/3: node 3's world matrix is singular"):
        gltfbake.bake(gltfbake.load(tmp_path / "flat.glb"), times=[0.0], space="local").result()


def test_mdd_byte_by_byte_with_uneven_times(tmp_path):
    times = [0.0, 0.1, 0.5, 1.0]  # MDD stores its times, so uneven is fine
    job = Bake(gltfbake.load(ARM), animation="bend", times=times)
    ref = job.result()
    (key,) = ref.primitives
    r = invoke("bake", ARM, "-o", tmp_path / "m", "--format", "mdd", "--times", "0,0.1,0.5,1")
    assert r.exit_code == 0, r.stderr
    (name,) = [n for n in outputs(tmp_path / "m") if n.endswith(".mdd")]
    assert name == "arm2d_arm_mesh_arm.mdd"  # node "arm_mesh", mesh "arm"
    data = open(tmp_path / "m" / name, "rb").read()
    frames, points = struct.unpack_from(">ii", data)
    assert (frames, points) == (4, 93)
    np.testing.assert_array_equal(np.frombuffer(data, ">f4", 4, 8), np.float32(times))
    body = np.frombuffer(data, ">f4", offset=8 + 16).reshape(frames, points, 3)
    np.testing.assert_array_equal(body, ref[key].positions)
    assert len(data) == 8 + 16 + 4 * 93 * 3 * 4


"""What the formats hold where users open them, checked against hand-computed
expectations and other readers: per-face flat normals, faces that index only existing lines,
vertex colours, material names, point caches with a matching rest mesh, and frame counts."""
import os
import struct

import numpy as np
import pytest

from shared import ARM, TETRA, asset_file, outputs, parse_obj, shared_dir, tetra_asset
from shared import invoke as cli


def test_point_caches_come_with_a_rest_mesh_of_the_same_vertices(tmp_path):
    src = tetra_asset(tmp_path / "t.glb", extra_vertex=True, uv=True)  # vertex 4: no triangle uses it
    for fmt in ("pc2", "mdd"):
        r = cli("bake", src, "-o", tmp_path / fmt, "--format", fmt, "--fps", 10)
        assert r.returncode == 0, r.stderr
        files = sorted(outputs(tmp_path / fmt), key=lambda f: f.endswith(fmt))
        assert files == ["t_tetra_tetra.obj", f"t_tetra_tetra.{fmt}"]  # node and mesh "tetra"
        data = open(tmp_path / fmt / files[1], "rb").read()
        points = struct.unpack_from("<i", data, 16)[0] if fmt == "pc2" else struct.unpack_from(">i", data, 4)[0]
        v, vt, _, faces, _ = parse_obj(tmp_path / fmt / files[0])
        assert points == 4 == len(v) == len(vt) and faces[:, :, 0].max() == 4
        body = (np.frombuffer(data, "<f4", offset=32) if fmt == "pc2"
                else np.frombuffer(data, ">f4", offset=8 + 4 * 11)).reshape(11, 4, 3)
        np.testing.assert_allclose(body[0], np.array(v), atol=1e-6)  # the rest mesh is the cache's frame 0
        np.testing.assert_allclose(body[0], TETRA, atol=1e-6)


def test_pc2_keeps_an_end_sample_on_the_grid(tmp_path):
    """AnimatedMorphCube ends at 4.19999743 s: at 30 fps the grid's end sample is the clip's end
    (within the grid's own tolerance), so the PC2 holds as many samples as the NPZ."""
    if not shared_dir():
        pytest.skip("../shared is not beside this clone")
    src = asset_file("AnimatedMorphCube")
    assert cli("bake", src, "-o", tmp_path / "m.npz").returncode == 0
    r = cli("bake", src, "-o", tmp_path / "pc", "--format", "pc2")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    with np.load(tmp_path / "m.npz") as d:
        n = len(d["times"])
    assert n == 127
    (name,) = [f for f in outputs(tmp_path / "pc") if f.endswith(".pc2")]
    data = open(tmp_path / "pc" / name, "rb").read()
    assert struct.unpack_from("<i", data, 28)[0] == n
    assert f", {n} frames," in r.stderr


def test_the_summary_counts_frames_written(tmp_path):
    r = cli("bake", ARM, "-o", tmp_path / "pc", "--format", "pc2", "-a", "wave", "--fps", 4.4)
    assert r.returncode == 0 and "off the 4.4 fps grid" in r.stderr
    assert ", 9 frames," in r.stderr  # 10 baked, the off-grid end not written


def test_frames_without_buffers_shape_flat_normals_per_face(tmp_path):
    import gltfbake
    from gltfbake import Bake

    job = Bake(gltfbake.load(tetra_asset(tmp_path / "t.glb")), times=[0.0, 0.5])
    pos, fn = job.frames(0, 2)["node0_mesh0_prim0"]
    assert pos.shape == (2, 4, 3) and fn.shape == (2, 4, 3)  # 4 vertices, 4 faces
    np.testing.assert_allclose(np.linalg.norm(fn, axis=-1), 1, atol=1e-6)


def test_a_baked_frame_as_trimesh_measures_what_the_hand_says(tmp_path):
    """The tetrahedron is rigid under its spin: volume 1/6 and area (3 + sqrt 3) / 2 every frame."""
    import gltfbake

    res = gltfbake.bake(gltfbake.load(tetra_asset(tmp_path / "t.glb")), fps=4).result()
    prim = res["node0_mesh0_prim0"]
    for f in range(len(res.times)):
        mesh = prim.to_trimesh(f)
        np.testing.assert_array_equal(mesh.vertices, prim.positions[f])
        assert mesh.is_watertight and mesh.volume == pytest.approx(1 / 6, rel=1e-6)
        assert mesh.area == pytest.approx((3 + np.sqrt(3)) / 2, rel=1e-6)
    assert list(res.scene(2).geometry) == ["node0_mesh0_prim0"]


@pytest.mark.skipif(__import__("shutil").which("make") is None, reason="GNU make is not installed")
def test_a_gltf_depfile_names_the_bin_it_wrote_too(tmp_path):
    """The depfile's targets are every file written: out.gltf and out.bin, so a rule making both
    (grouped, ``&:``) is up to date for either."""
    import subprocess
    import sys

    from gltfbake.samples import arm2d

    arm2d(segments=4).save(tmp_path / "arm.gltf")
    (tmp_path / "Makefile").write_text(
        f"all: out.gltf out.bin\nout.gltf out.bin &: arm.gltf\n"
        f"\t{sys.executable} -m gltfbake bake $< -o out.gltf --fps 5 --depfile out.d -q\n-include out.d\n")
    assert subprocess.run(["make", "-s"], cwd=tmp_path).returncode == 0
    assert (tmp_path / "out.d").read_text() == "out.gltf out.bin: arm.gltf arm.bin\n"
    for goal in ("all", "out.gltf", "out.bin"):
        assert subprocess.run(["make", "-q", goal], cwd=tmp_path).returncode == 0, goal
    earlier = os.path.getmtime(tmp_path / "arm.bin") - 10
    os.utime(tmp_path / "out.bin", (earlier, earlier))  # only the depfile says out.bin depends on arm.bin
    assert subprocess.run(["make", "-q", "out.bin"], cwd=tmp_path).returncode == 1


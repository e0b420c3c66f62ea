"""What the formats hold where users open them, checked against hand-computed
expectations and other readers: per-face flat normals, faces that index only existing lines,
vertex colours, material names, point caches with a matching rest mesh, and frame counts."""
import os

import numpy as np
import pytest

from shared import tetra_asset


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


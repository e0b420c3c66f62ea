"""What the formats hold where users open them, checked against hand-computed
expectations and other readers: per-face flat normals, faces that index only existing lines,
vertex colours, material names, point caches with a matching rest mesh, and frame counts."""
import os

import pytest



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


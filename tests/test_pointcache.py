"""Point caches (PC2 and MDD), read byte by byte: headers, sample counts and start frames, the
bake's positions in the body, uneven times refused by PC2 and stored by MDD, an end off the
--fps grid dropped with a warning, and the OBJ rest mesh written beside each cache holding the
same vertices as its frame 0."""
import os
import struct

import numpy as np
import pytest

import gltfbake
from gltfbake import Bake
from gltfbake.formats import write
from shared import ARM, TETRA, asset_file, invoke, outputs, parse_obj, shared_dir, tetra_asset
from shared import invoke as cli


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

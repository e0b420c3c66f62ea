"""NPZ output: the documented member layout and manifest, a ZIP other readers open (every CRC
checks out, fixed dates, --compress holding the same arrays), the streamed writer's bytes equal
to the in-memory writer's (one clip or several), and a write that fails leaves the old file or
nothing."""
import json
import os

import numpy as np
import pytest

import gltfbake
from gltfbake import Bake
from gltfbake.formats import write
from shared import ARM, TIMES
from shared import invoke as cli


def test_bake_writes_the_documented_npz_layout(tmp_path):
    out = tmp_path / "arm.npz"
    r = cli("bake", ARM, "-o", out, "--fps", 10)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    assert r.stderr == f"wrote {out}: {os.path.getsize(out) / 1000:.1f} KB, 11 frames, 1 primitive(s)\n"
    r = cli("bake", ARM, "-o", out, "--fps", 10, "-q")
    assert r.returncode == 0 and r.stdout == "" and r.stderr == ""
    with np.load(out, allow_pickle=False) as d:
        assert sorted(d.files) == ["manifest", "node3_mesh0_prim0/indices", "node3_mesh0_prim0/normals",
                                   "node3_mesh0_prim0/positions", "times"]
        assert d["times"].dtype == np.float64 and list(d["times"]) == [k / 10 for k in range(11)]
        p = d["node3_mesh0_prim0/positions"]
        assert p.dtype == np.float32 and p.shape == (11, 93, 3)
        assert d["node3_mesh0_prim0/normals"].shape == (11, 93, 3)
        assert d["node3_mesh0_prim0/indices"].dtype == np.uint32 and d["node3_mesh0_prim0/indices"].shape[1] == 3
        man = json.loads(d["manifest"].item())
    assert man["input"] == "arm2d.gltf" and man["animation"]["name"] == "bend" and man["space"] == "world"
    assert man["primitives"]["node3_mesh0_prim0"]["vertex_count"] == 93


def test_npz_is_a_valid_zip_for_other_readers(tmp_path):
    import zipfile

    out = tmp_path / "arm.npz"
    assert cli("bake", ARM, "-o", out, "--times", "0,0.5").returncode == 0
    with zipfile.ZipFile(out) as z:
        assert z.testzip() is None  # every CRC checks out
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in z.infolist())
    c = tmp_path / "c.npz"
    assert cli("bake", ARM, "-o", c, "--times", "0,0.5", "--compress").returncode == 0
    with np.load(out) as a, np.load(c) as b:
        assert a.files == b.files
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])


def test_a_write_failing_at_the_end_keeps_the_old_output(tmp_path, monkeypatch):
    from gltfbake.io import zipstore

    out = tmp_path / "x.npz"
    out.write_bytes(b"old")

    def boom(self):
        raise RuntimeError("disk on fire")  # after every member was written, before the directory

    monkeypatch.setattr(zipstore.StoredZipWriter, "close", boom)
    r = cli("bake", ARM, "-o", out, "--times", "0")
    assert r.returncode == 70 and r.stderr.startswith("error: internal error (RuntimeError: disk on fire)"), r.stderr
    assert out.read_bytes() == b"old" and os.listdir(tmp_path) == ["x.npz"]


@pytest.mark.parametrize("normals", [True, False])
def test_streamed_npz_is_byte_identical_to_the_in_memory_one(tmp_path, monkeypatch, normals):
    """A Bake is written chunk by chunk (two buffer sets, one written while the other is
    filled); the file must be the one the whole-array writer makes, and a valid ZIP."""
    import zipfile

    from gltfbake.samples import scalable_rig
    from gltfbake.formats import npz

    scalable_rig(vertices=3000, joints=12, influences=4, duration=1.0, keys=6).save(tmp_path / "rig.glb")
    asset = gltfbake.load(tmp_path / "rig.glb")
    times = np.linspace(0, 1, 31)
    npz.write_npz(Bake(asset, times=times, normals=normals).result(), tmp_path / "mem.npz", normals=normals)
    monkeypatch.setattr("gltfbake.engine.frames.CHUNK_BYTES", 3025 * 24 * 4)  # chunks of one group (24 frames), the last short
    npz.write_npz(Bake(asset, times=times, normals=normals), tmp_path / "str.npz", normals=normals)
    assert (tmp_path / "mem.npz").read_bytes() == (tmp_path / "str.npz").read_bytes()
    assert zipfile.ZipFile(tmp_path / "str.npz").testzip() is None  # every CRC checks out
    with np.load(tmp_path / "str.npz") as z:
        assert ("node12_mesh0_prim0/normals" in z.files) == normals
        assert z["node12_mesh0_prim0/positions"].shape == (31, asset.geometry(0, 0).vertex_count, 3)


def test_streamed_npz_of_several_clips_matches_the_in_memory_one(tmp_path):
    from gltfbake.formats import npz

    clips = lambda: [(label, Bake(gltfbake.load(ARM), animation=label, times=TIMES)) for label in ("bend", "wave")]
    npz.write_npz([(label, b.result()) for label, b in clips()], tmp_path / "mem.npz")
    npz.write_npz(clips(), tmp_path / "str.npz")
    assert (tmp_path / "mem.npz").read_bytes() == (tmp_path / "str.npz").read_bytes()
    with np.load(tmp_path / "str.npz") as z:
        assert {"bend/times", "wave/times", "bend/node3_mesh0_prim0/positions"} <= set(z.files)
        assert json.loads(z["manifest"].item())["clips"] == ["bend", "wave"]


def test_a_failure_midway_through_a_streamed_npz_leaves_nothing(tmp_path, monkeypatch):
    job = Bake(gltfbake.load(ARM), animation="bend", times=np.linspace(0, 1, 40))
    real = job.frames
    calls = []

    def frames(s, e, **kw):
        calls.append(s)
        if len(calls) == 2:
            raise RuntimeError("disk on fire")
        return real(s, e, **kw)

    monkeypatch.setattr(job, "frames", frames)
    monkeypatch.setattr("gltfbake.engine.frames.CHUNK_BYTES", 1)  # one frame per chunk
    with pytest.raises(RuntimeError):
        write(job, tmp_path / "out.npz")
    assert os.listdir(tmp_path) == []

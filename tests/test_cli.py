"""The command line as a pipeline sees it: files, exit codes, stdout and stderr."""
import json
import os

import numpy as np

from shared import ARM, REPO  # noqa: F401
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


def test_times_keep_the_order_given(tmp_path):
    a = tmp_path / "a.npz"
    assert cli("bake", ARM, "-o", a, "--times", "0.25,0,1").returncode == 0
    with np.load(a) as d:
        assert list(d["times"]) == [0.25, 0.0, 1.0]


def test_animation_by_name_index_and_none(tmp_path):
    for sel in ("wave", "1"):
        r = cli("bake", ARM, "-o", tmp_path / f"{sel}.npz", "-a", sel, "--times", "0.3")
        assert r.returncode == 0, r.stderr
    r = cli("bake", ARM, "-o", tmp_path / "rest.npz", "-a", "none")
    with np.load(tmp_path / "rest.npz") as d:
        assert list(d["times"]) == [0.0]
        np.testing.assert_allclose(d["node3_mesh0_prim0/positions"][0, 61], [3, 0, 0], atol=1e-6)


def test_unknown_clip_lists_the_available_ones_and_writes_nothing(tmp_path):
    out = tmp_path / "x.npz"
    r = cli("bake", ARM, "-o", out, "-a", "jump")
    assert r.returncode == 2  # an option that does not fit the asset
    assert r.stderr.strip() == f"error: {ARM}: no animation named 'jump'; available: 0 ('bend'), 1 ('wave')"
    assert not out.exists() and os.listdir(tmp_path) == []


def test_usage_errors_exit_2(tmp_path):
    assert cli("bake", ARM, "-o", tmp_path / "x.npz", "--times", "-1").returncode == 2
    assert cli("bake", ARM, "-o", tmp_path / "x.npz", "--fps", "0").returncode == 2
    r = cli("bake", ARM, "-o", tmp_path / "x.unknown")
    assert r.returncode == 2 and "output format" in r.stderr


def test_unwritable_output_exits_3_without_traceback(tmp_path):
    r = cli("bake", ARM, "-o", tmp_path / "missing-dir" / "x.npz")
    assert r.returncode == 3 and r.stderr.startswith("error: cannot write") and "Traceback" not in r.stderr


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


def test_info_text_and_json():
    r = cli("info", ARM)
    assert r.returncode == 0 and "skin 0 'arm': 3 joints" in r.stdout and "STEP" in r.stdout
    r = cli("info", ARM, "--json")
    s = json.loads(r.stdout)
    assert [a["name"] for a in s["animations"]] == ["bend", "wave"]
    ch = s["animations"][0]["channels"][0]
    assert ch == {"node": 1, "node_name": "elbow", "path": "rotation", "interpolation": "LINEAR", "keys": 3,
                  "first": 0.0, "last": 1.0, "pointer": None}


def test_missing_input_is_a_clean_error(tmp_path):
    r = cli("bake", tmp_path / "nope.glb", "-o", tmp_path / "x.npz")
    assert r.returncode == 1 and r.stderr.startswith(f"error: {tmp_path / 'nope.glb'}: cannot read input")

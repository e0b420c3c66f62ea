"""The command line as a pipeline sees it: files, exit codes, stdout and stderr."""
import json
import os

import numpy as np

from shared import ARM, REPO  # noqa: F401
from shared import invoke as cli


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


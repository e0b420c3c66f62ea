"""Golden bakes of the bundled samples, through the pytest plugin gltfbake installs
(``pytest --gltfbake-update-golden`` rewrites them after an intended change)."""
import os
import subprocess
import sys

import numpy as np
import pytest

import gltfbake

from gltfbake.testing import GoldenMismatch, assert_bake_matches

HERE = os.path.dirname(os.path.abspath(__file__))
SAMPLES = os.path.join(os.path.dirname(HERE), "samples")
GOLDEN = os.path.join(HERE, "golden")


@pytest.mark.parametrize("sample,clip", [("arm2d.glb", "bend"), ("arm2d.glb", "wave"), ("twist_bar.glb", "twist")])
def test_samples_match_their_golden_bakes(gltfbake_golden, sample, clip):
    gltfbake_golden(os.path.join(SAMPLES, sample), os.path.join(GOLDEN, f"{sample[:-4]}_{clip}.npz"),
                    animation=clip, fps=10, rtol=1e-6)


def test_mismatch_names_the_worst_primitive_frame_and_vertex(tmp_path):
    golden = tmp_path / "g.npz"
    src = os.path.join(SAMPLES, "arm2d.glb")
    assert_bake_matches(src, golden, animation="bend", times=[0, 0.5, 1], update=True)
    with np.load(golden) as d:
        members = {k: d[k] for k in d.files}
    members["node3_mesh0_prim0/positions"][2, 61] += [0.0, 0.01, 0.0]  # nudge the tip at t = 1
    np.savez(golden, **members)
    with pytest.raises(GoldenMismatch) as err:
        assert_bake_matches(src, golden, animation="bend", times=[0, 0.5, 1], update=False)
    msg = str(err.value)
    assert "worst node3_mesh0_prim0, frame 2 (t = 1 s), vertex 61" in msg and "--gltfbake-update-golden" in msg


def test_missing_golden_says_how_to_make_it(tmp_path):
    with pytest.raises(GoldenMismatch, match="--gltfbake-update-golden"):
        assert_bake_matches(os.path.join(SAMPLES, "arm2d.glb"), tmp_path / "none.npz", update=False)


def test_update_option_rewrites_golden_files(tmp_path):
    """The plugin's option, end to end, in a separate pytest run."""
    # child processes: the option is the plugin's process-wide state, which must not reach this session
    test = tmp_path / "test_g.py"
    golden = tmp_path / "golden.npz"
    test.write_text(
        "def test_it(gltfbake_golden):\n"
        f"    gltfbake_golden({os.path.join(SAMPLES, 'arm2d.glb')!r}, {str(golden)!r}, times=[0, 1])\n")
    env = {k: v for k, v in os.environ.items() if k != "GLTFBAKE_UPDATE_GOLDEN"}
    run = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(test)]
    assert subprocess.run(run, cwd=tmp_path, capture_output=True, env=env).returncode == 1  # no golden yet
    assert subprocess.run(run + ["--gltfbake-update-golden"], cwd=tmp_path, capture_output=True, env=env).returncode == 0
    assert golden.exists()
    r = subprocess.run(run, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout


def test_a_tolerance_that_is_not_a_positive_number_is_refused(tmp_path):
    """Like compare's --tolerance: rtol -1 passed every bake ("NOT within -1 of the diagonal")."""
    from gltfbake import ParameterError

    for rtol in (-1, 0, float("nan"), float("inf"), "1e-6", True):
        with pytest.raises(ParameterError, match="rtol must be a positive, finite fraction"):
            assert_bake_matches(os.path.join(SAMPLES, "arm2d.glb"), tmp_path / "g.npz", rtol=rtol, update=True)
    assert not (tmp_path / "g.npz").exists()


def test_tests_sharing_a_golden_keep_their_own_pictures_and_the_first_write_holds(tmp_path):
    """In a child pytest: tests that share one golden file and differ from it each name their own
    picture (they overwrote one another's, named after the golden); under
    --gltfbake-update-golden the first writes it and the later ones are compared with it: an
    option that cannot change the bake (threads) passes, a bake that differs (DQS) fails instead
    of silently replacing the first one's golden."""
    test = tmp_path / "test_two.py"
    src = os.path.join(SAMPLES, "arm2d.glb")
    test.write_text(
        "import pytest\n"
        "@pytest.mark.parametrize('extra', [{}, {'threads': 1}, {'skinning': 'dqs'}], ids=['lbs', 'one', 'dqs'])\n"
        "def test_it(gltfbake_golden, extra):\n"
        f"    gltfbake_golden({src!r}, 'shared.npz', animation='bend', times=[0, 1], **extra)\n")
    env = {k: v for k, v in os.environ.items() if k != "GLTFBAKE_UPDATE_GOLDEN"}
    env["GLTFBAKE_DIFF_DIR"] = str(tmp_path / "diffs")
    run = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist", str(test)]
    r = subprocess.run(run + ["--gltfbake-update-golden"], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 1 and "1 failed, 2 passed" in r.stdout and "test_it[dqs]" in r.stdout, r.stdout
    assert "differs from golden file shared.npz" in r.stdout, r.stdout
    lbs = gltfbake.bake(src, animation="bend", times=[0, 1]).result()
    with np.load(tmp_path / "shared.npz") as d:  # the first test's bake, kept
        first = d["node3_mesh0_prim0/positions"].copy()
    np.testing.assert_array_equal(first, lbs["node3_mesh0_prim0"].positions)
    np.savez(tmp_path / "shared.npz", **{"times": [0.0, 1.0], "node3_mesh0_prim0/positions": first + 0.5})
    r = subprocess.run(run, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 1 and "3 failed" in r.stdout, r.stdout
    pictures = sorted(os.listdir(tmp_path / "diffs"))
    assert pictures == [f"gltfbake-diff-test_two.py_test_it_{k}_.png" for k in ("dqs", "lbs", "one")], pictures

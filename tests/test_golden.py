"""Golden bakes of the bundled samples, through the pytest plugin gltfbake installs
(``pytest --gltfbake-update-golden`` rewrites them after an intended change)."""
import os
import subprocess
import sys

import numpy as np
import pytest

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

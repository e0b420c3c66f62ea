"""Frame selection, all clips at once, progress, verbose output, batch, compare and Make."""
import json

import numpy as np
import pytest

import gltfbake
from gltfbake.evaluate.times import TimeSpec

from shared import ARM, ARM_GLB, REPO  # noqa: F401
from shared import invoke as cli


@pytest.fixture(scope="module")
def arm():
    return gltfbake.load(ARM)


def test_start_end_are_clamped_and_end_exactly(arm):
    clip = arm.clip("bend")  # 0 .. 1 s
    t, rule, _ = TimeSpec(fps=10, start=0.25, end=5.0).resolve(clip)
    np.testing.assert_allclose(t, [0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95, 1.0])
    assert t[-1] == 1.0
    t, _, _ = TimeSpec(fps=10, start=-3, end=0.2).resolve(clip)
    np.testing.assert_allclose(t, [0.0, 0.1, 0.2])


def test_frames_keys_and_cycle(arm):
    clip = arm.clip("bend")
    t, _, _ = TimeSpec(frames=5).resolve(clip)
    np.testing.assert_allclose(t, [0, 0.25, 0.5, 0.75, 1.0])
    t, _, _ = TimeSpec(keys=True).resolve(clip)  # elbow 0, 0.4, 1; shoulder 0, 1; wrist 0, 0.5
    np.testing.assert_allclose(t, [0.0, 0.4, 0.5, 1.0], atol=1e-7)
    # bend does not loop: --cycle keeps its last sample; wave returns to its first pose
    assert len(TimeSpec(fps=10, cycle=True).resolve(clip)[0]) == 11
    t, rule, _ = TimeSpec(fps=10, cycle=True).resolve(arm.clip("wave"))
    assert len(t) == 20 and t[-1] == pytest.approx(1.9) and "--cycle" in rule


def test_compare_exit_codes_and_json(tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    cli("bake", ARM, "-o", a, "--fps", 10)
    cli("bake", ARM, "-o", tmp_path / "a.glb", "--fps", 10)
    r = cli("compare", a, tmp_path / "a.glb", "--json")
    rep = json.loads(r.stdout)
    assert r.exit_code == 0 and rep["ok"] and rep["max_rel"] < 1e-6
    with np.load(a) as d:
        m = {k: d[k] for k in d.files}
    m["node3_mesh0_prim0/positions"][4, 7] += [0.04, 0.0, 0.0]
    np.savez(b, **m)
    r = cli("compare", a, b)
    assert r.exit_code == 4
    assert "FAIL node3_mesh0_prim0: max 0.01" in r.stdout and "worst at frame 4 (t = 0.4 s), vertex 7" in r.stdout
    assert cli("compare", a, b, "--tolerance", "0.02").exit_code == 0


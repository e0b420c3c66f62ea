"""Frame selection, all clips at once, progress, verbose output, batch, compare and Make."""
import json
import os
import shutil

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


def test_batch_reports_a_broken_file_and_bakes_the_rest(tmp_path):
    shutil.copy(ARM_GLB, tmp_path / "good1.glb")
    shutil.copy(os.path.join(REPO, "samples", "twist_bar.glb"), tmp_path / "good2.glb")
    shutil.copy(os.path.join(REPO, "tests", "malformed", "skin_ibm_too_few.gltf"), tmp_path / "bad.gltf")
    inputs = [tmp_path / "bad.gltf", tmp_path / "good1.glb", tmp_path / "good2.glb"]
    r = cli("batch", *inputs, "-o", tmp_path / "out" / "{stem}.npz", "--jobs", "2", "--fps", "5")
    assert r.returncode == 1
    assert f"error: {inputs[0]}: /skins/0/inverseBindMatrices: accessor 5 has 2 matrices, skin has 3 joints" in r.stderr
    assert "2 of 3 baked, 1 failed" in r.stderr
    assert sorted(os.listdir(tmp_path / "out")) == ["good1.npz", "good2.npz"]
    single = gltfbake.bake(gltfbake.load(ARM_GLB), fps=5).result()
    with np.load(tmp_path / "out" / "good1.npz") as d:
        np.testing.assert_array_equal(d["node3_mesh0_prim0/positions"], single["node3_mesh0_prim0"].positions)


def test_a_failing_batch_job_never_removes_a_folder_another_job_writes_into(tmp_path):
    """The batch makes the output folders once: a job's rollback leaves them to the jobs beside it,
    and the folders that end up empty (every job writing there failed) go when the batch ends."""
    from gltfbake.cli.batch import _job
    from gltfbake.cli.options import bake_kwargs
    from gltfbake.io.atomic import shared_parents

    bad = os.path.join(REPO, "tests", "malformed", "skin_ibm_too_few.gltf")
    kwargs = bake_kwargs({**_cli_defaults(), "fps": 5.0})
    job = dict(strict=False, depfile=None, verbose=False, quiet=True, progress=False)
    out = tmp_path / "out" / "deep"
    with shared_parents([str(out / "bad.npz"), str(out / "good.npz")]):
        assert out.is_dir()
        _, _, error, _, _, _ = _job((bad, str(out / "bad.npz"), kwargs, job))
        assert error and out.is_dir()  # the failed job's rollback kept the batch's folder
        _, _, error, size, _, _ = _job((ARM_GLB, str(out / "good.npz"), kwargs, job))
        assert error is None and size > 0
    assert os.listdir(out) == ["good.npz"]
    with shared_parents([str(tmp_path / "none" / "x.npz")]):
        _job((bad, str(tmp_path / "none" / "x.npz"), kwargs, job))
    assert not (tmp_path / "none").exists()  # nothing was written there: the batch leaves no empty folder


def _cli_defaults() -> dict:
    """The parsed options of ``gltfbake batch`` with nothing given."""
    from gltfbake.cli import main

    ctx = main.commands["batch"].make_context("batch", ["x.glb", "-o", "{stem}.npz"])
    return dict(ctx.params)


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


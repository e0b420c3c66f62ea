"""Frame selection, all clips at once, progress, verbose output, batch, compare and Make."""
import json
import os
import pty
import shutil
import subprocess
import sys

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


def test_start_after_end_is_a_usage_error(tmp_path):
    r = cli("bake", ARM, "-o", tmp_path / "x.npz", "--start", "0.8", "--end", "0.2")
    assert r.exit_code == 2 and "is after --end" in r.stderr


def test_all_animations_npz_glb_and_folders(tmp_path):
    r = cli("bake", ARM, "-o", tmp_path / "all.npz", "--all-animations", "--fps", 10)
    assert r.exit_code == 0, r.stderr
    with np.load(tmp_path / "all.npz") as d:
        assert len(d["bend/times"]) == 11 and len(d["wave/times"]) == 21
        assert d["wave/node3_mesh0_prim0/positions"].shape == (21, 93, 3)
        man = json.loads(d["manifest"].item())
        assert man["clips"] == ["bend", "wave"] and man["manifests"]["wave"]["animation"]["name"] == "wave"
    r = cli("bake", ARM, "-o", tmp_path / "all.glb", "--all-animations", "--fps", 10)
    assert r.exit_code == 0, r.stderr
    replay = gltfbake.load(tmp_path / "all.glb")
    assert replay.animation_names == ["bend", "wave"]
    with np.load(tmp_path / "all.npz") as d:
        for clip in ("bend", "wave"):
            res = gltfbake.bake(replay, animation=clip, times=d[f"{clip}/times"]).result()
            np.testing.assert_allclose(res["node0_mesh0_prim0"].positions, d[f"{clip}/node3_mesh0_prim0/positions"],
                                       atol=1e-5)
    r = cli("bake", ARM, "-o", tmp_path / "objs", "--format", "obj", "--all-animations", "--fps", 5)
    assert r.exit_code == 0, r.stderr
    assert sorted(os.listdir(tmp_path / "objs")) == [".gltfbake", "bend", "wave"]  # the folder-output marker
    assert len(os.listdir(tmp_path / "objs" / "wave")) == 11


def test_verbose_says_what_was_baked(tmp_path):
    r = cli("bake", ARM, "-o", tmp_path / "a.npz", "-v", "--fps", 10)
    assert "node3_mesh0_prim0: 93 vertices, 120 triangles, skinned, 3 influences, normals from NORMAL" in r.stderr
    assert "animation 0 ('bend'), 11 frames" in r.stderr and r.stdout == ""


def test_progress_bar_on_a_terminal_and_not_otherwise(tmp_path):
    """A pseudo-terminal as stderr shows the bar (with the one-second delay taken away); a
    pipe, or --quiet, shows none."""
    # real processes: a pseudo-terminal as the stderr of one is what is judged
    code = ("import sys, gltfbake.cli.progress as p\n"
            "p.Progress.__init__.__defaults__ = (None, 0.0, None, 'baking')\n"
            "from gltfbake.cli import main\n"
            "main(sys.argv[1:], prog_name='gltfbake')\n")
    args = [sys.executable, "-c", code, "bake", ARM, "-o", str(tmp_path / "p.npz"), "--fps", "200"]
    master, slave = pty.openpty()
    env = {k: v for k, v in os.environ.items() if k != "GLTFBAKE_PROGRESS"}
    proc = subprocess.run(args, stdout=subprocess.PIPE, stderr=slave, env=env, timeout=120)
    os.close(slave)
    out = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:
            break
        if not chunk:
            break
        out += chunk
    os.close(master)
    assert proc.returncode == 0
    assert b"baking [" in out and b"201/201 frames" in out
    piped = subprocess.run(args, capture_output=True, env=env, timeout=120)
    assert b"baking [" not in piped.stderr
    quiet = subprocess.run(args + ["-q"], capture_output=True, env={**env, "GLTFBAKE_PROGRESS": "1"}, timeout=120)
    assert quiet.stderr == b""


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


@pytest.mark.skipif(shutil.which("make") is None, reason="GNU make is not installed")
def test_makefile_pattern_rule_with_depfile_is_up_to_date_on_the_second_run(tmp_path):
    from gltfbake.samples import arm2d

    arm2d(segments=4).save(tmp_path / "arm.gltf")  # a .gltf with its .bin beside it
    gltfbake_cmd = f"{sys.executable} -m gltfbake"
    (tmp_path / "Makefile").write_text(
        f"GLTFBAKE = {gltfbake_cmd}\n"
        "%.npz: %.gltf\n"
        "\t$(GLTFBAKE) bake $< -o $@ --depfile $@.d -q\n"
        "all: arm.npz\n"
        "-include $(wildcard *.d)\n")
    first = subprocess.run(["make", "-s", "all"], cwd=tmp_path, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    assert (tmp_path / "arm.npz").exists()
    assert (tmp_path / "arm.npz.d").read_text() == "arm.npz: arm.gltf arm.bin\n"
    second = subprocess.run(["make", "all", "-q"], cwd=tmp_path)  # -q: 0 = nothing to do
    assert second.returncode == 0
    os.utime(tmp_path / "arm.bin")  # touching the buffer (a dependency only the depfile names) rebakes
    os.utime(tmp_path / "arm.bin", (os.path.getmtime(tmp_path / "arm.npz") + 10,) * 2)
    assert subprocess.run(["make", "all", "-q"], cwd=tmp_path).returncode == 1

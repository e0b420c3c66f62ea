"""``gltfbake batch``: a broken input is reported and the rest are baked (exit 1), a job's rollback
never removes a folder the other jobs write into, and batch takes what bake takes: each job's
depfile named by its pattern, each job's report and progress as bake prints them, and what bake
refuses refused before anything is baked."""
import functools
import os
import shutil

import numpy as np
import pytest

import gltfbake
from shared import ARM, ARM_GLB, REPO, TWIST, invoke, one_line, read_gltf, run
from shared import invoke as cli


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


def test_batch_reports_a_job_whose_clip_does_not_exist_as_failed(tmp_path):
    """Such a job fails like any other (the others go on) and the batch exits 1."""
    r = invoke("batch", ARM, TWIST, "-o", str(tmp_path / "out" / "{stem}.npz"), "-a", "bend")
    assert r.exit_code == 1, r.stderr
    assert f"error: {TWIST}: no animation named 'bend'; available: 0 ('twist')" in r.stderr.splitlines()
    assert "1 of 2 baked, 1 failed" in r.stderr
    assert os.listdir(tmp_path / "out") == ["arm2d.npz"]


# -- batch takes what bake takes ------------------------------------------------------------------

def test_batch_writes_a_depfile_per_job_named_by_its_pattern(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shutil.copy(ARM, "arm2d.gltf")
    shutil.copy(TWIST, "twist_bar.glb")
    r = invoke("batch", "arm2d.gltf", "twist_bar.glb", "-o", "out/{stem}.npz", "--depfile", "deps/{stem}.d", "-q")
    assert r.exit_code == 0, r.stderr
    assert sorted(os.listdir("deps")) == ["arm2d.d", "twist_bar.d"]
    assert open("deps/arm2d.d").read() == "out/arm2d.npz: arm2d.gltf\n"
    assert open("deps/twist_bar.d").read() == "out/twist_bar.npz: twist_bar.glb\n"
    # two jobs writing one depfile are refused before anything is baked, naming --depfile
    shutil.rmtree("out")
    shutil.rmtree("deps")
    r = invoke("batch", "arm2d.gltf", "twist_bar.glb", "-o", "out/{stem}.npz", "--depfile", "deps/all.d")
    assert r.exit_code == 2, r.stderr
    assert one_line(r).startswith("error: Invalid value for '--depfile': arm2d.gltf and twist_bar.glb would both "
                                  "write deps/all.d")
    assert sorted(os.listdir(".")) == ["arm2d.gltf", "twist_bar.glb"]
    r = invoke("batch", "arm2d.gltf", "-o", "out/{stem}.npz", "--depfile", "{name}")  # the input itself
    assert r.exit_code == 2 and "would overwrite the input arm2d.gltf" in one_line(r)


def test_batch_reports_each_job_as_bake_does(tmp_path):
    """-v's lines and the compact replay's line follow each job's own `wrote` line."""
    r = invoke("batch", ARM, TWIST, "-o", str(tmp_path / "{stem}.glb"), "--tolerance", "1e-3", "-v")
    assert r.exit_code == 0, r.stderr
    lines = r.stderr.splitlines()
    for k, stem in enumerate(("arm2d", "twist_bar"), 1):
        out = tmp_path / f"{stem}.glb"
        at = lines.index(f"[{k}/2] wrote {out}: {os.path.getsize(out) / 1000:.1f} KB")
        compact = read_gltf(out)[0]["asset"]["extras"]["gltfbake"]["compact"]
        prims = [ln for ln in lines[at + 1:at + 4] if ln.startswith("  node")]
        assert len(prims) == 1 and " vertices, " in prims[0], lines
        (line,) = [ln for ln in lines[at + 1:at + 4] if ln.startswith("compact replay: ")]
        assert line.startswith(f"compact replay: kept {compact['frames_kept']} of {compact['frames_baked']} frames")
        assert f"largest error {compact['max_position_error']:.3g} of the diagonal (tolerance 0.001)" in line
    assert lines[-1] == "2 of 2 baked"
    r = invoke("batch", ARM, TWIST, "-o", str(tmp_path / "q" / "{stem}.glb"), "--tolerance", "1e-3", "-q")
    assert r.exit_code == 0 and r.stderr == ""


def test_batch_shows_each_jobs_progress_with_one_job_at_a_time(tmp_path, monkeypatch):
    from gltfbake.cli import progress

    monkeypatch.setattr(progress, "Progress", functools.partial(progress.Progress, delay=0.0))  # no 1 s wait
    r = invoke("batch", ARM, TWIST, "-o", str(tmp_path / "{stem}.npz"), "--progress")
    assert r.exit_code == 0, r.stderr
    assert f"\rbaking {ARM} [{'#' * 30}] 31/31 frames\n" in r.stderr
    assert f"\rbaking {TWIST} [{'#' * 30}] 31/31 frames\n" in r.stderr
    r = invoke("batch", ARM, TWIST, "-o", str(tmp_path / "j" / "{stem}.npz"), "--progress", "--jobs", "2")
    assert r.exit_code == 2 and one_line(r).startswith("error: --progress shows one job's frames at a time")
    assert not (tmp_path / "j").exists()


def test_batch_refuses_what_bake_refuses(tmp_path):
    r = invoke("batch", ARM, TWIST, "-o", str(tmp_path / "{stem}.npz"), "--tolerance", "1e-3")
    assert r.exit_code == 2 and one_line(r) == "error: --tolerance does nothing for npz output (it is for glb, gltf)"
    assert os.listdir(tmp_path) == []


def test_a_job_that_cannot_write_names_its_input_and_a_folder_that_cannot_be_made_is_named_as_given(tmp_path):
    """A job's write failure said "error: cannot write out/arm2d.npz: ..." without the input,
    where every other job error is "error: FILE: ..."; a folder the outputs need that cannot be
    made (a file in its way) stops the batch before any bake, exit 3, named as the pattern gave
    it (it was made absolute)."""
    import shutil

    shutil.copy(ARM_GLB, tmp_path / "arm2d.glb")
    (tmp_path / "out" / "arm2d.npz").mkdir(parents=True)  # a folder where the job's file goes
    r = run("batch", "arm2d.glb", "-o", "out/{stem}.npz", cwd=tmp_path)
    assert r.returncode == 1 and "error: arm2d.glb: cannot write out/arm2d.npz: it is a folder" in r.stderr, r.stderr
    (tmp_path / "block").write_text("a file where a folder must go")
    for pattern in ("block/sub/{stem}.npz", "block/{stem}.npz"):  # (the second was a job's failure, exit 1)
        r = run("batch", "arm2d.glb", "-o", pattern, cwd=tmp_path)
        assert r.returncode == 3 and r.stderr.strip().splitlines() == ["error: cannot write block: Not a directory"], \
            (pattern, r.stderr)


def test_a_pattern_takes_the_three_fields_and_format_specs_only(tmp_path):
    """{stem.upper} named a method's address (another name every run: Make never up to date),
    {stem!r} quoted it, {stem[0]} indexed it: all refused now, exit 2, nothing written."""
    for pattern in ("{stem.upper}.npz", "{stem!r}.npz", "{stem[0]}.npz", "{0}.npz", "{}.npz", "{stem.__class__}.npz"):
        r = cli("batch", ARM, "-o", str(tmp_path / pattern))
        assert r.returncode == 2 and "is not a field: use {stem}, {name} or {dir}" in r.stderr, (pattern, r.stderr)
    assert os.listdir(tmp_path) == []
    r = cli("batch", ARM, "-o", str(tmp_path / "{stem:_>8}.npz"))
    assert r.returncode == 0 and os.listdir(tmp_path) == ["___arm2d.npz"], os.listdir(tmp_path)


def test_a_batch_line_names_the_files_a_job_wrote(tmp_path):
    """--all-animations to USD writes a file per clip: the job's line said 'wrote bb/arm2d.usda',
    a file that does not exist; it now names them as bake's line does."""
    pytest.importorskip("pxr")
    r = cli("batch", ARM, "-o", str(tmp_path / "{stem}.usda"), "--all-animations", "--end", "0.2")
    assert r.returncode == 0, r.stderr
    line = r.stderr.splitlines()[0]
    assert line.startswith(f"[1/1] wrote 2 files (arm2d_bend.usda, arm2d_wave.usda in {tmp_path}): "), line
    assert sorted(os.listdir(tmp_path)) == ["arm2d_bend.usda", "arm2d_wave.usda"]

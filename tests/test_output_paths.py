"""Where a bake writes: outputs and depfiles that are not regular files, a depfile naming an
output or companion, the library and the pytest plugin over the input, folder formats named like
another format, one input given twice to batch, and how companions' paths are printed.  Each
case is judged by what is on disk afterwards (kind, bytes) and the exit status."""
import hashlib
import os
import shutil
import stat

import pytest

import gltfbake
from gltfbake.testing import assert_bake_matches
from shared import ARM_GLB, invoke as cli


def one_error_line(r, code, *words):
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def digest(path) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def listing(folder) -> dict:
    """{relative path: (kind, sha256 of a file's bytes)} of everything below ``folder``."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for n in dirs + files:
            p = os.path.join(root, n)
            mode = os.lstat(p).st_mode
            kind = stat.S_IFMT(mode)
            out[os.path.relpath(p, folder)] = (kind, digest(p) if stat.S_ISREG(mode) else None)
    return out


def special_files(tmp_path):
    """A character device (the null device's numbers) and a FIFO in ``tmp_path``; skipped where
    mknod is not permitted (not root)."""
    try:
        os.mknod(tmp_path / "mynull", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except (PermissionError, AttributeError, OSError) as exc:
        pytest.skip(f"mknod not permitted here ({exc})")
    os.mkfifo(tmp_path / "myfifo")
    return tmp_path / "mynull", tmp_path / "myfifo"


# -- 1. an existing output or depfile that is a device or a FIFO ---------------------------------

def test_device_and_fifo_outputs_and_depfiles_are_refused_untouched(tmp_path):
    null, fifo = special_files(tmp_path)
    shutil.copy(ARM_GLB, tmp_path / "arm.glb")
    cases = [("-o", null, "--format", "npz"), ("-o", fifo, "--format", "npz"),
             ("-o", null, "--format", "obj"), ("-o", fifo, "--format", "pc2"),
             ("-o", "a.npz", "--depfile", null), ("-o", "b.npz", "--depfile", fifo)]
    for args in cases:
        r = cli("bake", "arm.glb", *args, "--end", "0.1", cwd=tmp_path)
        one_error_line(r, 2, "not a regular file")
        assert stat.S_ISCHR(os.lstat(null).st_mode) and os.major(os.lstat(null).st_rdev) == 1
        assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
        assert sorted(os.listdir(tmp_path)) == ["arm.glb", "myfifo", "mynull"], args
    # a symlink to a device is the device
    os.symlink(null, tmp_path / "link")
    one_error_line(cli("bake", "arm.glb", "-o", "link", "--format", "npz", cwd=tmp_path), 2, "not a regular file")
    assert os.path.islink(tmp_path / "link")
    # batch refuses it before any job runs
    r = cli("batch", "arm.glb", "-o", "mynull", "--format", "npz", cwd=tmp_path)
    one_error_line(r, 2, "not a regular file")
    assert stat.S_ISCHR(os.lstat(null).st_mode)
    # the library too
    with pytest.raises(gltfbake.UsageError, match="not a regular file"):
        gltfbake.write(gltfbake.bake(tmp_path / "arm.glb", frames=2), null, format="npz")
    assert stat.S_ISCHR(os.lstat(null).st_mode)


# -- 2. a depfile naming an output or a companion -----------------------------------------------

@pytest.mark.parametrize("output,depfile,fmt", [
    ("c.npz", "c.npz", None), ("y.gltf", "y.gltf", None), ("c.gltf", "c.bin", None),
    ("f", "f/frame_0001.obj", "obj"), ("g", "g", "pc2")])
def test_a_depfile_that_is_an_output_or_companion_is_refused(tmp_path, output, depfile, fmt):
    shutil.copy(ARM_GLB, tmp_path / "arm.glb")
    before = listing(tmp_path)
    r = cli("bake", "arm.glb", "-o", output, "--depfile", depfile, "--end", "0.1",
            *(("--format", fmt) if fmt else ()), cwd=tmp_path)
    one_error_line(r, 2, depfile)
    assert listing(tmp_path) == before


def test_a_depfile_that_is_a_copied_usd_texture_is_refused(tmp_path):
    pytest.importorskip("pxr")
    from test_hostile import textured_arm

    src = textured_arm(tmp_path)
    before = listing(tmp_path)
    r = cli("bake", src, "-o", "c.usda", "--depfile", "c_texture0.png", cwd=tmp_path)
    one_error_line(r, 2, "c_texture0.png")
    assert listing(tmp_path) == before


def test_a_depfile_that_is_the_input_is_refused(tmp_path):
    shutil.copy(ARM_GLB, tmp_path / "arm.glb")
    before = listing(tmp_path)
    one_error_line(cli("bake", "arm.glb", "-o", "x.npz", "--depfile", "arm.glb", cwd=tmp_path), 2, "arm.glb")
    assert listing(tmp_path) == before


def test_batch_refuses_a_depfile_pattern_naming_the_output(tmp_path):
    shutil.copy(ARM_GLB, tmp_path / "arm.glb")
    before = listing(tmp_path)
    r = cli("batch", "arm.glb", "-o", "b5/{stem}.npz", "--depfile", "b5/{stem}.npz", cwd=tmp_path)
    one_error_line(r, 2, "b5/arm.npz")
    r = cli("batch", "arm.glb", "-o", "b5/{stem}.gltf", "--depfile", "b5/{stem}.bin", cwd=tmp_path)
    one_error_line(r, 2, "b5/arm.bin")
    assert listing(tmp_path) == before


# -- 3. the library and the pytest plugin over the input ----------------------------------------

def test_library_write_refuses_the_input_and_its_files(tmp_path):
    from test_hostile import textured_arm

    shutil.copy(ARM_GLB, tmp_path / "arm.glb")
    src = textured_arm(tmp_path, name="t.gltf")
    os.symlink(tmp_path / "arm.glb", tmp_path / "link.npz")
    before = listing(tmp_path)
    job = gltfbake.bake(str(tmp_path / "arm.glb"), animation="bend", frames=3)
    for target, fmt in [(tmp_path / "arm.glb", None), (tmp_path / "link.npz", None), (tmp_path, "obj")]:
        with pytest.raises(gltfbake.UsageError, match="refusing to write"):
            gltfbake.write(job, target, format=fmt)
    with pytest.raises(gltfbake.UsageError, match="refusing to write"):
        gltfbake.write(job.result(), tmp_path / "arm.glb")
    with pytest.raises(gltfbake.UsageError, match="refusing to write"):
        gltfbake.save(job, tmp_path / "arm.glb")
    textured = gltfbake.bake(src, frames=2)
    with pytest.raises(gltfbake.UsageError, match="refusing to write"):  # the .gltf's .bin is its buffer
        gltfbake.write(textured, tmp_path / "t.gltf")
    with pytest.raises(gltfbake.UsageError, match="refusing to write"):  # over its image
        gltfbake.write(textured, tmp_path / "skin.png", format="glb")
    assert listing(tmp_path) == before


def test_golden_file_that_is_the_input_is_refused_and_never_rewritten(tmp_path):
    shutil.copy(ARM_GLB, tmp_path / "victim.glb")
    before = digest(tmp_path / "victim.glb")
    for update in (False, True):
        with pytest.raises(gltfbake.UsageError, match="refusing to write") as err:
            assert_bake_matches(tmp_path / "victim.glb", tmp_path / "victim.glb", times=[0, 1], update=update)
        assert "update-golden" not in str(err.value)
        assert digest(tmp_path / "victim.glb") == before
    with pytest.raises(gltfbake.UsageError, match="refusing to write"):  # a link to it, a loaded asset
        os.symlink(tmp_path / "victim.glb", tmp_path / "link.npz")
        assert_bake_matches(gltfbake.load(tmp_path / "victim.glb"), tmp_path / "link.npz", times=[0], update=True)
    assert digest(tmp_path / "victim.glb") == before


def test_plugin_fixture_with_the_update_option_leaves_the_input_alone(tmp_path):
    """The fixture, end to end in a child pytest (the option is the plugin's process-wide state)."""
    import subprocess
    import sys

    (tmp_path / "assets").mkdir()
    shutil.copy(ARM_GLB, tmp_path / "assets" / "victim.glb")
    before = digest(tmp_path / "assets" / "victim.glb")
    (tmp_path / "test_v.py").write_text("def test_it(gltfbake_golden):\n"
                                         "    gltfbake_golden('assets/victim.glb', 'assets/victim.glb', times=[0, 1])\n")
    env = {k: v for k, v in os.environ.items() if k != "GLTFBAKE_UPDATE_GOLDEN"}
    for extra in ([], ["--gltfbake-update-golden"]):
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                            "test_v.py", *extra], cwd=tmp_path, capture_output=True, text=True, env=env)
        assert r.returncode == 1 and "refusing to write assets/victim.glb" in r.stdout, r.stdout
        assert "--gltfbake-update-golden to" not in r.stdout
        assert digest(tmp_path / "assets" / "victim.glb") == before


# -- 4. folder formats named like another format ------------------------------------------------

@pytest.mark.parametrize("name,fmt", [("new.glb", "vat"), ("new.npz", "obj"), ("new2.usd", "pc2"),
                                      ("new.gltf", "mdd"), ("new.USDA", "obj")])
def test_folder_formats_refuse_another_formats_extension(tmp_path, name, fmt):
    shutil.copy(ARM_GLB, tmp_path / "arm.glb")
    r = cli("bake", "arm.glb", "-o", name, "--format", fmt, "--end", "0.1", cwd=tmp_path)
    one_error_line(r, 2, "does not fit format")
    assert sorted(os.listdir(tmp_path)) == ["arm.glb"]
    assert cli("bake", "arm.glb", "-o", "frames.d", "--format", fmt, "--end", "0.1", cwd=tmp_path).returncode == 0


# -- 5. batch given one input twice ---------------------------------------------------------------

def test_batch_refuses_one_input_given_twice(tmp_path):
    shutil.copy(ARM_GLB, tmp_path / "arm.glb")
    before = listing(tmp_path)
    for second in ("arm.glb", "./arm.glb"):
        r = cli("batch", "arm.glb", second, "-o", "b6/{stem}.npz", cwd=tmp_path)
        one_error_line(r, 2, "b6/arm.npz")
        assert listing(tmp_path) == before


# -- 6. companions named as the output was ------------------------------------------------------

def test_companions_are_named_as_the_output_was_given(tmp_path, monkeypatch):
    from test_hostile import textured_arm

    shutil.copy(ARM_GLB, tmp_path / "arm.glb")
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path)
    report = gltfbake.write(gltfbake.bake("arm.glb", frames=2), "fox.gltf")
    assert report.files == ["fox.gltf", "fox.bin"]
    report = gltfbake.write(gltfbake.bake("arm.glb", frames=2), os.path.join("sub", "..", "fox2.gltf"))
    assert report.files == [os.path.join("sub", "..", "fox2.gltf"), os.path.join("sub", "..", "fox2.bin")]
    (tmp_path / "sub" / "a.bin").mkdir()  # the companion cannot be written: its error names it as given
    one_error_line(cli("bake", "arm.glb", "-o", "sub/a.gltf", cwd=tmp_path), 3, "cannot write sub/a.bin:")
    try:
        import pxr  # noqa: F401
    except ImportError:
        return
    textured_arm(tmp_path / "sub", name="t.gltf")
    report = gltfbake.write(gltfbake.bake("sub/t.gltf", frames=2), "sub/c.usda")
    assert report.files == ["sub/c.usda", "sub/c_texture0.png"]

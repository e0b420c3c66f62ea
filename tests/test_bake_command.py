"""``gltfbake bake`` as a pipeline sees it: the times and clips it bakes (--times order, -a by
name, index or none, --all-animations into NPZ, GLB and folders), its exit codes and one-line
errors (usage 2, unreadable input 1, unwritable output 3), errors naming the input as given,
-v and the progress bar on a terminal, and --depfile as Make reads it."""
import json
import os
import pty
import shutil
import subprocess
import sys

import numpy as np
import pytest

import gltfbake
from shared import ARM, invoke, one_line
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
    # an index past the clips is named as an index (it read "no animation named '7'"), one scene as one
    for args, line in ((("-a", "7"), f"error: {ARM}: animation 7 does not exist; available: 0 ('bend'), 1 ('wave')"),
                       (("--scene", "4"), f"error: {ARM}: scene 4 does not exist (1 scene: 0)")):
        r = cli("bake", ARM, "-o", out, *args)
        assert (r.returncode, r.stderr.strip()) == (2, line)
    r = cli("bake", ARM, "-o", out, "--max-output-gb", "0.00001")  # a bake smaller than 0.05 GiB: not "0.0 GiB"
    assert r.returncode == 1 and "would hold 0.000" in r.stderr and " 0.0 GiB" not in r.stderr, r.stderr
    (tmp_path / "empty.glb").write_bytes(b"")
    r = cli("bake", tmp_path / "empty.glb", "-o", out)
    assert r.returncode == 1 and r.stderr.strip().endswith("empty.glb: the file is empty"), r.stderr
    assert not out.exists()


def test_empty_names_negative_obj_frames_and_backward_pc2_times_are_usage_errors(tmp_path):
    """'--depfile ""' wrote no depfile and said nothing; OBJ frames from -2 were named
    arm2d_-002.obj, arm2d_-001.obj (which sort backwards); PC2 times 2,1,0 were refused as a
    float32 range problem (the sample rate -30), not as times that decrease."""
    for args, words in ((("-o", tmp_path / "x.npz", "--depfile", ""), "--depfile"), (("-o", ""), "--output"),
                        (("-o", tmp_path / "objs", "--format", "obj", "--frame-start", "-2"),
                         "--frame-start must be 0 or more for obj output, not -2"),
                        (("-o", tmp_path / "p", "--format", "pc2", "--times", "2,1,0"), "its times must increase"),
                        (("-o", tmp_path / "p", "--format", "pc2", "--times", "1,1,1"), "these repeat")):
        r = cli("bake", ARM, *args)
        assert r.returncode == 2 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
    r = cli("batch", ARM, "-o", tmp_path / "{stem}.npz", "--depfile", " ")
    assert r.returncode == 2 and "--depfile" in r.stderr
    assert os.listdir(tmp_path) == []
    r = cli("bake", ARM, "-o", tmp_path / "p", "--format", "pc2", "--frame-start", "-2")  # PC2 holds one, as a float
    assert r.returncode == 0, r.stderr


def test_negative_time_zero_fps_and_unknown_format_exit_2(tmp_path):
    assert cli("bake", ARM, "-o", tmp_path / "x.npz", "--times", "-1").returncode == 2
    assert cli("bake", ARM, "-o", tmp_path / "x.npz", "--fps", "0").returncode == 2
    r = cli("bake", ARM, "-o", tmp_path / "x.unknown")
    assert r.returncode == 2 and "output format" in r.stderr


def test_unwritable_output_exits_3_without_traceback(tmp_path):
    r = cli("bake", ARM, "-o", tmp_path / "missing-dir" / "x.npz")
    assert r.returncode == 3 and r.stderr.startswith("error: cannot write") and "Traceback" not in r.stderr


def test_missing_input_is_a_clean_error(tmp_path):
    r = cli("bake", tmp_path / "nope.glb", "-o", tmp_path / "x.npz")
    assert r.returncode == 1 and r.stderr.startswith(f"error: {tmp_path / 'nope.glb'}: cannot read input")


def test_errors_name_the_input_as_given_and_outputs_keep_its_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = invoke("bake", os.path.join("nonexist", "foo.glb"), "-o", "x.npz")
    assert r.exit_code == 1 and one_line(r) == "error: nonexist/foo.glb: cannot read input: No such file or directory"
    os.mkdir("in")
    shutil.copy(ARM, "in/arm2d.gltf")
    r = invoke("bake", "in/arm2d.gltf", "-o", "x.npz", "-a", "jump")
    assert one_line(r).startswith("error: in/arm2d.gltf: no animation named 'jump'")
    assert invoke("bake", "in/arm2d.gltf", "-o", "x.npz", "-q").exit_code == 0
    with np.load("x.npz") as d:
        assert json.loads(d["manifest"].item())["input"] == "arm2d.gltf"  # what outputs record is unchanged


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


@pytest.mark.skipif(__import__("shutil").which("make") is None, reason="GNU make is not installed")
def test_a_gltf_depfile_names_the_bin_it_wrote_too(tmp_path):
    """The depfile's targets are every file written: out.gltf and out.bin, so a rule making both
    (grouped, ``&:``) is up to date for either."""
    import subprocess
    import sys

    from gltfbake.samples import arm2d

    arm2d(segments=4).save(tmp_path / "arm.gltf")
    (tmp_path / "Makefile").write_text(
        f"all: out.gltf out.bin\nout.gltf out.bin &: arm.gltf\n"
        f"\t{sys.executable} -m gltfbake bake $< -o out.gltf --fps 5 --depfile out.d -q\n-include out.d\n")
    assert subprocess.run(["make", "-s"], cwd=tmp_path).returncode == 0
    assert (tmp_path / "out.d").read_text() == "out.gltf out.bin: arm.gltf arm.bin\n"
    for goal in ("all", "out.gltf", "out.bin"):
        assert subprocess.run(["make", "-q", goal], cwd=tmp_path).returncode == 0, goal
    earlier = os.path.getmtime(tmp_path / "arm.bin") - 10
    os.utime(tmp_path / "out.bin", (earlier, earlier))  # only the depfile says out.bin depends on arm.bin
    assert subprocess.run(["make", "-q", "out.bin"], cwd=tmp_path).returncode == 1


def test_an_npz_or_usd_given_as_input_is_named_for_what_it_is(tmp_path):
    """info/bake of gltfbake's own NPZ said 'not a GLB and not UTF-8 JSON (invalid continuation
    byte at byte 14)'; now what the file is, and what reads it."""
    assert cli("bake", ARM, "-o", tmp_path / "a.npz").returncode == 0
    for cmd in (("info", tmp_path / "a.npz"), ("bake", tmp_path / "a.npz", "-o", tmp_path / "b.npz")):
        r = cli(*cmd)
        assert r.returncode == 1 and r.stderr.strip().endswith(
            "a.npz: not glTF: a zip archive (an NPZ, such as gltfbake bake writes); this reads .gltf and .glb files "
            "(compare and preview also read NPZs)"), r.stderr


def test_span_and_key_options_for_the_rest_pose_are_refused(tmp_path):
    """The rest pose is one frame at 0 s: --end 1, --start, --keys and --cycle gave it and said
    nothing (an asset without clips, or -a none); --frames N still gives N of it."""
    for args in (("-a", "none", "--end", "1"), ("-a", "none", "--start", "0.5"), ("-a", "none", "--keys"),
                 ("-a", "none", "--cycle")):
        r = cli("bake", ARM, "-o", tmp_path / "r.npz", *args)
        flag = args[2]
        assert r.returncode == 2 and f"{flag} does nothing for the rest pose: it is one frame at 0 s" in r.stderr, \
            (args, r.stderr)
    assert os.listdir(tmp_path) == []
    assert cli("bake", ARM, "-o", tmp_path / "r.npz", "-a", "none", "--frames", "3").returncode == 0
    with np.load(tmp_path / "r.npz") as d:
        assert d["times"].tolist() == [0.0, 0.0, 0.0]

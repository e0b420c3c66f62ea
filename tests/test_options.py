"""The command line's options fit, or are refused with one line naming the option and why (an
option that would do nothing, a clip or scene that does not exist); --fps counts the frames of
formats that count them; the library names its parameters, the command line its flags; a size
limit past any machine is no limit.  (batch's own options are tests/test_batch_command.py.)"""
import os
import struct

import pytest

from shared import ARM, invoke, one_line


REFUSED = [  # (output, options, the option named, what the line says about it)
    ("x.npz", ["--tolerance", "1e-3"], "--tolerance", "does nothing for npz output (it is for glb, gltf)"),
    ("x.npz", ["--vat-width", "64"], "--vat-width", "does nothing for npz output (it is for vat)"),
    ("x.npz", ["--interpolation", "linear"], "--interpolation", "does nothing for npz output"),  # given, if default
    ("x.usda", ["--frame-start", "1"], "--frame-start", "does nothing for usd output (it is for obj, pc2)"),
    ("mdd", ["--format", "mdd", "--frame-start", "1"], "--frame-start", "does nothing for mdd output"),
    ("x.glb", ["--compress"], "--compress", "does nothing for glb output (it is for npz)"),
    ("obj", ["--format", "obj", "--vat-encoding", "png16"], "--vat-encoding", "does nothing for obj output"),
    ("x.glb", ["--basis", "4"], "--basis", "does nothing without --tolerance"),
    ("x.npz", ["--keys", "--frames", "5"], "--frames", "does nothing with --keys"),
    ("x.npz", ["--all-animations", "-a", "wave"], "--animation", "does nothing with --all-animations"),
    ("x.npz", ["--times", "0,1", "--start", "0.5"], "--start", "does nothing with --times"),
    ("x.npz", ["--times", "0,1", "--end", "0.5"], "--end", "does nothing with --times"),
    ("x.npz", ["--times", "0,1", "--keys"], "--keys", "does nothing with --times"),
    ("x.npz", ["--times", "0,1", "--cycle"], "--cycle", "does nothing with --times"),
    ("x.npz", ["--times", "0,1", "--fps", "24"], "--fps", "does nothing with --times for npz output"),
    ("x.glb", ["--frames", "5", "--fps", "10"], "--fps", "does nothing with --frames for glb output"),
    ("x.npz", ["--keys", "--fps", "10"], "--fps", "does nothing with --keys for npz output"),
    ("x.npz", ["-q", "-v"], "--verbose", "does nothing with --quiet"),
    ("x.npz", ["-q", "--progress"], "--progress", "does nothing with --quiet"),
]


@pytest.mark.parametrize("output, options, flag, why", REFUSED, ids=[" ".join(c[1]) for c in REFUSED])
def test_an_option_that_would_do_nothing_is_refused(tmp_path, output, options, flag, why):
    r = invoke("bake", ARM, "-o", tmp_path / output, *options)
    assert r.exit_code == 2, r.stderr
    assert one_line(r) == f"error: {flag} {why}" or one_line(r).startswith(f"error: {flag} {why}"), r.stderr
    assert os.listdir(tmp_path) == []


def test_fps_with_explicit_times_counts_the_frames_of_formats_that_count_them(tmp_path):
    """PC2 numbers its samples at --fps whatever the times: --times 0,0.5,1 --fps 24 starts at
    frame 0 and steps 12 frames (0.5 s x 24); USD counts its time codes at it.  For NPZ the same
    --fps would do nothing, and is refused."""
    from pxr import Usd

    r = invoke("bake", ARM, "-o", tmp_path / "pc", "--format", "pc2", "--times", "0,0.5,1", "--fps", "24",
               "--frame-start", "1")
    assert r.exit_code == 0, r.stderr
    (name,) = [n for n in os.listdir(tmp_path / "pc") if n.endswith(".pc2")]
    data = (tmp_path / "pc" / name).read_bytes()
    assert data[:12] == b"POINTCACHE2\0"
    start, rate, samples = struct.unpack_from("<ffi", data, 20)
    assert (start, rate, samples) == (1.0, 12.0, 3)
    assert invoke("bake", ARM, "-o", tmp_path / "t.usda", "--times", "0,0.5,1", "--fps", "24").exit_code == 0
    stage = Usd.Stage.Open(str(tmp_path / "t.usda"))
    assert stage.GetTimeCodesPerSecond() == 24 and stage.GetEndTimeCode() == 24
    r = invoke("bake", ARM, "-o", tmp_path / "t.npz", "--times", "0,0.5,1", "--fps", "24")
    assert r.exit_code == 2 and one_line(r).startswith("error: --fps does nothing with --times for npz output")


def test_a_clip_or_scene_that_does_not_exist_is_a_usage_error(tmp_path):
    r = invoke("bake", ARM, "-o", tmp_path / "x.npz", "-a", "jump")
    assert r.exit_code == 2 and one_line(r) == f"error: {ARM}: no animation named 'jump'; available: 0 ('bend'), 1 ('wave')"
    r = invoke("bake", ARM, "-o", tmp_path / "x.npz", "-a", "7")
    assert r.exit_code == 2 and one_line(r) == f"error: {ARM}: animation 7 does not exist; available: 0 ('bend'), 1 ('wave')"
    r = invoke("bake", ARM, "-o", tmp_path / "x.npz", "--scene", "3")
    assert r.exit_code == 2 and one_line(r) == f"error: {ARM}: scene 3 does not exist (1 scene: 0)"
    assert os.listdir(tmp_path) == []


def test_the_library_names_parameters_and_the_command_line_flags(tmp_path):
    import gltfbake
    from gltfbake.cli.cluster import parse_scheduler
    from gltfbake.errors import ParameterError, UsageError
    from gltfbake.evaluate.times import TimeSpec

    arm = gltfbake.load(ARM)
    with pytest.raises(ParameterError) as e:
        gltfbake.bake(arm, fps=-1).result()
    assert str(e.value) == "fps must be a positive, finite number, not -1"
    assert e.value.parameter == "fps" and isinstance(e.value, UsageError) and e.value.exit_code == 2
    for call, parameter, text in [
        (lambda: TimeSpec(frames=0).resolve(arm.clip("bend")), "frames", "frames must be between 1 and 10000000, not 0"),
        (lambda: TimeSpec(start=0.8, end=0.2).resolve(arm.clip("bend")), "start", "start 0.8 is after end 0.2"),
        (lambda: TimeSpec(times=[0.0, 1.0], cycle=True), "cycle", "cycle does nothing with times"),
        (lambda: parse_scheduler("local:0", 1), "scheduler", "scheduler 'local:0': local:N needs a number"),
        (lambda: gltfbake.bake(arm, animation="jump").result(), "animation", f"{ARM}: no animation named 'jump'"),
    ]:
        with pytest.raises(ParameterError) as e:
            call()
        assert e.value.parameter == parameter and str(e.value).startswith(text), str(e.value)
    r = invoke("bake", ARM, "-o", tmp_path / "x.glb", "--tolerance", "1e-300")
    assert r.exit_code == 2 and one_line(r) == ("error: no compact replay within 1e-300 of the diagonal was found; "
                                                "raise --tolerance")
    r = invoke("bake", ARM, "-o", tmp_path / "v", "--format", "vat", "--vat-width", "0")
    assert r.exit_code == 2 and "--vat-width" in one_line(r)
    r = invoke("bake", ARM, "-o", tmp_path / "x.npz", "--start", "0.8", "--end", "0.2")
    assert r.exit_code == 2 and one_line(r) == "error: --start 0.8 is after --end 0.2 (clip: 0 to 1 s)"


def test_a_value_holding_braces_is_shown_as_it_is():
    from gltfbake.errors import ParameterError

    e = ParameterError("{scheduler} {value!r} is not an address", "scheduler", value="{fps}")
    assert str(e) == "scheduler '{fps}' is not an address"
    assert e.render({"scheduler": "--scheduler"}) == "--scheduler '{fps}' is not an address"


def test_a_limit_past_any_machine_is_no_limit(tmp_path):
    """--max-output-gb 1e300 is 1e300 GiB: a float times 2**30 with no int to round to (it was
    exit 70); a limit past 2**63 bytes holds every bake there can be."""
    from gltfbake import BakeOptions

    assert BakeOptions(max_output_gb=1e300).max_output_bytes == 2**63
    r = invoke("bake", ARM, "-o", tmp_path / "a.npz", "--max-output-gb", "1e300")
    assert r.exit_code == 0, r.stderr
    assert invoke("compare", tmp_path / "a.npz", ARM, "--max-output-gb", "1e300").exit_code == 0
    r = invoke("preview", tmp_path / "a.npz", "-o", tmp_path / "a.png", "--max-output-gb", "1e300")
    assert r.exit_code == 0, r.stderr



def test_the_library_refuses_a_write_option_the_format_does_not_take_as_the_command_line_does(tmp_path):
    import gltfbake
    from gltfbake.errors import ParameterError

    job = gltfbake.bake(ARM, times=[0.0, 1.0])
    for name, kwargs, text in [
        ("a.npz", {"replay": "skin"}, "replay does nothing for npz output (it is for glb, gltf)"),
        ("a.npz", {"bones": 4}, "bones does nothing for npz output"),
        ("a.glb", {"replay": "skin", "basis": "global"}, "basis does nothing without tolerance"),
        ("a.glb", {"replay": "skin", "basis": "global", "tolerance": 1e-3}, "basis does nothing with replay skin"),
        ("a", {"format": "obj", "vat_width": 64}, "vat_width does nothing for obj output"),
    ]:
        with pytest.raises(ParameterError) as e:
            gltfbake.write(job, tmp_path / name, **kwargs)
        assert str(e.value).startswith(text), str(e.value)
        assert os.listdir(tmp_path) == [], name
    assert gltfbake.write(job, tmp_path / "a.glb", interpolation="step").files == [str(tmp_path / "a.glb")]

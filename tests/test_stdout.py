"""What a command prints on stdout, when stdout cannot take it: a full disk (/dev/full) is exit 3
with one line, as an output that could not be written; a reader that went away (a broken pipe,
`| head -0`) is a quiet exit 141 (128 + SIGPIPE, as a shell reports a tool killed by it); a
closed stdout prints nothing.  Each in a real process, as a pipeline runs it."""
import os
import subprocess
import sys

import pytest

from shared import ARM, ARM_GLB

FULL = "/dev/full"
pytestmark = pytest.mark.skipif(not os.path.exists(FULL), reason="no /dev/full here")


def gltfbake(args, stdout):
    return subprocess.run([sys.executable, "-m", "gltfbake", *map(str, args)], stdout=stdout,
                          stderr=subprocess.PIPE, text=True, timeout=300, env={**os.environ, "PYTHONWARNINGS": ""})


@pytest.fixture(scope="module")
def npz(tmp_path_factory):
    path = tmp_path_factory.mktemp("stdout") / "arm.npz"
    assert gltfbake(["bake", ARM_GLB, "-o", path, "-q"], subprocess.DEVNULL).returncode == 0
    return path


def commands(npz):
    return [["info", ARM], ["info", ARM, "--json"], ["compare", npz, npz], ["compare", npz, npz, "--json"],
            ["compare", npz, ARM_GLB], ["--help"], ["--version"], ["info", "--help"], ["preview", "--help"]]


def test_stdout_on_a_full_disk_is_exit_3_with_one_line(npz):
    for args in commands(npz):
        with open(FULL, "w") as full:
            r = gltfbake(args, full)
        assert r.returncode == 3, (args, r.stderr)
        assert r.stderr.splitlines() == ["error: cannot write to standard output: No space left on device"], args


def test_a_reader_that_went_away_is_a_quiet_exit_141(npz):
    for args in commands(npz):
        read, write = os.pipe()
        os.close(read)  # before the child starts: its first write to stdout is EPIPE
        try:
            r = gltfbake(args, write)
        finally:
            os.close(write)
        assert (r.returncode, r.stderr) == (141, ""), args


def test_head_0_in_a_shell_pipeline_is_quiet(npz):
    """The reader exits at once; whether it has gone before gltfbake writes is the kernel's timing:
    either way nothing but the pipeline's own status is seen."""
    cmd = f"{sys.executable} -m gltfbake info {ARM} --json | head -c 0; echo ${{PIPESTATUS[0]}}"
    r = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=300)
    assert r.stderr == "" and r.stdout.strip() in ("0", "141"), r


def test_a_closed_stdout_prints_nothing_and_is_not_an_error(npz):
    r = subprocess.run(["bash", "-c", f"{sys.executable} -m gltfbake info {ARM} >&-"], capture_output=True,
                       text=True, timeout=300)
    assert (r.returncode, r.stderr) == (0, "")


def test_a_report_that_cannot_be_printed_leaves_no_plot(npz, tmp_path):
    """compare prints its report before it draws --plot: the report lost, no picture is left either."""
    pytest.importorskip("PIL")
    with open(FULL, "w") as full:
        r = gltfbake(["compare", npz, ARM_GLB, "--plot", tmp_path / "d.png"], full)
    assert r.returncode == 3 and os.listdir(tmp_path) == [], r.stderr


def test_a_unicode_name_on_an_ascii_stdout_is_written_as_utf8(tmp_path):
    """An ASCII locale's stdout: click writes the text as UTF-8 to the stream's buffer, which the
    stdout check first hid (exit 70, UnicodeEncodeError) for a clip named 'bend_é走'."""
    import json

    doc = json.loads(open(ARM, encoding="utf-8").read())
    doc["animations"][0]["name"] = "bend_é走"
    (tmp_path / "uni.gltf").write_text(json.dumps(doc), encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "gltfbake", "info", tmp_path / "uni.gltf"], capture_output=True,
                       timeout=300, env={**os.environ, "PYTHONIOENCODING": "ascii", "PYTHONWARNINGS": ""})
    assert r.returncode == 0 and "animation 0 'bend_é走'".encode() in r.stdout, (r.returncode, r.stderr)

"""Signals that land at the awkward moments of a real command, placed there exactly (no timing):
a ``sitecustomize`` on the child's PYTHONPATH (:func:`_hooked`) sends the signal from inside the
step in question, as tests/test_kernel.py does from inside Thread.start.

- while usd-core is imported (its module loader catches what the import raises and prints it
  as a warning: the interrupt would be lost, the bake would go on and write);
- while a batch's workers start (a worker's interpreter would print a fatal error or a
  traceback on the way out), and to the whole process group, as Ctrl-C in a terminal;
- while a worker that has missed its signal goes on: the batch must still end (it used to wait
  for that worker forever).

Each is a real process: its exit status, stderr and files are what is judged."""
import os
import signal
import subprocess
import sys
import textwrap

import pytest

from shared import ARM_GLB, TWIST

INTERRUPTED = "error: interrupted ({}); unfinished outputs were removed"

HOOK = '''
import os, signal, sys, time

MODE = os.environ.get("HOOK_MODE", "")
WORKER = any("spawn_main" in a for a in sys.orig_argv)  # a batch worker (multiprocessing's spawn)


def send_then_wait(pid, sent, awaited, limit=30.0):
    """Send ``sent`` to ``pid``, then wait here (at most ``limit`` s) for ``awaited``: the handler
    in place runs, and raises here if it raises; returns once it has run."""
    got = []
    handler = signal.getsignal(awaited)

    def mark(signum, frame):
        got.append(signum)
        signal.signal(awaited, handler)
        if callable(handler):
            handler(signum, frame)

    signal.signal(awaited, mark)  # (before the signal is sent: the answer can come at once)
    os.kill(pid, sent)
    end = time.monotonic() + limit
    while not got and time.monotonic() < end:
        time.sleep(0.005)


def first():
    """Whether this is the first worker here (the other may have had its SIGTERM already)."""
    try:
        os.close(os.open("first-worker", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        return True
    except FileExistsError:
        return False


class Hook:
    fired = False

    def find_spec(self, name, path=None, target=None):
        if self.fired:
            return None
        if name == MODE.split(":")[-1] and MODE.startswith("cli-import:"):  # the command line is being imported
            self.fired = True
            os.kill(os.getpid(), getattr(signal, MODE.split(":")[1]))
        elif name == "pxr.Ar" and MODE.startswith("usd-import:"):  # usd-core's loader is importing this
            self.fired = True
            os.kill(os.getpid(), getattr(signal, MODE.split(":")[1]))
        elif name == "pxr.Ar" and MODE == "usd-import-parent" and WORKER and first():
            self.fired = True  # Ctrl-C to the parent, which stops this worker (SIGTERM) as it imports
            send_then_wait(os.getppid(), signal.SIGINT, signal.SIGTERM)
        elif name == "gltfbake.cli.pipeline" and MODE == "deaf-worker" and WORKER:
            self.fired = True  # a worker baking that misses its SIGTERM and goes on
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            os.kill(os.getppid(), signal.SIGINT)
            while True:  # deaf until killed: the batch's watchdog, or the test's timeout killing the group
                signal.pause()
        return None


if MODE:
    sys.meta_path.insert(0, Hook())
if MODE == "group" and WORKER:  # Ctrl-C in the terminal while a worker's interpreter starts
    os.killpg(os.getpgrp(), signal.SIGINT)
if MODE == "spawn" and not WORKER:  # Ctrl-C to the parent just as it has started its first worker
    import multiprocessing.util

    spawn = multiprocessing.util.spawnv_passfds

    def spawn_then_signal(path, args, passfds):
        pid = spawn(path, args, passfds)
        if any("spawn_main" in str(a) for a in args):  # a worker (not the resource tracker)
            multiprocessing.util.spawnv_passfds = spawn
            os.kill(os.getpid(), signal.SIGINT)
        return pid

    multiprocessing.util.spawnv_passfds = spawn_then_signal
if MODE == "deaf-worker" and not WORKER:
    import gltfbake.cli.batch

    gltfbake.cli.batch.STOP_GRACE = 1.0
'''


def _hooked(tmp_path, mode, args, timeout=30):
    """``gltfbake ARGS`` in its own session (a process group of its own, as a terminal's job),
    with the hook in ``mode``; (exit status, stderr).  Still running after ``timeout`` s: it hung
    (the test fails with that; the whole group is killed)."""
    hook = tmp_path / "hook"
    hook.mkdir(exist_ok=True)
    (hook / "sitecustomize.py").write_text(textwrap.dedent(HOOK))
    path = os.pathsep.join([str(hook)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    env = {**os.environ, "PYTHONPATH": path, "HOOK_MODE": mode, "PYTHONWARNINGS": ""}
    p = subprocess.Popen([sys.executable, "-m", "gltfbake", *map(str, args)], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path, start_new_session=True)
    try:
        _, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        _, err = p.communicate()
        pytest.fail(f"{mode}: still running {timeout} s after the signal; stderr:\n{err}")
    return p.returncode, err


def _inputs(tmp_path):
    import shutil

    (tmp_path / "in").mkdir()
    for f in (ARM_GLB, TWIST):
        shutil.copy(f, tmp_path / "in")
    return [tmp_path / "in" / os.path.basename(f) for f in (ARM_GLB, TWIST)]


def _left(folder) -> list:
    """Every file under ``folder`` (outputs, temporaries), relative."""
    return sorted(os.path.relpath(os.path.join(d, f), folder) for d, _, fs in os.walk(folder) for f in fs)


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_while_usd_core_is_imported_ends_the_bake(tmp_path, sig, code):
    """usd-core's loader would print the interrupt as a warning and go on: the output was written
    and the exit status 0."""
    pytest.importorskip("pxr")
    old = tmp_path / "out.usdc"
    old.write_bytes(b"keep me")
    status, err = _hooked(tmp_path, f"usd-import:{sig}", ["bake", ARM_GLB, "-o", old])
    assert (status, err.splitlines()) == (code, [INTERRUPTED.format(sig)])
    assert old.read_bytes() == b"keep me" and _left(tmp_path) == ["hook/sitecustomize.py", "out.usdc"]


def test_ctrl_c_while_a_usd_batch_worker_imports_usd_core_ends_the_batch(tmp_path):
    """The parent stops its workers (SIGTERM) as one imports usd-core: that SIGTERM was lost, the
    worker wrote its output after the batch said it had removed them, then waited for another
    job, and the parent waited for it forever."""
    pytest.importorskip("pxr")
    inputs = _inputs(tmp_path)
    status, err = _hooked(tmp_path, "usd-import-parent", ["batch", *inputs, "-o", "out/{stem}.usdc", "-j", "2"])
    assert (status, err.splitlines()) == (130, [INTERRUPTED.format("SIGINT")])
    assert (tmp_path / "first-worker").exists()  # (the hook did fire)
    assert not (tmp_path / "out").exists() or _left(tmp_path / "out") == []


def test_a_worker_that_misses_its_signal_does_not_hang_the_batch(tmp_path):
    """A worker that goes on after its SIGTERM (here it ignores it) is killed after the grace
    (made 1 s by the hook), and the batch ends 130."""
    inputs = _inputs(tmp_path)
    status, err = _hooked(tmp_path, "deaf-worker", ["batch", *inputs, "-o", "out/{stem}.npz", "-j", "2"])
    assert (status, err.splitlines()) == (130, [INTERRUPTED.format("SIGINT")])


@pytest.mark.parametrize("mode", ["spawn", "group"])
def test_ctrl_c_as_the_workers_start_prints_one_line(tmp_path, mode):
    """``spawn``: SIGINT to the parent just after it has started its first worker (the pool was
    left half-made: the worker read a truncated start-up message and printed EOFError's traceback).
    ``group``: SIGINT to the whole process group while a worker's interpreter starts, as Ctrl-C
    in a terminal (the worker printed "Fatal Python error: init_import_site", unless the parent
    had stopped it first)."""
    inputs = _inputs(tmp_path)
    for _ in range(3):  # (the parent ending first can cut a worker's message short: a few runs, to see it)
        status, err = _hooked(tmp_path, mode, ["batch", *inputs, "-o", "out/{stem}.npz", "-j", "2"])
        assert (status, err.splitlines()) == (130, [INTERRUPTED.format("SIGINT")])
        assert not (tmp_path / "out").exists() or _left(tmp_path / "out") == []


@pytest.mark.parametrize("module", ["click", "gltfbake.engine.options"])
@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_while_the_command_line_is_imported_is_one_line(tmp_path, sig, code, module):
    """Before the command line's handlers are there (importing click and the package takes a
    tenth of a second): Python's KeyboardInterrupt traceback, or for SIGTERM a silent -15; now
    the entry point's first handler gives one line and the command's exit status."""
    out = tmp_path / "out.npz"
    status, err = _hooked(tmp_path, f"cli-import:{sig}:{module}", ["bake", ARM_GLB, "-o", out])
    assert (status, err.strip()) == (code, f"error: interrupted ({sig})"), err
    assert not out.exists()


def test_the_console_script_starts_at_the_entry_point_that_handles_signals_first():
    """The installed `gltfbake` command is gltfbake.__main__:run (the early handlers), as
    `python -m gltfbake` is: the test above covers both."""
    from importlib.metadata import entry_points

    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "gltfbake"]
    assert script.value == "gltfbake.__main__:run"

"""Termination signals as the command line handles them (gltfbake.cli.signals), with the
critical sections they wait for (gltfbake.io.critical), in this process: the handlers are
installed by ``raised()`` and put back after it."""
import os
import signal

import pytest

from gltfbake.cli import signals
from gltfbake.io import critical


def test_a_signal_within_a_critical_section_is_raised_as_the_section_ends():
    steps = []
    with pytest.raises(signals.Terminated) as caught:
        with signals.raised():
            with critical.section():
                os.kill(os.getpid(), signal.SIGTERM)  # delivered here: its handler runs at once
                steps.append("the block went on")
                with critical.section():  # nested: only the outermost section's end raises
                    pass
                steps.append("and on")
            steps.append("never")
    assert steps == ["the block went on", "and on"]
    assert caught.value.signum == signal.SIGTERM and signals.exit_status(caught.value) == 143


def test_ctrl_c_within_a_section_is_a_plain_keyboard_interrupt_even_when_the_section_fails():
    with pytest.raises(KeyboardInterrupt) as caught:
        with signals.raised():
            with critical.section():
                os.kill(os.getpid(), signal.SIGINT)
                raise ValueError("the block's own failure")
    assert type(caught.value) is KeyboardInterrupt and signals.exit_status(caught.value) == 130
    assert isinstance(caught.value.__context__, ValueError)


def test_outside_a_section_the_signal_is_raised_where_it_lands():
    before = signal.getsignal(signal.SIGHUP)
    with pytest.raises(signals.Terminated):
        with signals.raised():
            os.kill(os.getpid(), signal.SIGHUP)
            pytest.fail("SIGHUP's handler did not raise")
    assert signal.getsignal(signal.SIGHUP) is before  # put back


def test_a_signal_as_a_temporary_is_created_still_finds_it_to_remove(tmp_path, monkeypatch):
    """SIGINT sent from inside mkstemp, just after the temporary exists and before the
    transaction has recorded it: the signal waits for the record, so the rollback removes it."""
    import tempfile

    from gltfbake.io.atomic import transaction

    make = tempfile.mkstemp

    def make_then_signal(*args, **kwargs):
        made = make(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)
        return made

    monkeypatch.setattr(tempfile, "mkstemp", make_then_signal)
    with pytest.raises(KeyboardInterrupt):
        with signals.raised():
            with transaction() as outputs:
                with outputs.file(str(tmp_path / "out.npz")) as fh:
                    fh.write(b"never committed")
    assert os.listdir(tmp_path) == []


def test_a_signal_during_the_commit_lands_after_every_output_is_in_place(tmp_path, monkeypatch):
    """SIGTERM sent from inside the first of three renames (a .gltf, its .bin, a folder that
    replaces an old one): the outputs are all the new ones, never some new beside others old,
    and the old folder is gone."""
    from gltfbake.io.atomic import MARKER, transaction

    for name in ("a.gltf", "a.bin"):
        (tmp_path / name).write_text("old")
    (tmp_path / "frames").mkdir()
    (tmp_path / "frames" / "f.obj").write_text("old")
    (tmp_path / "frames" / MARKER).write_text("{}")  # a gltfbake output, which the next bake replaces
    replace = os.replace

    def replace_then_signal(src, dst):
        replace(src, dst)
        monkeypatch.setattr(os, "replace", replace)
        os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(signals.Terminated):
        with signals.raised():
            with transaction() as outputs:
                for name in ("a.gltf", "a.bin"):
                    with outputs.file(str(tmp_path / name)) as fh:
                        fh.write(b"new")
                with outputs.folder(str(tmp_path / "frames")) as folder:
                    with open(os.path.join(folder, "f.obj"), "w") as fh:
                        fh.write("new")
                monkeypatch.setattr(os, "replace", replace_then_signal)
    assert (tmp_path / "a.gltf").read_text() == (tmp_path / "a.bin").read_text() == "new"
    assert (tmp_path / "frames" / "f.obj").read_text() == "new"
    assert sorted(os.listdir(tmp_path)) == ["a.bin", "a.gltf", "frames"]

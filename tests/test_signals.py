"""Termination signals as the command line handles them (gltfbake.cli.signals), in this
process: the handlers are installed by ``raised()`` and put back after it."""
import os
import signal

import pytest

from gltfbake.cli import signals


def test_a_signal_within_a_deferred_block_is_raised_as_the_block_ends():
    steps = []
    with pytest.raises(signals.Terminated) as caught:
        with signals.raised():
            with signals.deferred():
                os.kill(os.getpid(), signal.SIGTERM)  # delivered here: its handler runs at once
                steps.append("the block went on")
                with signals.deferred():  # nested: only the outermost block's end raises
                    pass
                steps.append("and on")
            steps.append("never")
    assert steps == ["the block went on", "and on"]
    assert caught.value.signum == signal.SIGTERM and signals.exit_status(caught.value) == 143


def test_ctrl_c_within_a_deferred_block_is_a_plain_keyboard_interrupt_even_when_the_block_fails():
    with pytest.raises(KeyboardInterrupt) as caught:
        with signals.raised():
            with signals.deferred():
                os.kill(os.getpid(), signal.SIGINT)
                raise ValueError("the block's own failure")
    assert type(caught.value) is KeyboardInterrupt and signals.exit_status(caught.value) == 130
    assert isinstance(caught.value.__context__, ValueError)


def test_without_a_deferred_block_the_signal_is_raised_where_it_lands():
    with pytest.raises(signals.Terminated):
        with signals.raised():
            os.kill(os.getpid(), signal.SIGHUP)
            pytest.fail("SIGHUP's handler did not raise")
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_DFL  # put back

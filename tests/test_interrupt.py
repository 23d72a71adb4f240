"""Cooperative interruption (bertctl.core.interrupt): inside ``deferred_interrupts`` a Ctrl-C or
SIGTERM is a request honoured at a safe point, never an exception in the middle of Optuna's
heartbeat bookkeeping (which left a process waiting for a heartbeat thread forever)."""

from __future__ import annotations

import os
import signal

import pytest

from bertctl.core.interrupt import deferred_interrupts, raise_if_stop_requested, stop_requested


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_inside_the_block_waits_for_the_next_safe_point(sig: signal.Signals) -> None:
    reached_after_signal = False
    with pytest.raises(KeyboardInterrupt), deferred_interrupts():
        os.kill(os.getpid(), sig)
        reached_after_signal = True  # the signal did not raise here ...
        assert stop_requested()
        raise_if_stop_requested()  # ... but here
    assert reached_after_signal and not stop_requested()


def test_a_second_signal_stops_at_once() -> None:
    with pytest.raises(KeyboardInterrupt), deferred_interrupts():
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)
        pytest.fail("the second Ctrl-C must raise before this line")


def test_a_request_still_pending_at_the_end_of_the_block_is_raised_there() -> None:
    with pytest.raises(KeyboardInterrupt), deferred_interrupts():
        os.kill(os.getpid(), signal.SIGTERM)
    assert not stop_requested()


def test_the_previous_handlers_come_back_and_no_request_means_no_interrupt() -> None:
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with deferred_interrupts():
        raise_if_stop_requested()  # nothing pending: a no-op
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before

"""Ctrl-C in the campaign command: never lost, never in the middle of the cluster's start."""

from __future__ import annotations

import logging
import os
import signal
import time

import pytest

from eltrack import campaign_cli
from eltrack.interrupts import held_interrupts


def _busy(seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(0.005)


def test_a_ctrl_c_handled_inside_a_finalizer_still_stops_the_command():
    # Python drops an exception raised in a finalizer; distributed's Future.__del__ runs in
    # the command's main thread, so the signal can be handled there (seen: one Ctrl-C in eight
    # lost). The command's handler must still end in a KeyboardInterrupt outside it.
    class Finalized:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # the handler runs at this loop's first check, in __del__
                pass

    level = logging.getLogger("distributed").level
    previous = signal.signal(signal.SIGINT, campaign_cli._interrupt)
    raised_at = None
    try:
        Finalized()
        deadline = time.monotonic() + 5.0
        try:
            while time.monotonic() < deadline:
                time.sleep(0.005)
        except KeyboardInterrupt:
            raised_at = deadline - time.monotonic()
    finally:
        signal.signal(signal.SIGINT, previous)
        logging.getLogger("distributed").setLevel(level)
    assert raised_at is not None and raised_at > 4.0
    assert campaign_cli._INTERRUPTED.is_set()
    campaign_cli._INTERRUPTED.clear()


def test_a_signal_during_a_held_block_reaches_its_handler_when_the_block_ends():
    seen = []

    def record(signum, frame):
        seen.append(signum)

    previous = signal.signal(signal.SIGINT, record)
    try:
        with held_interrupts():
            os.kill(os.getpid(), signal.SIGINT)
            _busy(0.05)
            inside = list(seen)
        after = list(seen)
        assert signal.getsignal(signal.SIGINT) is record
    finally:
        signal.signal(signal.SIGINT, previous)
    assert inside == [] and after == [signal.SIGINT]


def test_the_default_handler_raises_after_the_held_block_and_a_second_signal_inside_it():
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        finished = False
        with pytest.raises(KeyboardInterrupt), held_interrupts():
            os.kill(os.getpid(), signal.SIGINT)
            _busy(0.05)
            finished = True
        assert finished
        # Pressed twice, Ctrl-C is not held: the block stops at the second.
        reached = False
        with pytest.raises(KeyboardInterrupt), held_interrupts():
            os.kill(os.getpid(), signal.SIGINT)
            _busy(0.05)
            os.kill(os.getpid(), signal.SIGINT)
            _busy(0.05)
            reached = True
        assert not reached
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)

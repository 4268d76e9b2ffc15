"""Ctrl-C in the campaign command: never lost, never in the middle of the cluster's start."""

from __future__ import annotations

import gc
import logging
import os
import signal
import sys
import time
import weakref

import pytest

from eltrack import campaign_cli
from eltrack.interrupts import held_interrupts, interrupts_outside_finalizers


def _busy(seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(0.005)


def _signal_here() -> None:
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(1000):  # the handler runs at this loop's first check, in the finalizer
        pass


class _Finalized:
    def __del__(self) -> None:
        _signal_here()


class _Object:
    pass


def _in_del() -> None:
    _Finalized()


def _in_weakref_callback() -> None:
    obj = _Object()
    ref = weakref.ref(obj, lambda _: _signal_here())
    del obj
    assert ref() is None


def _in_weakref_finalize() -> None:
    obj = _Object()
    weakref.finalize(obj, _signal_here)
    del obj


def _in_generator_closed_by_collection() -> None:
    def counting():
        try:
            yield 1
        finally:
            _signal_here()

    it = counting()
    next(it)
    del it


def _in_gc_callback() -> None:
    def callback(phase, info):
        if phase == "start":
            _signal_here()

    gc.callbacks.append(callback)
    try:
        gc.collect()
    finally:
        gc.callbacks.remove(callback)


def _seconds_to_interrupt(handler, finalize=_in_del) -> float | None:
    """Run a finalizer that gets SIGINT, then wait up to 2 s: how long after the finalizer's
    call the KeyboardInterrupt came (0 if during it), or None."""
    previous = signal.signal(signal.SIGINT, handler)
    returned = []
    try:
        try:
            with interrupts_outside_finalizers():
                # The call may take long (a full collection in a large process): the time
                # that counts is from its end.
                finalize()
                returned.append(time.monotonic())
                _busy(2.0)
        except KeyboardInterrupt:
            return time.monotonic() - returned[0] if returned else 0.0
        return None
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize(
    "finalize",
    [
        _in_del,
        _in_weakref_callback,
        _in_weakref_finalize,
        _in_generator_closed_by_collection,
        _in_gc_callback,
    ],
)
def test_a_ctrl_c_handled_inside_a_finalizer_is_raised_outside_it(finalize, capfd):
    # Python drops an exception raised in a finalizer; distributed's Future.__del__ runs in
    # the campaign's main thread, so the signal can be handled there (seen: one Ctrl-C in
    # eight lost by the command).
    waited = _seconds_to_interrupt(signal.default_int_handler, finalize)
    assert waited is not None and waited < 0.5
    assert "Exception ignored" not in capfd.readouterr().err


def test_an_interrupt_due_when_the_block_ends_is_raised_by_the_block():
    # A local's finalizer runs as the function returns, inside the decorator: the
    # KeyboardInterrupt must come from the call, not later in the caller's code.
    @interrupts_outside_finalizers()
    def run() -> str:
        finalized = _Finalized()  # noqa: F841 - let go of as the frame goes
        return "result"

    hook = sys.unraisablehook
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            run()
        _busy(0.1)  # nothing comes after
    finally:
        signal.signal(signal.SIGINT, previous)
    assert sys.unraisablehook is hook


def test_the_command_s_handler_gets_the_interrupt_from_outside_the_finalizer_too():
    level = logging.getLogger("distributed").level
    try:
        waited = _seconds_to_interrupt(campaign_cli._interrupt)
    finally:
        logging.getLogger("distributed").setLevel(level)
    assert waited is not None and waited < 0.5
    # ...and remembers it, for a KeyboardInterrupt that a library might catch.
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

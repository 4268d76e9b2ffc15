"""Ctrl-C at the right moment: a run stopped between stretches of steps, a campaign's
interrupt never lost in a finalizer nor inside the local cluster's start.

Python runs a signal's handler in the main thread, at the next point where that thread checks
for signals, whatever it is running then. The context managers here (usable as decorators)
keep a handler's KeyboardInterrupt out of places where it would do harm. All act in the main
thread only, the one where Python runs handlers; elsewhere they do nothing.
"""

from __future__ import annotations

import _thread
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = [
    "Interrupted",
    "held_interrupts",
    "interrupts_outside_finalizers",
    "kept_on_interrupt",
    "stop_requests",
]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped a computation part-way; what it had done is kept.

    A KeyboardInterrupt, so code that does not know it stops as on any Ctrl-C.

    Parameters
    ----------
    result : object
        What the computation had done: a run's Dataset, or a comparison or a sweep of the
        runs so far, the last one up to the interrupt.
    message : str
        Where it stopped.
    """

    def __init__(self, result: Any, message: str) -> None:
        super().__init__(message)
        self.result = result


def kept_on_interrupt(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[Any, Any]:
    """``(fn(*args, **kwargs), None)``, or on :class:`Interrupted` ``(what it kept, it)``: the
    caller keeps the partial result and decides when to let the interrupt go on."""
    try:
        return fn(*args, **kwargs), None
    except Interrupted as stop:
        return stop.result, stop


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def held_interrupts() -> Iterator[None]:
    """Hold SIGINT and SIGTERM during the block and deliver them when it ends.

    A Ctrl-C that lands inside ``LocalCluster(...)`` leaves a half-started cluster that no one
    holds: nothing can close it, and distributed's exit hook then fails on it with a
    traceback after the command's own message. Held, the signal reaches its handler once the
    cluster exists and can be closed. A second signal during the block goes to its handler at
    once (a user who presses Ctrl-C again means it). Only Python-level handlers are replaced;
    ``SIG_DFL`` and ``SIG_IGN`` are left as they are.
    """
    if not _in_main_thread():
        yield
        return
    held: list[int] = []
    closing = False
    previous: dict[int, Any] = {}

    def hold(signum: int, frame: FrameType | None) -> None:
        # While the handlers are put back, a signal is only noted: it is delivered below.
        if held and not closing:
            held.clear()  # the first one goes with this one
            previous[signum](signum, frame)
            return
        held.append(signum)

    for sig in _SIGNALS:
        handler = signal.getsignal(sig)
        if callable(handler):
            previous[sig] = signal.signal(sig, hold)
    try:
        yield
    finally:
        closing = True
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        # In the main thread, raise_signal runs the restored handler before it returns.
        for sig in held[:1]:
            signal.raise_signal(sig)


@contextmanager
def stop_requests() -> Iterator[Callable[[], bool]]:
    """During the block, a first Ctrl-C (SIGINT) is noted instead of raised; the block asks.

    Yields a function that tells whether one came. A run's driver asks between its stretches of
    compiled steps and stops there with every step taken so far, where a KeyboardInterrupt
    raised after the compiled call returned could land before its result is stored, with the
    state already advanced. A second Ctrl-C goes to the previous handler at once (a user who
    presses it again means it). Outside the main thread, or when SIGINT has no Python handler
    (``SIG_IGN``, ``SIG_DFL``), nothing changes and the function always says no.
    """
    seen: list[int] = []
    if not _in_main_thread() or not callable(signal.getsignal(signal.SIGINT)):
        yield lambda: bool(seen)
        return

    def note(signum: int, frame: FrameType | None) -> None:
        if seen:
            previous(signum, frame)
            return
        seen.append(signum)

    previous = signal.signal(signal.SIGINT, note)
    try:
        yield lambda: bool(seen)
    finally:
        signal.signal(signal.SIGINT, previous)


@contextmanager
def interrupts_outside_finalizers() -> Iterator[None]:
    """During the block, a KeyboardInterrupt that a finalizer drops is raised again, outside.

    An exception raised in a finalizer (``__del__``, a weakref callback, a generator closed by
    the collector, a ``gc`` callback) is printed ("Exception ignored in ...") and dropped.
    distributed's ``Future.__del__`` runs in the main thread each time the caller lets go of a
    finished chunk's future, so a Ctrl-C whose handler ran there was lost: one time in eight
    in the command, which then finished the campaign (or, when the same signal had stopped
    the workers, waited for them for ever). Python reports each such exception to
    :func:`sys.unraisablehook`; during the block, a KeyboardInterrupt that reaches it is not
    printed, and SIGINT's handler runs again 10 ms later (or later still, until the main
    thread has left the hook), when the main thread is (most likely) out of the finalizer; if
    not, the same happens again. One still due when the block ends runs then, so it never
    reaches code after the block. Other reports go to the hook that was there before.
    """
    if not _in_main_thread():
        yield
        return
    previous = sys.unraisablehook
    lock = threading.Lock()
    state = {"due": False, "open": True, "in_hook": 0}

    def later() -> None:
        timer = threading.Timer(0.01, fire)
        timer.daemon = True
        timer.start()

    def fire() -> None:
        with lock:
            if not (state["open"] and state["due"]):
                return
            # Not while the main thread is still in the hook below: an exception raised
            # there is dropped too ("Exception ignored in sys.unraisablehook"), and was, when
            # a loaded machine kept the main thread in the hook's thread start for 10 ms.
            if state["in_hook"] == 0:
                state["due"] = False
                # Marks SIGINT as arrived; the main thread runs its handler at its next
                # check. Under the lock, which the block's end takes: a block ending now
                # raises the interrupt itself, rather than its caller's code after it.
                _thread.interrupt_main(signal.SIGINT)
                return
        later()

    def redeliver(unraisable: Any) -> None:
        # A plain store first (no call, so no handler can run before it); undone last,
        # whatever happens in between. The whole hook counts, the previous hook's printing of
        # another finalizer's error too (Python code, under rich's redirected stderr).
        state["in_hook"] += 1
        try:
            if not issubclass(unraisable.exc_type, KeyboardInterrupt):
                previous(unraisable)
                return
            # Not from here: this hook is itself called inside the finalizer's frame, where
            # a handler's exception would be dropped again.
            with lock:
                state["due"] = True
            later()
        finally:
            state["in_hook"] -= 1

    sys.unraisablehook = redeliver
    try:
        yield
    finally:
        # First the plain stores, which cannot run a handler; the lock's call can.
        sys.unraisablehook = previous
        state["open"] = False
        with lock:
            due, state["due"] = state["due"], False
        if due:
            _thread.interrupt_main(signal.SIGINT)

"""Ctrl-C during a campaign: never lost in a finalizer, held while the local cluster starts.

Python runs a signal's handler in the main thread, at the next point where that thread checks
for signals, whatever it is running then. Two places make that wrong for a campaign, and the
context managers here (both usable as decorators) keep a handler out of them.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = ["held_interrupts", "interrupts_outside_finalizers"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def held_interrupts() -> Iterator[None]:
    """Hold SIGINT and SIGTERM during the block and deliver them when it ends.

    A Ctrl-C that lands inside ``LocalCluster(...)`` leaves a half-started cluster that no one
    holds: nothing can close it, and distributed's exit hook then fails on it with a
    traceback after the command's own message. Held, the signal reaches its handler once the
    cluster exists and can be closed. A second signal during the block is not held (a user who
    presses Ctrl-C again means it). Only Python-level handlers are replaced, and only in the
    main thread, the one place where Python runs them; ``SIG_DFL`` and ``SIG_IGN`` are left
    as they are.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []

    def hold(signum: int, frame: FrameType | None) -> None:
        if held:
            raise KeyboardInterrupt
        held.append(signum)

    previous = _replace_handlers(lambda handler: hold)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        # In the main thread, raise_signal runs the restored handler before it returns.
        for sig in held[:1]:
            signal.raise_signal(sig)


def _in_finalizer(frame: FrameType | None) -> bool:
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


@contextmanager
def interrupts_outside_finalizers() -> Iterator[None]:
    """During the block, a SIGINT or SIGTERM handled inside a finalizer is delivered again.

    An exception raised in a finalizer is printed ("Exception ignored in ...") and dropped,
    and distributed's ``Future.__del__`` runs in the main thread each time the caller lets go
    of a finished chunk's future: a Ctrl-C handled there was lost, one time in eight in the
    command (which then finished the campaign, or waited for ever on workers the same signal
    had stopped). Its handler now runs again 10 ms later, outside. Python-level handlers
    only, in the main thread only.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def outside_finalizers(handler: Callable[[int, FrameType | None], Any]):
        def deliver(signum: int, frame: FrameType | None) -> None:
            if _in_finalizer(frame):
                threading.Timer(0.01, signal.raise_signal, (signum,)).start()
                return
            handler(signum, frame)

        return deliver

    previous = _replace_handlers(outside_finalizers)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _replace_handlers(make: Callable[[Any], Any]) -> dict[int, Any]:
    """Replace each Python-level handler of :data:`_SIGNALS` by ``make(handler)``; the old ones."""
    previous = {}
    for sig in _SIGNALS:
        handler = signal.getsignal(sig)
        if callable(handler):
            previous[sig] = signal.signal(sig, make(handler))
    return previous

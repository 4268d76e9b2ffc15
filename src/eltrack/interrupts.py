"""Ctrl-C held back while a step that cannot be cut short runs (the local cluster's start)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["held_interrupts"]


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

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(sig)
        if callable(handler):
            previous[sig] = signal.signal(sig, hold)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        # In the main thread, raise_signal runs the restored handler before it returns.
        for sig in held[:1]:
            signal.raise_signal(sig)

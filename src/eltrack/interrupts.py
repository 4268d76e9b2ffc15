"""Ctrl-C as a request to stop, noted by the signal's handler and acted on at safe points.

Python runs a signal's handler in the main thread, between two bytecodes of whatever it runs
then: a finalizer (whose exception Python drops), the middle of a file's write, a library's
start-up. So inside :func:`stop_requests` the handler raises nothing: it notes the request,
and the code asks at its safe points (between stretches of RK4 steps, between a campaign's
chunks and while it waits for them, between the files of a write) and stops there, with what
it has done. A second Ctrl-C raises KeyboardInterrupt at once, wherever the program is: a
user who presses it again means it, and each file is written whole or not at all
(:mod:`eltrack.atomic`), so the worst it leaves is a file missing.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = ["Interrupted", "kept_on_interrupt", "stop_requests"]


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


class _Requests:
    """The requests noted while the outermost block is open, and the handlers it replaced."""

    def __init__(self) -> None:
        self.seen: list[int] = []
        self.previous: dict[int, Any] = {}

    def __call__(self) -> bool:
        return bool(self.seen)


# The open block's requests; None outside any block. Blocks nest (a campaign's replay inside
# the campaign's own): an inner one shares the outer one's requests.
_open: _Requests | None = None


def _note(signum: int, frame: FrameType | None) -> None:
    requests = _open
    if requests is None or requests.seen:
        # Pressed again: to the handler the block replaced (Python's own raises
        # KeyboardInterrupt, here, at once); a signal whose action was the default one (a
        # SIGTERM's ends the process) raises KeyboardInterrupt, so that what is open is closed.
        previous = None if requests is None else requests.previous.get(signum)
        if not callable(previous):
            raise KeyboardInterrupt
        previous(signum, frame)
        return
    requests.seen.append(signum)


@contextmanager
def stop_requests(
    signals: Sequence[signal.Signals] = (signal.SIGINT,),
) -> Iterator[Callable[[], bool]]:
    """During the block, a first Ctrl-C (or another of ``signals``) is noted, not raised.

    Yields a function that tells whether one came, which the block asks at its safe points;
    it keeps its answer after the block. A second signal goes to the handler the block
    replaced, at once: Python's own SIGINT handler raises KeyboardInterrupt, and so does the
    block for a signal whose action was the default (SIGTERM's would end the process before
    what is open is closed). Blocks nest: an inner one shares the outer one's requests. The
    handlers the block replaced are put back when it ends. Only in the main thread
    (Python runs handlers there only), and only over a handler Python installed (SIGINT's),
    one of the program's own, or the default action of another signal (SIGTERM's); a signal
    that is ignored (``SIG_IGN``), or SIGINT with its default action, is left as it is.
    """
    global _open
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    outer = _open
    requests = outer if outer is not None else _Requests()
    installed: dict[int, Any] = {}
    for sig in signals:
        handler = signal.getsignal(sig)
        if handler is _note or handler in (signal.SIG_IGN, None):
            continue
        if sig == signal.SIGINT and handler is signal.SIG_DFL:
            continue
        installed[sig] = signal.signal(sig, _note)
        requests.previous.setdefault(sig, handler)
    _open = requests
    try:
        yield requests
    finally:
        _open = outer
        for sig, handler in installed.items():
            signal.signal(sig, handler)

"""Waiting for Dask futures with an ear for a stop request: a check between short waits.

distributed's own waits (``as_completed``'s iteration, ``Future.result``) return only when a
future has finished, so that a Ctrl-C noted meanwhile (:mod:`eltrack.interrupts`) would be
acted on only then: seconds later for a chunk, or never for one stuck in a worker.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

from distributed import as_completed

__all__ = ["POLL_S", "as_finished", "result_of"]

POLL_S = 0.1
"""Longest wait between two checks, in seconds."""


def as_finished(futures: Iterable[Any], check: Callable[[], None]) -> Iterator[Any]:
    """The futures as they finish; ``check()`` is called before each, and every
    :data:`POLL_S` while none has finished: it raises to stop."""
    finishing = as_completed(list(futures))
    while not finishing.is_empty():
        check()
        ready = finishing.next_batch(block=False)
        if not ready:
            # Woken by the next future to finish, as distributed's own iteration is.
            with finishing.thread_condition:
                finishing.thread_condition.wait(timeout=POLL_S)
            continue
        for fut in ready:
            check()
            yield fut


def result_of(future: Any, check: Callable[[], None]) -> Any:
    """``future.result()``, with ``check()`` called while it is awaited."""
    for _ in as_finished([future], check):
        pass
    return future.result()

"""One compiler per cached kernel across processes: the others wait and load its result.

A campaign's Dask workers, a command's subprocess and the processes of a parallel test run
start with the same compositions to compile. From an empty numba cache each compiled the same
kernel at the same time (20-25 s each, several sharing the cores). Around the first compile of
a disk-cached kernel in a process, :func:`compiling` takes an exclusive lock on a file named
for the kernel in its cache directory: the first process compiles and writes the cache entry;
the others wait on the lock, then find the entry and load it (a second or less).

The lock is advisory (``fcntl.flock``) and held by an open file, so a process that dies while
compiling releases it. Where ``fcntl`` does not exist (Windows) no lock is taken and each
process compiles for itself, as numba does.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from numba.core.caching import NullCache

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["compiling"]


def _lock_path(dispatcher: Any) -> str | None:
    cache = getattr(dispatcher, "_cache", None)
    if cache is None or isinstance(cache, NullCache):
        return None
    # The kernel's qualified name carries its composition's digest (eltrack._jit.specialize):
    # one lock per cache entry, shared by every process that would compute the same entry.
    folder = getattr(cache, "_cache_path", None) or tempfile.gettempdir()
    name = dispatcher.py_func.__qualname__.replace("<", "").replace(">", "")
    return os.path.join(folder, f"{dispatcher.py_func.__module__}.{name}.compile-lock")


@contextmanager
def compiling(dispatcher: Any) -> Iterator[None]:
    """Hold the kernel's compile lock while the body compiles or loads ``dispatcher``.

    Parameters
    ----------
    dispatcher : numba Dispatcher
        A kernel not yet compiled in this process. Without a disk cache (a closure over a
        user's kernel, a Python model) or once compiled here, no lock is taken.
    """
    path = _lock_path(dispatcher) if fcntl is not None and not dispatcher.signatures else None
    if path is None:
        yield
        return
    try:
        handle = open(path, "a+b")  # noqa: SIM115 - held until the body ends
    except OSError:
        # A cache folder numba can write but this process cannot lock in: compile unlocked.
        yield
        return
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        yield
    finally:
        handle.close()

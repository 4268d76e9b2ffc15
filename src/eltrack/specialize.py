"""Compile one template function per composition of kernels, with an on-disk cache.

Numba compiles a function that calls other jitted functions through its globals, and it can
cache that on disk; a closure over dispatchers cannot be cached (numba hashes the pickled
closure cells, and a dispatcher pickles with a per-process id). The closed loop therefore
writes its drivers once as module-level templates that name their components as globals,
and :func:`specialize` makes a copy of a template whose globals bind those names to one
composition's kernels and integer sizes (numba reads globals as compile-time constants, so
loops over n unroll as they would in hand-written code).

The copy's qualified name carries a digest of everything it was specialized with: the
kernels' qualified names, the source text of the modules that define them, the constants,
and the source text of the whole eltrack package (a template also reaches helpers through
its own module's globals, e.g. the law's linear algebra, and numba checks only the stamp of
the file that holds the template). That keeps one cache file per composition and makes any
edit of eltrack, or of a user's module that defines a kernel, produce a new name, so a stale
cache entry is never loaded. Compositions with kernels that
are not importable module-level functions (closures, a user's interactive code) are compiled
without the disk cache.
"""

from __future__ import annotations

import hashlib
import inspect
import sys
import types
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = ["cacheable", "reaches_only", "specialize"]


def _importable(fn: Any) -> bool:
    py = getattr(fn, "py_func", fn)
    module = sys.modules.get(getattr(py, "__module__", ""), None)
    qualname = getattr(py, "__qualname__", "")
    return module is not None and "<locals>" not in qualname and hasattr(module, "__file__")


def reaches_only(fn: Any, accept: Callable[[Any], bool], seen: set[int] | None = None) -> bool:
    """Whether ``accept`` holds for ``fn`` and for every compiled function its code names
    through its globals, all the way down."""
    if not accept(fn):
        return False
    seen = set() if seen is None else seen
    py = fn.py_func
    for name in py.__code__.co_names:
        value = py.__globals__.get(name)
        if hasattr(value, "py_func") and id(value) not in seen:
            seen.add(id(value))
            if not reaches_only(value, accept, seen):
                return False
    return True


def cacheable(kernels: tuple[Any, ...]) -> bool:
    """Whether every kernel is a numba dispatcher of an importable module-level function, and
    so is every compiled function it names, all the way down.

    The digest of a specialized copy names its kernels by qualified name and module source. A
    kernel specialized in turn over run-time functions (computed torque over a closure) has an
    importable name of its own while what it calls does not: two different models would then
    share one cache entry. (A Python model's kernels are module-level, and find the model by
    its key at run time: :mod:`eltrack.plants.bridge`.)
    """
    seen: set[int] = set()
    return all(reaches_only(k, _importable_dispatcher, seen) for k in kernels)


def _importable_dispatcher(fn: Any) -> bool:
    return hasattr(fn, "py_func") and _importable(fn)


@lru_cache(maxsize=1)
def _package_digest() -> bytes:
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.digest()


def _digest(namespace: dict[str, Any]) -> str:
    h = hashlib.sha256(_package_digest())
    sources: set[str] = set()
    for key in sorted(namespace):
        value = namespace[key]
        py = getattr(value, "py_func", value)
        if callable(py):
            h.update(f"{key}={py.__module__}.{py.__qualname__};".encode())
            try:
                sources.add(inspect.getsourcefile(py) or "")
            except TypeError:
                sources.add("")
        else:
            h.update(f"{key}={value!r};".encode())
    for path in sorted(sources):
        if path:
            with open(path, "rb") as fh:
                h.update(fh.read())
    return h.hexdigest()[:16]


def specialize(template: Any, namespace: dict[str, Any]) -> Any:
    """A copy of ``template`` whose globals are overridden by ``namespace``.

    Parameters
    ----------
    template : function
        A module-level function.
    namespace : dict
        Global names to bind (kernels, constants).

    Returns
    -------
    function
        A plain Python function, ready for ``numba.njit``; its ``__qualname__`` is unique to
        the namespace (see the module docstring).
    """
    glb = dict(template.__globals__)
    glb.update(namespace)
    fn = types.FunctionType(
        template.__code__, glb, template.__name__, template.__defaults__, template.__closure__
    )
    fn.__qualname__ = f"{template.__qualname__}_{_digest(namespace)}"
    fn.__module__ = template.__module__
    fn.__doc__ = template.__doc__
    return fn

"""Compile one template function per composition of kernels, with an on-disk cache.

Numba compiles a function that calls other jitted functions through its globals, and it can
cache that on disk; a closure over dispatchers cannot be cached (numba hashes the pickled
closure cells, and a dispatcher pickles with a per-process id). The closed loop therefore
writes its drivers once as module-level templates that name their components as globals,
and :func:`specialize` makes a copy of a template whose globals bind those names to one
composition's kernels and integer sizes (numba reads globals as compile-time constants, so
loops over n unroll as they would in hand-written code).

Cache keys. Numba checks only the stamp of the file that holds the template, so the copy's
qualified name carries a digest of what its machine code can depend on: the source files of
every function the template reaches through its globals, closures and module attributes, all
the way down (the kernels it is specialized with, the law's linear algebra, the bridge to a
Python model, a user's module), the values of the constants it reads and of every name the
specialization binds, and the versions of Python, NumPy, numba and llvmlite with the host
CPU's name and features. An edit of one file recompiles only the compositions whose code comes
from it, and a stale cache entry is never loaded. Compositions with kernels that are not
importable module-level functions (closures, a user's interactive code) are compiled without
the disk cache.

Placeholders. A template's module binds each name that :func:`specialize` must supply to
:data:`UNBOUND`; specializing a template that reads one left unbound is an error that names it.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import platform
import sys
import types
from collections.abc import Callable, Iterator
from functools import cache
from typing import Any

import llvmlite
import llvmlite.binding as llvm
import numba
import numpy as np

from .inline_copies import install as _install_inline_copies

__all__ = ["UNBOUND", "cacheable", "reaches_only", "specialize"]

# Before any composition compiles (inline_copies says why).
_install_inline_copies()


class _Unbound:
    """The value of a template's global that :func:`specialize` must bind."""

    _instance: _Unbound | None = None

    def __new__(cls) -> _Unbound:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "UNBOUND"

    def __reduce__(self) -> str:
        return "UNBOUND"


UNBOUND: Any = _Unbound()
"""Placeholder for a template's global that each specialization binds (a size, a kernel)."""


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
    its key at run time: :mod:`eltrack._jit.bridge`.)
    """
    seen: set[int] = set()
    return all(reaches_only(k, _importable_dispatcher, seen) for k in kernels)


def _importable_dispatcher(fn: Any) -> bool:
    return hasattr(fn, "py_func") and _importable(fn)


# Code from these packages is covered by their versions in the digest.
_VERSIONED = frozenset({"numpy", "numba", "llvmlite", "builtins", "math", "cmath", "operator"})


@cache
def _environment() -> bytes:
    return "|".join(
        (
            platform.python_version(),
            np.__version__,
            numba.__version__,
            llvmlite.__version__,
            llvm.get_host_cpu_name(),
            llvm.get_host_cpu_features().flatten(),
        )
    ).encode()


def _file_digest(path: str) -> bytes:
    stat = os.stat(path)
    return _file_content_digest(path, stat.st_mtime_ns, stat.st_size)


@cache
def _file_content_digest(path: str, mtime_ns: int, size: int) -> bytes:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).digest()


def _names(code: types.CodeType) -> Iterator[str]:
    yield from code.co_names
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _names(const)


def _python_function(value: Any) -> types.FunctionType | None:
    """The Python function behind a dispatcher, an intrinsic or a plain function."""
    for candidate in (getattr(value, "py_func", None), getattr(value, "_defn", None), value):
        if isinstance(candidate, types.FunctionType):
            return candidate
    return None


def _constant(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"array{value.dtype.str}{value.shape}:{hashlib.sha256(value.tobytes()).hexdigest()}"
    return repr(value)


class _Reach:
    """The sources and constants a template's machine code can depend on."""

    def __init__(self) -> None:
        self.files: set[str] = set()
        self.constants: list[str] = []
        self.seen: set[int] = set()

    def function(self, fn: types.FunctionType, glb: dict[str, Any]) -> None:
        if id(fn) in self.seen:
            return
        self.seen.add(id(fn))
        try:
            self.files.add(inspect.getsourcefile(fn) or "")
        except TypeError:
            self.files.add("")
        label = f"{fn.__module__}.{fn.__qualname__}"
        for cell in fn.__closure__ or ():
            try:
                self.value(f"{label}<cell>", cell.cell_contents)
            except ValueError:  # an empty cell
                continue
        names = set(_names(fn.__code__))
        for name in sorted(names):
            if name in glb:
                value = glb[name]
                if isinstance(value, types.ModuleType):
                    self.module(value, names)
                else:
                    self.value(f"{label}:{name}", value)

    def module(self, module: types.ModuleType, names: set[str]) -> None:
        if module.__name__.partition(".")[0] in _VERSIONED:
            return
        for name in sorted(names):
            value = getattr(module, name, None)
            if value is not None and not isinstance(value, types.ModuleType):
                self.value(f"{module.__name__}.{name}", value)

    def value(self, label: str, value: Any) -> None:
        fn = _python_function(value)
        if fn is not None:
            if fn.__module__.partition(".")[0] not in _VERSIONED:
                self.constants.append(f"{label}={fn.__module__}.{fn.__qualname__}")
                self.function(fn, fn.__globals__)
        elif not isinstance(value, type) or value.__module__ not in _VERSIONED:
            self.constants.append(f"{label}={_constant(value)}")


def _digest(template: types.FunctionType, glb: dict[str, Any], namespace: dict[str, Any]) -> str:
    reach = _Reach()
    reach.function(template, glb)
    # Every binding counts, read by the template or not: a caller may bind a name only to
    # tell two compilations apart that differ in their options (a parallel and a serial batch
    # kernel of one template), which numba's cache index does not record.
    for key in sorted(namespace):
        reach.value(f"namespace:{key}", namespace[key])
    h = hashlib.sha256(_environment())
    for entry in reach.constants:
        h.update(entry.encode())
        h.update(b";")
    for path in sorted(reach.files):
        h.update(path.rpartition("/")[2].encode())
        if path:
            h.update(_file_digest(path))
    return h.hexdigest()[:16]


def _unbound(code: types.CodeType, glb: dict[str, Any]) -> list[str]:
    return sorted({name for name in _names(code) if glb.get(name) is UNBOUND})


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
        what its compiled code depends on (see the module docstring).

    Raises
    ------
    TypeError
        If the template reads a placeholder (:data:`UNBOUND`) that ``namespace`` leaves unbound.
    """
    glb = dict(template.__globals__)
    glb.update(namespace)
    missing = _unbound(template.__code__, glb)
    if missing:
        raise TypeError(
            f"{template.__module__}.{template.__qualname__}: placeholder(s) "
            f"{', '.join(missing)} not bound by the specialization"
        )
    fn = types.FunctionType(
        template.__code__, glb, template.__name__, template.__defaults__, template.__closure__
    )
    fn.__qualname__ = f"{template.__qualname__}_{_digest(fn, glb, namespace)}"
    fn.__module__ = template.__module__
    fn.__doc__ = template.__doc__
    return fn

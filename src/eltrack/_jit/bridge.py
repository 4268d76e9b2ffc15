"""Calls from compiled kernels into a model written in Python, through one C callback.

A plant whose terms are computed by the interpreter (plain numpy functions, a rigid-body
library) is still simulated by the compiled closed loop: its kernels call one C function, a
``ctypes`` callback made once per process and known to the JIT linker by a symbol name, which
looks the model up by a key and evaluates it on views of the kernel's own arrays. The key
travels in the plant's parameter vector (its last entry), not as a compile-time constant, and
the callback is linked by name, not by address, so the kernels are ordinary module-level
functions and the closed loop over any such model is compiled once and cached on disk like a
built-in plant's. Keys are random 52-bit integers: a plant's parameters carried to another
process (a pickled plant) name no model there, and the call fails cleanly. The callback takes
the GIL for the call and releases it after; the kernels themselves run without it.

A model that raises cannot unwind compiled code through a C frame: the callback returns a
nonzero code, the kernel fills what it asked for with NaN (so the run stops at that step, as
for any non-finite force or state), and the exception goes into a journal, with the thread
that made the call. The simulator reads the journal after each compiled call (:func:`mark`,
:func:`raised_since`) and turns a stop into "a model raised", with the exception.
"""

from __future__ import annotations

import ctypes
import itertools
import secrets
import threading
import weakref
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
from llvmlite import binding, ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = [
    "CORIOLIS",
    "DISTURBANCE",
    "EVALUATE",
    "GRAVITY",
    "INERTIA",
    "ModelRaise",
    "call_model",
    "calls_python",
    "is_caller",
    "mark",
    "parameters",
    "raised_since",
    "reraised",
    "hold",
    "register",
    "unregister",
]

# What the kernel asks for; the callback's first argument.
EVALUATE, INERTIA, CORIOLIS, GRAVITY, DISTURBANCE = range(5)

_PROTOTYPE = ctypes.CFUNCTYPE(
    ctypes.c_int,
    ctypes.c_int64,  # what: EVALUATE, INERTIA, CORIOLIS, GRAVITY or DISTURBANCE
    ctypes.c_double,  # the model's key
    ctypes.c_double,  # t (EVALUATE, DISTURBANCE) or the view's uncertainty factor
    ctypes.c_void_p,  # x (EVALUATE) or p
    ctypes.c_void_p,  # v (CORIOLIS)
    ctypes.c_void_p,  # buf (EVALUATE) or the view's output
)


@dataclass(frozen=True)
class ModelRaise:
    """One exception raised by a Python model inside a compiled call."""

    seq: int
    thread: int
    exception: BaseException


_models: dict[int, Any] = {}
_journal: deque[ModelRaise] = deque(maxlen=256)
_seq = itertools.count(1)
_last = 0
# Views of the kernels' buffers by (address, size). A kernel passes the same few buffers again
# and again (numba's allocator reuses them), and building a view costs more than most models'
# arithmetic; a view is only ever used during a call, while the kernel guarantees the memory.
_views: dict[tuple[int, int], np.ndarray] = {}
# How many live objects hold each model (see hold).
_holders: dict[int, int] = {}
_holders_lock = threading.RLock()
_MAX_VIEWS = 4096


def _view(address: int, size: int) -> np.ndarray:
    view = _views.get((address, size))
    if view is None:
        if len(_views) >= _MAX_VIEWS:
            _views.clear()
        view = np.ctypeslib.as_array((ctypes.c_double * size).from_address(address))
        _views[(address, size)] = view
    return view


def _record(exc: BaseException) -> None:
    global _last
    _last = next(_seq)
    _journal.append(ModelRaise(_last, threading.get_ident(), exc))


def _dispatch(what: int, key: float, s: float, a: int, b: int, out: int) -> int:
    # No exception may leave a ctypes callback (it would be printed and the call would return
    # 0 as if it had worked): every one is recorded, and the kernel is told.
    try:
        model = _models.get(int(key))
        if model is None:
            raise RuntimeError(
                f"no Python model has the key {int(key)} in this process: the plant that "
                "registered it was collected (a copy of its parameters outlived it), or the "
                "parameters came from another process (build plants where they run)"
            )
        n = model.n
        if what == EVALUATE:
            model.evaluate(s, _view(a, 2 * n), _view(out, n * n + 3 * n))
        elif what == INERTIA:
            model.inertia_into(_view(a, n), s, _view(out, n * n))
        elif what == CORIOLIS:
            model.coriolis_into(_view(a, n), _view(b, n), s, _view(out, n * n))
        elif what == GRAVITY:
            model.gravity_into(_view(a, n), s, _view(out, n))
        elif what == DISTURBANCE:
            model.disturbance_into(s, _view(out, n))
        else:  # pragma: no cover - the kernels pass the constants above
            raise RuntimeError(f"unknown model call {what}")
    except BaseException as exc:  # noqa: BLE001 - a user's model may raise anything
        _record(exc)
        return 1
    return 0


_CALLBACK = _PROTOTYPE(_dispatch)
# The kernels call this symbol; the JIT linker resolves it in each process, to that process's
# callback (numba resolves its own runtime's functions in the same way), so code loaded from
# the disk cache calls the right one.
SYMBOL = "eltrack_python_model_call"
binding.add_symbol(SYMBOL, ctypes.cast(_CALLBACK, ctypes.c_void_p).value)


def register(model: Any) -> int:
    """Register ``model`` for the callback; its key (see :func:`parameters`)."""
    key = secrets.randbits(52)  # exact in a float64
    while key in _models or key == 0:
        key = secrets.randbits(52)
    _models[key] = model
    return key


def parameters(key: int) -> list[float]:
    """The entry a bridged plant's parameter vector ends with: the model's key."""
    return [float(key)]


def hold(key: int, owner: Any) -> None:
    """Keep the model of ``key`` registered while ``owner`` lives (and every other holder).

    Every plant over the model holds it (``Plant.__post_init__``, which a copy or a
    ``dataclasses.replace`` also runs), so a copy that outlives the plant it came from still
    names a model. A key with no model here (a plant unpickled in another process) is left
    as it is: its call fails there with a message.
    """
    with _holders_lock:
        if key not in _models:
            return
        _holders[key] = _holders.get(key, 0) + 1
    weakref.finalize(owner, _release, key)


def _release(key: int) -> None:
    # A finalizer may run in any thread, and inside hold() of the same thread (a collection
    # during it): hence a reentrant lock.
    with _holders_lock:
        left = _holders.get(key, 0) - 1
        if left > 0:
            _holders[key] = left
        else:
            _holders.pop(key, None)
            _models.pop(key, None)


def unregister(key: int) -> None:
    """Forget a model whose plant was never made."""
    with _holders_lock:
        _holders.pop(key, None)
        _models.pop(key, None)


_callers: set[int] = set()


def calls_python(kernel: Any) -> Any:
    """Mark a compiled kernel as one that calls a Python model back (a decorator): the closed
    loop keeps numba's runtime and heap views wherever such a kernel can be reached."""
    _callers.add(id(kernel))
    return kernel


def is_caller(kernel: Any) -> bool:
    """Whether ``kernel`` was marked by :func:`calls_python`."""
    return id(kernel) in _callers


def mark() -> int:
    """The journal's position now; pass it to :func:`raised_since` after a compiled call."""
    return _last


def raised_since(position: int, this_thread: bool = True) -> list[ModelRaise]:
    """The models' exceptions recorded after ``position``: those raised in calls made from
    this thread (a serial kernel runs its callbacks in the calling thread), or from any."""
    if _last == position:
        return []
    me = threading.get_ident()
    found = [r for r in list(_journal) if r.seq > position and (not this_thread or r.thread == me)]
    for r in found:
        # A KeyboardInterrupt (a second Ctrl-C, while the model's Python code ran in the main
        # thread) or a SystemExit is not the model's failure: it goes on up, as if the model
        # had been called from Python.
        if not isinstance(r.exception, Exception):
            raise r.exception
    return found


@contextmanager
def reraised() -> Iterator[None]:
    """On leaving, raise again the first exception a Python model raised in this thread in
    the block (compiled code could not carry it): around a compiled call made from Python."""
    position = _last
    yield
    raised = raised_since(position)
    if raised:
        raise raised[0].exception


@intrinsic
def _call(typingctx, what, key, s, a, b, out):
    sig = types.int32(types.int64, types.float64, types.float64, a, b, out)

    def codegen(context, builder, signature, args):
        what_v, key_v, s_v, a_v, b_v, out_v = args
        void_p = ir.IntType(8).as_pointer()
        data = []
        for ty, value in zip(signature.args[3:], (a_v, b_v, out_v), strict=True):
            arr = context.make_array(ty)(context, builder, value)
            data.append(builder.bitcast(arr.data, void_p))
        fnty = ir.FunctionType(
            ir.IntType(32),
            [ir.IntType(64), ir.DoubleType(), ir.DoubleType(), void_p, void_p, void_p],
        )
        fn = cgutils.get_or_insert_function(builder.module, fnty, SYMBOL)
        return builder.call(fn, [what_v, key_v, s_v, *data])

    return sig, codegen


@njit(inline="always")
def call_model(params, what, s, a, b, out):
    """Call the model whose key ends ``params`` (compiled code only).

    ``a``, ``b`` and ``out`` must be C-contiguous float64 arrays of the sizes the call reads
    and writes. Returns 0, or nonzero when the model raised (its exception is in the journal).
    """
    return _call(np.int64(what), params[params.shape[0] - 1], s, a, b, out)

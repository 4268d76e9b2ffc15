"""Euler-Lagrange models written in Python, called back from the compiled loop.

A :class:`PythonModel` (a user's class, a rigid-body library's, or :class:`FunctionModel` over
plain numpy functions) is evaluated by the interpreter once per right-hand side, through the C
callback of :mod:`eltrack._jit.bridge`; the controller and the integrator stay compiled. The
kernels here are the same for every such model (its key is in the plant's parameters), so the
closed loop over one is cached on disk too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from .._jit import bridge
from .._jit.specialize import specialize
from .base import real_array
from .el_dynamics import F_D, F_G, F_V, el_acceleration

__all__ = [
    "FunctionModel",
    "PYTHON_MODEL_KERNELS",
    "PythonModel",
    "python_model_coriolis",
    "python_model_disturbance",
    "python_model_gravity",
    "python_model_inertia",
    "python_model_rhs",
]


class PythonModel:
    """EL terms evaluated by the interpreter, called back from the compiled kernels.

    Subclasses set ``n`` and ``name`` and implement :meth:`inertia`, :meth:`coriolis`,
    :meth:`gravity` (and :meth:`disturbance` when there is one). :meth:`evaluate` is what the
    compiled plant calls once per right-hand side; override it when the terms share work (one
    library call for several of them).

    Methods may be called from several threads of a batch at once (each call holds the GIL,
    but the interpreter may switch threads between bytecodes): keep per-call state local.
    """

    n: int = 0
    name: str = "python"
    _has_disturbance: bool | None = None

    @property
    def has_disturbance(self) -> bool:
        """Whether ``d(t)`` is evaluated: as set, or else whether the class overrides
        :meth:`disturbance`."""
        if self._has_disturbance is not None:
            return self._has_disturbance
        return type(self).disturbance is not PythonModel.disturbance

    @has_disturbance.setter
    def has_disturbance(self, value: bool) -> None:
        self._has_disturbance = bool(value)

    def inertia(self, p: np.ndarray) -> np.ndarray:
        """``D(p)``, shape (n, n)."""
        raise NotImplementedError

    def coriolis(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``V(p, v)``, shape (n, n), damping included."""
        raise NotImplementedError

    def gravity(self, p: np.ndarray) -> np.ndarray:
        """``G(p)``, shape (n,)."""
        raise NotImplementedError

    def disturbance(self, t: float) -> np.ndarray:
        """``d(t)`` of eq. (1), shape (n,); zero unless overridden."""
        return np.zeros(self.n)

    def evaluate(self, t: float, x: np.ndarray, buf: np.ndarray) -> None:
        """Fill ``buf = [D (row-major) | V v | G | d]`` at time ``t`` and state ``x = [p; v]``.

        ``x`` and ``buf`` are views of the simulator's memory, valid only during the call:
        copy what must outlive it, and never keep a reference.
        """
        n = self.n
        nn = n * n
        p = np.array(x[:n])
        v = np.array(x[n : 2 * n])
        D = _checked(self.inertia(p), (n, n), self.name, "inertia", t=t)
        V = _checked(self.coriolis(p, v), (n, n), self.name, "coriolis", t=t)
        buf[:nn] = D.ravel()
        buf[nn : nn + n] = V @ v
        buf[nn + n : nn + 2 * n] = _checked(self.gravity(p), (n,), self.name, "gravity", t=t)
        if self.has_disturbance:
            d = _checked(self.disturbance(t), (n,), self.name, "disturbance", t=t)
            buf[nn + 2 * n :] = d
        else:
            buf[nn + 2 * n :] = 0.0

    # Checked as evaluate's terms are: a wrong shape would broadcast into ``out`` silently.
    def inertia_into(self, p: np.ndarray, factor: float, out: np.ndarray) -> None:
        """``out = factor * D(p)`` flat (the EL view's ``inertia`` kernel)."""
        n = self.n
        p = np.array(p)
        D = _checked(self.inertia(p), (n, n), self.name, "inertia", p=p)
        out[:] = factor * D.ravel()

    def coriolis_into(self, p: np.ndarray, v: np.ndarray, factor: float, out: np.ndarray) -> None:
        """``out = factor * V(p, v)`` flat (the EL view's ``coriolis`` kernel)."""
        n = self.n
        p, v = np.array(p), np.array(v)
        V = _checked(self.coriolis(p, v), (n, n), self.name, "coriolis", p=p, v=v)
        out[:] = factor * V.ravel()

    def gravity_into(self, p: np.ndarray, factor: float, out: np.ndarray) -> None:
        """``out = factor * G(p)`` (the EL view's ``gravity`` kernel)."""
        p = np.array(p)
        G = _checked(self.gravity(p), (self.n,), self.name, "gravity", p=p)
        out[:] = factor * G

    def disturbance_into(self, t: float, out: np.ndarray) -> None:
        """``out = d(t)``, the model's own disturbance (zero without one), the plant's
        ``disturbance`` kernel."""
        if self.has_disturbance:
            out[:] = _checked(self.disturbance(t), (self.n,), self.name, "disturbance", t=t)
        else:
            out[:] = 0.0


def _checked(
    value: Any,
    shape: tuple[int, ...],
    plant: str,
    what: str,
    t: float | None = None,
    p: np.ndarray | None = None,
    v: np.ndarray | None = None,
) -> np.ndarray:
    """``value`` as a float64 array of ``shape``, or a ValueError naming the term and where
    (``at t = 1.2 s`` or ``at p = [...]``, ``v = [...]``)."""
    try:
        arr = real_array(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"plant {plant!r}: {what} returned {type(value).__name__} {_where(t, p, v)}, not an "
            "array of real numbers"
        ) from None
    if arr.shape != shape:
        raise ValueError(
            f"plant {plant!r}: {what} returned shape {arr.shape} {_where(t, p, v)}, "
            f"expected {shape}"
        )
    return arr


def _where(t: float | None, p: np.ndarray | None, v: np.ndarray | None) -> str:
    # Formatted only for a message: an array's text costs about 70 us, and the checks run at
    # every call of the model.
    if t is not None:
        return f"at t = {t:.6g} s"
    return f"at p = {p}" + ("" if v is None else f", v = {v}")


class FunctionModel(PythonModel):
    """A :class:`PythonModel` from the user's functions (plain numpy, or jitted ones run
    from the interpreter), in either form of :func:`function_form`."""

    def __init__(
        self,
        n: int,
        inertia: Callable,
        coriolis: Callable,
        gravity: Callable,
        disturbance: Callable | None = None,
        name: str = "el",
        form: str = "return",
    ) -> None:
        self.n = int(n)
        self.name = name
        self._inertia = inertia
        self._coriolis = coriolis
        self._gravity = gravity
        self._disturbance = disturbance
        self.has_disturbance = disturbance is not None
        self._inplace = form == "inplace"

    def _written(self, fn: Callable, shape: tuple[int, ...], *args: Any) -> np.ndarray:
        # NaN-filled, so an entry the function forgets to write is caught as not finite.
        out = np.full(shape, np.nan)
        fn(*args, out)
        return out

    def inertia(self, p: np.ndarray) -> np.ndarray:
        n = self.n
        return self._written(self._inertia, (n, n), p) if self._inplace else self._inertia(p)

    def coriolis(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        n = self.n
        if self._inplace:
            return self._written(self._coriolis, (n, n), p, v)
        return self._coriolis(p, v)

    def gravity(self, p: np.ndarray) -> np.ndarray:
        return self._written(self._gravity, (self.n,), p) if self._inplace else self._gravity(p)

    def disturbance(self, t: float) -> np.ndarray:
        if self._disturbance is None:
            return np.zeros(self.n)
        if self._inplace:
            return self._written(self._disturbance, (self.n,), t)
        return self._disturbance(t)


@njit(inline="always")
def _contiguous(a):
    # The callback reads plain memory: a slice of a work array is copied first.
    c = np.empty(a.shape[0])
    for i in range(a.shape[0]):
        c[i] = a[i]
    return c


@njit(inline="always")
def _nan_unless(ok, out):
    # A model that raised gave nothing: NaN stops the run at this step, as a non-finite
    # force or state does, and the simulator names the exception (eltrack._jit.bridge).
    if ok != 0:
        for i in range(out.shape[0]):
            out[i] = np.nan


def _python_model_rhs_template(t, x, tau, params, xdot):
    """Right-hand side of a plant whose model is Python code (:mod:`.bridge`)."""
    n = x.shape[0] // 2
    # NaN-filled: a model's evaluate that leaves an entry unwritten stops the run.
    buf = np.full(n * n + 3 * n, np.nan)
    xc = _contiguous(x)
    _nan_unless(bridge.call_model(params, bridge.EVALUATE, t, xc, xc, buf), buf)
    el_acceleration(t, x, tau, params, buf, n, xdot)


def _python_model_inertia_template(p, params, out):
    """``f_D D(p)`` (flat) of a Python model."""
    n = p.shape[0]
    res = np.full(n * n, np.nan)
    pc = _contiguous(p)
    _nan_unless(bridge.call_model(params, bridge.INERTIA, params[F_D], pc, pc, res), res)
    for i in range(n * n):
        out[i] = res[i]


def _python_model_coriolis_template(p, v, params, out):
    """``f_V V(p, v)`` (flat) of a Python model."""
    n = p.shape[0]
    res = np.full(n * n, np.nan)
    pc = _contiguous(p)
    vc = _contiguous(v)
    _nan_unless(bridge.call_model(params, bridge.CORIOLIS, params[F_V], pc, vc, res), res)
    for i in range(n * n):
        out[i] = res[i]


def _python_model_gravity_template(p, params, out):
    """``f_G G(p)`` of a Python model."""
    n = p.shape[0]
    res = np.full(n, np.nan)
    pc = _contiguous(p)
    _nan_unless(bridge.call_model(params, bridge.GRAVITY, params[F_G], pc, pc, res), res)
    for i in range(n):
        out[i] = res[i]


def _python_model_disturbance_template(t, params, out):
    """``d(t)`` of a Python model (its own, without the parametric part)."""
    n = out.shape[0]
    res = np.full(n, np.nan)
    _nan_unless(bridge.call_model(params, bridge.DISTURBANCE, t, res, res, res), res)
    for i in range(n):
        out[i] = res[i]


# One set of compiled kernels for every Python model: each plant's parameters say which model.
# Specialized over nothing, for the digest of what they reach in their names
# (eltrack._jit.specialize): numba checks only the stamp of this file, and an edit of the
# calling convention in bridge.py must not load a cached kernel that calls the model the old way.
PYTHON_MODEL_KERNELS = tuple(
    bridge.calls_python(njit(cache=True)(specialize(template, {})))
    for template in (
        _python_model_rhs_template,
        _python_model_inertia_template,
        _python_model_coriolis_template,
        _python_model_gravity_template,
        _python_model_disturbance_template,
    )
)
(
    python_model_rhs,
    python_model_inertia,
    python_model_coriolis,
    python_model_gravity,
    python_model_disturbance,
) = PYTHON_MODEL_KERNELS

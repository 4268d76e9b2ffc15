"""References written by the user as a Python function (``reference.kind = "python"``).

The function is ``f(t, **options)`` and returns ``(p_d, p_d', p_d'')`` at time ``t``: three
arrays of n entries, or one array of shape (3, n). Options are real numbers, passed by name.
A scenario names the module as plants do (:mod:`eltrack.plants.user`: a ``.py`` path, its
folder importable, or an importable module name).

Execution follows the function: a ``numba.njit`` function is called from a compiled kernel
specialized over it (the options in the reference's parameters, so a campaign that varies them
compiles once); a plain Python function is called back from the compiled loop through the
C callback of :mod:`eltrack._jit.bridge`, as an interpreted plant is, at about a microsecond
per call.

At load time the derivatives are checked against central differences
(:func:`check_derivatives`): a function whose ``p_d'`` is not the derivative of its ``p_d``,
or whose ``p_d''`` is not that of its ``p_d'``, is a ValueError naming the coordinate, the
derivative, the time and both values.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from .._jit import bridge
from .._jit.specialize import UNBOUND, cacheable, specialize
from ..plants.base import real_array
from ..plants.user import load_user_module, user_function
from .base import Reference

__all__ = ["check_derivatives", "load_python_reference", "python_reference"]


# --- the compiled form ----------------------------------------------------------------------

N = N_OPTIONS = USER_FUNCTION = UNBOUND


def _compiled_template(t, params, out):
    """``[p_d, p_d', p_d'']`` from a compiled user function; options are ``params``."""
    res = USER_FUNCTION(t, *to_fixed_tuple(params[:N_OPTIONS], N_OPTIONS))
    # Checked at load time, but a function may return another shape later: never read
    # past what it gave (the kernels index without bounds checks); NaN stops the run.
    if len(res) != 3 or res[0].shape[0] != N or res[1].shape[0] != N or res[2].shape[0] != N:
        for i in range(3 * N):
            out[i] = np.nan
        return
    for i in range(N):
        out[i] = res[0][i]
        out[N + i] = res[1][i]
        out[2 * N + i] = res[2][i]


# One kernel per function, size and number of options: building the same reference again (a
# campaign's next run) reuses it, and with it the compiled closed loop.
_COMPILED: dict[tuple[Any, int, int], Any] = {}


def _compiled_kernel(fn: Any, n: int, n_options: int) -> Any:
    key = (fn, n, n_options)
    kernel = _COMPILED.get(key)
    if kernel is None:
        space = {"USER_FUNCTION": fn, "N": n, "N_OPTIONS": n_options}
        kernel = njit(cache=cacheable((fn,)))(specialize(_compiled_template, space))
        _COMPILED[key] = kernel
    return kernel


# --- the interpreted form -------------------------------------------------------------------


class _FunctionReference:
    """A plain Python reference function behind the bridge's callback.

    The bridge's time-only call (``DISTURBANCE``: ``t`` in, ``model.n`` values out) is the
    call a reference needs, so ``n`` here is the 3n values of ``[p_d, p_d', p_d'']``.
    """

    def __init__(self, fn: Callable[..., Any], n: int, options: dict[str, float], name: str):
        self.n = 3 * n
        self._fn = fn
        self._options = options
        self._name = name

    def disturbance_into(self, t: float, out: np.ndarray) -> None:
        out[:] = _stacked(self._fn(t, **self._options), self.n // 3, self._name, t)


def _bridged_template(t, params, out):
    """``[p_d, p_d', p_d'']`` from a Python function, called back (:mod:`.bridge`)."""
    m = out.shape[0]
    # The callback writes plain memory: a buffer of its own, NaN if the function raised.
    res = np.full(m, np.nan)
    if bridge.call_model(params, bridge.DISTURBANCE, t, res, res, res) != 0:
        for i in range(m):
            res[i] = np.nan
    for i in range(m):
        out[i] = res[i]


# Specialized over nothing, for the digest of what it reaches (as plants/el_python.py's).
python_reference_kernel = bridge.calls_python(njit(cache=True)(specialize(_bridged_template, {})))


# --- building and checking ------------------------------------------------------------------


def _stacked(value: Any, n: int | None, name: str, t: float) -> np.ndarray:
    """A function's ``(p_d, p_d', p_d'')`` as one vector of 3n entries, or a ValueError."""
    try:
        if isinstance(value, tuple | list):
            parts = [real_array(v) for v in value]
            arr = np.stack(parts) if len({p.shape for p in parts}) == 1 else None
        else:
            arr = real_array(value)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim != 2 or arr.shape[0] != 3 or (n is not None and arr.shape[1] != n):
        shape = f"(3, {n})" if n is not None else "(3, n)"
        raise ValueError(
            f"function: {name} returned {_describe(value)} at t = {t:.6g} s; expected "
            f"(p_d, p_d', p_d''), three arrays of n entries or one array of shape {shape}"
        )
    return arr.ravel()


def _describe(value: Any) -> str:
    if isinstance(value, tuple | list):
        return f"a {type(value).__name__} of {len(value)}"
    shape = getattr(value, "shape", None)
    return f"shape {shape}" if shape is not None else type(value).__name__


def _options(fn: Callable[..., Any], options: Mapping[str, Any], name: str) -> dict[str, float]:
    """The options by the function's parameter names, defaults filled in, as floats."""
    py = getattr(fn, "py_func", fn)
    try:
        signature = inspect.signature(py)
        bound = signature.bind(0.0, **options)
    except TypeError as exc:
        raise ValueError(f"options: {name}(t, **options): {exc}") from None
    except ValueError:  # no signature (a builtin): options by name only
        return {key: _real(key, value) for key, value in options.items()}
    bound.apply_defaults()
    values = dict(bound.arguments)
    values.pop(next(iter(signature.parameters)))
    for key, parameter in signature.parameters.items():
        if parameter.kind in (parameter.VAR_POSITIONAL, parameter.VAR_KEYWORD):
            extra = values.pop(key, ())
            if parameter.kind is parameter.VAR_KEYWORD:
                values.update(extra)
    return {key: _real(key, value) for key, value in values.items()}


def _real(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"options.{key}: must be a real number, got {value!r}")
    if not np.isfinite(value):
        raise ValueError(f"options.{key}: must be finite, got {value!r}")
    return float(value)


def python_reference(
    function: Callable[..., Any],
    options: Mapping[str, float] | None = None,
    *,
    horizon: float = 100.0,
    name: str | None = None,
) -> Reference:
    """A reference from a function ``f(t, **options) -> (p_d, p_d', p_d'')``.

    Parameters
    ----------
    function : callable
        A ``numba.njit`` function (run compiled) or a plain Python one (called back from the
        compiled loop). It returns three arrays of n entries or one array of shape (3, n).
    options : mapping of str to float, optional
        Keyword arguments of ``function``, real numbers.
    horizon : float
        The run's length (s): the derivatives are checked at times inside ``[0, horizon]``.
    name : str, optional
        The reference's name; the function's by default.

    Raises
    ------
    ValueError
        Options that are not the function's parameters or not real numbers, a result of the
        wrong form, or a derivative that does not match central differences
        (:func:`check_derivatives`).
    """
    if not callable(function):
        raise ValueError(f"function: {function!r} is not callable")
    if not (np.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon: must be positive, got {horizon}")
    label = name or getattr(function, "__name__", "python")
    values = _options(function, options or {}, label)
    try:
        first = function(0.0, **values)
    except Exception as exc:  # the user's function may raise anything: name it
        raise ValueError(f"function: {label}(0.0, **options) raised "
                         f"{type(exc).__name__}: {exc}") from exc  # fmt: skip
    n = _stacked(first, None, label, 0.0).shape[0] // 3
    if n < 1:
        raise ValueError(f"function: {label} returned no coordinates")
    if hasattr(function, "py_func"):
        kernel = _compiled_kernel(function, n, len(values))
        params = np.array(list(values.values()), dtype=np.float64)
        reference = Reference(name=label, n=n, params=params, kernel=kernel)
    else:
        key = bridge.register(_FunctionReference(function, n, values, label))
        try:
            params = np.array(bridge.parameters(key))
            reference = Reference(name=label, n=n, params=params, kernel=python_reference_kernel)
        except BaseException:
            bridge.unregister(key)
            raise
    check_derivatives(reference, horizon)
    return reference


def load_python_reference(
    module: str,
    function: str = "reference",
    options: Mapping[str, float] | None = None,
    *,
    horizon: float = 100.0,
) -> Reference:
    """:func:`python_reference` over the function ``function`` of a user's module.

    Parameters
    ----------
    module : str
        A ``.py`` path or an importable module name (:func:`eltrack.plants.user.load_user_module`).
    function : str
        The function's name in it.
    options, horizon
        As :func:`python_reference`.
    """
    fn = user_function(load_user_module(module), function, "function")
    return python_reference(fn, options, horizon=horizon, name=function)


# The checks' times: K points spread over the horizon at irrational offsets, so they fall on
# no grid a user's piecewise function is likely to switch at.
_CHECKS = 8
_OFFSET = (np.sqrt(5.0) - 1.0) / 2.0


def check_derivatives(reference: Reference, horizon: float, samples: int = _CHECKS) -> None:
    """Check ``p_d'`` and ``p_d''`` against central differences of ``p_d`` and ``p_d'``.

    At ``samples`` times inside ``[0, horizon]`` the central difference
    ``D_h = (f(t + h) - f(t - h)) / 2h`` with ``h = eps^(1/3) max(1, t)`` (the step that
    balances its truncation error, ``h^2 f''' / 6``, against rounding, ``eps |f| / h``) is
    compared with what the reference gives.

    Raises
    ------
    ValueError
        Naming the coordinate, the derivative, the time and both values, when the difference
        exceeds the tolerance: an estimate of the truncation error from the same differences
        at twice the step (``D_2h - D_h = 3 h^2 f''' / 6`` to leading order, so it bounds the
        error of ``D_h``), plus a bound of the rounding (64 ulps of ``f`` over the step, room
        for a function computed in a few dozen operations), plus 1e-8 of the value (a
        function computed to single-ish accuracy is not wrong).
    """
    eps = np.finfo(np.float64).eps
    for k in range(samples):
        t = horizon * (k + _OFFSET) / samples
        h = eps ** (1.0 / 3.0) * max(1.0, abs(t))
        # The steps actually taken: t + h rounds, and the quotient must use what it rounded to.
        points = np.array([t - 2 * h, t - h, t + h, t + 2 * h])
        try:
            values = reference.sample(points)  # shape (4, 3, n)
            claimed = reference.sample(np.array([t]))[0]
        except ValueError:
            raise
        except Exception as exc:  # the user's function may raise anything: name it
            raise ValueError(
                f"function: the {reference.name} reference raised {type(exc).__name__} "
                f"near t = {t:.6g} s: {exc}"
            ) from exc
        for d in (1, 2):
            f = values[:, d - 1, :]
            fd_h = (f[2] - f[1]) / (points[2] - points[1])
            fd_2h = (f[3] - f[0]) / (points[3] - points[0])
            rounding = 64.0 * eps * np.abs(f).max(axis=0) / h
            tolerance = np.abs(fd_2h - fd_h) + rounding + 1e-8 * np.abs(fd_h)
            gap = np.abs(claimed[d] - fd_h)
            bad = np.flatnonzero(~(gap <= tolerance))
            if bad.size:
                i = int(bad[0])
                what = "p_d'" if d == 1 else "p_d''"
                of = "p_d" if d == 1 else "p_d'"
                raise ValueError(
                    f"function: the {reference.name} reference's {what}[{i}] (coordinate {i}) "
                    f"is not the derivative of its {of}[{i}] at t = {t:.6g} s: the function "
                    f"gives {claimed[d][i]:.9g}, central differences of {of} give "
                    f"{fd_h[i]:.9g}"
                )

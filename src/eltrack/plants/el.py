"""A generic Euler-Lagrange plant from the user's D(p), V(p, v), G(p) (eqs. 1-2).

Native state ``x = [p; v]``; the dynamics are eq. (1) solved for the acceleration::

    p' = v,    v' = (f_D D(p))^-1 (tau - f_V V(p, v) v - f_G G(p) - f_d d(t))

The disturbance enters with the sign of eq. (1), ``D p'' + V v + G + d = tau`` (eq. 2 writes
``+D^-1 d``; the sign of an unknown bounded disturbance is a convention, and eq. (1) is the
model). The factors ``f_D, f_V, f_G`` turn the user's model into the true plant of an
uncertainty study, as ``mass_factor`` etc. do for the ship; ``f_d`` is 1 for the true plant and
0 for its ``nominal``. ``d = d_user(t) + d_s(t)``: the user's optional function plus a
parametric ``d_s,i = o_i + a_i sin(w_i t) + b_i cos(w_i t)`` held in the parameter vector.

The user writes three functions that return arrays (the disturbance is optional)::

    inertia(p) -> (n, n)        coriolis(p, v) -> (n, n)        gravity(p) -> (n,)
    disturbance(t) -> (n,)

or, for compiled plants at the speed of the hand-written ones, the same functions writing into
a last argument instead (``inertia(p, D)``, ``coriolis(p, v, V)``, ``gravity(p, G)``,
``disturbance(t, d)``, every entry written; :func:`function_form` tells the forms apart): a
jitted function that returns an array allocates it at every call, and at this problem size
the allocations cost more than the arithmetic (``benchmarks/bench_plants.py``).

Two ways to run them, one arithmetic:

- numba-compiled functions (``numba.njit``) are called from the plant's kernels, which are
  module-level templates bound to the user's functions as compile-time constants (the
  closed loop's :mod:`eltrack._jit.specialize`), so the whole closed loop stays one compiled
  kernel, cached on disk when the functions live in an importable module;
- plain Python/numpy functions are called back once per evaluation of the right-hand side,
  through a C callback (:mod:`eltrack._jit.bridge`): the controller and the integrator stay
  compiled, only the plant's terms are evaluated by the interpreter. The kernels are the same
  for every such model (its key is in the plant's parameters), so that closed loop too is
  cached on disk.

Either way the terms land in a small buffer ``[D | V v | G | d]`` and the same compiled code
(:func:`el_acceleration`) solves for the acceleration by Cholesky, so both forms give the
same trajectory to round-off.

Anything that computes ``D, V v, G, d`` in Python (e.g. a rigid-body library) plugs into the
second route by subclassing :class:`PythonModel`; :mod:`eltrack.plants.urdf` does so.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import Any

import numpy as np
from numba import carray, njit, types
from numba.core import cgutils
from numba.core.dispatcher import Dispatcher
from numba.extending import intrinsic

from .._jit import bridge
from .._jit.specialize import UNBOUND, cacheable, specialize
from .._jit.trig import sincos
from .base import Plant, StateGroup, check_factors, real_array

__all__ = [
    "PythonModel",
    "FunctionModel",
    "check_el_terms",
    "el_acceleration",
    "el_actuator",
    "el_output",
    "el_plant",
    "function_form",
    "is_compiled",
    "model_plant",
    "sinusoidal_disturbance",
]

# Parameter vector of every plant built here: the factors of the module docstring, then the
# parametric disturbance (offset, sin amplitude, cos amplitude, frequency; n entries each).
_F_D, _F_V, _F_G, _F_DIST = range(4)
_PARAMS = 4

# Relative asymmetry of D(p) accepted at the initial state: round-off of a symmetric formula or
# of a library that fills one triangle, never a modelling error.
_SYMMETRY_RTOL = 1e-9


def is_compiled(fn: Any) -> bool:
    """Whether ``fn`` is a numba-compiled function (a dispatcher of ``numba.njit``)."""
    return isinstance(fn, Dispatcher)


@njit(cache=True)
def el_acceleration(t, x, tau, params, buf, n, xdot):
    """Eq. (1) solved for ``v'``: ``xdot = [v; (f_D D)^-1 (tau - f_V c - f_G G - f_d d)]``.

    ``buf = [D (n*n, row-major) | c = V v (n) | G (n) | d_user (n)]``; its D block is
    overwritten by the Cholesky factor. ``d = d_user + d_s(t)`` with the parametric
    ``d_s,i = o_i + a_i sin(w_i t) + b_i cos(w_i t)`` read from ``params`` (so a campaign can
    vary it without compiling again). D is read as ``(D + D^T) / 2``, so a model symmetric
    only to round-off still gives a symmetric solve. A D that is not positive definite here
    has no acceleration: ``v'`` becomes NaN and the simulator stops with "state not finite".
    """
    nn = n * n
    oc = nn
    og = nn + n
    od = nn + 2 * n
    f_d = params[_F_D]
    f_v = params[_F_V]
    f_g = params[_F_G]
    f_dist = params[_F_DIST]
    for i in range(n):
        d = buf[od + i] + params[_PARAMS + i]
        a = params[_PARAMS + n + i]
        b = params[_PARAMS + 2 * n + i]
        if a != 0.0 or b != 0.0:
            w = params[_PARAMS + 3 * n + i]
            sw, cw = sincos(w * t)
            d += a * sw + b * cw
        xdot[i] = x[n + i]
        xdot[n + i] = tau[i] - f_v * buf[oc + i] - f_g * buf[og + i] - f_dist * d
    # Cholesky D = L L^T in place (L in the lower triangle); n is small, so plain loops beat a
    # LAPACK call with its allocation and dispatch.
    for j in range(n):
        s = buf[j * n + j]
        for k in range(j):
            s -= buf[j * n + k] * buf[j * n + k]
        if not s > 0.0:
            for i in range(n):
                xdot[n + i] = np.nan
            return
        ljj = np.sqrt(s)
        buf[j * n + j] = ljj
        for i in range(j + 1, n):
            s = 0.5 * (buf[i * n + j] + buf[j * n + i])
            for k in range(j):
                s -= buf[i * n + k] * buf[j * n + k]
            buf[i * n + j] = s / ljj
    # Forward then backward substitution on the force held in xdot[n:].
    for i in range(n):
        s = xdot[n + i]
        for k in range(i):
            s -= buf[i * n + k] * xdot[n + k]
        xdot[n + i] = s / buf[i * n + i]
    for i in range(n - 1, -1, -1):
        s = xdot[n + i]
        for k in range(i + 1, n):
            s -= buf[k * n + i] * xdot[n + k]
        xdot[n + i] = s / buf[i * n + i]
    # (f_d D)^-1 = D^-1 / f_d: scale once, after the solve, so no row reuses a scaled value.
    for i in range(n):
        xdot[n + i] /= f_d


@njit(cache=True, inline="always")
def el_output(x, params, p, v):
    """Generalized coordinates of an EL plant: the native state is ``[p; v]``."""
    n = p.shape[0]
    for i in range(n):
        p[i] = x[i]
        v[i] = x[n + i]


@njit(cache=True, inline="always")
def el_actuator(x, tau, params, u):
    """Fully actuated in its own coordinates: the joints apply ``tau`` itself."""
    for i in range(tau.shape[0]):
        u[i] = tau[i]


# --- compiled user functions ---------------------------------------------------------------


@intrinsic
def _stack_pointer(typingctx, size):
    """Pointer to ``size`` float64 on the calling kernel's stack (a compile-time constant).

    The terms buffer of one right-hand side lives only during that call; a heap array would
    cost an allocation and its atomic reference counts at every evaluation, several times
    the arithmetic of a small plant.
    """
    if not isinstance(size, types.IntegerLiteral):
        return None
    count = size.literal_value

    def codegen(context, builder, signature, args):
        ty = context.get_value_type(types.float64)
        return cgutils.alloca_once(builder, ty, size=count)

    return types.CPointer(types.float64)(size), codegen


# What a compiled user function of the returning form gave, checked at every call: an array
# of another shape later in a run would be read out of bounds (a few compares against the
# arithmetic). One per term, as numba's exception messages are constants.
@njit(cache=True, inline="always")
def _check_inertia(D, n):
    if D.shape[0] != n or D.shape[1] != n:
        raise ValueError("the plant's inertia returned an array of the wrong shape")


@njit(cache=True, inline="always")
def _check_coriolis(V, n):
    if V.shape[0] != n or V.shape[1] != n:
        raise ValueError("the plant's coriolis returned an array of the wrong shape")


@njit(cache=True, inline="always")
def _check_gravity(G, n):
    if G.shape[0] != n:
        raise ValueError("the plant's gravity returned an array of the wrong shape")


@njit(cache=True, inline="always")
def _check_disturbance(d, n):
    if d.shape[0] != n:
        raise ValueError("the plant's disturbance returned an array of the wrong shape")


# Globals of the kernel templates below, bound per model by ``specialize`` (as the closed loop
# does, see :mod:`eltrack._jit.specialize`): numba reads them as compile-time constants, and a
# model whose functions live in an importable module gets its kernels cached on disk.
N = NN = SIZE = UNBOUND
user_inertia = user_coriolis = user_gravity = user_disturbance = fill_terms = base_fill = UNBOUND


def _fill_template(t, x, buf):
    """``buf = [D | V v | G | 0]`` from jitted user functions that return arrays."""
    p = x[0:N]
    v = x[N : 2 * N]
    D = user_inertia(p)
    V = user_coriolis(p, v)
    G = user_gravity(p)
    _check_inertia(D, N)
    _check_coriolis(V, N)
    _check_gravity(G, N)
    for i in range(N):
        s = 0.0
        for j in range(N):
            buf[i * N + j] = D[i, j]
            s += V[i, j] * v[j]
        buf[NN + i] = s
        buf[NN + N + i] = G[i]
        buf[NN + 2 * N + i] = 0.0


def _fill_disturbed_template(t, x, buf):
    """``buf = [D | V v | G | d(t)]`` from jitted user functions that return arrays."""
    base_fill(t, x, buf)
    d = user_disturbance(t)
    _check_disturbance(d, N)
    for i in range(N):
        buf[NN + 2 * N + i] = d[i]


def _fill_inplace_template(t, x, buf):
    """``buf = [D | V v | G | 0 | V]`` from jitted user functions that write into ``out``."""
    p = x[0:N]
    v = x[N : 2 * N]
    user_inertia(p, buf[0:NN].reshape((N, N)))
    V = buf[NN + 3 * N : 2 * NN + 3 * N].reshape((N, N))
    user_coriolis(p, v, V)
    for i in range(N):
        s = 0.0
        for j in range(N):
            s += V[i, j] * v[j]
        buf[NN + i] = s
        buf[NN + 2 * N + i] = 0.0
    user_gravity(p, buf[NN + N : NN + 2 * N])


def _fill_inplace_disturbed_template(t, x, buf):
    """``buf = [D | V v | G | d(t) | V]`` from jitted user functions that write into ``out``."""
    base_fill(t, x, buf)
    user_disturbance(t, buf[NN + 2 * N : NN + 3 * N])


def _rhs_template(t, x, tau, params, xdot):
    """The plant's ``rhs`` kernel (module docstring)."""
    buf = carray(_stack_pointer(SIZE), (SIZE,))
    fill_terms(t, x, buf)
    el_acceleration(t, x, tau, params, buf, N, xdot)


def _inertia_template(p, params, out):
    """The EL view's ``inertia`` kernel: ``f_D D(p)``, flat."""
    D = user_inertia(p)
    _check_inertia(D, N)
    f = params[_F_D]
    for i in range(N):
        for j in range(N):
            out[i * N + j] = f * D[i, j]


def _coriolis_template(p, v, params, out):
    """The EL view's ``coriolis`` kernel: ``f_V V(p, v)``, flat."""
    V = user_coriolis(p, v)
    _check_coriolis(V, N)
    f = params[_F_V]
    for i in range(N):
        for j in range(N):
            out[i * N + j] = f * V[i, j]


def _gravity_template(p, params, out):
    """The EL view's ``gravity`` kernel: ``f_G G(p)``."""
    G = user_gravity(p)
    _check_gravity(G, N)
    f = params[_F_G]
    for i in range(N):
        out[i] = f * G[i]


def _inertia_inplace_template(p, params, out):
    """:func:`_inertia_template` for a function that writes into ``out``."""
    user_inertia(p, out.reshape((N, N)))
    f = params[_F_D]
    for i in range(NN):
        out[i] *= f


def _coriolis_inplace_template(p, v, params, out):
    """:func:`_coriolis_template` for a function that writes into ``out``."""
    user_coriolis(p, v, out.reshape((N, N)))
    f = params[_F_V]
    for i in range(NN):
        out[i] *= f


def _gravity_inplace_template(p, params, out):
    """:func:`_gravity_template` for a function that writes into ``out``."""
    user_gravity(p, out)
    f = params[_F_G]
    for i in range(N):
        out[i] *= f


_TEMPLATES = {
    # form: (fill, fill with disturbance, inertia, coriolis, gravity)
    "return": (_fill_template, _fill_disturbed_template, _inertia_template,
               _coriolis_template, _gravity_template),
    "inplace": (_fill_inplace_template, _fill_inplace_disturbed_template,
                _inertia_inplace_template, _coriolis_inplace_template, _gravity_inplace_template),
}  # fmt: skip


def _positional_arity(fn: Any) -> int | None:
    try:
        sig = inspect.signature(getattr(fn, "py_func", fn))
    except (TypeError, ValueError):
        return None
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    params = sig.parameters.values()
    if any(p.kind == inspect.Parameter.VAR_POSITIONAL for p in params):
        return None
    return sum(1 for p in params if p.kind in kinds and p.default is inspect.Parameter.empty)


def function_form(functions: dict[str, Callable]) -> str:
    """``"return"`` or ``"inplace"``: how the user's functions hand back their terms.

    Each function either returns its array (``inertia(p)``) or writes into a last argument
    (``inertia(p, out)``), told apart by the number of required positional parameters. One
    plant uses one form for all of its functions.
    """
    inputs = {"inertia": 1, "coriolis": 2, "gravity": 1, "disturbance": 1}
    forms = {}
    for label, fn in functions.items():
        arity = _positional_arity(fn)
        forms[label] = "inplace" if arity == inputs[label] + 1 else "return"
    if len(set(forms.values())) > 1:
        # Told apart by argument counts only, so a slip in one signature (gravity(p, v))
        # reads as the other form: the message says what each function was taken for.
        writers = [k for k, f in forms.items() if f == "inplace"]
        returners = [k for k in forms if k not in writers]
        usual = {"inertia": "p", "coriolis": "p, v", "gravity": "p", "disturbance": "t"}
        raise ValueError(
            f"{_names(writers)} {'takes' if len(writers) == 1 else 'take'} one argument more "
            f"than {_names(returners)}: a plant's functions all return their arrays ("
            + ", ".join(f"{k}({usual[k]})" for k in forms)
            + ") or all write into a last argument ("
            + ", ".join(f"{k}({usual[k]}, out)" for k in forms)
            + ")"
        )
    return next(iter(forms.values()))


def _names(names: list[str]) -> str:
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


@lru_cache(maxsize=32)
def _compiled_kernels(
    inertia: Any, coriolis: Any, gravity: Any, disturbance: Any, n: int, form: str
) -> tuple[Any, ...]:
    """Kernels around jitted user functions; cached so that one model compiles once."""
    functions = [inertia, coriolis, gravity] + ([disturbance] if disturbance is not None else [])
    cache = cacheable(tuple(functions))
    space: dict[str, Any] = dict(
        N=n,
        NN=n * n,
        # [D | V v | G | d] for el_acceleration, then V for the in-place form.
        SIZE=2 * n * n + 3 * n,
        user_inertia=inertia,
        user_coriolis=coriolis,
        user_gravity=gravity,
    )
    fill, fill_disturbed, *views = _TEMPLATES[form]
    space["fill_terms"] = space["base_fill"] = njit(cache=cache)(specialize(fill, space))
    if disturbance is not None:
        space["user_disturbance"] = disturbance
        space["fill_terms"] = njit(cache=cache)(specialize(fill_disturbed, space))
    return tuple(
        njit(cache=cache)(specialize(template, space)) for template in (_rhs_template, *views)
    )


# --- Python models, called back from compiled code ------------------------------------------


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
    _nan_unless(bridge.call_model(params, bridge.INERTIA, params[_F_D], pc, pc, res), res)
    for i in range(n * n):
        out[i] = res[i]


def _python_model_coriolis_template(p, v, params, out):
    """``f_V V(p, v)`` (flat) of a Python model."""
    n = p.shape[0]
    res = np.full(n * n, np.nan)
    pc = _contiguous(p)
    vc = _contiguous(v)
    _nan_unless(bridge.call_model(params, bridge.CORIOLIS, params[_F_V], pc, vc, res), res)
    for i in range(n * n):
        out[i] = res[i]


def _python_model_gravity_template(p, params, out):
    """``f_G G(p)`` of a Python model."""
    n = p.shape[0]
    res = np.full(n, np.nan)
    pc = _contiguous(p)
    _nan_unless(bridge.call_model(params, bridge.GRAVITY, params[_F_G], pc, pc, res), res)
    for i in range(n):
        out[i] = res[i]


# One set of compiled kernels for every Python model: each plant's parameters say which model.
# Specialized over nothing, for the digest of what they reach in their names
# (eltrack._jit.specialize): numba checks only the stamp of this file, and an edit of the
# calling convention in bridge.py must not load a cached kernel that calls the model the old way.
_PYTHON_MODEL_KERNELS = tuple(
    bridge.calls_python(njit(cache=True)(specialize(template, {})))
    for template in (
        _python_model_rhs_template,
        _python_model_inertia_template,
        _python_model_coriolis_template,
        _python_model_gravity_template,
    )
)
python_model_rhs, python_model_inertia, python_model_coriolis, python_model_gravity = (
    _PYTHON_MODEL_KERNELS
)


# --- validation -------------------------------------------------------------------------------


def check_el_terms(
    D: Any,
    V: Any,
    G: Any,
    d: Any,
    n: int,
    where: str = "at the initial state",
    *,
    disturbance: bool | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check ``D, V, G`` (and ``d``, when the model has a disturbance) of an n-coordinate EL
    model. ``disturbance`` says whether it has one (default: whether ``d`` is not None); a
    term that is None where one is due is reported as a function that returned nothing.

    Shapes ``(n, n), (n, n), (n,), (n,)``, finite values, D symmetric positive definite.

    Returns
    -------
    tuple of ndarray
        ``(D, V, G)`` as float arrays.

    Raises
    ------
    ValueError
        Naming the term and the problem.
    """
    out = []
    for label, value, shape in (
        ("inertia D(p)", D, (n, n)),
        ("coriolis V(p, v)", V, (n, n)),
        ("gravity G(p)", G, (n,)),
        ("disturbance d(t)", d, (n,)),
    ):
        if label.startswith("disturbance") and not (
            d is not None if disturbance is None else disturbance
        ):
            continue
        if value is None:
            raise ValueError(f"{label} {where} returned None (a function without a return?)")
        try:
            arr = real_array(value)
        except (TypeError, ValueError):
            raise ValueError(
                f"{label} {where} is not an array of real numbers (got {type(value).__name__})"
            ) from None
        if arr.shape != shape:
            raise ValueError(f"{label} {where} has shape {arr.shape}, expected {shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{label} {where} is not finite: {arr.tolist()}")
        out.append(arr)
    Dm = out[0]
    scale = max(1.0, float(np.max(np.abs(Dm))))
    asym = float(np.max(np.abs(Dm - Dm.T)))
    if asym > _SYMMETRY_RTOL * scale:
        raise ValueError(f"inertia D(p) {where} is not symmetric (max |D - D^T| = {asym:.3g})")
    eig = np.linalg.eigvalsh(0.5 * (Dm + Dm.T))
    if not eig[0] > 0.0:
        raise ValueError(
            f"inertia D(p) {where} is not positive definite (smallest eigenvalue {eig[0]:.6g})"
        )
    return out[0], out[1], out[2]


def _vector(value: Any, label: str, n: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{label}: must be a list of numbers") from None
    # A number is the one entry of a one-coordinate plant; a nested list is a slip, not a
    # vector to flatten.
    if arr.ndim > 1:
        raise ValueError(f"{label}: must be a vector, got an array of shape {arr.shape}")
    arr = arr.reshape(-1)
    if arr.shape[0] < 1:
        raise ValueError(f"{label}: needs at least one entry")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{label}: has {arr.shape[0]} entries, the plant has {n} coordinates")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{label}: must be finite")
    return arr


def _first_line(exc: BaseException) -> str:
    text = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    if not text:
        return type(exc).__name__
    # numba's errors open with the pipeline stage that failed; the reason is the next line.
    if text[0].startswith("Failed in ") and len(text) > 1:
        return f"{text[0]}: {text[1]}"
    return text[0]


# --- the plant ----------------------------------------------------------------------------


def sinusoidal_disturbance(
    n: int,
    offset: Sequence[float] | None = None,
    sin_amplitude: Sequence[float] | None = None,
    cos_amplitude: Sequence[float] | None = None,
    frequency: Sequence[float] | None = None,
) -> np.ndarray:
    """Pack ``d_i(t) = o_i + a_i sin(w_i t) + b_i cos(w_i t)`` for the plant's parameters.

    Omitted parts are zero (frequency: 1 rad/s). Returns ``[o, a, b, w]`` (4n values).
    """
    parts = []
    for label, value, default in (
        ("disturbance.offset", offset, 0.0),
        ("disturbance.sin_amplitude", sin_amplitude, 0.0),
        ("disturbance.cos_amplitude", cos_amplitude, 0.0),
        ("disturbance.frequency", frequency, 1.0),
    ):
        if value is None or len(value) == 0:
            parts.append(np.full(n, default))
        else:
            parts.append(_vector(value, label, n))
    return np.concatenate(parts)


def _assemble(
    name: str,
    n: int,
    kernels: tuple[Any, ...],
    p0: np.ndarray,
    v0: np.ndarray,
    D0_nominal: np.ndarray,
    factors: tuple[float, float, float],
    disturbance: np.ndarray,
    coordinates: Sequence[str] | None,
    coordinate_units: Sequence[str] | None,
    actuator_units: Sequence[str] | None,
    metadata: dict | None,
    model: PythonModel | None = None,
) -> Plant:
    """The plant and its nominal twin; ``model``: a Python model, called through the bridge."""
    rhs, inertia_kernel, coriolis_kernel, gravity_kernel = kernels
    coords = tuple(coordinates) if coordinates else tuple(f"q{i + 1}" for i in range(n))
    units = tuple(coordinate_units) if coordinate_units else ("1",) * n
    forces = tuple(actuator_units) if actuator_units else ("1",) * n
    for label, seq in (("coordinates", coords), ("coordinate_units", units),
                       ("actuator_units", forces)):  # fmt: skip
        if len(seq) != n:
            raise ValueError(f"{label}: has {len(seq)} entries, the plant has {n} coordinates")
    if len(set(coords)) != n:
        raise ValueError(f"coordinates: names must be distinct, got {list(coords)}")
    common = dict(
        name=name,
        n=n,
        rhs=rhs,
        output=el_output,
        actuator=el_actuator,
        initial_state=np.concatenate([p0, v0]),
        state_groups=(
            StateGroup("p", coords, units, "generalized position"),
            StateGroup("v", coords, tuple(f"{u}/s" for u in units), "generalized velocity"),
        ),
        coordinates=coords,
        coordinate_units=units,
        actuators=tuple(f"tau_{c}" for c in coords),
        actuator_units=forces,
        # The designer's guess of C2 = D^-1 (notes §5): the nominal inverse inertia at p(0).
        nominal_inverse_inertia=np.linalg.inv(D0_nominal),
        inertia=inertia_kernel,
        coriolis=coriolis_kernel,
        gravity=gravity_kernel,
    )
    meta = dict(metadata or {})
    no_disturbance = sinusoidal_disturbance(n)
    key = None if model is None else bridge.register(model)
    tail = [] if key is None else bridge.parameters(key)
    try:
        nominal = Plant(
            params=np.concatenate([[1.0, 1.0, 1.0, 0.0], no_disturbance, tail]),
            metadata={**meta, "factors": [1.0, 1.0, 1.0]},
            **common,
        )
        plant = Plant(
            params=np.concatenate([[*factors, 1.0], disturbance, tail]),
            nominal=nominal,
            metadata={**meta, "factors": list(factors)},
            **common,
        )
    except BaseException:
        if key is not None:
            bridge.unregister(key)
        raise
    # Evaluate the right-hand side once: compiles the kernel (numba errors surface here, not
    # deep inside the closed loop) and catches a model that fails on the way from D to v'.
    try:
        xdot = plant.derivative(0.0, plant.initial_state, np.zeros(n))
    except Exception as exc:  # numba typing errors have many classes; report the first line
        raise ValueError(
            f"plant {name!r}: evaluating the dynamics failed: {_first_line(exc)}"
        ) from exc
    if not np.all(np.isfinite(xdot)):
        raise ValueError(f"plant {name!r}: the dynamics at the initial state are not finite")
    return plant


def el_plant(
    inertia: Callable,
    coriolis: Callable,
    gravity: Callable,
    initial_position: Sequence[float] | np.ndarray,
    initial_velocity: Sequence[float] | np.ndarray | None = None,
    *,
    disturbance: Callable | None = None,
    disturbance_offset: Sequence[float] | None = None,
    disturbance_sin: Sequence[float] | None = None,
    disturbance_cos: Sequence[float] | None = None,
    disturbance_frequency: Sequence[float] | None = None,
    mass_factor: float = 1.0,
    coriolis_factor: float = 1.0,
    gravity_factor: float = 1.0,
    name: str = "el",
    coordinates: Sequence[str] | None = None,
    coordinate_units: Sequence[str] | None = None,
    actuator_units: Sequence[str] | None = None,
    compiled: bool | None = None,
    metadata: dict | None = None,
) -> Plant:
    """An Euler-Lagrange plant from user functions (eq. 1), compiled or interpreted.

    Parameters
    ----------
    inertia : callable
        ``inertia(p) -> ndarray (n, n)``: the inertia matrix D(p), symmetric positive definite.
        Or ``inertia(p, D)`` writing it into ``D`` (the in-place form, all functions alike).
    coriolis : callable
        ``coriolis(p, v) -> ndarray (n, n)``: V(p, v), Coriolis/centripetal (and damping, if
        any) such that the force is ``V(p, v) v``; or ``coriolis(p, v, V)``.
    gravity : callable
        ``gravity(p) -> ndarray (n,)``: G(p); or ``gravity(p, G)``.
    initial_position, initial_velocity : array_like
        ``p(0)`` (its length fixes n) and ``v(0)`` (zero when omitted).
    disturbance : callable, optional
        ``disturbance(t) -> ndarray (n,)``: a user d(t) of eq. (1),
        ``D p'' + V v + G + d = tau``; or ``disturbance(t, d)``.
    disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency : sequence
        A parametric disturbance ``d_i = o_i + a_i sin(w_i t) + b_i cos(w_i t)`` added to the
        user's (n entries each; omitted: zero, frequency 1 rad/s).
    mass_factor, coriolis_factor, gravity_factor : float
        The true plant uses ``f_D D, f_V V, f_G G``; the functions are the nominal model,
        which ``plant.nominal`` runs (factors 1, no disturbance).
    name : str
        Kind recorded in results.
    coordinates, coordinate_units, actuator_units : sequence of str, optional
        Names and units of the n coordinates and of the generalized forces.
    compiled : bool, optional
        True: the functions must be ``numba.njit`` functions and run inside the compiled
        kernel. False: call them back from the compiled loop, in the interpreter (works for
        any Python callable). Default: compiled when every function is jitted.
    metadata : dict, optional
        Plain values stored with results.

    Returns
    -------
    Plant
        With the EL view (``inertia``, ``coriolis``, ``gravity`` kernels of the true plant) and
        ``nominal``.

    Raises
    ------
    ValueError
        A term of the wrong shape or not finite, D not symmetric positive definite at the
        initial state, a function that fails or does not compile; the message names it.
    """
    functions = {"inertia": inertia, "coriolis": coriolis, "gravity": gravity}
    if disturbance is not None:
        functions["disturbance"] = disturbance
    for label, fn in functions.items():
        if not callable(fn):
            raise ValueError(f"{label}: must be a function, got {type(fn).__name__}")
    p0 = _vector(initial_position, "initial_position")
    n = int(p0.shape[0])
    v0 = np.zeros(n) if initial_velocity is None else _vector(initial_velocity,
                                                              "initial_velocity", n)  # fmt: skip
    check_factors(mass_factor, coriolis_factor=coriolis_factor, gravity_factor=gravity_factor)
    dist = sinusoidal_disturbance(
        n, disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency
    )
    all_jitted = all(is_compiled(fn) for fn in functions.values())
    if compiled is None:
        compiled = all_jitted
    if compiled and not all_jitted:
        plain = [k for k, fn in functions.items() if not is_compiled(fn)]
        raise ValueError(
            f"compiled=True needs numba.njit functions; not compiled: {', '.join(plain)}"
        )
    form = function_form(functions)
    probe = FunctionModel(n, inertia, coriolis, gravity, disturbance, name, form)
    terms = []
    for label, fn, args in (
        ("inertia", probe.inertia, (p0.copy(),)),
        ("coriolis", probe.coriolis, (p0.copy(), v0.copy())),
        ("gravity", probe.gravity, (p0.copy(),)),
        ("disturbance", probe.disturbance if disturbance is not None else None, (0.0,)),
    ):
        if fn is None:
            terms.append(None)
            continue
        try:
            terms.append(fn(*args))
        except Exception as exc:  # a user function may raise anything; name it
            raise ValueError(
                f"{label}: calling it at the initial state failed: {_first_line(exc)}"
            ) from exc
    D0, _, _ = check_el_terms(*terms, n, disturbance=disturbance is not None)
    if compiled:
        kernels = _compiled_kernels(inertia, coriolis, gravity, disturbance, n, form)
        model = None
    else:
        kernels = _PYTHON_MODEL_KERNELS
        model = FunctionModel(n, inertia, coriolis, gravity, disturbance, name, form)
    meta = {"compiled": bool(compiled), "form": form, **(metadata or {})}
    return _assemble(name, n, kernels, p0, v0, D0, (mass_factor, coriolis_factor, gravity_factor),
                     dist, coordinates, coordinate_units, actuator_units, meta, model)  # fmt: skip


def model_plant(
    model: PythonModel,
    initial_position: Sequence[float] | np.ndarray,
    initial_velocity: Sequence[float] | np.ndarray | None = None,
    *,
    disturbance_offset: Sequence[float] | None = None,
    disturbance_sin: Sequence[float] | None = None,
    disturbance_cos: Sequence[float] | None = None,
    disturbance_frequency: Sequence[float] | None = None,
    mass_factor: float = 1.0,
    coriolis_factor: float = 1.0,
    gravity_factor: float = 1.0,
    coordinates: Sequence[str] | None = None,
    coordinate_units: Sequence[str] | None = None,
    actuator_units: Sequence[str] | None = None,
    metadata: dict | None = None,
) -> Plant:
    """A plant from a :class:`PythonModel`, called back from the compiled loop (module doc).

    Parameters are those of :func:`el_plant`; the model provides n, the terms and its own
    disturbance (if any), to which the parametric one is added.
    """
    n = int(model.n)
    p0 = _vector(initial_position, "initial_position", n)
    v0 = np.zeros(n) if initial_velocity is None else _vector(initial_velocity,
                                                              "initial_velocity", n)  # fmt: skip
    check_factors(mass_factor, coriolis_factor=coriolis_factor, gravity_factor=gravity_factor)
    dist = sinusoidal_disturbance(
        n, disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency
    )
    try:
        terms = (
            model.inertia(p0.copy()),
            model.coriolis(p0.copy(), v0.copy()),
            model.gravity(p0.copy()),
            model.disturbance(0.0) if model.has_disturbance else None,
        )
    except Exception as exc:  # a model may raise anything; report it
        raise ValueError(
            f"plant {model.name!r}: evaluating the model at the initial state failed: "
            f"{_first_line(exc)}"
        ) from exc
    D0, _, _ = check_el_terms(*terms, n, disturbance=model.has_disturbance)
    meta = {"compiled": False, **(metadata or {})}
    return _assemble(model.name, n, _PYTHON_MODEL_KERNELS, p0, v0, D0,
                     (mass_factor, coriolis_factor, gravity_factor), dist, coordinates,
                     coordinate_units, actuator_units, meta, model)  # fmt: skip

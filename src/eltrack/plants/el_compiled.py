"""Kernels of an Euler-Lagrange plant composed from a user's jitted functions.

The plant's kernels are module-level templates bound to the user's ``inertia``, ``coriolis``,
``gravity`` (and ``disturbance``) as compile-time constants (:mod:`eltrack._jit.specialize`),
so the closed loop over them stays one compiled kernel, cached on disk when the functions live
in an importable module. :func:`function_form` tells the two forms of the functions apart
(returning their arrays, or writing into a last argument).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from functools import lru_cache
from typing import Any

from numba import carray, njit, types
from numba.core import cgutils
from numba.core.dispatcher import Dispatcher
from numba.extending import intrinsic

from .._jit.specialize import UNBOUND, cacheable, specialize
from .el_dynamics import F_D, F_G, F_V, el_acceleration

__all__ = ["compiled_kernels", "function_form", "is_compiled"]


def is_compiled(fn: Any) -> bool:
    """Whether ``fn`` is a numba-compiled function (a dispatcher of ``numba.njit``)."""
    return isinstance(fn, Dispatcher)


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
    f = params[F_D]
    for i in range(N):
        for j in range(N):
            out[i * N + j] = f * D[i, j]


def _coriolis_template(p, v, params, out):
    """The EL view's ``coriolis`` kernel: ``f_V V(p, v)``, flat."""
    V = user_coriolis(p, v)
    _check_coriolis(V, N)
    f = params[F_V]
    for i in range(N):
        for j in range(N):
            out[i * N + j] = f * V[i, j]


def _gravity_template(p, params, out):
    """The EL view's ``gravity`` kernel: ``f_G G(p)``."""
    G = user_gravity(p)
    _check_gravity(G, N)
    f = params[F_G]
    for i in range(N):
        out[i] = f * G[i]


def _inertia_inplace_template(p, params, out):
    """:func:`_inertia_template` for a function that writes into ``out``."""
    user_inertia(p, out.reshape((N, N)))
    f = params[F_D]
    for i in range(NN):
        out[i] *= f


def _coriolis_inplace_template(p, v, params, out):
    """:func:`_coriolis_template` for a function that writes into ``out``."""
    user_coriolis(p, v, out.reshape((N, N)))
    f = params[F_V]
    for i in range(NN):
        out[i] *= f


def _gravity_inplace_template(p, params, out):
    """:func:`_gravity_template` for a function that writes into ``out``."""
    user_gravity(p, out)
    f = params[F_G]
    for i in range(N):
        out[i] *= f


def _disturbance_template(t, params, out):
    """The plant's ``disturbance`` kernel: the user's ``d(t)`` (without the parametric part)."""
    d = user_disturbance(t)
    _check_disturbance(d, N)
    for i in range(N):
        out[i] = d[i]


def _disturbance_inplace_template(t, params, out):
    """:func:`_disturbance_template` for a function that writes into ``out``."""
    user_disturbance(t, out)


_DISTURBANCE_TEMPLATES = {"return": _disturbance_template, "inplace": _disturbance_inplace_template}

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
def compiled_kernels(
    inertia: Any, coriolis: Any, gravity: Any, disturbance: Any, n: int, form: str
) -> tuple[Any, ...]:
    """Kernels around jitted user functions; cached so that one model compiles once.

    Returns ``(rhs, inertia, coriolis, gravity, disturbance)``, the last None without a
    ``disturbance`` function.
    """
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
    kernels = tuple(
        njit(cache=cache)(specialize(template, space)) for template in (_rhs_template, *views)
    )
    # d(t) alone, evaluated only to explain a stop (Plant.explain_nonfinite): compiled on
    # that first call.
    if disturbance is None:
        return (*kernels, None)
    return (*kernels, njit(cache=cache)(specialize(_DISTURBANCE_TEMPLATES[form], space)))

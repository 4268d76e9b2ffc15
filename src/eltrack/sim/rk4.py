"""Classical fixed-step fourth-order Runge-Kutta (notes §5).

``make_rk4_step(rhs)`` returns a step for a right-hand side ``rhs(t, y, ydot, args) -> int``
(non-zero: the model cannot be evaluated there, and the step stops with that code). The first
stage is passed in, because the driver has already evaluated it to record the sample at t.
"""

from __future__ import annotations

from collections.abc import Callable

from numba import njit

from .._jit.specialize import UNBOUND, specialize

__all__ = ["make_rk4_step"]


# The right-hand side a specialized copy of the template calls; bound by ``specialize``.
rhs = UNBOUND


def rk4_step_template(t, y, dt, k1, args, work, y_new):
    """One RK4 step of ``rhs``; see :func:`make_rk4_step` for the arguments."""
    ny = y.shape[0]
    k2 = work[0]
    k3 = work[1]
    k4 = work[2]
    yt = work[3]
    half = 0.5 * dt
    for i in range(ny):
        yt[i] = y[i] + half * k1[i]
    status = rhs(t + half, yt, k2, args)
    if status != 0:
        return status
    for i in range(ny):
        yt[i] = y[i] + half * k2[i]
    status = rhs(t + half, yt, k3, args)
    if status != 0:
        return status
    for i in range(ny):
        yt[i] = y[i] + dt * k3[i]
    status = rhs(t + dt, yt, k4, args)
    if status != 0:
        return status
    sixth = dt / 6.0
    for i in range(ny):
        y_new[i] = y[i] + sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    return 0


def make_rk4_step(rhs: Callable, compiled: bool = True) -> Callable:
    """Build ``step(t, y, dt, k1, args, work, y_new) -> int`` for ``rhs``.

    Parameters
    ----------
    rhs : callable
        ``rhs(t, y, ydot, args) -> int``; a numba dispatcher when ``compiled``.
    compiled : bool
        Compile the step with numba.

    Notes
    -----
    ``work`` is a ``(4, len(y))`` scratch array; ``k1 = rhs(t, y)`` must be filled on entry.
    ``y_new`` receives ``y(t + dt)``; ``y`` is left untouched so a failed step keeps the last
    good state.
    """
    fn = specialize(rk4_step_template, {"rhs": rhs})
    return njit(fn) if compiled else fn

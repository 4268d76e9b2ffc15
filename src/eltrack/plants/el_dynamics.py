"""The dynamics every Euler-Lagrange plant of :mod:`eltrack.plants.el` shares (eq. 1).

Its parameter vector: the factors ``f_D, f_V, f_G, f_d`` (the module docstring of
:mod:`eltrack.plants.el`), then the parametric disturbance (offset, sin amplitude, cos
amplitude, frequency; n entries each), then, for a Python model, the model's key
(:mod:`eltrack._jit.bridge`). :func:`el_acceleration` solves eq. (1) from the terms buffer
``[D | V v | G | d]`` that either route (compiled functions, or Python called back) fills.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._jit.trig import sincos

__all__ = [
    "F_D",
    "F_DIST",
    "F_G",
    "F_V",
    "N_FACTORS",
    "el_acceleration",
    "el_actuator",
    "el_native",
    "el_output",
]

# Indices of the factors in the parameter vector; the disturbance's 4n values follow them.
F_D, F_V, F_G, F_DIST = range(4)
N_FACTORS = 4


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
    f_d = params[F_D]
    f_v = params[F_V]
    f_g = params[F_G]
    f_dist = params[F_DIST]
    for i in range(n):
        d = buf[od + i] + params[N_FACTORS + i]
        a = params[N_FACTORS + n + i]
        b = params[N_FACTORS + 2 * n + i]
        if a != 0.0 or b != 0.0:
            w = params[N_FACTORS + 3 * n + i]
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


@njit(cache=True)
def el_native(p, v, params, x):
    """The native state of generalized ``(p, v)``: ``[p; v]`` (``el_output`` inverted)."""
    n = p.shape[0]
    for i in range(n):
        x[i] = p[i]
        x[n + i] = v[i]


@njit(cache=True, inline="always")
def el_actuator(x, tau, params, u):
    """Fully actuated in its own coordinates: the joints apply ``tau`` itself."""
    for i in range(tau.shape[0]):
        u[i] = tau[i]

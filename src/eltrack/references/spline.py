"""References given by samples: a piecewise polynomial through them, evaluated compiled.

Two constructions, both with continuous ``p_d``, ``p_d'`` and ``p_d''`` (the law's Ω, eq. 16,
reads ``p_d''``; a jump in it is a jump in the force):

- :func:`spline_reference`: the quintic interpolating spline through a time series
  (``scipy.interpolate.make_interp_spline``, degree 5, C⁴ between the first and the last
  sample). Two end conditions each end: ``"rest"`` (``p_d' = p_d'' = 0``) or ``"natural"``
  (``p_d''' = p_d'''' = 0``, the derivatives at the ends follow the data).
- :func:`waypoint_reference`: a rest-to-rest quintic between consecutive waypoints (the
  minimum-jerk profile ``p_a + (p_b - p_a)(10 s^3 - 15 s^4 + 6 s^5)``; scipy's
  ``BPoly.from_derivatives`` with ``p_d' = p_d'' = 0`` at every waypoint). C², its third
  derivative jumps at the waypoints.

Before the first sample and after the last one the reference holds that position with zero
derivatives. A reference whose ``p_d``, ``p_d'`` or ``p_d''`` jumps at a breakpoint the run
can reach (t >= 0), such as the end of a ``"natural"`` spline that still moves, gets a
:class:`SmoothnessWarning`.

The kernel is one compiled function for every such reference: the breakpoints and the
power-basis coefficients of every piece are in the parameter vector,
``[n, m, k + 1, x_0 .. x_m, c]`` with ``c[(j n + i)(k + 1) + r]`` the coefficient of
``(t - x_j)^(k - r)`` of piece j, coordinate i (scipy's ``PPoly`` order, highest power first).
"""

from __future__ import annotations

import warnings

import numpy as np
from numba import njit

from .base import Reference

__all__ = [
    "SmoothnessWarning",
    "piecewise_kernel",
    "piecewise_reference",
    "spline_reference",
    "waypoint_reference",
]

# Offsets of the header of a piecewise reference's parameters.
_N, _M, _ORDER, _BREAKS = 0, 1, 2, 3


class SmoothnessWarning(UserWarning):
    """A reference's ``p_d``, ``p_d'`` or ``p_d''`` jumps: the law's α̇ assumes them smooth."""


@njit(cache=True, inline="always")
def _piece(params: np.ndarray, t: float) -> int:
    """The piece j with ``x_j <= t < x_{j+1}`` (bisection; t inside ``[x_0, x_m)``)."""
    m = int(params[_M])
    lo = 0
    hi = m
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if params[_BREAKS + mid] <= t:
            lo = mid
        else:
            hi = mid
    return lo


# Inlined into the closed loop like the built-in references: it allocates nothing and calls
# only eltrack's code, so the right-hand side over it is built without numba's runtime.
@njit(cache=True, inline="always")
def piecewise_kernel(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """``[p_d, p_d', p_d'']`` of a piecewise polynomial (layout in the module docstring).

    Horner's scheme for the value and its first two derivatives at once: with ``s = t - x_j``
    and the coefficients ``c_0 .. c_k`` (highest power first), after step r the three
    accumulators hold the value, the first derivative and half the second derivative of the
    polynomial ``c_0 s^r + ... + c_r``.
    """
    n = int(params[_N])
    m = int(params[_M])
    order = int(params[_ORDER])
    first = params[_BREAKS]
    last = params[_BREAKS + m]
    hold = t < first or t >= last
    if t < first:
        j = 0
        s = 0.0
    elif t >= last:
        # The last piece at its right end: the hold starts where the polynomial ends.
        j = m - 1
        s = last - params[_BREAKS + m - 1]
    else:
        j = _piece(params, t)
        s = t - params[_BREAKS + j]
    base = _BREAKS + m + 1 + j * n * order
    for i in range(n):
        row = base + i * order
        value = params[row]
        d1 = 0.0
        half_d2 = 0.0
        for r in range(1, order):
            half_d2 = half_d2 * s + d1
            d1 = d1 * s + value
            value = value * s + params[row + r]
        out[i] = value
        if hold:
            out[n + i] = 0.0
            out[2 * n + i] = 0.0
        else:
            out[n + i] = d1
            out[2 * n + i] = 2.0 * half_d2


def piecewise_reference(
    breaks: np.ndarray, coefficients: np.ndarray, name: str = "piecewise"
) -> Reference:
    """A reference from a piecewise polynomial in scipy's ``PPoly`` form.

    Parameters
    ----------
    breaks : array_like, shape (m + 1,)
        Strictly increasing breakpoints ``x_0 < ... < x_m`` (s).
    coefficients : array_like, shape (k + 1, m, n)
        ``coefficients[r, j, i]`` multiplies ``(t - x_j)^(k - r)`` on piece j for coordinate
        i (``PPoly.c`` of one polynomial per coordinate, stacked on the last axis).
    name : str
        The reference's name.

    Warns
    -----
    SmoothnessWarning
        When ``p_d``, ``p_d'`` or ``p_d''`` jumps at a breakpoint at t >= 0 (the holds
        before ``x_0`` and after ``x_m`` included).
    """
    x = np.asarray(breaks, dtype=np.float64)
    c = np.asarray(coefficients, dtype=np.float64)
    if c.ndim != 3 or x.ndim != 1 or x.shape[0] != c.shape[1] + 1 or c.shape[1] < 1:
        raise ValueError(
            f"piecewise reference: coefficients of shape (k + 1, m, n) and m + 1 breaks "
            f"needed, got {c.shape} and {x.shape}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(c))):
        raise ValueError("piecewise reference: every break and coefficient must be finite")
    if not np.all(np.diff(x) > 0):
        raise ValueError("piecewise reference: the breaks must increase strictly")
    order, m, n = c.shape
    header = np.array([n, m, order], dtype=np.float64)
    params = np.concatenate([header, x, np.transpose(c, (1, 2, 0)).ravel()])
    reference = Reference(name=name, n=n, params=params, kernel=piecewise_kernel)
    jump = _first_jump(reference, x)
    if jump is not None:
        warnings.warn(jump, SmoothnessWarning, stacklevel=2)
    return reference


_DERIVATIVES = ("p_d", "p_d'", "p_d''")


def _first_jump(reference: Reference, breaks: np.ndarray) -> str | None:
    """The first jump of ``p_d``, ``p_d'`` or ``p_d''`` at a breakpoint the run reaches."""
    n = reference.n
    params = reference.params
    m = breaks.shape[0] - 1
    order = int(params[_ORDER])
    coefficients = params[_BREAKS + m + 1 :].reshape(m, n, order)
    # Left limits from the piece that ends there (the hold before x_0: constant at rest),
    # right limits from the kernel itself.
    scale = np.abs(reference.sample(breaks)).max(axis=0) + 1.0
    for j, x in enumerate(breaks):
        # The run starts at t = 0: a first sample there has no "before" that it reaches.
        if x < 0.0 or (j == 0 and x <= 0.0):
            continue
        right = reference(x)
        if j == 0:
            left = (right[0], np.zeros(n), np.zeros(n))
        else:
            left = _ends(coefficients[j - 1], x - breaks[j - 1])
        for d, name in enumerate(_DERIVATIVES):
            # The limits of one polynomial evaluated at its two ends: rounding alone leaves
            # them a few ulps of the coefficients' size apart (the interior breaks of a
            # spline agree to ~1e-14 of the scale); a jump is far larger.
            gap = np.abs(left[d] - right[d])
            bad = np.flatnonzero(gap > 1e-9 * scale[d])
            if bad.size:
                i = int(bad[0])
                where = "the last sample" if j == m else ("the first sample" if j == 0 else "")
                at = f" ({where})" if where else ""
                return (
                    f"the {reference.name} reference's {name}[{i}] jumps at t = {x:.6g} s{at}: "
                    f"from {left[d][i]:.6g} to {right[d][i]:.6g}. The law's α̇ (eq. 16) assumes "
                    "p_d, p_d' and p_d'' continuous: expect a jump in the force there "
                    '(end the samples at rest, or use ends = "rest")'
                )
    return None


def _ends(coefficients: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first and second derivative of one piece (shape (n, k + 1)) at ``s``."""
    order = coefficients.shape[1]
    powers = order - 1 - np.arange(order)
    value = coefficients @ s ** powers.astype(float)
    d1 = coefficients[:, :-1] @ (powers[:-1] * s ** (powers[:-1] - 1.0))
    d2 = coefficients[:, :-2] @ (powers[:-2] * (powers[:-2] - 1) * s ** (powers[:-2] - 2.0))
    return value, d1, d2


_END_CONDITIONS = {
    # Two conditions each end for degree 5: the derivatives set to zero there.
    "rest": [(1, 0.0), (2, 0.0)],
    "natural": [(3, 0.0), (4, 0.0)],
}


def _samples(times: np.ndarray, positions: np.ndarray, least: int) -> tuple[np.ndarray, ...]:
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim == 1:
        p = p[:, None]
    if t.ndim != 1 or p.ndim != 2 or p.shape[0] != t.shape[0]:
        raise ValueError(
            f"times of shape (m,) and positions of shape (m, n) needed, got {t.shape} and {p.shape}"
        )
    if t.shape[0] < least:
        raise ValueError(f"needs at least {least} samples, got {t.shape[0]}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise ValueError("every time and position must be finite")
    if not np.all(np.diff(t) > 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ValueError(
            f"times must increase: sample {k + 1} (t = {t[k + 1]:.6g}) is not after sample "
            f"{k} (t = {t[k]:.6g})"
        )
    return t, p


def _scipy_interpolate():
    # scipy.interpolate takes about 0.5 s to import, and only sampled references need it:
    # imported when one is built, not whenever a scenario is read.
    import scipy.interpolate

    return scipy.interpolate


def spline_reference(
    times: np.ndarray, positions: np.ndarray, ends: str = "rest", name: str = "spline"
) -> Reference:
    """The quintic interpolating spline through a time series.

    Parameters
    ----------
    times : array_like, shape (m,)
        Strictly increasing sample times (s, the simulation's clock); m >= 2.
    positions : array_like, shape (m, n)
        ``p_d`` at each time.
    ends : {"rest", "natural"}
        ``"rest"``: ``p_d' = p_d'' = 0`` at the first and the last sample, so the holds
        before and after join smoothly. ``"natural"``: ``p_d''' = p_d'''' = 0`` there, the
        end velocities follow the data (and a reference still moving at its last sample
        warns: the hold after it jumps).
    name : str
        The reference's name.
    """
    if ends not in _END_CONDITIONS:
        raise ValueError(f"ends: {ends!r} is not one of {', '.join(_END_CONDITIONS)}")
    # A quintic with two conditions each end is determined by two samples; the natural one
    # needs more for the conditions to be independent (scipy refuses fewer than six).
    t, p = _samples(times, positions, 2 if ends == "rest" else 6)
    interpolate = _scipy_interpolate()
    bc = _END_CONDITIONS[ends]
    pieces = []
    for i in range(p.shape[1]):
        spline = interpolate.make_interp_spline(t, p[:, i], k=5, bc_type=(bc, bc))
        pieces.append(interpolate.PPoly.from_spline(spline))
    # from_spline keeps a piece per knot interval, the repeated end knots' empty ones too,
    # and the extrapolation outside [t_0, t_m]: only the pieces of [t_0, t_m] are the spline.
    x = pieces[0].x
    keep = np.flatnonzero((np.diff(x) > 0) & (x[:-1] >= t[0]) & (x[1:] <= t[-1]))
    breaks = np.append(x[keep], x[keep[-1] + 1])
    c = np.stack([pp.c[:, keep] for pp in pieces], axis=-1)
    return piecewise_reference(breaks, c, name=name)


def waypoint_reference(
    times: np.ndarray, positions: np.ndarray, name: str = "waypoints"
) -> Reference:
    """Rest-to-rest quintic segments through waypoints (``p_d' = p_d'' = 0`` at each).

    Parameters
    ----------
    times : array_like, shape (m,)
        Strictly increasing arrival times (s); m >= 2.
    positions : array_like, shape (m, n)
        The waypoints.
    name : str
        The reference's name.
    """
    t, p = _samples(times, positions, 2)
    interpolate = _scipy_interpolate()
    zero = np.zeros(t.shape[0])
    pieces = [
        interpolate.PPoly.from_bernstein_basis(
            interpolate.BPoly.from_derivatives(t, np.stack([p[:, i], zero, zero], axis=1))
        )
        for i in range(p.shape[1])
    ]
    c = np.stack([pp.c for pp in pieces], axis=-1)
    return piecewise_reference(pieces[0].x, c, name=name)

"""Large yaw rates in the hand point's zero dynamics: escape (H29) and the yaw-rate margin.

The linearisation of :mod:`eltrack.plants.hand_stability` says whether a steady motion is
stable; it does not say how far the yaw rate may be pushed from it (by the transient before the
hand point tracks, or by a disturbance) and still come back. For large ``|r|`` the sway
damping of (H23) is ``f_D k(eps) |r| r`` to leading order, and where ``k(eps) > 0`` the yaw
rate grows without bound in finite time: CyberShip II's ``|r| r`` sway term ``Y_|r|r`` then
outweighs the ``|v| v`` term, which the hand point's offset turns into yaw damping. Equations:
docs/underactuated.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.integrate import solve_ivp

from .hand_stability import (
    circle_zero_dynamics,
    pivot_point,
    straight_line_zero_dynamics,
    zero_dynamics,
)
from .usv import ShipCoefficients

__all__ = ["yaw_escape_epsilon", "yaw_rate_margin"]

# A yaw rate this far (rad/s) from the steady one counts as escaped: CyberShip II's fitted
# model is far outside its range there, and the blow-up of (H29) is under way.
_ESCAPED = 100.0
# After the run, "back" means within these of the steady heading (mod 2 pi) and yaw rate.
_BACK_HEADING, _BACK_RATE = 1e-3, 1e-3


def yaw_escape_epsilon(coeffs: ShipCoefficients) -> float:
    """The ``eps`` beyond which large yaw rates are damped in the zero dynamics (H29).

    With ``v = -U sin e - eps r``, the sway damping of (H23) is ``k(eps) |r| r + O(r)`` for
    large ``|r|``, ``k(eps) = Y'_|r|r + (Y'_|v|r - Y'_|r|v) eps - Y'_|v|v eps^2`` (the primes:
    the coefficients with the sign that makes damping positive). Beyond the pivot point a
    positive ``k`` makes ``r`` escape in finite time once it is large; the returned ``eps`` is
    where ``k`` turns negative for good. The model error factors scale ``k`` by ``f_D`` only,
    so they do not move it.

    Parameters
    ----------
    coeffs : ShipCoefficients
        The ship's coefficients.

    Returns
    -------
    float
        ``eps`` (m): the larger root of ``k``, the pivot point if ``k < 0`` beyond it
        everywhere, ``inf`` if ``k`` never turns negative.
    """
    d = coeffs.damping
    y_vv, y_rv = -d["Y_absv_v"], -d["Y_absr_v"]
    y_vr, y_rr = -d["Y_absv_r"], -d["Y_absr_r"]
    pivot = pivot_point(coeffs)
    # k(eps) = -y_vv eps^2 + (y_vr - y_rv) eps + y_rr
    quadratic, linear, constant = -y_vv, y_vr - y_rv, y_rr
    if quadratic == 0.0:
        if linear < 0.0:
            return max(pivot, -constant / linear)
        return pivot if linear == 0.0 and constant < 0.0 else math.inf
    if quadratic > 0.0:
        return math.inf
    disc = linear * linear - 4.0 * quadratic * constant
    if disc < 0.0:
        return pivot
    root = (-linear - math.sqrt(disc)) / (2.0 * quadratic)
    return max(pivot, root)


def _returns(f, steady: np.ndarray, step: float, horizon: float) -> bool:
    def escaped(_t: float, y: np.ndarray) -> float:
        return abs(y[1] - steady[1]) - _ESCAPED

    escaped.terminal = True
    sol = solve_ivp(f, (0.0, horizon), steady + np.array([0.0, step]), method="DOP853",
                    rtol=1e-8, atol=1e-11, events=escaped)  # fmt: skip
    if sol.status != 0:
        return False
    heading = (sol.y[0, -1] - steady[0] + math.pi) % (2.0 * math.pi) - math.pi
    return abs(heading) < _BACK_HEADING and abs(sol.y[1, -1] - steady[1]) < _BACK_RATE


def yaw_rate_margin(
    coeffs: ShipCoefficients,
    speed: float,
    epsilon: float,
    radius: float | None = None,
    factors: Sequence[float] = (1.0, 1.0, 1.0),
    limit: float = 5.0,
    tolerance: float = 1e-3,
) -> float:
    """How far the yaw rate may step from the steady motion and the zero dynamics come back.

    From the steady motion (the straight line's ``psi = r = 0`` or the circle's steady turn,
    H25), the yaw rate is stepped by ``+dr`` and by ``-dr`` and the nonlinear zero dynamics
    (H23) are run for 15 time constants of the linearisation (at most 5000 s); the margin is the
    largest ``dr`` after which both runs return (heading mod 2 pi within 1e-3 rad, yaw rate within
    1e-3 rad/s), found by bisection. A run whose yaw rate moves 100 rad/s away has escaped.

    Parameters
    ----------
    coeffs : ShipCoefficients
        The ship's coefficients.
    speed : float
        ``U`` (m/s).
    epsilon : float
        The hand point's distance ahead of the body origin (m).
    radius : float or None
        The circle's radius (m); None for the straight line.
    factors : sequence of float
        ``(f_M, f_C, f_D)`` of the true plant.
    limit : float
        The largest step tried (rad/s); returned when even that comes back.
    tolerance : float
        The bisection's resolution (rad/s).

    Returns
    -------
    float
        The margin (rad/s); 0 where the steady motion is not stable.
    """
    if radius is None:
        z = straight_line_zero_dynamics(coeffs, speed, epsilon, factors)
    else:
        z = circle_zero_dynamics(coeffs, speed, radius, epsilon, factors)
    if not (math.isfinite(limit) and limit > 0.0 and math.isfinite(tolerance) and tolerance > 0.0):
        raise ValueError(f"limit and tolerance must be positive, got {limit} and {tolerance}")
    if not z.stable:
        return 0.0
    f = zero_dynamics(coeffs, speed, epsilon, radius=radius, factors=factors)
    steady = np.array([z.heading_offset, z.yaw_rate])
    horizon = min(15.0 / abs(z.max_real_part), 5000.0)

    def back(step: float) -> bool:
        return _returns(f, steady, step, horizon) and _returns(f, steady, -step, horizon)

    if back(limit):
        return float(limit)
    low, high = 0.0, float(limit)
    while high - low > tolerance:
        middle = 0.5 * (low + high)
        if back(middle):
            low = middle
        else:
            high = middle
    return low

"""A straight line, then a turn at the same speed: the manoeuvre a vessel meets entering a
turn from a transit (docs/references.md).

For ``t < t_1 = L / U`` the point moves from ``p_0`` along the course ``chi_0`` at speed U; from
``t_1`` on it follows a circle of radius R_t, turning left (``k = +1``) or right (``k = -1``):
``theta(t) = chi_0 + k U (t - t_1) / R_t``, ``p_d = c + k R_t [sin theta, -cos theta]`` with
the centre ``c = p_1 + k R_t [-sin chi_0, cos chi_0]``. The velocity ``U [cos theta, sin theta]``
is continuous; the acceleration steps from 0 to the centripetal ``U^2 / R_t`` at ``t_1`` (a
bounded jump, which the law's ``p_d''`` in Ω takes as it comes). With three coordinates the
heading is the course ``theta``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._jit.trig import sincos
from .base import Reference

__all__ = ["line_turn_reference"]


@njit(cache=True, inline="always")
def line_turn_kernel(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """``[p_d, p_d', p_d'']`` of the line and turn; ``params[7]`` is the coordinates (2, 3)."""
    x0 = params[0]
    y0 = params[1]
    chi0 = params[2]
    speed = params[3]
    t1 = params[4]
    radius = params[5]
    k = params[6]
    n = int(params[7])
    s0, c0 = sincos(chi0)
    if t < t1:
        theta = chi0
        rate = 0.0
        px = x0 + speed * t * c0
        py = y0 + speed * t * s0
        ax = 0.0
        ay = 0.0
        s, c = s0, c0
    else:
        rate = k * speed / radius
        theta = chi0 + rate * (t - t1)
        s, c = sincos(theta)
        # The centre of the turn, at R_t to the turning side of the line's end point.
        cx = x0 + speed * t1 * c0 - k * radius * s0
        cy = y0 + speed * t1 * s0 + k * radius * c0
        px = cx + k * radius * s
        py = cy - k * radius * c
        ax = -speed * rate * s
        ay = speed * rate * c
    out[0] = px
    out[1] = py
    out[n] = speed * c
    out[n + 1] = speed * s
    out[2 * n] = ax
    out[2 * n + 1] = ay
    if n == 3:
        out[2] = theta
        out[5] = rate
        out[8] = 0.0


def line_turn_reference(
    start: tuple[float, float] = (0.0, 0.0),
    course: float = 0.0,
    speed: float = 0.5,
    length: float = 10.0,
    radius: float = 5.0,
    turn: str = "left",
    coordinates: int = 3,
) -> Reference:
    """A straight line of ``length`` m along ``course`` at ``speed``, then a circle of
    ``radius`` turning ``turn``.

    Parameters
    ----------
    start : tuple of float
        ``p_0`` in m.
    course : float
        ``chi_0`` in rad, the direction of the line (earth frame, as the heading).
    speed, length, radius : float
        U in m/s, L and R_t in m, each positive.
    turn : {"left", "right"}
        The side of the turn (left: counter-clockwise).
    coordinates : {3, 2}
        3: ``[x, y, psi]`` with the heading along the course; 2: the path of a point.
    """
    if turn not in ("left", "right"):
        raise ValueError(f"turn: 'left' or 'right', got {turn!r}")
    if coordinates not in (2, 3):
        raise ValueError(f"coordinates: 2 or 3, got {coordinates}")
    for label, value in (("speed", speed), ("length", length), ("radius", radius)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{label}: must be positive, got {value}")
    if len(start) != 2:
        raise ValueError(f"start: expected two numbers (x, y), got {start!r}")
    k = 1.0 if turn == "left" else -1.0
    params = np.array(
        [start[0], start[1], course, speed, length / speed, radius, k, coordinates], np.float64
    )
    if not np.all(np.isfinite(params)):
        raise ValueError("line_turn reference: every value must be finite")
    return Reference(name="line_turn", n=coordinates, params=params, kernel=line_turn_kernel)

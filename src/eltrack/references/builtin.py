"""The built-in references: circle, sinusoid and figure eight, each a compiled kernel with
analytic first and second derivatives (the law needs p_d'' in Ω, eq. 16)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .._jit.trig import sincos
from .base import Reference

__all__ = ["circle_reference", "figure_eight_reference", "sinusoid_reference"]


@njit(cache=True, inline="always")
def circle_kernel(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """The paper's circle (Section 4): ``p_d = [c_x + R cos wt, c_y + R sin wt, wt + psi_0]``."""
    radius = params[0]
    omega = params[1]
    cx = params[2]
    cy = params[3]
    psi0 = params[4]
    s, c = sincos(omega * t)
    out[0] = cx + radius * c
    out[1] = cy + radius * s
    out[2] = omega * t + psi0
    out[3] = -radius * omega * s
    out[4] = radius * omega * c
    out[5] = omega
    out[6] = -radius * omega * omega * c
    out[7] = -radius * omega * omega * s
    out[8] = 0.0


@njit(cache=True, inline="always")
def circle_path_kernel(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """The circle of :func:`circle_kernel` as a path of a point, without the heading."""
    radius = params[0]
    omega = params[1]
    s, c = sincos(omega * t)
    out[0] = params[2] + radius * c
    out[1] = params[3] + radius * s
    out[2] = -radius * omega * s
    out[3] = radius * omega * c
    out[4] = -radius * omega * omega * c
    out[5] = -radius * omega * omega * s


def _planar(coordinates: int) -> bool:
    if coordinates not in (2, 3):
        raise ValueError(
            f"coordinates: 3 (x, y and the heading) or 2 (the path of a point), got {coordinates}"
        )
    return coordinates == 2


def circle_reference(
    radius: float = 5.0,
    angular_rate: float = 0.2,
    center: tuple[float, float] = (0.0, 0.0),
    heading_offset: float = np.pi / 2,
    coordinates: int = 3,
) -> Reference:
    """Planar circle with heading along the path tangent (the paper's reference).

    Parameters
    ----------
    radius : float
        Circle radius R in metres.
    angular_rate : float
        Angular rate w in rad/s (positive: counter-clockwise).
    center : tuple of float
        Circle center ``(c_x, c_y)``.
    heading_offset : float
        ``psi_0``; ``pi/2`` makes the heading the tangent of a counter-clockwise circle.
    coordinates : {3, 2}
        3: ``[x, y, psi]``; 2: ``[x, y]`` only, the path of a point such as an underactuated
        vessel's hand position (plants/usv_hand.py), whose heading is not commanded.
    """
    c = np.asarray(center, dtype=np.float64)
    if c.shape != (2,):
        raise ValueError(f"center: expected two numbers (c_x, c_y), got {center!r}")
    params = np.array([radius, angular_rate, c[0], c[1], heading_offset], dtype=np.float64)
    if not np.all(np.isfinite(params)):
        raise ValueError("circle reference: every value must be finite")
    if not radius > 0.0:
        raise ValueError(f"radius: must be positive, got {radius}")
    if _planar(coordinates):
        return Reference(name="circle", n=2, params=params, kernel=circle_path_kernel)
    return Reference(name="circle", n=3, params=params, kernel=circle_kernel)


@njit(cache=True, inline="always")
def sinusoid_kernel(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """Per coordinate ``p_d,i = o_i + a_i sin(w_i t + phi_i)`` with analytic derivatives.

    ``params = [n, o (n), a (n), w (n), phi (n)]``.
    """
    n = int(params[0])
    for i in range(n):
        offset = params[1 + i]
        amplitude = params[1 + n + i]
        omega = params[1 + 2 * n + i]
        phase = params[1 + 3 * n + i]
        s, c = sincos(omega * t + phase)
        out[i] = offset + amplitude * s
        out[n + i] = amplitude * omega * c
        out[2 * n + i] = -amplitude * omega * omega * s


def sinusoid_reference(
    offset: np.ndarray | list[float],
    amplitude: np.ndarray | list[float],
    angular_frequency: np.ndarray | list[float],
    phase: np.ndarray | list[float] | None = None,
) -> Reference:
    """Joint-space sinusoids ``p_d = offset + amplitude * sin(w t + phase)``, per coordinate.

    Smooth (every derivative bounded), so it suits robot arms: with ``|a_i w_i|`` and
    ``|a_i w_i^2|`` inside the joint's rate and acceleration limits the arm can follow it.

    Parameters
    ----------
    offset, amplitude, angular_frequency : array_like, shape (n,)
        ``o_i`` (rad or m), ``a_i`` and ``w_i`` (rad/s) of each coordinate.
    phase : array_like, shape (n,), optional
        ``phi_i`` in rad; zero when omitted.
    """
    o = np.asarray(offset, dtype=np.float64).ravel()
    n = o.shape[0]
    if n < 1:
        raise ValueError("offset: needs at least one entry")
    parts = [o]
    for label, value in (
        ("amplitude", amplitude),
        ("angular_frequency", angular_frequency),
        ("phase", np.zeros(n) if phase is None else phase),
    ):
        arr = np.asarray(value, dtype=np.float64).ravel()
        if arr.shape[0] != n:
            raise ValueError(f"{label}: has {arr.shape[0]} entries, offset has {n}")
        parts.append(arr)
    params = np.concatenate([[float(n)], *parts])
    if not np.all(np.isfinite(params)):
        raise ValueError("sinusoid reference: every value must be finite")
    return Reference(name="sinusoid", n=n, params=params, kernel=sinusoid_kernel)


@njit(cache=True, inline="always")
def figure_eight_kernel(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """Figure-eight ``x = c_x + A sin(wt)``, ``y = c_y + B sin(2wt)``, heading the tangent.

    The tangent angle of this curve never winds (turning number zero) but sweeps through the
    branch cut of ``atan2``; measured from -pi/2, the rotated tangent ``(-y', x')`` never
    points along the negative axis when B > 0 (``x' = 0`` forces ``y' = -2 B w < 0``), so
    ``psi_d = -pi/2 + atan2(x', -y')`` is continuous for every t. Its derivatives follow from
    ``psi_d' = (x' y'' - y' x'') / (x'^2 + y'^2)`` by the quotient rule (the ``x'' y''`` terms
    of the numerator's derivative cancel).
    """
    A = params[0]
    B = params[1]
    w = params[2]
    cx = params[3]
    cy = params[4]
    s1, c1 = sincos(w * t)
    s2, c2 = sincos(2.0 * w * t)
    xd = A * w * c1
    yd = 2.0 * B * w * c2
    xdd = -A * w * w * s1
    ydd = -4.0 * B * w * w * s2
    xddd = -A * w * w * w * c1
    yddd = -8.0 * B * w * w * w * c2
    num = xd * ydd - yd * xdd
    num_dot = xd * yddd - yd * xddd
    speed2 = xd * xd + yd * yd
    speed2_dot = 2.0 * (xd * xdd + yd * ydd)
    out[0] = cx + A * s1
    out[1] = cy + B * s2
    out[2] = -0.5 * np.pi + np.arctan2(xd, -yd)
    out[3] = xd
    out[4] = yd
    out[5] = num / speed2
    out[6] = xdd
    out[7] = ydd
    out[8] = (num_dot * speed2 - num * speed2_dot) / (speed2 * speed2)


@njit(cache=True, inline="always")
def figure_eight_path_kernel(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """The figure eight of :func:`figure_eight_kernel` as a path of a point, without heading."""
    A = params[0]
    B = params[1]
    w = params[2]
    s1, c1 = sincos(w * t)
    s2, c2 = sincos(2.0 * w * t)
    out[0] = params[3] + A * s1
    out[1] = params[4] + B * s2
    out[2] = A * w * c1
    out[3] = 2.0 * B * w * c2
    out[4] = -A * w * w * s1
    out[5] = -4.0 * B * w * w * s2


def figure_eight_reference(
    x_amplitude: float = 6.0,
    y_amplitude: float = 3.0,
    angular_rate: float = 0.1,
    center: tuple[float, float] = (0.0, 0.0),
    coordinates: int = 3,
) -> Reference:
    """Planar figure-eight (a lemniscate of Gerono, stretched) with heading along the tangent.

    ``p_d = [c_x + A sin(wt), c_y + B sin(2wt), psi_d(t)]``: the path crosses itself at the
    centre and turns both ways, so a law meets the Coriolis and damping couplings with either
    sign of yaw rate (the circle only ever turns left). Speed never vanishes, so the tangent
    heading is defined everywhere; ``psi_d(0) = atan(2B/A)``.

    Parameters
    ----------
    x_amplitude, y_amplitude : float
        A and B in metres, both positive.
    angular_rate : float
        w in rad/s, positive (one figure takes ``2 pi / w`` seconds).
    center : tuple of float
        ``(c_x, c_y)``.
    coordinates : {3, 2}
        As :func:`circle_reference`: 2 leaves the heading out.
    """
    for label, value in (
        ("x_amplitude", x_amplitude),
        ("y_amplitude", y_amplitude),
        ("angular_rate", angular_rate),
    ):
        if not (np.isfinite(value) and value > 0.0):
            raise ValueError(f"{label}: must be positive, got {value}")
    params = np.array(
        [x_amplitude, y_amplitude, angular_rate, center[0], center[1]], dtype=np.float64
    )
    if not np.all(np.isfinite(params)):
        raise ValueError("figure-eight reference: every value must be finite")
    if _planar(coordinates):
        return Reference(name="figure_eight", n=2, params=params, kernel=figure_eight_path_kernel)
    return Reference(name="figure_eight", n=3, params=params, kernel=figure_eight_kernel)

"""The internal dynamics a ship's hand-point output leaves free: their stability (H20-H29).

The hand point ``p_h = [x, y] + eps [cos psi, sin psi]`` (Paliotta, Lefeber, Pettersen et al.,
IEEE TCST 27(4), 2019) of a ship with surge force and yaw moment only is a fully actuated
output away from the pivot point. When ``p_h`` follows its reference exactly, the sway equation
of eq. (29), which no input drives, leaves two states free: the heading relative to the path
tangent ``e = psi - chi`` and the yaw rate ``r``. These are the zero dynamics (H23). This module
states them for a straight line and a circle at constant speed, finds the steady turn (H25),
linearises about it (H26, H27) and maps where the linearisation is stable (H28, H29), so a
user can choose ``eps`` and the reference before running. Equations: docs/underactuated.md.

The true plant scales the inertia, the Coriolis and the damping terms by ``factors``
``(f_M, f_C, f_D)`` as :func:`eltrack.plants.usv.usv_plant` does. The sway disturbance is a
forcing term of (H23), not part of its stability, and is left out here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .base import check_factors
from .usv import ShipCoefficients

__all__ = [
    "PIVOT_CLEARANCE",
    "ZeroDynamics",
    "circle_zero_dynamics",
    "pivot_point",
    "smallest_stable_epsilon",
    "stability_map",
    "straight_line_zero_dynamics",
    "zero_dynamics",
]

# The smallest distance (m) from the pivot point an analysed eps may have: the zero dynamics
# divide by f_M (eps m22 - m23) (H23), 1 mm from the pivot about 0.03 kg m for CyberShip II.
PIVOT_CLEARANCE = 1e-3

# Headings sampled in (-pi/2, pi/2) to bracket the roots of the steady sway equation (H25).
_HEADING_SAMPLES = 721


@dataclass(frozen=True)
class _Terms:
    """The numbers of (H23): nominal inertia entries, sway damping coefficients, factors."""

    m11: float
    m22: float
    m23: float
    # d22 = y_v + y_vv |v| + y_rv |r|, d23 = y_r + y_vr |v| + y_rr |r| (notes §1, positive)
    y_v: float
    y_vv: float
    y_rv: float
    y_r: float
    y_vr: float
    y_rr: float
    f_m: float
    f_c: float
    f_d: float

    def sway_damping(self, v, r):
        """``S = d22(nu) v + d23(nu) r`` of (H23) and its partial derivatives in v and r.

        Elementwise: floats or numpy arrays of the same shape.
        """
        av, ar = np.abs(v), np.abs(r)
        d22 = self.y_v + self.y_vv * av + self.y_rv * ar
        d23 = self.y_r + self.y_vr * av + self.y_rr * ar
        # |v| v and |r| r have derivatives 2|v|, 2|r|; |r| v and |v| r the sign terms, which
        # multiply zero where the sign jumps unless the other velocity is non-zero there.
        s_v = self.y_v + 2.0 * self.y_vv * av + self.y_rv * ar + self.y_vr * np.sign(v) * r
        s_r = self.y_rv * np.sign(r) * v + self.y_r + self.y_vr * av + 2.0 * self.y_rr * ar
        return d22 * v + d23 * r, s_v, s_r


def _finite(label: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{label} must be a finite number, got {value}")
    return value


def _terms(coeffs: ShipCoefficients, factors: Sequence[float]) -> _Terms:
    values = tuple(float(f) for f in factors)
    if len(values) != 3:
        raise ValueError(
            f"factors: needs three numbers (mass, Coriolis, damping), got {tuple(factors)}"
        )
    check_factors(values[0], coriolis_factor=values[1], damping_factor=values[2])
    M0 = coeffs.mass_matrix()
    if not (M0[0, 0] > 0.0 and M0[1, 1] > 0.0):
        raise ValueError(
            f"the ship {coeffs.name!r} needs positive m11 and m22, got {M0[0, 0]} and {M0[1, 1]}"
        )
    d = coeffs.damping
    return _Terms(
        m11=float(M0[0, 0]),
        m22=float(M0[1, 1]),
        m23=float(M0[1, 2]),
        y_v=-d["Y_v"],
        y_vv=-d["Y_absv_v"],
        y_rv=-d["Y_absr_v"],
        y_r=-d["Y_r"],
        y_vr=-d["Y_absv_r"],
        y_rr=-d["Y_absr_r"],
        f_m=values[0],
        f_c=values[1],
        f_d=values[2],
    )


def pivot_point(coeffs: ShipCoefficients, mass_factor: float = 1.0) -> float:
    """The pivot point ``eps_p = m23 / m22`` (H24), in metres ahead of the body origin.

    There the coefficient ``f_M (eps m22 - m23)`` of ``r'`` in the zero dynamics (H23)
    vanishes and the map from (surge force, yaw moment) to the hand point's acceleration is
    singular. A mass factor scales ``m22`` and ``m23`` alike, so it leaves the point unchanged.

    Parameters
    ----------
    coeffs : ShipCoefficients
        The ship's coefficients (:func:`eltrack.plants.usv.load_ship_coefficients`).
    mass_factor : float
        ``f_M`` of the true plant, ``M = f_M M0`` (positive).

    Returns
    -------
    float
        ``eps_p`` (m).
    """
    mass_factor = _finite("mass_factor", mass_factor)
    check_factors(mass_factor)
    m22 = mass_factor * coeffs.mass_matrix()[1, 1]
    if not m22 > 0.0:
        raise ValueError(f"the ship {coeffs.name!r} needs a positive m22, got {m22}")
    return coeffs.pivot_point()


def _check_epsilon(epsilon: float, pivot: float) -> float:
    epsilon = _finite("epsilon", epsilon)
    if abs(epsilon - pivot) <= PIVOT_CLEARANCE:
        raise ValueError(
            f"epsilon = {epsilon} m is within {PIVOT_CLEARANCE * 1e3:.0f} mm of the pivot point "
            f"m23/m22 = {pivot:.6g} m, where (surge force, yaw moment) cannot move the hand point "
            "sideways (the zero dynamics H23 divide by eps m22 - m23)"
        )
    return epsilon


def _yaw_rate(speed: float, radius: float | None) -> float:
    """The reference's turn rate ``omega = U / R`` (H21); 0 on the straight line."""
    if radius is None:
        return 0.0
    radius = float(radius)
    if not math.isfinite(radius):
        raise ValueError(
            f"radius must be a finite number, got {radius} (radius=None is the straight line)"
        )
    if not radius > 0.0:
        raise ValueError(f"radius must be positive, got {radius} m")
    if speed == 0.0:
        raise ValueError("a circle needs a non-zero speed (at rest every heading is steady)")
    return speed / radius


def _rate(t: _Terms, U: float, w: float, eps: float, e: float, r: float) -> float:
    """``r'`` of (H23)."""
    v = -U * math.sin(e) - eps * r
    s, _, _ = t.sway_damping(v, r)
    c = U * math.cos(e)
    a = t.f_m * (eps * t.m22 - t.m23)
    return (t.f_c * t.m11 * c * r - t.f_m * t.m22 * c * (r - w) + t.f_d * s) / a


def _jacobian(t: _Terms, U: float, w: float, eps: float, e: float, r: float) -> np.ndarray:
    """The Jacobian (H26) of (H23) in ``(e, r)``."""
    se, ce = math.sin(e), math.cos(e)
    v = -U * se - eps * r
    _, s_v, s_r = t.sway_damping(v, r)
    a = t.f_m * (eps * t.m22 - t.m23)
    # v = -U sin e - eps r: dv/de = -U cos e, dv/dr = -eps.
    n_e = -t.f_c * t.m11 * U * se * r + t.f_m * t.m22 * U * se * (r - w) - t.f_d * s_v * U * ce
    n_r = (t.f_c * t.m11 - t.f_m * t.m22) * U * ce + t.f_d * (s_r - eps * s_v)
    return np.array([[0.0, 1.0], [n_e / a, n_r / a]])


def _steady_heading(t: _Terms, U: float, w: float, eps: float) -> float:
    """The root of the steady sway equation (H25) nearest the path tangent, in (-pi/2, pi/2)."""

    def residual(e):
        s, _, _ = t.sway_damping(-U * np.sin(e) - eps * w, w)
        return t.f_c * t.m11 * U * np.cos(e) * w + t.f_d * s

    if w == 0.0:
        return 0.0
    grid = np.linspace(-0.5 * np.pi, 0.5 * np.pi, _HEADING_SAMPLES)[1:-1]
    values = residual(grid)
    roots = [float(e) for e in grid[values == 0.0]]
    for i in np.flatnonzero(values[:-1] * values[1:] < 0.0):
        roots.append(brentq(residual, grid[i], grid[i + 1], xtol=1e-15))
    if not roots:
        raise ValueError(
            f"no steady turn at speed {U} m/s on radius {U / w} m with epsilon = {eps} m keeps "
            "the heading within 90 degrees of the path tangent (the steady sway equation H25 "
            "has no root there)"
        )
    return min(roots, key=abs)


@dataclass(frozen=True)
class ZeroDynamics:
    """The zero dynamics (H23) of the hand point linearised about a steady motion.

    Attributes
    ----------
    speed : float
        The hand point's speed ``U`` along the reference (m/s; negative: reversing).
    epsilon : float
        The hand point's distance ahead of the body origin (m).
    radius : float
        The reference circle's radius (m); ``inf`` for the straight line.
    yaw_rate : float
        The steady yaw rate ``omega = U / R`` (rad/s).
    heading_offset : float
        The steady heading relative to the path tangent, ``e = psi - chi`` (rad, H25).
    sway_speed : float
        The steady body-frame sway speed ``v = -U sin e - eps omega`` (m/s, H25).
    matrix : numpy.ndarray
        The 2-by-2 Jacobian of (H23) in ``(e, r)`` at the steady motion (H26, H27).
    eigenvalues : numpy.ndarray
        Its two eigenvalues (1/s, complex).
    """

    speed: float
    epsilon: float
    radius: float
    yaw_rate: float
    heading_offset: float
    sway_speed: float
    matrix: np.ndarray
    eigenvalues: np.ndarray

    @property
    def max_real_part(self) -> float:
        """The largest real part of the eigenvalues (1/s); negative where stable."""
        return float(np.max(self.eigenvalues.real))

    @property
    def stable(self) -> bool:
        """Whether the linearisation is asymptotically stable (H28)."""
        return self.max_real_part < 0.0


def zero_dynamics(
    coeffs: ShipCoefficients,
    speed: float,
    epsilon: float,
    radius: float | None = None,
    factors: Sequence[float] = (1.0, 1.0, 1.0),
) -> Callable[[float, np.ndarray], np.ndarray]:
    """The nonlinear zero dynamics (H23) as ``f(t, [e, r]) -> [e', r']``, for an ODE solver.

    ``e = psi - chi`` is the heading relative to the path tangent ``chi`` (on the straight
    line ``chi = 0``, so ``e = psi``), ``r`` the yaw rate. The hand point moves at ``speed``
    along the line ``[U t, 0]`` or counterclockwise on a circle of ``radius``.

    Parameters
    ----------
    coeffs : ShipCoefficients
        The ship's coefficients.
    speed : float
        ``U`` (m/s): positive forward, negative reversing.
    epsilon : float
        The hand point's distance ahead of the body origin (m), not within 1 mm of the pivot.
    radius : float or None
        The circle's radius ``R`` (m, positive); None for the straight line.
    factors : sequence of float
        ``(f_M, f_C, f_D)``: the true plant's ``M = f_M M0``, ``C = f_C C0``, ``D = f_D D0``.

    Returns
    -------
    callable
        ``f(t, y)`` with ``y = [e, r]`` (rad, rad/s), independent of ``t``.
    """
    t = _terms(coeffs, factors)
    U = _finite("speed", speed)
    eps = _check_epsilon(epsilon, t.m23 / t.m22)
    w = _yaw_rate(U, radius)

    def rhs(_time: float, y: np.ndarray) -> np.ndarray:
        e, r = float(y[0]), float(y[1])
        return np.array([r - w, _rate(t, U, w, eps, e, r)])

    return rhs


def straight_line_zero_dynamics(
    coeffs: ShipCoefficients,
    speed: float,
    epsilon: float,
    factors: Sequence[float] = (1.0, 1.0, 1.0),
) -> ZeroDynamics:
    """The zero dynamics on the straight line ``p_h = [U t, 0]``, linearised at ``psi = r = 0``.

    Eq. (H27): ``A = [[0, 1], [-f_D d22 U / a, -b / a]]`` with ``a = f_M (eps m22 - m23)``,
    ``b = (f_M m22 - f_C m11) U + f_D (d22 eps - d23)``, the damping at the equilibrium
    ``nu = (U, 0, 0)`` (its ``|v|`` and ``|r|`` terms vanish there, and so do their
    derivatives); stable iff ``a``, ``U`` and ``b`` are all positive or all negative (H28).

    Parameters
    ----------
    coeffs : ShipCoefficients
        The ship's coefficients.
    speed : float
        ``U`` (m/s): positive forward, negative reversing.
    epsilon : float
        The hand point's distance ahead of the body origin (m), not within 1 mm of the pivot.
    factors : sequence of float
        ``(f_M, f_C, f_D)`` of the true plant.

    Returns
    -------
    ZeroDynamics
        With ``radius = inf``, zero yaw rate, heading offset and sway speed.
    """
    t = _terms(coeffs, factors)
    U = _finite("speed", speed)
    eps = _check_epsilon(epsilon, t.m23 / t.m22)
    a = t.f_m * (eps * t.m22 - t.m23)
    b = (t.f_m * t.m22 - t.f_c * t.m11) * U + t.f_d * (t.y_v * eps - t.y_r)
    A = np.array([[0.0, 1.0], [-t.f_d * t.y_v * U / a, -b / a]])
    return ZeroDynamics(U, eps, math.inf, 0.0, 0.0, 0.0, A, np.linalg.eigvals(A))


def circle_zero_dynamics(
    coeffs: ShipCoefficients,
    speed: float,
    radius: float,
    epsilon: float,
    factors: Sequence[float] = (1.0, 1.0, 1.0),
) -> ZeroDynamics:
    """The zero dynamics on a circle, linearised about the steady turn (H25, H26, H29).

    The hand point runs counterclockwise on a circle of ``radius`` at ``speed``, so the yaw
    rate settles at ``omega = U / R``; the heading offset ``e`` from the path tangent solves
    the steady sway equation (H25) (the root nearest the tangent in (-90, 90) degrees). A
    clockwise circle is the mirror image: the same eigenvalues, ``e`` and ``v`` of the
    opposite sign.

    Parameters
    ----------
    coeffs : ShipCoefficients
        The ship's coefficients.
    speed : float
        ``U`` (m/s, non-zero): positive forward, negative reversing.
    radius : float
        ``R`` (m, positive).
    epsilon : float
        The hand point's distance ahead of the body origin (m), not within 1 mm of the pivot.
    factors : sequence of float
        ``(f_M, f_C, f_D)`` of the true plant.

    Returns
    -------
    ZeroDynamics
        The steady yaw rate, heading offset and sway speed (what a run records once the hand
        point tracks), the Jacobian (H26) and its eigenvalues.
    """
    if radius is None:
        raise ValueError("radius must be a positive number (straight_line_zero_dynamics: a line)")
    t = _terms(coeffs, factors)
    U = _finite("speed", speed)
    eps = _check_epsilon(epsilon, t.m23 / t.m22)
    w = _yaw_rate(U, radius)
    e = _steady_heading(t, U, w, eps)
    A = _jacobian(t, U, w, eps, e, w)
    v = -U * math.sin(e) - eps * w
    return ZeroDynamics(U, eps, float(radius), w, e, v, A, np.linalg.eigvals(A))


def _analyse(
    coeffs: ShipCoefficients,
    speed: float,
    epsilon: float,
    radius: float | None,
    factors: Sequence[float],
) -> ZeroDynamics:
    if radius is None:
        return straight_line_zero_dynamics(coeffs, speed, epsilon, factors)
    return circle_zero_dynamics(coeffs, speed, radius, epsilon, factors)


def _max_real_part(
    coeffs: ShipCoefficients,
    speed: float,
    epsilon: float,
    radius: float | None,
    factors: Sequence[float],
) -> float:
    """The largest real part, NaN where there is nothing to analyse: at the pivot, at rest on
    a circle, or where the circle has no steady turn."""
    t = _terms(coeffs, factors)
    if abs(epsilon - t.m23 / t.m22) <= PIVOT_CLEARANCE or (radius is not None and speed == 0.0):
        return math.nan
    try:
        return _analyse(coeffs, speed, epsilon, radius, factors).max_real_part
    except ValueError as exc:
        if "no steady turn" in str(exc):
            return math.nan
        raise


def stability_map(
    coeffs: ShipCoefficients,
    speeds: Sequence[float],
    epsilons: Sequence[float],
    radius: float | None = None,
    factors: Sequence[float] = (1.0, 1.0, 1.0),
) -> np.ndarray:
    """The largest real part of the zero dynamics' eigenvalues over a grid of speed and eps.

    Parameters
    ----------
    coeffs : ShipCoefficients
        The ship's coefficients.
    speeds : sequence of float
        Speeds ``U`` (m/s).
    epsilons : sequence of float
        Hand-point distances ``eps`` (m).
    radius : float or None
        The circle's radius (m); None for the straight line.
    factors : sequence of float
        ``(f_M, f_C, f_D)`` of the true plant.

    Returns
    -------
    numpy.ndarray
        Shape ``(len(speeds), len(epsilons))``, 1/s; negative where stable. NaN within 1 mm of
        the pivot point, at zero speed on a circle, and where the circle has no steady turn.
    """
    U = np.array([_finite("speeds", s) for s in np.ravel(speeds)])
    E = np.array([_finite("epsilons", s) for s in np.ravel(epsilons)])
    _terms(coeffs, factors)
    _yaw_rate(1.0, radius)
    out = np.empty((U.size, E.size))
    for i, s in enumerate(U):
        for j, eps in enumerate(E):
            out[i, j] = _max_real_part(coeffs, float(s), float(eps), radius, factors)
    return out


def smallest_stable_epsilon(
    coeffs: ShipCoefficients,
    speed: float,
    radius: float | None = None,
    factors: Sequence[float] = (1.0, 1.0, 1.0),
    epsilon_max: float = 20.0,
    samples: int = 400,
) -> float:
    """The smallest ``eps`` beyond the pivot point for which the zero dynamics are stable.

    The eps from 1 mm beyond the pivot to ``epsilon_max`` are sampled, and the boundary between
    the first stable sample and the one below it is bisected to 1e-9 m. The stable eps need
    not reach ``epsilon_max``: on a circle, an eps of about the radius leaves no steady turn.

    Parameters
    ----------
    coeffs : ShipCoefficients
        The ship's coefficients.
    speed : float
        ``U`` (m/s).
    radius : float or None
        The circle's radius (m); None for the straight line.
    factors : sequence of float
        ``(f_M, f_C, f_D)`` of the true plant.
    epsilon_max : float
        The largest eps searched (m).
    samples : int
        The number of eps sampled (at least 2).

    Returns
    -------
    float
        The boundary (m). The pivot point itself when the first sample is stable (any eps
        from 1 mm beyond the pivot will do); ``inf`` when no sample is.
    """
    t = _terms(coeffs, factors)
    U = _finite("speed", speed)
    pivot = t.m23 / t.m22
    epsilon_max = _finite("epsilon_max", epsilon_max)
    low = pivot + PIVOT_CLEARANCE * (1.0 + 1e-9)
    if not epsilon_max > low:
        raise ValueError(
            f"epsilon_max must exceed the pivot point plus 1 mm ({low:.6g} m), got {epsilon_max}"
        )
    if int(samples) < 2:
        raise ValueError(f"samples must be at least 2, got {samples}")
    _yaw_rate(U, radius)
    grid = np.linspace(low, epsilon_max, int(samples))

    def real_part(eps: float) -> float:
        return _max_real_part(coeffs, U, float(eps), radius, factors)

    stable = np.array([real_part(eps) < 0.0 for eps in grid])
    if not stable.any():
        return math.inf
    first = int(np.argmax(stable))
    if first == 0:
        return float(pivot)
    # Bisection on "stable" (NaN counts as not stable): the boundary to 1e-9 m.
    below, above = float(grid[first - 1]), float(grid[first])
    while above - below > 1e-9:
        middle = 0.5 * (below + above)
        if real_part(middle) < 0.0:
            above = middle
        else:
            below = middle
    return above

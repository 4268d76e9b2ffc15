"""CyberShip II without a sway force, and the hand position that makes it fully actuated
(docs/equations.md H1-H9; Paliotta, Lefeber, Pettersen et al., IEEE TCST 27(4), 2019).

The vessel has two actuators, surge force ``tau_u`` and yaw moment ``tau_r``: its body force is
``tau_b = B [tau_u, tau_r]`` with ``B = [[1, 0], [0, 0], [0, 1]]`` (H1), the sway force
identically zero. Two outputs are offered:

- ``output = "hand"``: the hand position ``p_h = [x, y] + eps [cos psi, sin psi]`` (H2), a
  point ``eps`` ahead of the body origin, with ``n = 2``. The map from ``(tau_u, tau_r)`` to
  ``p_h''`` is ``R(psi) A_eps`` (H4), ``A_eps = diag(1/m11, (eps m22 - m23)/Delta)``, singular
  only at the pivot point ``eps = m23/m22``; a law's force ``tau_h`` becomes the actuators'
  through the *nominal* map, ``[tau_u, tau_r] = K R(psi)^T tau_h`` with
  ``K = A_eps,0^-1 / m11_0``, so that the nominal hand point is a free mass ``m11_0`` (H5): the
  law's ``C2`` is then ``I / (f_M m11_0)``, constant, and everything the
  nominal map leaves out is its model error. The heading and the sway speed are internal
  states the output leaves free (docs/underactuated.md); a guard stops the run when the
  vessel's hand point moves against its heading (H9).
- ``output = "pose"``: the paper's coordinates ``p = eta`` (``n = 3``) with the law's sway
  force dropped at the actuators: the naive variant, kept as an ablation that shows why the
  output has to change.
"""

from __future__ import annotations

import functools
import math
import warnings
from pathlib import Path

import numpy as np
from numba import njit

from .._jit.trig import sincos
from .base import ACTUATOR_LIMITS, Plant, StateGroup
from .ship_data import ship_inputs
from .usv import (
    PARAMETERS_SIZE,
    body_disturbance,
    body_rates,
    ship_matrices,
    ship_parameters,
    usv_coriolis,
    usv_gravity,
    usv_inertia,
    usv_output,
)

__all__ = [
    "HAND_OUTPUTS",
    "HandDistanceWarning",
    "hand_point_model",
    "usv_hand_plant",
]

HAND_OUTPUTS = ("hand", "pose")
"""The outputs of the underactuated vessel: the hand position (n = 2) or the pose (n = 3)."""

# The hand point's block after the ship's parameters: eps, the nominal yaw scale g_r of (H5),
# the hand point's inertia m11 (H6), cos of the largest drift angle, the speed below which
# the drift is not looked at, and the largest yaw rate (H9).
_EPS = PARAMETERS_SIZE
_YAW = _EPS + 1
_MASS = _EPS + 2
_COS_DRIFT = _EPS + 3
_MIN_SPEED = _EPS + 4
_MAX_YAW_RATE = _EPS + 5
_SIZE = _EPS + 6

# Nearer the pivot point than this, the yaw scale g_r ~ 1/(eps - eps_p) of (H5) amplifies
# every error of the law's force into yaw moment (at 1 cm: 2.5 times g_r at 4 cm).
_PIVOT_MARGIN = 0.01


class HandDistanceWarning(UserWarning):
    """A hand distance at which the vessel's internal dynamics cannot be stable under way."""


def _yaw_scale(M0: np.ndarray, eps: float) -> float:
    """``g_r`` of (H5): ``tau_r = g_r a_2`` makes the nominal hand point a free mass m11_0."""
    delta = M0[1, 1] * M0[2, 2] - M0[1, 2] * M0[2, 1]
    return float(delta / (M0[0, 0] * (eps * M0[1, 1] - M0[1, 2])))


@njit(cache=True, inline="always")
def _hand_velocity(x, params):
    """The hand point's body-frame velocity ``w = [u, v + eps r]`` (H3)."""
    return x[3], x[4] + params[_EPS] * x[5]


@njit(cache=True, inline="always")
def hand_output(x, params, p, v):
    """(H2)-(H3): ``p = [x, y] + eps [cos psi, sin psi]``, ``v = R(psi) [u, v + eps r]``."""
    s, c = sincos(x[2])
    w0, w1 = _hand_velocity(x, params)
    eps = params[_EPS]
    p[0] = x[0] + eps * c
    p[1] = x[1] + eps * s
    v[0] = c * w0 - s * w1
    v[1] = s * w0 + c * w1


@njit(cache=True, inline="always")
def hand_actuator(x, tau, params, u):
    """(H5): ``[tau_u, tau_r] = diag(1, g_r) R(psi)^T tau_h``; the sway force is zero (H1)."""
    s, c = sincos(x[2])
    u[0] = c * tau[0] + s * tau[1]
    u[1] = 0.0
    u[2] = params[_YAW] * (-s * tau[0] + c * tau[1])


@njit(cache=True, inline="always")
def hand_actuation(x, u, params, tau):
    """(H5) inverted: the hand force of surge force ``u[0]`` and yaw moment ``u[2]`` (a sway
    entry is not an actuator's and is ignored)."""
    s, c = sincos(x[2])
    a0 = u[0]
    a1 = u[2] / params[_YAW]
    tau[0] = c * a0 - s * a1
    tau[1] = s * a0 + c * a1


@njit(cache=True, inline="always")
def hand_rhs(t, x, tau, params, xdot):
    """Eq. (29) under (H1) and (H5): the law's hand force through the nominal input map."""
    s, c = sincos(x[2])
    b0 = c * tau[0] + s * tau[1]
    b2 = params[_YAW] * (-s * tau[0] + c * tau[1])
    body_rates(t, x, s, c, b0, 0.0, b2, params, xdot)


@njit(cache=True, inline="always")
def hand_guard(x, params):
    """(H9): outside when the yaw rate exceeds the largest (the hull spinning about a hand point
    that stands still; returns ``-|r|``), or when the hand point, faster than the least speed,
    moves at a drift angle from the heading above the largest (``u < cos(beta_max) |w|``;
    returns the angle)."""
    # No trigonometry: the guard runs at every step's sample.
    w0, w1 = _hand_velocity(x, params)
    if abs(x[5]) > params[_MAX_YAW_RATE]:
        return True, -abs(x[5])
    speed2 = w0 * w0 + w1 * w1
    least = params[_MIN_SPEED]
    if speed2 > least * least and w0 < params[_COS_DRIFT] * np.sqrt(speed2):
        return True, math.atan2(abs(w1), w0)
    return False, 0.0


def _guard_message(value: float, max_drift_angle: float, max_yaw_rate: float) -> str:
    """What a stop at the guard (H9) says, from its value (a drift angle, or ``-|r|``)."""
    if value < 0.0:
        return (
            f"the yaw rate reached {-value:.4g} rad/s, more than max_yaw_rate = "
            f"{max_yaw_rate:.4g} rad/s: the hull spins about its hand point (a reference that "
            "stops or slows leaves the heading unstable; docs/underactuated.md)"
        )
    return (
        f"the hand point moves at {value:.4g} rad from the heading, more than max_drift_angle "
        f"= {max_drift_angle:.4g} rad: the vessel slides sideways or backwards and its heading "
        "no longer follows the path (a reference that reverses or turns too fast for it; "
        "docs/underactuated.md)"
    )


@njit(cache=True)
def hand_inertia(p, params, D):
    """(H6): the hand point's inertia ``f_M m11_0 I``, the same in every direction."""
    m = params[_MASS]
    D[0] = m
    D[1] = 0.0
    D[2] = 0.0
    D[3] = m


@njit(cache=True)
def hand_coriolis(p, v, params, V):
    """(H7): zero in the output's own coordinates; the Coriolis, damping and sway terms depend
    on the internal state (heading, sway speed), which ``(p_h, p_h')`` does not contain."""
    for i in range(4):
        V[i] = 0.0


@njit(cache=True)
def hand_gravity(p, params, G):
    """No restoring force in the horizontal plane."""
    G[0] = 0.0
    G[1] = 0.0


@njit(cache=True, inline="always")
def pose_actuator(x, tau, params, u):
    """The paper's ``tau_b = J(psi)^T tau`` with the sway force dropped (H1)."""
    s, c = sincos(x[2])
    u[0] = c * tau[0] + s * tau[1]
    u[1] = 0.0
    u[2] = tau[2]


@njit(cache=True, inline="always")
def pose_actuation(x, u, params, tau):
    """``tau = J(psi) B [u_0, u_2]``: the generalized force of surge force and yaw moment."""
    s, c = sincos(x[2])
    tau[0] = c * u[0]
    tau[1] = s * u[0]
    tau[2] = u[2]


@njit(cache=True, inline="always")
def pose_rhs(t, x, tau, params, xdot):
    """Eq. (29) under the paper's force with its sway component dropped (H1)."""
    s, c = sincos(x[2])
    body_rates(t, x, s, c, c * tau[0] + s * tau[1], 0.0, tau[2], params, xdot)


def hand_point_model(plant: Plant, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hand point's Euler-Lagrange form ``D_h p_h'' + n_h = tau_h`` at ``(t, x)`` (H8).

    From the ship's matrices, independently of the compiled kernels:
    ``D_h = (R A K R^T)^-1`` with ``A = H M^-1 B``, ``H = [[1, 0, 0], [0, 1, eps]]``, ``K``
    the nominal map of (H5), and ``n_h = -D_h R (H M^-1 (d - (C + D) nu) + r S w)``.

    Returns
    -------
    D_h : ndarray, shape (2, 2)
    n_h : ndarray, shape (2,)
    """
    if plant.params.shape[0] != _SIZE:
        raise ValueError(f"plant {plant.name!r} is not the hand point of a vessel")
    eps = float(plant.params[_EPS])
    nu = np.asarray(x[3:6], float)
    M, C, D = ship_matrices(plant.params, nu)
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, eps]])
    B = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    K = np.diag([1.0, float(plant.params[_YAW])])
    psi = float(x[2])
    R = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    Minv = np.linalg.inv(M)
    D_h = np.linalg.inv(R @ H @ Minv @ B @ K @ R.T)
    u, v, r = nu
    w = np.array([u, v + eps * r])
    drift = H @ Minv @ (body_disturbance(plant, t) - (C + D) @ nu) + r * np.array([-w[1], w[0]])
    return D_h, -D_h @ R @ drift


def usv_hand_plant(
    parameters: str | Path = "cybership2",
    output: str = "hand",
    hand_distance: float = 0.5,
    max_drift_angle: float = math.pi / 2,
    min_speed: float = 0.05,
    max_yaw_rate: float = 1.0,
    mass_factor: float = 1.2,
    coriolis_factor: float = 1.2,
    damping_factor: float = 1.2,
    disturbance_offset: tuple[float, float, float] = (0.0, 0.0, 0.1),
    disturbance_sin: tuple[float, float, float] = (0.5, 0.0, 0.0),
    disturbance_cos: tuple[float, float, float] = (0.0, -0.1, 0.0),
    disturbance_frequency: tuple[float, float, float] = (1.0, 1.0, 1.0),
    initial_eta: tuple[float, float, float] = (5.0, 0.0, np.pi / 2),
    initial_nu: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Plant:
    """CyberShip II with surge force and yaw moment only (H1).

    Parameters
    ----------
    parameters : str or Path
        Coefficient set: the shipped ``"cybership2"`` or a TOML file (plants/usv.py).
    output : {"hand", "pose"}
        ``"hand"``: the hand position, n = 2 (H2); ``"pose"``: ``eta``, n = 3, the law's sway
        force dropped (the naive variant).
    hand_distance : float
        ``eps`` in m, ahead of the body origin; at least 1 cm from the pivot point
        ``m23/m22`` (0.032 m for CyberShip II). docs/underactuated.md says which ``eps`` keeps
        the internal dynamics stable at which speed.
    max_drift_angle : float
        The guard's bound (H9) in rad, in (0, pi]: the run stops when the hand point moves at a
        larger angle from the heading (pi: never).
    min_speed : float
        The hand point's speed (m/s) below which the guard does not look at the drift angle (at
        rest its course is not defined).
    max_yaw_rate : float
        The guard's bound on ``|r|`` in rad/s (inf: none): a hull spinning about a hand point
        that stands still is caught by it.
    initial_eta : tuple
        ``(x, y, psi)`` at t = 0; with ``output = "hand"``, ``(x, y)`` is the hand point's
        position (the body origin starts ``eps`` behind it), so a change of ``eps`` keeps the
        start.
    mass_factor, coriolis_factor, damping_factor, disturbance_*, initial_nu
        As :func:`eltrack.plants.usv.usv_plant`: the true plant, its disturbance, the initial
        body velocity.
    """
    if output not in HAND_OUTPUTS:
        raise ValueError(f"output: {output!r} is not one of {', '.join(HAND_OUTPUTS)}")
    coeffs, x0, dist = ship_inputs(
        parameters,
        (mass_factor, coriolis_factor, damping_factor),
        (disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency),
        initial_eta,
        initial_nu,
    )
    M0 = coeffs.mass_matrix()
    eps = float(hand_distance)
    pivot = coeffs.pivot_point()
    if output == "hand" and not (math.isfinite(eps) and abs(eps - pivot) >= _PIVOT_MARGIN):
        raise ValueError(
            f"hand_distance: {hand_distance} m is within {_PIVOT_MARGIN} m of the pivot point "
            f"m23/m22 = {pivot:.4g} m of {coeffs.name!r}, where surge force and yaw moment "
            "cannot move the hand point sideways (docs/underactuated.md)"
        )
    if not (0.0 < max_drift_angle <= math.pi):
        raise ValueError(f"max_drift_angle: must be in (0, pi] rad, got {max_drift_angle}")
    if not (math.isfinite(min_speed) and min_speed >= 0.0):
        raise ValueError(f"min_speed: must be a non-negative speed in m/s, got {min_speed}")
    if not max_yaw_rate > 0.0:
        raise ValueError(f"max_yaw_rate: must be a positive rate in rad/s, got {max_yaw_rate}")
    if output == "hand" and eps < pivot:
        warnings.warn(
            f"hand_distance: {eps} m is behind the pivot point {pivot:.4g} m, where the internal "
            "dynamics are unstable under way forward (docs/underactuated.md)",
            HandDistanceWarning,
            stacklevel=2,
        )
    if output == "hand":
        # The hand point's own start: the body origin is eps behind it along the heading.
        x0[:2] -= eps * np.array([math.cos(x0[2]), math.sin(x0[2])])
    limits = coeffs.actuator_limits
    common: dict = dict(
        name="usv_underactuated",
        initial_state=x0,
        state_groups=(
            StateGroup("eta", ("x", "y", "psi"), ("m", "m", "rad"), "earth-frame pose"),
            StateGroup("nu", ("u", "v", "r"), ("m/s", "m/s", "rad/s"), "body-frame velocity"),
        ),
        actuators=("surge", "sway", "yaw"),
        actuator_units=("N", "N", "N m"),
    )
    meta = {
        "parameters": coeffs.name,
        "output": output,
        **({} if limits is None else {ACTUATOR_LIMITS: list(limits)}),
    }
    if output == "pose":
        common.update(
            n=3,
            rhs=pose_rhs,
            output=usv_output,
            actuator=pose_actuator,
            actuation=pose_actuation,
            coordinates=("x", "y", "psi"),
            coordinate_units=("m", "m", "rad"),
            nominal_inverse_inertia=np.linalg.inv(M0),
            inertia=usv_inertia,
            coriolis=usv_coriolis,
            gravity=usv_gravity,
        )

        def pack(factors: tuple[float, float, float], d: np.ndarray) -> np.ndarray:
            return ship_parameters(coeffs, *factors, d)
    else:
        yaw = _yaw_scale(M0, eps)
        guard = [math.cos(max_drift_angle), min_speed, max_yaw_rate]
        meta["hand_distance"] = eps
        meta["pivot_point"] = pivot
        common.update(
            n=2,
            rhs=hand_rhs,
            output=hand_output,
            actuator=hand_actuator,
            actuation=hand_actuation,
            guard=hand_guard,
            guard_text=functools.partial(
                _guard_message, max_drift_angle=max_drift_angle, max_yaw_rate=max_yaw_rate
            ),
            min_reference_speed=min_speed,
            coordinates=("x_h", "y_h"),
            coordinate_units=("m", "m"),
            nominal_inverse_inertia=np.eye(2) / M0[0, 0],
            inertia=hand_inertia,
            coriolis=hand_coriolis,
            gravity=hand_gravity,
        )

        def pack(factors: tuple[float, float, float], d: np.ndarray) -> np.ndarray:
            block = [eps, yaw, factors[0] * M0[0, 0], *guard]
            return np.concatenate([ship_parameters(coeffs, *factors, d), block])

    nominal = Plant(
        params=pack((1.0, 1.0, 1.0), np.zeros(12)),
        metadata={**meta, "factors": [1.0, 1.0, 1.0]},
        **common,
    )
    factors = (mass_factor, coriolis_factor, damping_factor)
    return Plant(
        params=pack(factors, dist),
        nominal=nominal,
        metadata={**meta, "factors": list(factors)},
        **common,
    )

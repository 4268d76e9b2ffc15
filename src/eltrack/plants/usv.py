"""CyberShip II, the 3-DOF surface vessel of Section 4 (eq. 29; notes §1 and §2).

Native state ``x = [eta; nu]``: earth-frame pose ``eta = (x, y, psi)`` and body-frame velocity
``nu = (u, v, r)``. Dynamics ``M nu' + C(nu) nu + D(nu) nu = tau_b + d(t)``, ``eta' = J(psi) nu``.

The controller is derived for ``p' = v``; it runs on ``p = eta``, ``v = J(psi) nu`` and its
generalized force ``tau_e`` becomes the body-frame force ``tau_b = J(psi)^T tau_e`` by virtual
work (notes §2).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
from numba import njit

from .._jit.trig import sincos
from .base import Plant, StateGroup
from .current import OceanCurrent, current_block, current_velocity
from .ship_data import (
    ShipCoefficients,
    limits_metadata,
    load_ship_coefficients,
    ship_inputs,
)
from .waves import Waves, wave_block, wave_elevation, wave_load

# ShipCoefficients, load_ship_coefficients and ship_inputs live in plants/ship_data.py and
# are re-exported here, with the ship they describe.
__all__ = [
    "PARAMETERS_SIZE",
    "ShipCoefficients",
    "load_ship_coefficients",
    "body_disturbance",
    "body_rates",
    "current_at",
    "nominal_matrices",
    "ship_inputs",
    "ship_matrices",
    "ship_parameters",
    "usv_plant",
    "wave_elevation_at",
    "wave_load_at",
]

# Offsets into the parameter vector (see ``ship_parameters``).
_MINV = 0
_M = 9
_MC = 18  # m11, m22, m23 as used by C(nu), scaled by the Coriolis factor
_DL = 21  # 15 damping coefficients, sign-flipped so that D(nu) is positive, scaled
_DIST = 36  # offset(3), sin amplitude(3), cos amplitude(3), frequency(3)
_SIZE = 48
PARAMETERS_SIZE = _SIZE
"""Length of the ship's own parameter vector (:func:`ship_parameters`); a plant built on it
(plants/usv_hand.py) appends its own block from there."""
# With a current or waves (usv_environment_rhs), the vector goes on: at _SIZE the offset of
# the waves' block (plants/waves.py), from _CURRENT the current's block (plants/current.py).
_CURRENT = _SIZE + 1


def nominal_matrices(coeffs: ShipCoefficients, nu: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(M0, C0(nu), D0(nu))`` evaluated in numpy, for inspection and tests (notes §1)."""
    return ship_matrices(ship_parameters(coeffs, 1.0, 1.0, 1.0, np.zeros(12)), nu)


def ship_matrices(params: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(M, C(nu), D(nu))`` of a ship parameter vector (its factors included), in numpy."""
    params = np.asarray(params, float)
    cd = np.empty(9)
    _coriolis_damping(np.asarray(nu, float), params, cd, 1.0, 0.0)
    C = cd.reshape(3, 3).copy()
    _coriolis_damping(np.asarray(nu, float), params, cd, 0.0, 1.0)
    return params[_M : _M + 9].reshape(3, 3).copy(), C, cd.reshape(3, 3).copy()


def ship_parameters(
    coeffs: ShipCoefficients,
    mass_factor: float,
    coriolis_factor: float,
    damping_factor: float,
    disturbance: np.ndarray,
) -> np.ndarray:
    """The parameter vector of the ship's kernels: ``M^-1``, ``M``, the Coriolis and damping
    coefficients scaled by their factors, the disturbance's 12 values (notes §1)."""
    M0 = coeffs.mass_matrix()
    M = mass_factor * M0
    params = np.zeros(_SIZE)
    params[_MINV : _MINV + 9] = np.linalg.inv(M).ravel()
    params[_M : _M + 9] = M.ravel()
    params[_MC : _MC + 3] = coriolis_factor * np.array([M0[0, 0], M0[1, 1], M0[1, 2]])
    params[_DL : _DL + 15] = damping_factor * coeffs.damping_vector()
    params[_DIST : _DIST + 12] = disturbance
    return params


@njit(cache=True)
def _entries(u, v, r, params):
    """The non-zero entries of C(nu) and D(nu) (notes §1): ``c13, c23, d11, ..., d33``."""
    m11 = params[_MC]
    m22 = params[_MC + 1]
    m23 = params[_MC + 2]
    dl = params[_DL : _DL + 15]
    au = abs(u)
    av = abs(v)
    ar = abs(r)
    return (
        -m22 * v - m23 * r,
        m11 * u,
        dl[0] + dl[1] * au + dl[2] * u * u,
        dl[3] + dl[4] * av + dl[5] * ar,
        dl[6] + dl[7] * av + dl[8] * ar,
        dl[9] + dl[10] * av + dl[11] * ar,
        dl[12] + dl[13] * av + dl[14] * ar,
    )


@njit(cache=True)
def _coriolis_damping(nu, params, out, wc, wd):
    """Flat ``wc*C(nu) + wd*D(nu)``: C skew-symmetric, D the damping matrix."""
    c13, c23, d11, d22, d23, d32, d33 = _entries(nu[0], nu[1], nu[2], params)
    out[0] = wd * d11
    out[1] = 0.0
    out[2] = wc * c13
    out[3] = 0.0
    out[4] = wd * d22
    out[5] = wc * c23 + wd * d23
    out[6] = -wc * c13
    out[7] = -wc * c23 + wd * d32
    out[8] = wd * d33


@njit(cache=True, inline="always")
def _sincos_reusing(w, t, w_known, s_known, c_known):
    """``sin(w t), cos(w t)``, reusing the pair already computed for ``w_known`` if equal."""
    if w == w_known:
        return s_known, c_known
    return sincos(w * t)


# Inlined: a call is a barrier that spills every vector register live in the caller.
@njit(cache=True, inline="always")
def _disturbance(t, params):
    """Body-frame disturbance ``d_i(t) = o_i + a_i sin(w_i t) + b_i cos(w_i t)``.

    Components that share a frequency (all three in the paper) share one sine and cosine
    (the C library's sincos had 15-20 % of the closed loop's profile samples).
    """
    o = params[_DIST : _DIST + 12]
    s0, c0 = sincos(o[9] * t)
    s1, c1 = _sincos_reusing(o[10], t, o[9], s0, c0)
    if o[11] == o[9]:
        s2, c2 = s0, c0
    else:
        s2, c2 = _sincos_reusing(o[11], t, o[10], s1, c1)
    return (
        o[0] + o[3] * s0 + o[6] * c0,
        o[1] + o[4] * s1 + o[7] * c1,
        o[2] + o[5] * s2 + o[8] * c2,
    )


@njit(cache=True)
def _coriolis_damping_force(u, v, r, params):
    """``(C(nu) + D(nu)) nu`` without forming the matrices (hot loop: no allocation)."""
    c13, c23, d11, d22, d23, d32, d33 = _entries(u, v, r, params)
    return (
        c13 * r + d11 * u,
        c23 * r + d22 * v + d23 * r,
        -c13 * u - c23 * v + d32 * v + d33 * r,
    )


@njit(cache=True, inline="always")
def body_rates(t, x, s, c, b0, b1, b2, params, xdot):
    """Eq. (29) under the body-frame force ``tau_b = (b0, b1, b2)``: ``eta' = J(psi) nu`` and
    ``M nu' = tau_b + d(t) - (C(nu) + D(nu)) nu``; ``s, c`` are the heading's sine and cosine."""
    u = x[3]
    v = x[4]
    r = x[5]
    xdot[0] = c * u - s * v
    xdot[1] = s * u + c * v
    xdot[2] = r
    d0, d1, d2 = _disturbance(t, params)
    n0, n1, n2 = _coriolis_damping_force(u, v, r, params)
    f0 = b0 + d0 - n0
    f1 = b1 + d1 - n1
    f2 = b2 + d2 - n2
    mi = params[_MINV : _MINV + 9]
    xdot[3] = mi[0] * f0 + mi[1] * f1 + mi[2] * f2
    xdot[4] = mi[3] * f0 + mi[4] * f1 + mi[5] * f2
    xdot[5] = mi[6] * f0 + mi[7] * f1 + mi[8] * f2


@njit(cache=True, inline="always")
def usv_rhs(t, x, tau, params, xdot):
    """Eq. (29) with ``tau_b = J(psi)^T tau``: kinematics and body-frame dynamics."""
    s, c = sincos(x[2])
    body_rates(t, x, s, c, c * tau[0] + s * tau[1], -s * tau[0] + c * tau[1], tau[2], params, xdot)


@njit(cache=True, inline="always")
def usv_environment_rhs(t, x, tau, params, xdot):
    """Eq. (E2) with ``tau_b = J(psi)^T tau``: the ship in a current and waves.

    ``nu`` (the state) is the velocity over ground; ``C`` and ``D`` act on the velocity
    through the water ``nu_r = nu - nu_c`` and ``nu' = nu_r' + nu_c'`` (eq. E3).
    """
    s, c = sincos(x[2])
    u = x[3]
    v = x[4]
    r = x[5]
    xdot[0] = c * u - s * v
    xdot[1] = s * u + c * v
    xdot[2] = r
    vcx, vcy, acx, acy = current_velocity(t, params, _CURRENT)
    # nu_c = J(psi)^T v_c and its rate -S(r) nu_c + J(psi)^T v_c' (eq. E3).
    uc = c * vcx + s * vcy
    vc = -s * vcx + c * vcy
    ducdt = r * vc + c * acx + s * acy
    dvcdt = -r * uc - s * acx + c * acy
    d0, d1, d2 = _disturbance(t, params)
    w0, w1, w2 = wave_load(t, x[0], x[1], x[2], params, int(params[_SIZE]))
    n0, n1, n2 = _coriolis_damping_force(u - uc, v - vc, r, params)
    f0 = c * tau[0] + s * tau[1] + d0 + w0 - n0
    f1 = -s * tau[0] + c * tau[1] + d1 + w1 - n1
    f2 = tau[2] + d2 + w2 - n2
    mi = params[_MINV : _MINV + 9]
    xdot[3] = mi[0] * f0 + mi[1] * f1 + mi[2] * f2 + ducdt
    xdot[4] = mi[3] * f0 + mi[4] * f1 + mi[5] * f2 + dvcdt
    xdot[5] = mi[6] * f0 + mi[7] * f1 + mi[8] * f2


def body_disturbance(plant: Plant, t: float) -> np.ndarray:
    """The body-frame disturbance ``d(t)`` of a ship plant."""
    return np.array(_disturbance(float(t), plant.params))


def _environment_offset(plant: Plant) -> int:
    if plant.rhs is not usv_environment_rhs:
        raise ValueError(f"the {plant.name} plant has no current or waves")
    return int(plant.params[_SIZE])


def current_at(plant: Plant, t: float) -> np.ndarray:
    """The earth-frame current velocity ``v_c(t) = (v_x, v_y)`` of a ship plant (eq. E1)."""
    _environment_offset(plant)
    return np.array(current_velocity(float(t), plant.params, _CURRENT)[:2])


def wave_load_at(plant: Plant, t: float, x: np.ndarray) -> np.ndarray:
    """The body-frame wave load ``(X, Y, N)`` on a ship plant at native state ``x`` (E7)."""
    o = _environment_offset(plant)
    return np.array(wave_load(float(t), x[0], x[1], x[2], plant.params, o))


def wave_elevation_at(plant: Plant, t: float, point: tuple[float, float]) -> float:
    """The wave elevation ``zeta(t)`` at an earth-frame point (eq. E6)."""
    o = _environment_offset(plant)
    return float(wave_elevation(float(t), float(point[0]), float(point[1]), plant.params, o))


@njit(cache=True, inline="always")
def usv_output(x, params, p, v):
    """Generalized coordinates (notes §2): ``p = eta``, ``v = J(psi) nu``."""
    s, c = sincos(x[2])
    p[0] = x[0]
    p[1] = x[1]
    p[2] = x[2]
    v[0] = c * x[3] - s * x[4]
    v[1] = s * x[3] + c * x[4]
    v[2] = x[5]


@njit(cache=True, inline="always")
def usv_actuator(x, tau, params, u):
    """Body-frame force by virtual work (notes §2): ``tau_b = J(psi)^T tau_e``."""
    s, c = sincos(x[2])
    u[0] = c * tau[0] + s * tau[1]
    u[1] = -s * tau[0] + c * tau[1]
    u[2] = tau[2]


@njit(cache=True, inline="always")
def usv_actuation(x, u, params, tau):
    """Earth-frame generalized force of body-frame force ``u``: ``tau_e = J(psi) tau_b``."""
    s, c = sincos(x[2])
    tau[0] = c * u[0] - s * u[1]
    tau[1] = s * u[0] + c * u[1]
    tau[2] = u[2]


@njit(cache=True)
def usv_native(p, v, params, x):
    """The native state of generalized ``(p, v)``: ``[eta; nu]``, ``nu = J(psi)^T v``."""
    s, c = sincos(p[2])
    x[0] = p[0]
    x[1] = p[1]
    x[2] = p[2]
    x[3] = c * v[0] + s * v[1]
    x[4] = -s * v[0] + c * v[1]
    x[5] = v[2]


@njit(cache=True)
def _rotation(psi):
    """``J(psi)`` of eq. (29), flat row-major, as a tuple (no allocation in the hot loop)."""
    s, c = sincos(psi)
    return (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


@njit(cache=True)
def _congruence(J, A, oa, out):
    """``out = J A J^T`` for flat 3-by-3 ``J`` and ``A = A_flat[oa:oa+9]``."""
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                for m in range(3):
                    acc += J[i * 3 + k] * A[oa + k * 3 + m] * J[j * 3 + m]
            out[i * 3 + j] = acc


@njit(cache=True)
def usv_inertia(p, params, D):
    """Earth-frame inertia ``M_eta = J M J^T`` (notes §2)."""
    _congruence(_rotation(p[2]), params, _M, D)


@njit(cache=True)
def usv_coriolis(p, v, params, V):
    """Earth-frame ``V_eta = J (C + D) J^T + J M J'^T`` with ``nu = J^T v`` (notes §2)."""
    s, c = sincos(p[2])
    J = (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    c13, c23, d11, d22, d23, d32, d33 = _entries(
        c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2], params
    )
    cd = (d11, 0.0, c13, 0.0, d22, c23 + d23, -c13, -c23 + d32, d33)
    r = v[2]
    # J'^T = r * dJ/dpsi^T, non-zero only in its upper-left 2x2 block.
    jdt = (-s * r, c * r, 0.0, -c * r, -s * r, 0.0, 0.0, 0.0, 0.0)
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                for m in range(3):
                    acc += J[i * 3 + k] * (
                        cd[k * 3 + m] * J[j * 3 + m] + params[_M + k * 3 + m] * jdt[m * 3 + j]
                    )
            V[i * 3 + j] = acc


@njit(cache=True)
def usv_gravity(p, params, G):
    """A surface vessel has no restoring force in the horizontal plane."""
    G[0] = 0.0
    G[1] = 0.0
    G[2] = 0.0


def usv_plant(
    parameters: str | Path = "cybership2",
    mass_factor: float = 1.2,
    coriolis_factor: float = 1.2,
    damping_factor: float = 1.2,
    disturbance_offset: tuple[float, float, float] = (0.0, 0.0, 0.1),
    disturbance_sin: tuple[float, float, float] = (0.5, 0.0, 0.0),
    disturbance_cos: tuple[float, float, float] = (0.0, -0.1, 0.0),
    disturbance_frequency: tuple[float, float, float] = (1.0, 1.0, 1.0),
    initial_eta: tuple[float, float, float] = (5.0, 0.0, np.pi / 2),
    initial_nu: tuple[float, float, float] = (0.0, 0.0, 0.0),
    current: OceanCurrent | None = None,
    waves: Waves | None = None,
) -> Plant:
    """CyberShip II as the true plant of the paper's experiment (defaults: notes §1, §5).

    Parameters
    ----------
    parameters : str or Path
        Coefficient set: the shipped ``"cybership2"`` or a TOML file.
    mass_factor, coriolis_factor, damping_factor : float
        True plant = factor times nominal: ``M = f_M M0``, ``C = f_C C0``, ``D = f_D D0``. The
        paper's 20 % deviation is 1.2 for all three.
    disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency : tuple
        Body-frame disturbance ``d_i = o_i + a_i sin(w_i t) + b_i cos(w_i t)``; the defaults are
        the paper's ``[0.5 sin t, -0.1 cos t, 0.1]``.
    initial_eta, initial_nu : tuple
        Initial pose and body-frame velocity (over ground).
    current : OceanCurrent or None
        An ocean current (plants/current.py); its velocity enters through ``nu_r``.
    waves : Waves or None
        A JONSWAP sea state (plants/waves.py); its loads need the parameter set's ``[hull]``.

    Without a current and waves the plant runs eq. (29) (``usv_rhs``); with either, eq. (E2)
    (``usv_environment_rhs``). The nominal plant has neither.
    """
    coeffs, x0, dist = ship_inputs(
        parameters,
        (mass_factor, coriolis_factor, damping_factor),
        (disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency),
        initial_eta,
        initial_nu,
    )
    M0 = coeffs.mass_matrix()
    common = dict(
        name="usv",
        n=3,
        rhs=usv_rhs,
        output=usv_output,
        actuator=usv_actuator,
        actuation=usv_actuation,
        native=usv_native,
        initial_state=x0,
        state_groups=(
            StateGroup("eta", ("x", "y", "psi"), ("m", "m", "rad"), "earth-frame pose"),
            StateGroup("nu", ("u", "v", "r"), ("m/s", "m/s", "rad/s"), "body-frame velocity"),
        ),
        coordinates=("x", "y", "psi"),
        coordinate_units=("m", "m", "rad"),
        actuators=("surge", "sway", "yaw"),
        actuator_units=("N", "N", "N m"),
        # notes §5: the designer's guess is the nominal body-frame inverse inertia.
        nominal_inverse_inertia=np.linalg.inv(M0),
        inertia=usv_inertia,
        coriolis=usv_coriolis,
        gravity=usv_gravity,
    )
    nominal = Plant(
        params=ship_parameters(coeffs, 1.0, 1.0, 1.0, np.zeros(12)),
        metadata={
            "parameters": coeffs.name,
            "factors": [1.0, 1.0, 1.0],
            **limits_metadata(coeffs),
        },
        **common,
    )
    params = ship_parameters(coeffs, mass_factor, coriolis_factor, damping_factor, dist)
    metadata: dict = {
        "parameters": coeffs.name,
        "factors": [mass_factor, coriolis_factor, damping_factor],
        **limits_metadata(coeffs),
    }
    if current is not None or waves is not None:
        if waves is not None and waves.hs > 0.0 and coeffs.hull is None:
            raise ValueError(
                f"waves: the ship parameter set {coeffs.name!r} has no [hull] table "
                "(hull.length and hull.beam, m), which the wave loads need"
            )
        block = current_block(current)
        params = np.concatenate(
            [params, [_CURRENT + block.size], block, wave_block(waves, coeffs.hull)]
        )
        common["rhs"] = usv_environment_rhs
        for key, value in (("current", current), ("waves", waves)):
            if value is not None:
                metadata[key] = asdict(value)
    return Plant(params=params, nominal=nominal, metadata=metadata, **common)

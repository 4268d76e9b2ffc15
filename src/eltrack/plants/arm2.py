"""The two-link planar arm with gravity: a fully actuated EL plant with ``p' = v``.

Inertial parameters from Slotine and Li (1991), *Applied Nonlinear Control*, Section 9.2
(shipped as ``plants/data/arm2.toml``); the model is the book's two-link manipulator with a
load, in the form of its Section 9.1::

    D(q) = [[a1 + 2 a3 c2 + 2 a4 s2,  a2 + a3 c2 + a4 s2],
            [a2 + a3 c2 + a4 s2,      a2               ]]
    V(q, v) = [[-h v2, -h (v1 + v2)], [h v1, 0]] + diag(b1, b2),   h = a3 s2 - a4 c2
    a1 = I1 + m1 lc1^2 + Ie + me lce^2 + me l1^2,   a2 = Ie + me lce^2,
    a3 = me l1 lce cos(delta),   a4 = me l1 lce sin(delta)

V is the Christoffel form (Spong, Hutchinson and Vidyasagar 2006, *Robot Modeling and
Control*, Ch. 7), so ``D' - 2V`` is skew-symmetric without friction. The book's arm is
horizontal; eltrack mounts it in a vertical plane with q1 from the horizontal. The potential
energy ``P = g (m1 lc1 + me l1) sin q1 + g me lce sin(q1 + q2 - delta)`` gives::

    G(q) = [g1 c1 + g2c c12 + g2s s12,  g2c c12 + g2s s12],
    g1 = (m1 lc1 + me l1) g,  g2c = me lce g cos(delta),  g2s = me lce g sin(delta)

The viscous friction ``b_i`` and the disturbance are not part of the book's model: they are
the unmodelled effects of an uncertainty study, absent from the ``nominal`` plant. The
disturbance enters as in eq. (1): ``D q'' + V v + G + d = tau``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from .._jit.trig import sincos
from .base import Plant, StateGroup, load_parameter_data
from .el_dynamics import el_actuator, el_native, el_output

__all__ = ["ArmParameters", "arm2_plant", "load_arm_parameters"]

# Offsets into the parameter vector (see ``_pack``).
_A = 0  # a1, a2, a3, a4
_GR = 4  # g1, g2c, g2s
_FR = 7  # b1, b2
_DIST = 9  # offset(2), sin amplitude(2), cos amplitude(2), frequency(2)
_SIZE = 17


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of the two-link arm (SI units; see ``plants/data/arm2.toml``).

    ``m1, l1, lc1, I1`` describe link 1; ``me, lce, delta, Ie`` link 2 with its load, its
    centre of mass at the angle ``-delta`` (rad) from the link's axis; ``g`` is gravity.
    """

    name: str
    m1: float
    l1: float
    lc1: float
    I1: float
    me: float
    lce: float
    delta: float
    Ie: float
    g: float

    def lumped(self, link1_factor: float = 1.0, link2_factor: float = 1.0) -> np.ndarray:
        """``[a1, a2, a3, a4, g1, g2c, g2s]`` with link i's mass and inertia scaled by its factor.

        Scaling a link's mass and inertia together is a physical change (a denser link), so the
        perturbed arm is again an EL system: D positive definite, D' - 2V skew-symmetric.
        """
        m1 = self.m1 * link1_factor
        I1 = self.I1 * link1_factor
        me = self.me * link2_factor
        Ie = self.Ie * link2_factor
        l1, lc1, lce, d, g = self.l1, self.lc1, self.lce, self.delta, self.g
        return np.array(
            [
                I1 + m1 * lc1 * lc1 + Ie + me * lce * lce + me * l1 * l1,
                Ie + me * lce * lce,
                me * l1 * lce * math.cos(d),
                me * l1 * lce * math.sin(d),
                (m1 * lc1 + me * l1) * g,
                me * lce * g * math.cos(d),
                me * lce * g * math.sin(d),
            ]
        )


def load_arm_parameters(source: str | Path = "arm2") -> ArmParameters:
    """Load arm parameters from a shipped data set name or a TOML file path.

    Parameters
    ----------
    source : str or Path
        ``"arm2"`` (shipped, Slotine and Li 1991) or the path of a TOML file with the same
        tables (``link1``, ``link2``, ``environment``).
    """
    data = load_parameter_data(source, "arm")
    try:
        l1, l2, env = data["link1"], data["link2"], data["environment"]
        params = ArmParameters(
            name=str(data.get("name", source)),
            m1=float(l1["mass"]),
            l1=float(l1["length"]),
            lc1=float(l1["com"]),
            I1=float(l1["inertia"]),
            me=float(l2["mass"]),
            lce=float(l2["com"]),
            delta=math.radians(float(l2["com_angle_deg"])),
            Ie=float(l2["inertia"]),
            g=float(env["gravity"]),
        )
    except KeyError as exc:
        raise ValueError(f"arm parameter set {source!s}: missing {exc.args[0]}") from None
    values = [params.m1, params.l1, params.lc1, params.I1, params.me, params.lce, params.Ie]
    if not all(math.isfinite(v) and v > 0.0 for v in values):
        raise ValueError(f"arm parameter set {source!s}: masses, lengths and inertias must be "
                         "positive")  # fmt: skip
    return params


def _pack(lumped: np.ndarray, friction: np.ndarray, disturbance: np.ndarray) -> np.ndarray:
    params = np.zeros(_SIZE)
    params[_A : _A + 7] = lumped
    params[_FR : _FR + 2] = friction
    params[_DIST : _DIST + 8] = disturbance
    return params


@njit(cache=True)
def _disturbance(t, params, i):
    o = params[_DIST + i]
    a = params[_DIST + 2 + i]
    b = params[_DIST + 4 + i]
    w = params[_DIST + 6 + i]
    s, c = sincos(w * t)
    return o + a * s + b * c


@njit(cache=True, inline="always")
def arm2_rhs(t, x, tau, params, xdot):
    """Eq. (1) for the arm: ``q'' = D^-1 (tau - V v - G - d)`` with D inverted in closed form."""
    q1 = x[0]
    q2 = x[1]
    v1 = x[2]
    v2 = x[3]
    a1 = params[_A]
    a2 = params[_A + 1]
    a3 = params[_A + 2]
    a4 = params[_A + 3]
    s2, c2 = sincos(q2)
    c1 = sincos(q1)[1]
    s12, c12 = sincos(q1 + q2)
    d11 = a1 + 2.0 * (a3 * c2 + a4 * s2)
    d12 = a2 + a3 * c2 + a4 * s2
    h = a3 * s2 - a4 * c2
    gl = params[_GR + 1] * c12 + params[_GR + 2] * s12
    f1 = tau[0] + h * v2 * (2.0 * v1 + v2) - params[_FR] * v1 - params[_GR] * c1 - gl
    f2 = tau[1] - h * v1 * v1 - params[_FR + 1] * v2 - gl
    f1 -= _disturbance(t, params, 0)
    f2 -= _disturbance(t, params, 1)
    inv_det = 1.0 / (d11 * a2 - d12 * d12)
    xdot[0] = v1
    xdot[1] = v2
    xdot[2] = (a2 * f1 - d12 * f2) * inv_det
    xdot[3] = (d11 * f2 - d12 * f1) * inv_det


@njit(cache=True)
def arm2_inertia(p, params, D):
    """Flat ``D(q)`` (module docstring)."""
    s2, c2 = sincos(p[1])
    a2 = params[_A + 1]
    a3 = params[_A + 2]
    a4 = params[_A + 3]
    d12 = a2 + a3 * c2 + a4 * s2
    D[0] = params[_A] + 2.0 * (a3 * c2 + a4 * s2)
    D[1] = d12
    D[2] = d12
    D[3] = a2


@njit(cache=True)
def arm2_coriolis(p, v, params, V):
    """Flat ``V(q, v)``: the Christoffel form plus viscous friction (module docstring)."""
    s2, c2 = sincos(p[1])
    h = params[_A + 2] * s2 - params[_A + 3] * c2
    V[0] = -h * v[1] + params[_FR]
    V[1] = -h * (v[0] + v[1])
    V[2] = h * v[0]
    V[3] = params[_FR + 1]


@njit(cache=True)
def arm2_gravity(p, params, G):
    """``G(q)`` of the vertical-plane arm (module docstring)."""
    s12, c12 = sincos(p[0] + p[1])
    gl = params[_GR + 1] * c12 + params[_GR + 2] * s12
    G[0] = params[_GR] * sincos(p[0])[1] + gl
    G[1] = gl


def _pair(value: tuple[float, float] | list[float] | np.ndarray, label: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).ravel()
    if arr.shape != (2,):
        raise ValueError(f"{label}: needs 2 entries (one per joint), got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{label}: must be finite")
    return arr


def arm2_plant(
    parameters: str | Path = "arm2",
    link_mass_factors: tuple[float, float] = (1.0, 1.0),
    viscous_friction: tuple[float, float] = (0.0, 0.0),
    disturbance_offset: tuple[float, float] = (0.0, 0.0),
    disturbance_sin: tuple[float, float] = (0.0, 0.0),
    disturbance_cos: tuple[float, float] = (0.0, 0.0),
    disturbance_frequency: tuple[float, float] = (1.0, 1.0),
    initial_position: tuple[float, float] = (0.0, 0.0),
    initial_velocity: tuple[float, float] = (0.0, 0.0),
) -> Plant:
    """The two-link arm as a true plant, with its nominal model (module docstring).

    Parameters
    ----------
    parameters : str or Path
        Parameter set: the shipped ``"arm2"`` (Slotine and Li 1991) or a TOML file.
    link_mass_factors : tuple of float
        True link i = factor times the nominal link's mass and inertia (geometry unchanged);
        ``(1.2, 0.8)`` is a 20 % heavier first link and a 20 % lighter load.
    viscous_friction : tuple of float
        Joint viscous friction ``b_i`` in N m s/rad (not in the nominal model).
    disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency : tuple
        ``d_i = o_i + a_i sin(w_i t) + b_i cos(w_i t)`` in N m, entering as in eq. (1).
    initial_position, initial_velocity : tuple of float
        ``q(0)`` in rad and ``q'(0)`` in rad/s.
    """
    arm = load_arm_parameters(parameters)
    factors = _pair(link_mass_factors, "link_mass_factors")
    if np.any(factors <= 0.0):
        raise ValueError("link_mass_factors: must be positive (a link's mass stays positive)")
    friction = _pair(viscous_friction, "viscous_friction")
    if np.any(friction < 0.0):
        raise ValueError("viscous_friction: must be non-negative (friction dissipates)")
    dist = np.concatenate(
        [
            _pair(disturbance_offset, "disturbance_offset"),
            _pair(disturbance_sin, "disturbance_sin"),
            _pair(disturbance_cos, "disturbance_cos"),
            _pair(disturbance_frequency, "disturbance_frequency"),
        ]
    )
    x0 = np.concatenate([_pair(initial_position, "initial_position"),
                         _pair(initial_velocity, "initial_velocity")])  # fmt: skip
    nominal_params = _pack(arm.lumped(), np.zeros(2), np.zeros(8))
    D0 = np.empty(4)
    arm2_inertia(x0[:2], nominal_params, D0)
    coords = ("q1", "q2")
    common = dict(
        name="arm2",
        n=2,
        rhs=arm2_rhs,
        output=el_output,
        actuator=el_actuator,
        actuation=el_actuator,
        native=el_native,
        initial_state=x0,
        state_groups=(
            StateGroup("p", coords, ("rad", "rad"), "joint angles"),
            StateGroup("v", coords, ("rad/s", "rad/s"), "joint rates"),
        ),
        coordinates=coords,
        coordinate_units=("rad", "rad"),
        actuators=("tau_q1", "tau_q2"),
        actuator_units=("N m", "N m"),
        # notes §5 for a configuration-dependent inertia: the nominal D(q(0))^-1.
        nominal_inverse_inertia=np.linalg.inv(D0.reshape(2, 2)),
        inertia=arm2_inertia,
        coriolis=arm2_coriolis,
        gravity=arm2_gravity,
    )
    nominal = Plant(
        params=nominal_params,
        metadata={"parameters": arm.name, "link_mass_factors": [1.0, 1.0]},
        **common,
    )
    return Plant(
        params=_pack(arm.lumped(*factors), friction, dist),
        nominal=nominal,
        metadata={
            "parameters": arm.name,
            "link_mass_factors": factors.tolist(),
            "viscous_friction": friction.tolist(),
        },
        **common,
    )

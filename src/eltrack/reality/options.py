"""The digital controller's and the actuators' options, checked, and their parameter layout.

The options are run-time parameters of one compiled kernel (not constants compiled into it):
a campaign over sample periods or force limits runs every value on the same machine code. They
are packed after the law's own parameters (:class:`RealityLayout`, declared once here and read
by the kernel, :mod:`eltrack.sim.digital_loop`, and by the results).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm

__all__ = ["ANTI_WINDUP", "VELOCITY", "Actuators", "DigitalControl", "RealityLayout", "Sensors"]

ANTI_WINDUP = ("none", "freeze")
"""The anti-windup rules for the adaptive laws (docs/design.md, "Actuators"): ``none`` adapts
on whatever the actuators did; ``freeze`` holds the estimates at every sample whose command is
beyond an actuator's limit (conditional adaptation)."""


VELOCITY = ("measured", "estimated")
"""What the law gets as velocity: the plant's, measured (with its noise and bias), or an
estimate from the measured positions by a low-pass differentiator (docs/design.md)."""


def _per_component(value: Any, size: int, label: str, what: str) -> np.ndarray:
    """``value`` (one number for every component, or one per component) as ``size`` floats."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ValueError(f"{label}: needs one value per {what} ({size}), got {np.shape(value)}")
    return arr


def _per_actuator(value: Any, nu: int, label: str, allow_zero: bool) -> np.ndarray:
    """``value`` (a number for every actuator, or one per actuator; None: inf) as ``nu``
    floats."""
    arr = _per_component(np.inf if value is None else value, nu, label, "actuator")
    if np.any(np.isnan(arr)):
        raise ValueError(f"{label}: {arr.tolist()} is not a number")
    if np.any(arr < 0) or (not allow_zero and np.any(arr == 0)):
        bound = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{label}: every entry must be {bound}, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class DigitalControl:
    """The law as a computer runs it.

    Parameters
    ----------
    sample_period : float or None
        Ts in seconds, a multiple of the simulation's step: the law is evaluated at the samples
        only, its force held (zero-order hold) until the next, and its adaptive states advanced
        by one explicit Euler step of Ts per sample (as :class:`~eltrack.ControllerStepper`).
        None evaluates it at every step (Ts = dt).
    computation_delay : bool
        The force computed from the sample at t_k is applied from t_k + Ts (a whole sample of
        computation and communication), not at once.
    """

    sample_period: float | None = None
    computation_delay: bool = False

    def __post_init__(self) -> None:
        ts = self.sample_period
        if ts is not None and not (np.isfinite(ts) and ts > 0):
            raise ValueError(f"digital.sample_period: must be a positive time in s, got {ts}")

    def steps(self, dt: float) -> int:
        """Simulation steps per sample; a ValueError when Ts is not a multiple of ``dt``."""
        if self.sample_period is None:
            return 1
        ratio = self.sample_period / dt
        m = round(ratio)
        if m < 1 or abs(ratio - m) > 1e-9 * ratio:
            raise ValueError(
                f"digital.sample_period: {self.sample_period} s is not a multiple of the "
                f"simulation step dt = {dt} s"
            )
        return int(m)


@dataclass(frozen=True)
class Actuators:
    """Limits and dynamics of the actuators, in their own coordinates (the plant's
    ``actuators``: body-frame forces for the ship, joint torques for an arm).

    Parameters
    ----------
    saturation : float or sequence of float, optional
        ``u_max,i``: the applied force obeys ``|u_i| <= u_max,i``. One number for all, or one
        per actuator; inf (default) for none.
    rate_limit : float or sequence of float, optional
        ``r_max,i``: the applied force changes no faster than ``|du_i/dt| <= r_max,i`` (force
        units per second).
    time_constant : float or sequence of float, optional
        First-order lag ``T_i du_i/dt = u_cmd,i - u_i`` (s); 0 (default) for none.
    anti_windup : str
        One of :data:`ANTI_WINDUP`.
    """

    saturation: float | Sequence[float] | None = None
    rate_limit: float | Sequence[float] | None = None
    time_constant: float | Sequence[float] | None = None
    anti_windup: str = "none"

    def __post_init__(self) -> None:
        if self.anti_windup not in ANTI_WINDUP:
            raise ValueError(
                f"actuators.anti_windup: {self.anti_windup!r} is not one of {list(ANTI_WINDUP)}"
            )

    def arrays(self, nu: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u_max, r_max, T)``, each ``nu`` floats, checked."""
        u_max = _per_actuator(self.saturation, nu, "actuators.saturation", allow_zero=False)
        r_max = _per_actuator(self.rate_limit, nu, "actuators.rate_limit", allow_zero=False)
        lag = _per_actuator(
            0.0 if self.time_constant is None else self.time_constant,
            nu,
            "actuators.time_constant",
            allow_zero=True,
        )
        if not np.all(np.isfinite(lag)):
            raise ValueError(f"actuators.time_constant: must be finite, got {lag.tolist()}")
        return u_max, r_max, lag

    @property
    def active(self) -> bool:
        """Whether any limit or lag is set."""
        return (
            self.saturation is not None
            or self.rate_limit is not None
            or self.time_constant is not None
            or self.anti_windup != "none"
        )


@dataclass(frozen=True)
class Sensors:
    """What the law measures, per generalized coordinate (the ship: x, y and heading).

    Parameters
    ----------
    position_noise, velocity_noise : float or sequence of float
        Standard deviation of a seeded Gaussian noise on each measured position and velocity
        (0: none), drawn afresh at every sample of the law.
    position_bias, velocity_bias : float or sequence of float
        A constant offset of each measurement.
    position_step, velocity_step : float or sequence of float
        Quantisation step (0: none): the measurement is rounded to a multiple of it.
    delay : int
        Whole samples between a measurement and the law that uses it (0: none).
    velocity : str
        One of :data:`VELOCITY`.
    filter_bandwidth, filter_damping : float
        ω_f (rad/s) and ζ of the low-pass differentiator of ``velocity = "estimated"``.
    seed : int
        The noise's seed: a sample's noise depends only on (seed, sample, coordinate), so a
        run repeats bit for bit in any batch, chunk or worker.
    """

    position_noise: float | Sequence[float] = 0.0
    velocity_noise: float | Sequence[float] = 0.0
    position_bias: float | Sequence[float] = 0.0
    velocity_bias: float | Sequence[float] = 0.0
    position_step: float | Sequence[float] = 0.0
    velocity_step: float | Sequence[float] = 0.0
    delay: int = 0
    velocity: str = "measured"
    filter_bandwidth: float = 20.0
    filter_damping: float = 0.7071067811865476
    seed: int = 0

    def __post_init__(self) -> None:
        if self.velocity not in VELOCITY:
            raise ValueError(f"sensors.velocity: {self.velocity!r} is not one of {list(VELOCITY)}")
        if isinstance(self.delay, bool) or int(self.delay) != self.delay or self.delay < 0:
            raise ValueError(
                f"sensors.delay: must be a whole number of samples >= 0, got {self.delay}"
            )
        for name in ("filter_bandwidth", "filter_damping"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"sensors.{name}: must be positive, got {value}")
        if not 0 <= int(self.seed) < 2**53:
            raise ValueError(f"sensors.seed: must be in [0, 2^53), got {self.seed}")

    def arrays(self, n: int) -> np.ndarray:
        """The six per-coordinate arrays, stacked ``(6, n)``, checked."""
        rows = []
        for name in (
            "position_noise",
            "velocity_noise",
            "position_bias",
            "velocity_bias",
            "position_step",
            "velocity_step",
        ):
            label = f"sensors.{name}"
            arr = _per_component(getattr(self, name), n, label, "coordinate")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{label}: must be finite, got {arr.tolist()}")
            if "bias" not in name and np.any(arr < 0):
                raise ValueError(f"{label}: must be non-negative, got {arr.tolist()}")
            rows.append(arr)
        return np.array(rows)

    def filter_matrices(self, ts: float) -> tuple[np.ndarray, np.ndarray]:
        """The low-pass differentiator discretised exactly over a sample (zero-order hold).

        ``ẋ1 = x2, ẋ2 = ω²(p − x1) − 2ζω x2`` (velocity estimate ``x2``; transfer function
        ``ω² s / (s² + 2ζω s + ω²)`` from position to estimate) gives ``x_{j+1} = Φ x_j + Γ p_j``
        with ``Φ = exp(A Ts)`` and ``Γ = A⁻¹(Φ − I) B``, flat row-major.
        """
        w, z = self.filter_bandwidth, self.filter_damping
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        b = np.array([0.0, w * w])
        phi = expm(a * ts)
        gamma = np.linalg.solve(a, (phi - np.eye(2)) @ b)
        return phi.ravel(), gamma

    @property
    def active(self) -> bool:
        """Whether any sensor option is set."""
        return self != Sensors()


@dataclass(frozen=True)
class RealityLayout:
    """Where the options sit in the wrapped controller's parameters and state.

    Parameters: ``[law's (law_params) | Ts, delay, freeze, seed, estimate | u_max (nu) |
    r_max (nu) | T (nu) | sensor arrays (6n: Sensors.arrays) | Φ (4) | Γ (2)]``.
    State: ``[law's (law_state) | u_held (nu) | u_next (nu) | u_applied (nu) | filter (2n) |
    measurements (2n (delay + 1))]``: the command the hold applies, the one computed for the
    next sample (with a computation delay), the force the actuators apply, the differentiator's
    state per coordinate (position, velocity estimate), the ring of the last ``delay + 1``
    measurements.
    """

    law_params: int
    law_state: int
    nu: int
    n: int
    delay: int = 0

    TS = 0
    DELAY = 1
    FREEZE = 2
    SEED = 3
    ESTIMATE = 4
    HEADER = 5

    @property
    def q(self) -> int:
        """Offset of the options in the parameters."""
        return self.law_params

    @property
    def u_max(self) -> int:
        return self.q + self.HEADER

    @property
    def r_max(self) -> int:
        return self.u_max + self.nu

    @property
    def lag(self) -> int:
        return self.r_max + self.nu

    @property
    def sensors(self) -> int:
        """Offset of the six per-coordinate sensor arrays."""
        return self.lag + self.nu

    @property
    def phi(self) -> int:
        return self.sensors + 6 * self.n

    @property
    def gamma(self) -> int:
        return self.phi + 4

    @property
    def params_size(self) -> int:
        return self.gamma + 2

    @property
    def held(self) -> int:
        """Offset of the held command in the state."""
        return self.law_state

    @property
    def next(self) -> int:
        return self.held + self.nu

    @property
    def applied(self) -> int:
        return self.next + self.nu

    @property
    def filter(self) -> int:
        return self.applied + self.nu

    @property
    def ring(self) -> int:
        return self.filter + 2 * self.n

    @property
    def state_size(self) -> int:
        return self.ring + 2 * self.n * (self.delay + 1)

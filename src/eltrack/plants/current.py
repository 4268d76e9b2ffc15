"""Ocean current for a surface vessel: constant, or slowly varying (docs/equations.md E1-E4).

Irrotational current of speed ``V_c`` and direction ``beta_c`` (the direction it flows
towards, measured in the earth frame like the heading ``psi``); earth-frame velocity
``v_c = V_c [cos beta_c, sin beta_c]``. A slowly varying current has speed and direction
``V_c = V + dV(t)``, ``beta_c = beta + db(t)``, where ``dV`` and ``db`` are first-order
Gauss-Markov processes (Fossen 2021, Section 10.3): ``d' = -d / T + w``, ``w`` white noise
scaled so the stationary standard deviation is the given ``std``.

The processes are drawn before the run, on a uniform time grid, from a seeded
``numpy.random.Generator``, with the exact discretisation of the process over a grid step
(eq. E4), and packed with the plant's parameters; the kernel interpolates the earth-frame
velocity linearly between the grid points. Every RK4 stage then sees a fixed function of t,
so a run repeats bit for bit whatever the worker or the chunking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["OceanCurrent", "current_block", "current_velocity"]

# Block layout: [n, t0 (always 0), step, vx(n), vy(n)]
_HEAD = 3


@dataclass(frozen=True)
class OceanCurrent:
    """An irrotational ocean current (docs/equations.md E1-E4).

    Parameters
    ----------
    speed : float
        Mean speed ``V`` (m/s, >= 0).
    direction : float
        Mean direction ``beta`` the current flows towards (rad, earth frame, like ``psi``).
    time_constant : float
        Gauss-Markov time constant ``T`` of both processes (s); 0 means a constant current.
    speed_std, direction_std : float
        Stationary standard deviations of ``dV`` (m/s) and ``db`` (rad).
    seed : int
        Seed of the ``numpy.random.Generator`` that draws the processes.
    horizon : float
        Length of the time grid (s); past it the current keeps its last value.
    """

    speed: float = 0.0
    direction: float = 0.0
    time_constant: float = 0.0
    speed_std: float = 0.0
    direction_std: float = 0.0
    seed: int = 0
    horizon: float = 1000.0

    def __post_init__(self) -> None:
        for key in ("speed", "direction", "time_constant", "speed_std", "direction_std",
                    "horizon"):  # fmt: skip
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"current.{key}: must be a finite number, got {value!r}")
        for key in ("speed", "time_constant", "speed_std", "direction_std"):
            if getattr(self, key) < 0.0:
                raise ValueError(f"current.{key}: must be non-negative, got {getattr(self, key)!r}")
        if not self.horizon > 0.0:
            raise ValueError(f"current.horizon: must be positive, got {self.horizon!r}")
        varying = self.speed_std > 0.0 or self.direction_std > 0.0
        if varying and self.time_constant == 0.0:
            raise ValueError(
                "current.time_constant: must be positive when current.speed_std or "
                "current.direction_std is (the Gauss-Markov processes need it)"
            )
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"current.seed: must be a non-negative integer, got {self.seed!r}")

    @property
    def varying(self) -> bool:
        """Whether speed or direction vary in time."""
        return self.time_constant > 0.0 and (self.speed_std > 0.0 or self.direction_std > 0.0)

    def grid_step(self) -> float:
        """The grid step (s): a twentieth of the time constant, at most 1 s."""
        return min(1.0, self.time_constant / 20.0) if self.varying else self.horizon

    def speed_and_direction(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t, V_c, beta_c)`` on the grid (eq. E4), speed clipped at zero (eq. E3)."""
        h = self.grid_step()
        n = int(math.ceil(self.horizon / h)) + 1
        t = h * np.arange(n)
        speed = np.full(n, self.speed)
        direction = np.full(n, self.direction)
        if self.varying:
            rng = np.random.default_rng(self.seed)
            a = math.exp(-h / self.time_constant)
            b = math.sqrt(-math.expm1(-2.0 * h / self.time_constant))
            # Both processes drawn from one stream, speed first: one seed, one realisation.
            xi = rng.standard_normal((2, n))
            for row, std, out in ((0, self.speed_std, speed), (1, self.direction_std, direction)):
                d = np.empty(n)
                d[0] = std * xi[row, 0]  # started stationary
                for k in range(1, n):
                    d[k] = a * d[k - 1] + std * b * xi[row, k]
                out += d
            np.maximum(speed, 0.0, out=speed)
        return t, speed, direction


def current_block(current: OceanCurrent | None) -> np.ndarray:
    """The current's parameter block: ``[n, 0, step, v_x(n), v_y(n)]`` (earth frame, eq. E1).

    ``None`` gives a zero current.
    """
    if current is None:
        current = OceanCurrent()
    t, speed, direction = current.speed_and_direction()
    n = t.size
    block = np.empty(_HEAD + 2 * n)
    block[0] = n
    block[1] = 0.0
    block[2] = current.grid_step()
    block[_HEAD : _HEAD + n] = speed * np.cos(direction)
    block[_HEAD + n :] = speed * np.sin(direction)
    return block


@njit(cache=True, inline="always")
def current_velocity(t, params, o):
    """Earth-frame current ``(v_x, v_y)`` and its time derivative at ``t`` (eq. E1).

    Linear between the grid points of the block at ``params[o:]``; held past its ends.
    """
    n = int(params[o])
    h = params[o + 2]
    vx = o + _HEAD
    vy = vx + n
    s = (t - params[o + 1]) / h
    if s <= 0.0 or n < 2:
        return params[vx], params[vy], 0.0, 0.0
    k = int(s)
    if k >= n - 1:
        return params[vx + n - 1], params[vy + n - 1], 0.0, 0.0
    w = s - k
    dx = params[vx + k + 1] - params[vx + k]
    dy = params[vy + k + 1] - params[vy + k]
    return params[vx + k] + w * dx, params[vy + k] + w * dy, dx / h, dy / h

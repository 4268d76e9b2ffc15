"""Large yaw rates in the hand point's zero dynamics (docs/underactuated.md H29)."""

from __future__ import annotations

import math
import tomllib
from importlib import resources

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eltrack.plants.hand_escape import yaw_escape_epsilon, yaw_rate_margin
from eltrack.plants.hand_stability import circle_zero_dynamics, zero_dynamics
from eltrack.plants.usv import load_ship_coefficients

COEFFS = load_ship_coefficients("cybership2")
DM = tomllib.loads(resources.files("eltrack.plants").joinpath("data/cybership2.toml").read_text())[
    "damping"
]


def _k(eps: float) -> float:
    """k(eps) of (H29) from the parameter file's numbers."""
    return -DM["Y_absr_r"] + (DM["Y_absr_v"] - DM["Y_absv_r"]) * eps + DM["Y_absv_v"] * eps**2


def _peak_yaw_rate(speed, eps, r0, horizon, radius=None):
    def runaway(_t, y):
        return abs(y[1]) - 1e3

    runaway.terminal = True
    f = zero_dynamics(COEFFS, speed, eps, radius=radius)
    sol = solve_ivp(f, (0.0, horizon), [0.0, r0], method="DOP853", rtol=1e-10, atol=1e-12,
                    events=runaway)  # fmt: skip
    return sol.status, np.abs(sol.y[1, -1])


def test_escape_epsilon_is_the_root_of_k():
    eps = yaw_escape_epsilon(COEFFS)
    assert abs(_k(eps)) < 1e-12
    assert _k(eps - 1e-3) > 0.0 > _k(eps + 1e-3)
    assert 0.30 < eps < 0.31


def test_large_yaw_rates_escape_below_the_escape_epsilon_and_die_out_above():
    eps = yaw_escape_epsilon(COEFFS)
    # At 1 m/s on the line every eps beyond the pivot is linearly stable (H28); a yaw rate of
    # 30 rad/s still escapes within a second below eps_k, and decays above it.
    status, _ = _peak_yaw_rate(1.0, eps - 0.05, 30.0, 5.0)
    assert status == 1
    status, last = _peak_yaw_rate(1.0, eps + 0.05, 30.0, 5.0)
    assert status == 0 and last < 3.0


def test_yaw_rate_margin_separates_returning_and_escaping_steps():
    speed, radius, eps = 1.0, 5.0, 0.1  # the paper's circle, eps below eps_k
    margin = yaw_rate_margin(COEFFS, speed, eps, radius=radius, tolerance=1e-2)
    assert 0.5 < margin < 2.0
    z = circle_zero_dynamics(COEFFS, speed, radius, eps)
    f = zero_dynamics(COEFFS, speed, eps, radius=radius)
    steady = np.array([z.heading_offset, z.yaw_rate])

    def final(step):
        sol = solve_ivp(f, (0.0, 60.0), steady + [0.0, step], method="DOP853", rtol=1e-10,
                        atol=1e-12)  # fmt: skip
        return sol.y[:, -1] - steady

    inside = [final(0.9 * margin), final(-0.9 * margin)]
    assert all(abs(d[1]) < 1e-3 for d in inside)
    outside = [final(1.1 * margin + 1e-2), final(-1.1 * margin - 1e-2)]
    assert any(not (np.all(np.isfinite(d)) and abs(d[1]) < 1e-3) for d in outside)


def test_yaw_rate_margin_at_the_limit_and_where_unstable():
    assert yaw_rate_margin(COEFFS, 1.0, 0.5, radius=5.0, limit=2.0) == 2.0
    assert yaw_rate_margin(COEFFS, 0.3, 0.5) == 0.0  # below the line's boundary (H28)
    with pytest.raises(ValueError, match="limit and tolerance"):
        yaw_rate_margin(COEFFS, 1.0, 0.5, limit=math.inf)

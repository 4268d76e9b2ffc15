"""CyberShip II (notes §1) and its earth-frame Euler-Lagrange view (notes §2)."""

from __future__ import annotations

import numpy as np
import pytest
from free_motion import free_motion
from reference_model import M0, Ship, coriolis, damping, rotation
from scipy.integrate import solve_ivp

from eltrack.plants.usv import load_ship_coefficients, nominal_matrices, usv_plant


def test_derived_matrices_match_notes(rng):
    coeffs = load_ship_coefficients("cybership2")
    for _ in range(10):
        nu = rng.normal(size=3)
        M, C, D = nominal_matrices(coeffs, nu)
        np.testing.assert_allclose(M, M0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(C, coriolis(nu, M0), atol=1e-12)
        np.testing.assert_allclose(D, damping(nu), atol=1e-12)
        np.testing.assert_allclose(C, -C.T, atol=0)


def test_rhs_matches_equation_29(plant, rng):
    ship = Ship()
    for _ in range(20):
        x = rng.normal(size=6)
        tau = rng.normal(scale=20, size=3)
        t = rng.uniform(0, 50)
        np.testing.assert_allclose(
            plant.derivative(t, x, tau), ship.rhs(t, x, tau), rtol=1e-12, atol=1e-12
        )


def _kinetic_energy_drift(dt: float) -> float:
    plant = usv_plant(
        damping_factor=0.0,
        disturbance_offset=(0, 0, 0),
        disturbance_sin=(0, 0, 0),
        disturbance_cos=(0, 0, 0),
    )
    M = 1.2 * M0
    x0 = np.array([0.0, 0.0, 0.3, 1.0, 0.3, 0.5])
    y = free_motion(plant, x0, dt, round(10.0 / dt))[-1]
    e0 = 0.5 * x0[3:] @ M @ x0[3:]
    return abs(0.5 * y[3:] @ M @ y[3:] - e0) / e0


def test_kinetic_energy_conserved_to_fourth_order():
    # C(nu) is skew, so with tau = d = 0 and no damping d/dt (nu^T M nu / 2) = 0 exactly;
    # RK4's energy error must shrink at least 2^4-fold when the step halves (order >= 4;
    # the drift of a conservative system can converge slightly faster than the local order).
    e1 = _kinetic_energy_drift(0.02)
    e2 = _kinetic_energy_drift(0.01)
    assert e1 < 1e-6
    assert 3.8 < np.log2(e1 / e2) < 5.2


def test_earth_frame_view_reproduces_body_motion(plant):
    ship = Ship()

    def tau_e(t):
        return np.array([10 * np.cos(0.3 * t), 5.0, 0.5 * np.sin(t)])

    def body(t, x):
        return ship.rhs(t, x, tau_e(t))

    def earth(t, s):
        eta, eta_dot = s[:3], s[3:]
        D, V, G = plant.el_matrices(eta, eta_dot)
        # EL form D p'' + V p' + G + d_e = tau with the body disturbance d_e = -J d_b.
        d_e = -rotation(eta[2]) @ np.array([0.5 * np.sin(t), -0.1 * np.cos(t), 0.1])
        return np.concatenate([eta_dot, np.linalg.solve(D, tau_e(t) - V @ eta_dot - G - d_e)])

    x0 = np.array([5.0, 0.0, np.pi / 2, 0.4, -0.1, 0.2])
    s0 = np.concatenate([x0[:3], rotation(x0[2]) @ x0[3:]])
    tt = np.linspace(0, 15, 31)
    a = solve_ivp(body, (0, 15), x0, t_eval=tt, rtol=1e-11, atol=1e-12, method="DOP853")
    b = solve_ivp(earth, (0, 15), s0, t_eval=tt, rtol=1e-11, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(b.y[:3], a.y[:3], atol=1e-7)
    vel_body_in_earth = np.stack([rotation(a.y[2, k]) @ a.y[3:, k] for k in range(len(tt))], 1)
    np.testing.assert_allclose(b.y[3:], vel_body_in_earth, atol=1e-7)


def test_earth_frame_inertia_spd_and_passivity(plant, rng):
    conservative = usv_plant(damping_factor=0.0)
    h = 1e-6
    for _ in range(10):
        p = rng.normal(size=3)
        v = rng.normal(size=3)
        D, V, _ = conservative.el_matrices(p, v)
        np.testing.assert_allclose(D, D.T, atol=1e-12)
        assert np.min(np.linalg.eigvalsh(D)) > 0
        # D(p(t)) along p' = v, differentiated numerically: D' - 2V is skew without damping.
        Ddot = (
            conservative.el_matrices(p + h * v, v)[0] - conservative.el_matrices(p - h * v, v)[0]
        ) / (2 * h)
        S = Ddot - 2 * V
        np.testing.assert_allclose(S, -S.T, atol=1e-6)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_mass_factor_must_be_positive(bad):
    with pytest.raises(ValueError, match="mass_factor"):
        usv_plant(mass_factor=bad)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"coriolis_factor": -1.0}, "coriolis_factor must be non-negative"),
        ({"damping_factor": -0.5}, "damping_factor must be non-negative"),
        ({"initial_eta": (float("nan"), 0.0, 1.0)}, "initial_eta: must be three finite numbers"),
        ({"initial_nu": (0.0, 0.0)}, "initial_nu: must be three finite numbers"),
    ],
)
def test_bad_ship_settings_are_named_at_once(kwargs, message):
    with pytest.raises(ValueError, match=message):
        usv_plant(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "label"),
    [
        ({"disturbance_offset": (0.1, 0.2)}, "disturbance_offset"),
        ({"disturbance_sin": 0.5}, "disturbance_sin"),
        ({"disturbance_cos": (0.0, float("nan"), 0.0)}, "disturbance_cos"),
        ({"disturbance_frequency": (1.0, 1.0, float("inf"))}, "disturbance_frequency"),
    ],
)
def test_a_bad_ship_disturbance_is_named(kwargs, label):
    with pytest.raises(ValueError, match=f"{label}: must be three finite numbers"):
        usv_plant(**kwargs)

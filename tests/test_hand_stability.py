"""The hand point's zero dynamics (docs/underactuated.md H20-H29) against the ship itself.

The ship is the plain-numpy statement of eq. (29) in reference_model.py (no code shared with
eltrack); the eigenvalues are checked against an ODE solver's run of the nonlinear equations.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources

import numpy as np
import pytest
from reference_model import M0, Ship, coriolis, damping, rotation
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from eltrack.plants.hand_stability import (
    circle_zero_dynamics,
    pivot_point,
    smallest_stable_epsilon,
    stability_map,
    straight_line_zero_dynamics,
    zero_dynamics,
)
from eltrack.plants.usv import load_ship_coefficients

COEFFS = load_ship_coefficients("cybership2")
TOML = tomllib.loads(resources.files("eltrack.plants").joinpath("data/cybership2.toml").read_text())
RB, AM, DM = TOML["rigid_body"], TOML["added_mass"], TOML["damping"]
M11 = RB["m"] - AM["X_udot"]
M22 = RB["m"] - AM["Y_vdot"]
M23 = RB["m"] * RB["x_g"] - AM["Y_rdot"]
D22, D23 = -DM["Y_v"], -DM["Y_r"]  # the sway damping at v = r = 0
PIVOT = M23 / M22
UNEVEN = (0.8, 1.2, 1.1)  # mass, Coriolis, damping factors that do not cancel in (H23)


def _central_jacobian(f, y: np.ndarray, h: float) -> np.ndarray:
    columns = [(f(0.0, y + h * dy) - f(0.0, y - h * dy)) / (2 * h) for dy in np.eye(2)]
    return np.column_stack(columns)


def test_pivot_point_is_m23_over_m22_of_the_parameter_file():
    assert pivot_point(COEFFS) == pytest.approx(PIVOT, rel=1e-15)
    assert abs(PIVOT - 0.0324) < 1e-4  # the 0.032 m
    # f_M scales m22 and m23 alike; the quotient may move by an ulp.
    assert pivot_point(COEFFS, mass_factor=1.2) == pytest.approx(PIVOT, rel=1e-15)


@pytest.mark.parametrize("factors", [(1.0, 1.0, 1.0), UNEVEN])
@pytest.mark.parametrize("radius", [None, 5.0])
def test_zero_dynamics_are_the_ship_with_its_hand_point_on_the_reference(rng, radius, factors):
    # Put the ship on the tracking manifold (H21), choose the surge force and yaw moment that
    # give the hand point the reference's acceleration, and read r' off eq. (29) itself.
    ship = Ship(*factors, with_disturbance=False)
    speed, eps = 0.7, 0.6
    w = 0.0 if radius is None else speed / radius
    f = zero_dynamics(COEFFS, speed, eps, radius=radius, factors=factors)
    for _ in range(5):
        e, r, theta = rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(0, 2 * np.pi)
        if radius is None:
            chi, hand_acc = 0.0, np.zeros(2)
        else:
            chi, hand_acc = theta + np.pi / 2, -speed * w * np.array([np.cos(theta), np.sin(theta)])
        psi = chi + e
        nu = np.array([speed * np.cos(e), -speed * np.sin(e) - eps * r, r])
        x = np.concatenate([[1.0, 2.0, psi], nu])
        J = rotation(psi)

        def hand_acceleration(tau_b, x=x, J=J, psi=psi):
            u, v, rr = x[3:]
            du, dv, dr = ship.rhs(0.0, x, J @ tau_b)[3:]
            body = np.array([du - rr * (v + eps * rr), dv + eps * dr + rr * u])
            return rotation(psi)[:2, :2] @ body

        base = hand_acceleration(np.zeros(3))
        B = np.column_stack([hand_acceleration(k) - base for k in np.eye(3)[[0, 2]]])
        tau_u, tau_r = np.linalg.solve(B, hand_acc - base)
        nudot = ship.rhs(0.0, x, J @ np.array([tau_u, 0.0, tau_r]))[3:]
        e_dot, r_dot = f(0.0, np.array([e, r]))
        assert e_dot == pytest.approx(r - w, abs=1e-15)
        np.testing.assert_allclose(r_dot, nudot[2], rtol=1e-10, atol=1e-12)
        # The surge stays on the manifold too: u = U cos e, so u' = -U sin e (r - w).
        np.testing.assert_allclose(nudot[0], -speed * np.sin(e) * (r - w), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(("speed", "eps"), [(1.0, 0.5), (0.3, 1.0), (-0.5, 0.2), (0.4, -0.3)])
def test_straight_line_linearisation_is_eq_h27(speed, eps):
    z = straight_line_zero_dynamics(COEFFS, speed, eps)
    a = eps * M22 - M23
    b = (M22 - M11) * speed + D22 * eps - D23
    np.testing.assert_allclose(z.matrix, [[0, 1], [-D22 * speed / a, -b / a]], rtol=1e-13)
    # ... and the Jacobian of the nonlinear zero dynamics (H23) at psi = r = 0. A central
    # difference of the odd |v| v there is Y_|v|v U^2 h / a, not 0: h = 1e-9 keeps it < 1e-8.
    fd = _central_jacobian(zero_dynamics(COEFFS, speed, eps), np.zeros(2), 1e-9)
    np.testing.assert_allclose(z.matrix, fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(
        np.sort_complex(z.eigenvalues), np.sort_complex(np.roots([a, b, D22 * speed])), rtol=1e-12
    )


@pytest.mark.parametrize("factors", [(1.0, 1.0, 1.0), UNEVEN])
@pytest.mark.parametrize(
    ("speed", "radius", "eps"), [(1.0, 5.0, 0.4), (0.1, 5.0, 0.5), (0.5, 2.0, 1.5)]
)
def test_circle_steady_turn_and_its_linearisation(speed, radius, eps, factors):
    z = circle_zero_dynamics(COEFFS, speed, radius, eps, factors=factors)
    w = speed / radius
    assert z.yaw_rate == pytest.approx(w, rel=1e-15)
    assert abs(z.heading_offset) < np.pi / 2
    # Steady: nu constant, so row 2 of eq. (29) with no sway force is C(nu) nu + D(nu) nu = 0.
    nu = np.array([speed * np.cos(z.heading_offset), z.sway_speed, w])
    force = factors[1] * coriolis(nu, M0) @ nu + factors[2] * damping(nu) @ nu
    assert abs(force[1]) < 1e-12
    assert z.sway_speed == pytest.approx(-speed * np.sin(z.heading_offset) - eps * w, rel=1e-14)
    f = zero_dynamics(COEFFS, speed, eps, radius=radius, factors=factors)
    np.testing.assert_allclose(f(0.0, np.array([z.heading_offset, w])), 0.0, atol=1e-12)
    # Away from v = 0 and r = 0 the zero dynamics are smooth: O(h^2) central differences.
    fd = _central_jacobian(f, np.array([z.heading_offset, w]), 1e-6)
    np.testing.assert_allclose(z.matrix, fd, rtol=1e-7, atol=1e-9)


def _linear_and_nonlinear(z, f, y_steady, dy0, horizon):
    times = np.linspace(0.0, horizon, 41)
    sol = solve_ivp(f, (0.0, horizon), y_steady + dy0, method="DOP853", rtol=1e-10,
                    atol=1e-14, t_eval=times)  # fmt: skip
    assert sol.success
    linear = np.array([expm(z.matrix * t) @ dy0 for t in times]).T
    return sol.y - y_steady[:, None], linear


@pytest.mark.parametrize(
    ("speed", "radius", "eps", "stable"),
    [
        (1.0, None, 0.5, True),  # b > 0
        (0.3, None, 1.0, False),  # b < 0: a complex pair in the right half-plane
        (0.5, None, -0.2, False),  # eps behind the pivot going forward: a saddle
        (1.0, 5.0, 0.4, True),  # the paper's circle
        (0.1, 5.0, 0.5, False),  # the same circle slowly
    ],
)
def test_eigenvalues_predict_the_nonlinear_zero_dynamics(speed, radius, eps, stable):
    z = straight_line_zero_dynamics(COEFFS, speed, eps) if radius is None else (
        circle_zero_dynamics(COEFFS, speed, radius, eps))  # fmt: skip
    assert z.stable is stable
    rate = z.max_real_part
    f = zero_dynamics(COEFFS, speed, eps, radius=radius)
    y_steady = np.array([z.heading_offset, z.yaw_rate])
    dy0 = np.array([1e-7, 0.0])
    # Long enough for the envelope to move by a factor e^4, while the perturbation stays small
    # enough (below 1e-5 rad) that Y_|v|v |v| stays below 1e-3 of Y_v, the linear damping.
    horizon = 4.0 / abs(rate)
    nonlinear, linear = _linear_and_nonlinear(z, f, y_steady, dy0, horizon)
    scale = np.max(np.abs(linear), axis=1, keepdims=True)
    assert np.max(np.abs(nonlinear - linear) / scale) < 1e-3
    start, end = np.abs(nonlinear[:, :4]).max(), np.abs(nonlinear[:, -4:]).max()
    assert (end < 0.1 * start) if stable else (end > 10 * start)


def test_large_radius_approaches_the_straight_line():
    line = np.sort_complex(straight_line_zero_dynamics(COEFFS, 0.5, 4.0).eigenvalues)
    gaps = []
    for radius in (1e4, 1e5, 1e6):
        z = circle_zero_dynamics(COEFFS, 0.5, radius, 4.0)
        gaps.append(np.max(np.abs(np.sort_complex(z.eigenvalues) - line)))
    # The steady sway is O(1/R), and the |v| terms make the linearisation move with it.
    assert gaps[2] < 0.2 * gaps[1] and gaps[1] < 0.2 * gaps[0]
    assert gaps[2] < 1e-3 * np.max(np.abs(line))


@pytest.mark.parametrize("radius", [None, 5.0])
def test_uniform_model_error_leaves_the_zero_dynamics_unchanged(radius):
    # (H23) is homogeneous in (f_M, f_C, f_D): the paper's 1.2 on all three cancels.
    analyse = straight_line_zero_dynamics if radius is None else (
        lambda c, s, e, factors: circle_zero_dynamics(c, s, radius, e, factors))  # fmt: skip
    nominal = analyse(COEFFS, 0.6, 0.8, factors=(1.0, 1.0, 1.0))
    scaled = analyse(COEFFS, 0.6, 0.8, factors=(1.2, 1.2, 1.2))
    uneven = analyse(COEFFS, 0.6, 0.8, factors=UNEVEN)
    # Different roundings of the same numbers: a tolerance, not bitwise.
    np.testing.assert_allclose(scaled.matrix, nominal.matrix, rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(uneven.matrix - nominal.matrix)) > 1e-2


def test_straight_line_boundary_is_eq_h28():
    for speed in (0.1, 0.3, 0.5):
        for fm, fc, fd in ((1.0, 1.0, 1.0), UNEVEN):
            bound = (fd * D23 - (fm * M22 - fc * M11) * speed) / (fd * D22)
            found = smallest_stable_epsilon(COEFFS, speed, factors=(fm, fc, fd))
            assert found == pytest.approx(bound, abs=1e-8)
    # Fast enough, every eps beyond the pivot is stable; reversing, none is.
    fast = (D23 / (M22 - M11)) * 1.05
    assert smallest_stable_epsilon(COEFFS, fast) == pytest.approx(PIVOT, rel=1e-15)
    assert smallest_stable_epsilon(COEFFS, -0.5) == math.inf
    # Reversing with the hand point behind the pivot (a, U, b all negative) is stable.
    assert straight_line_zero_dynamics(COEFFS, -0.5, 0.0).stable
    assert not straight_line_zero_dynamics(COEFFS, 0.5, 0.0).stable


def test_circle_boundary_is_where_the_largest_real_part_crosses_zero():
    found = smallest_stable_epsilon(COEFFS, 0.3, radius=5.0, samples=50, epsilon_max=3.0)
    assert PIVOT < found < 3.0
    below = circle_zero_dynamics(COEFFS, 0.3, 5.0, found - 1e-6)
    above = circle_zero_dynamics(COEFFS, 0.3, 5.0, found + 1e-6)
    assert not below.stable and above.stable
    assert abs(above.max_real_part) < 1e-4


def test_stability_map_is_the_largest_real_part_at_each_point():
    speeds, epsilons = [-0.2, 0.3, 1.0], [0.0, PIVOT + 5e-4, 0.5, 2.0]
    line = stability_map(COEFFS, speeds, epsilons)
    circle = stability_map(COEFFS, [0.0, *speeds], epsilons, radius=5.0)
    assert line.shape == (3, 4) and circle.shape == (4, 4)
    assert np.isnan(line[:, 1]).all() and np.isnan(circle[:, 1]).all()
    assert np.isnan(circle[0]).all()  # at rest on a circle: nothing steady to analyse
    for i, s in enumerate(speeds):
        for j in (0, 2, 3):
            z = straight_line_zero_dynamics(COEFFS, s, epsilons[j])
            assert line[i, j] == z.max_real_part == np.max(z.eigenvalues.real)
    assert circle[2, 2] == circle_zero_dynamics(COEFFS, 0.3, 5.0, 0.5).max_real_part


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: straight_line_zero_dynamics(COEFFS, 1.0, PIVOT), "within 1 mm of the pivot"),
        (lambda: straight_line_zero_dynamics(COEFFS, 1.0, PIVOT - 9e-4), "within 1 mm"),
        (lambda: circle_zero_dynamics(COEFFS, 1.0, 5.0, PIVOT + 0.999e-3), "pivot point"),
        (lambda: zero_dynamics(COEFFS, 1.0, PIVOT + 2e-4), "pivot point"),
        (lambda: circle_zero_dynamics(COEFFS, 1.0, 0.0, 0.5), "radius must be positive"),
        (lambda: circle_zero_dynamics(COEFFS, 1.0, -5.0, 0.5), "radius must be positive"),
        (lambda: circle_zero_dynamics(COEFFS, 1.0, math.inf, 0.5), "radius must be a finite"),
        (lambda: stability_map(COEFFS, [1.0], [0.5], radius=-1.0), "radius must be positive"),
        (lambda: circle_zero_dynamics(COEFFS, 0.0, 5.0, 0.5), "non-zero speed"),
        (lambda: straight_line_zero_dynamics(COEFFS, math.nan, 0.5), "speed must be a finite"),
        (lambda: straight_line_zero_dynamics(COEFFS, 1.0, math.inf), "epsilon must be a finite"),
        (lambda: stability_map(COEFFS, [1.0, math.nan], [0.5]), "speeds must be a finite"),
        (lambda: stability_map(COEFFS, [1.0], [math.nan]), "epsilons must be a finite"),
        (lambda: straight_line_zero_dynamics(COEFFS, 1.0, 0.5, (0.0, 1.0, 1.0)), "mass_factor"),
        (lambda: straight_line_zero_dynamics(COEFFS, 1.0, 0.5, (1.0, 1.0)), "three numbers"),
        (lambda: pivot_point(COEFFS, math.nan), "mass_factor must be a finite"),
        (lambda: circle_zero_dynamics(COEFFS, 0.1, 5.0, 10.0), "no steady turn"),
        (lambda: smallest_stable_epsilon(COEFFS, 1.0, epsilon_max=PIVOT), "epsilon_max"),
    ],
)
def test_bad_values_are_named(call, message):
    with pytest.raises(ValueError, match=message):
        call()

"""The underactuated CyberShip II (plants/usv_hand.py): no sway force, the hand point's EL form
against finite differences of a simulated run, the paper's law on the circle, the guard."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from eltrack import load_scenario
from eltrack.experiment import run_scenario
from eltrack.internal_dynamics import internal_metrics
from eltrack.metrics import compute_metrics
from eltrack.plants.hand_stability import pivot_point
from eltrack.plants.usv import load_ship_coefficients
from eltrack.plants.usv_hand import (
    HandDistanceWarning,
    hand_point_model,
    usv_hand_plant,
)
from eltrack.reality import FeasibilityWarning, check_forward_speed
from eltrack.references import (
    check_derivatives,
    circle_reference,
    figure_eight_reference,
    line_turn_reference,
    waypoint_reference,
)
from eltrack.scenario import ScenarioError
from eltrack.status import INTERNAL_DYNAMICS
from eltrack.studies.compare import comparison_scenario

SCENARIO = "paper_usv_underactuated"


def hand_point(eps: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H2)-(H3) in numpy, apart from the compiled output kernel: ``p_h`` and ``p_h'``."""
    psi, u, v, r = x[2], x[3], x[4], x[5]
    R = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    return x[:2] + eps * R[:, 0], R @ np.array([u, v + eps * r])


@pytest.fixture(scope="module")
def paper_run():
    """The scenario's own run: the paper's law, 100 s (0.1 s of simulation)."""
    return run_scenario(load_scenario(SCENARIO))


# A reference that moves the hand point along y and back: forward at 1 m/s at the start, at
# rest at t = pi / (2 * 0.2) = 7.85 s, then reversing.
REVERSING = {
    "reference": {
        "kind": "sinusoid",
        "offset": [5.0, 0.0],
        "amplitude": [0.0, 5.0],
        "angular_frequency": [0.2, 0.2],
    }
}


@pytest.fixture(scope="module")
def pid_run():
    """PID on the hand point, the first 5 s of the reversing reference (still forward), every
    step recorded (for the finite differences)."""
    overrides = {**REVERSING, "simulation.horizon": 5.0, "simulation.record_every": 1}
    sc = comparison_scenario(load_scenario(SCENARIO, overrides), "pid")
    return sc, run_scenario(sc)


def test_the_sway_force_is_exactly_zero_for_the_law_and_a_baseline(paper_run, pid_run):
    for ds in (paper_run, pid_run[1]):
        assert ds.attrs["status"] == "ok"
        sway = ds.tau_actuator.sel(actuator="sway").values
        assert np.all(sway == 0.0)
        assert np.abs(ds.tau_actuator.sel(actuator="surge").values).max() > 1.0


def test_every_hand_force_maps_to_no_sway_and_back(rng):
    plant = usv_hand_plant(hand_distance=0.3)
    for _ in range(20):
        x = rng.normal(size=6)
        tau = rng.normal(size=2) * 10
        u = np.empty(3)
        plant.actuator(x, tau, plant.params, u)
        assert u[1] == 0.0
        back = np.empty(2)
        plant.actuation(x, u, plant.params, back)
        # Two rotations and a scale and its inverse: a few ulps of |tau|.
        np.testing.assert_allclose(back, tau, rtol=0, atol=1e-13 * np.abs(tau).max())


def test_hand_point_model_matches_finite_differences_of_a_run(pid_run):
    """D_h p_h'' + n_h = tau_h (H8), from the ship's matrices, against the recorded run."""
    sc, ds = pid_run
    plant, _, _ = sc.build()
    dt = float(ds.attrs["dt"])
    x = np.concatenate([ds.eta.values, ds.nu.values], axis=1)
    v = ds.v.values
    tau = ds.tau.values
    # Five-point central differences of the recorded p_h' (RK4 at 1 ms: its own error is
    # O(dt^4) too).
    acc_fd = np.full_like(v, np.nan)
    acc_fd[2:-2] = (v[:-4] - 8 * v[1:-3] + 8 * v[3:-1] - v[4:]) / (12 * dt)
    rows = range(2, len(v) - 2, 97)
    worst = 0.0
    for k in rows:
        D_h, n_h = hand_point_model(plant, float(ds.time[k]), x[k])
        acc = np.linalg.solve(D_h, tau[k] - n_h)
        scale = np.abs(acc_fd[k]).max() + 1e-3
        worst = max(worst, float(np.abs(acc - acc_fd[k]).max() / scale))
        # The recorded output is the hand point of the recorded state (H2-H3).
        p, pv = hand_point(plant.metadata["hand_distance"], x[k])
        np.testing.assert_allclose(p, ds.p.values[k], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(pv, v[k], rtol=1e-12, atol=1e-13)
    # The difference's truncation, dt^4/30 times the sixth derivative of p_h over p_h'', and
    # its rounding, 1e-16 |p_h'| / dt, are both far below this; a wrong term of (H8) is O(1).
    assert worst < 1e-6


def test_the_inertia_is_isotropic_and_the_map_singular_at_the_pivot():
    coeffs = load_ship_coefficients("cybership2")
    M0 = coeffs.mass_matrix()
    eps_p = pivot_point(coeffs)
    assert eps_p == pytest.approx((23.8 * 0.046 - 0.0) / (23.8 + 10.0), rel=1e-12)
    assert eps_p == pytest.approx(0.0324, abs=1e-4)
    plant = usv_hand_plant(hand_distance=0.5, mass_factor=1.2)
    D_h, _ = hand_point_model(plant, 0.0, np.array([0.0, 0.0, 0.4, 0.5, 0.1, 0.2]))
    np.testing.assert_allclose(D_h, 1.2 * M0[0, 0] * np.eye(2), rtol=1e-12, atol=1e-12)
    # The yaw moment per unit of sideways hand force grows like 1/(eps - eps_p) (H5).
    u = []
    for eps in (eps_p + 0.02, eps_p + 0.04):
        p = usv_hand_plant(hand_distance=eps)
        out = np.empty(3)
        p.actuator(np.zeros(6), np.array([0.0, 1.0]), p.params, out)
        u.append(out[2])
    assert u[0] / u[1] == pytest.approx(2.0, rel=1e-9)


def test_the_paper_law_tracks_the_hand_point_on_the_circle(paper_run):
    m = compute_metrics(paper_run)
    assert m["status"] == "ok"
    # The hand point settles in a residual set of a few mm under the 20 % model error and
    # the paper's disturbance; the start puts it on the reference at rest.
    assert m["rms_z1"] < 0.01
    assert m["max_z1"] < 0.01
    # The internal dynamics stay bounded: the heading settles at a steady offset from the
    # tangent (into the turn), the sway speed and yaw rate near the circle's 0.2 rad/s.
    inner = internal_metrics(paper_run)
    assert 0.1 < inner["heading_error_mean_late"] < 0.6
    assert inner["heading_error_max_late"] - abs(inner["heading_error_mean_late"]) < 0.05
    assert inner["sway_speed_max_late"] < 0.6
    assert inner["yaw_rate_max_late"] == pytest.approx(0.2, abs=0.02)


def test_a_reversing_reference_is_warned_of_and_stops_with_the_guard():
    overrides = {**REVERSING, "simulation.horizon": 12.0}
    sc = comparison_scenario(load_scenario(SCENARIO, overrides), "pid")
    with pytest.warns(FeasibilityWarning, match="slows to"):
        ds = run_scenario(sc)
    assert ds.attrs["status_code"] == INTERNAL_DYNAMICS
    assert "max_drift_angle" in ds.attrs["status"]
    # The hand point reverses at t = pi / (2 * 0.2) = 7.85 s; the guard stops after it.
    assert 7.85 < float(ds.attrs["stop_time"]) < 12.0
    angle = float(ds.attrs["fault_value"])
    assert math.pi / 2 < angle <= math.pi


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"plant.hand_distance": 0.035}, "pivot point"),
        ({"plant.hand_distance": 0.0324}, "pivot point"),
        ({"plant.max_drift_angle": 0.0}, "max_drift_angle"),
        ({"reference.angular_rate": 0.0}, "speed stays below"),
        ({"plant.output": "sway"}, "output"),
    ],
)
def test_bad_values_are_clear_errors(overrides, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FeasibilityWarning)
        with pytest.raises(ScenarioError, match=match):
            load_scenario(SCENARIO, overrides).build()


def test_the_pose_variant_drops_only_the_sway_force(rng):
    plant = usv_hand_plant(output="pose")
    assert plant.n == 3 and plant.guard is None
    for _ in range(10):
        x = rng.normal(size=6)
        tau = rng.normal(size=3)
        u = np.empty(3)
        plant.actuator(x, tau, plant.params, u)
        c, s = math.cos(x[2]), math.sin(x[2])
        assert u[1] == 0.0
        assert u[0] == pytest.approx(c * tau[0] + s * tau[1], rel=1e-14)
        assert u[2] == tau[2]


@pytest.mark.parametrize("coordinates", [2, 3])
def test_line_turn_derivatives_and_continuity(coordinates):
    ref = line_turn_reference((1.0, 2.0), 0.3, 0.5, 4.0, 3.0, "right", coordinates=coordinates)
    check_derivatives(ref, 30.0)
    n = coordinates
    t1 = 4.0 / 0.5
    before, after = ref(t1 - 1e-9), ref(t1)
    np.testing.assert_allclose(after[0], before[0], atol=1e-8)
    # The velocity is continuous; with a heading, its rate steps to U / R_t as the turn starts.
    np.testing.assert_allclose(after[1][:2], before[1][:2], atol=1e-12)
    # On the turn the acceleration is centripetal, U^2 / R, to the right of the course.
    _, v, a = ref(t1 + 2.0)
    assert np.hypot(*a[:2]) == pytest.approx(0.5**2 / 3.0, rel=1e-12)
    assert v[0] * a[1] - v[1] * a[0] < 0.0
    assert len(v) == n


@pytest.mark.parametrize("kind", ["circle", "figure_eight"])
def test_the_planar_paths_are_the_first_two_coordinates(kind):
    make = circle_reference if kind == "circle" else figure_eight_reference
    full, path = make(coordinates=3), make(coordinates=2)
    assert path.n == 2
    times = np.linspace(0.0, 60.0, 37)
    a, b = full.sample(times), path.sample(times)
    # Two kernels compiled apart, the same expressions: a few ulps.
    np.testing.assert_allclose(b, a[:, :, :2], rtol=1e-14, atol=1e-14)


def test_the_guard_catches_a_hull_spinning_about_a_still_hand_point():
    plant = usv_hand_plant(hand_distance=0.5, max_yaw_rate=1.0)
    eps = 0.5
    # The hand point still (u = 0, v + eps r = 0) while the hull turns at 1.2 rad/s about it.
    spinning = np.array([0.0, 0.0, 0.3, 0.0, -eps * 1.2, 1.2])
    _, v = plant.generalized(spinning)
    np.testing.assert_allclose(v, 0.0, atol=1e-15)
    outside, value = plant.guard(spinning, plant.params)
    assert outside and value == -1.2
    assert "yaw rate reached 1.2 rad/s" in plant.guard_message(value)
    # Under way along the heading at the circle's rate: inside.
    assert plant.guard(np.array([0.0, 0.0, 0.3, 1.0, -0.1, 0.2]), plant.params) == (False, 0.0)
    # Moving backwards along the heading: the drift angle, pi.
    outside, value = plant.guard(np.array([0.0, 0.0, 0.3, -0.5, 0.0, 0.0]), plant.params)
    assert outside and value == pytest.approx(math.pi)
    assert "max_drift_angle" in plant.guard_message(value)


def test_a_start_from_rest_is_not_warned_of_but_a_stop_is():
    plant = usv_hand_plant()
    # At rest at the first and last waypoints, moving in between: the stop at 20 s is what
    # is warned of, not the start.
    ref = waypoint_reference([0.0, 20.0], [[0.0, 0.0], [10.0, 0.0]])
    with pytest.warns(FeasibilityWarning, match=r"from t = 1[89]\.\d+ s"):
        check_forward_speed(plant, ref, 40.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_forward_speed(plant, ref, 15.0) is None


def test_a_hand_point_behind_the_pivot_is_warned_of():
    with pytest.warns(HandDistanceWarning, match="behind the pivot point"):
        usv_hand_plant(hand_distance=-0.5)

"""The digital controller and the actuators (eltrack.reality, eltrack.sim.digital_loop).

Every test runs the two-link arm under PID (one compiled digital loop for the file, the
integrator standing in for the adaptive estimates where the anti-windup is concerned), each
option against a computation of its own: a hand-stepped sampled loop, the lag's exponential,
the limits' definitions.
"""

from __future__ import annotations

import numpy as np
import pytest
from hand_loop import rk4_held
from rounding import assert_close

from eltrack import ControllerStepper, load_scenario, simulate
from eltrack.experiment import reference_feasibility, run_scenario
from eltrack.metrics import compute_metrics
from eltrack.plants.usv import load_ship_coefficients, usv_actuation, usv_actuator
from eltrack.reality import (
    Actuators,
    DigitalControl,
    FeasibilityWarning,
    check_reference,
    digital_controller,
)
from eltrack.scenario import ScenarioError
from eltrack.scenario.reality import ActuatorsConfig, DigitalConfig, realize
from eltrack.sim.batch import simulate_batch
from eltrack.sim.simulate import run

DT = 1e-3
HORIZON = 0.5


@pytest.fixture(scope="module")
def arm():
    scenario = load_scenario("arm2", {"controller.kind": "pid", "simulation.horizon": HORIZON})
    return scenario.build()


def _run(arm, digital=None, actuators=None, horizon=HORIZON, dt=DT):
    plant, reference, pid = arm
    controller = digital_controller(pid, plant, digital, actuators)
    return simulate(plant, reference, controller, dt=dt, horizon=horizon, record_every=1)


@pytest.mark.parametrize("delay", [False, True])
def test_the_hold_is_a_hand_stepped_sampled_loop(arm, delay):
    # The law at every 5th step through the user-loop stepper (Euler estimates over Ts), its
    # force held over the steps between, the arm stepped by RK4 in numpy.
    plant, reference, pid = arm
    ts, m = 5 * DT, 5
    ds = _run(arm, DigitalControl(ts, delay))
    stepper = ControllerStepper(pid, reference, dt=ts)
    x = plant.initial_state.copy()
    held = np.zeros(2)
    waiting = np.zeros(2)
    positions = [x[:2].copy()]
    for j in range(round(HORIZON / ts)):
        tau = stepper.step(j * ts, x[:2], x[2:])
        held, waiting = (waiting, tau) if delay else (tau, waiting)
        for i in range(m):
            x = rk4_held(plant, (j * m + i) * DT, x, held, DT)
            positions.append(x[:2].copy())
    # Two compilations and numpy: rounding only (tests/rounding.py), carried by a stable loop.
    assert_close(ds.p.values, np.array(positions))
    # A sample records the estimate it advanced, for the interval after it: the stepper's last
    # (at 0.495 s) is the record before the horizon's sample.
    assert_close(ds.z1_integral.values[-2], stepper.state)
    # The force is held: constant between samples, changing at them.
    u = ds.tau_actuator.values
    steps = np.flatnonzero(np.any(np.diff(u, axis=0) != 0, axis=1)) + 1
    assert set(steps) <= set(range(0, len(u), m))
    assert len(steps) > 0.9 * HORIZON / ts - 2


def test_a_sample_period_of_dt_is_the_continuous_law_to_first_order(arm):
    plant, reference, pid = arm
    errors = []
    for dt in (2e-3, 1e-3):
        ideal = simulate(plant, reference, pid, dt=dt, horizon=HORIZON, record_every=1)
        sampled = _run(arm, DigitalControl(dt), dt=dt)
        errors.append(float(np.abs(sampled.p.values - ideal.p.values).max()))
    # Euler estimates and a force held over a step: an O(dt) difference, halved with dt.
    assert errors[0] < 1e-3
    assert 1.6 < errors[0] / errors[1] < 2.4, errors


def test_the_applied_force_keeps_its_limits(arm):
    u_max, r_max = np.array([60.0, 25.0]), np.array([4000.0, 3000.0])
    ds = _run(arm, DigitalControl(2e-3), Actuators(u_max, r_max))
    applied = ds.u_applied.values
    assert np.all(np.abs(applied) <= u_max)
    # The rate limit moves the force by r dt at most per step (and rounding of that sum).
    assert np.all(np.abs(np.diff(applied, axis=0)) <= r_max * DT * (1 + 1e-12))
    held = ds.u_held.values
    assert np.abs(held).max(axis=0).tolist() > u_max.tolist()  # the law asked for more
    # tau_actuator is the applied force; the saturated samples are those asking beyond a limit.
    assert np.array_equal(ds.tau_actuator.values, applied)
    beyond = np.any(np.abs(held) > u_max, axis=1)
    samples = np.arange(len(held)) % 2 == 0  # the law's own samples (Ts = 2 dt)
    assert np.array_equal(ds.saturated.values[samples] > 0.5, beyond[samples])
    fraction = compute_metrics(ds)["saturated_fraction"]
    assert fraction == pytest.approx(np.mean(ds.saturated.values > 0.5), abs=1e-12)
    assert 0.0 < fraction < 1.0


def test_an_actuator_lag_is_the_first_order_response(arm):
    lag = 0.02
    ds = _run(arm, DigitalControl(10 * DT), Actuators(time_constant=lag))
    applied, held = ds.u_applied.values, ds.u_held.values
    # Between samples the command is constant: u(t_j + s) = c + (u(t_j) - c) exp(-s / T).
    s = np.arange(1, 10) * DT
    for j in range(10, 400, 10):
        c = held[j]
        expected = c + (applied[j] - c) * np.exp(-s[:, None] / lag)
        # RK4's local error on the exponential: (dt/T)^5 / 120 = 2.6e-9 of the gap per step,
        # under 2.4e-8 of it over the nine steps.
        gap = float(np.abs(applied[j] - c).max())
        np.testing.assert_allclose(applied[j + 1 : j + 10], expected, atol=3e-8 * gap + 1e-12)


def test_freeze_holds_the_integrator_at_saturated_samples(arm):
    ts = 2e-3
    limits = dict(saturation=[40.0, 15.0])
    none = _run(arm, DigitalControl(ts), Actuators(**limits))
    frozen = _run(arm, DigitalControl(ts), Actuators(**limits, anti_windup="freeze"))
    for ds, moves in ((none, True), (frozen, False)):
        state = ds.z1_integral.values
        sat = ds.saturated.values > 0.5
        # Sample k records the estimate it advanced (held until the next sample).
        at = [k for k in range(2, len(sat), 2) if sat[k]]
        assert len(at) > 10
        changed = [bool(np.any(state[k] != state[k - 1])) for k in at]
        assert all(changed) if moves else not any(changed)
    assert not np.array_equal(none.p.values, frozen.p.values)


def test_a_batch_runs_each_option_as_a_single_run_does(arm):
    plant, reference, pid = arm
    options = [
        (DigitalControl(2e-3), Actuators(saturation=50.0)),
        (DigitalControl(5e-3, True), Actuators(rate_limit=2000.0, anti_windup="freeze")),
    ]
    controllers = [digital_controller(pid, plant, d, a) for d, a in options]
    runs, timings = simulate_batch(
        [(plant, reference, c) for c in controllers], DT, HORIZON, record_every=1
    )
    # One kernel for every sample period and limit: one group.
    assert timings.groups == 1
    for res, c in zip(runs, controllers, strict=True):
        alone = run(plant, reference, c, dt=DT, horizon=HORIZON, record_every=1)
        # The batch kernel and the single-run driver: two compilations (tests/rounding.py).
        assert_close(res.raw().y, alone.y)
        assert_close(res.raw().aux, alone.aux)


def test_the_ship_actuation_inverts_its_actuator_map(rng):
    for _ in range(5):
        x = rng.normal(size=6)
        tau = rng.normal(size=3)
        u = np.empty(3)
        usv_actuator(x, tau, np.empty(0), u)
        back = np.empty(3)
        usv_actuation(x, u, np.empty(0), back)
        # A rotation and its transpose: rounding of a few products.
        np.testing.assert_allclose(back, tau, rtol=1e-14, atol=1e-14)


def test_no_option_is_the_ideal_controller_itself(arm):
    plant, _, pid = arm
    assert realize(pid, plant, DigitalConfig(), ActuatorsConfig()) is pid


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"digital.sample_period": 0.0025}, "not a multiple of the simulation step"),
        ({"digital.sample_period": -0.01}, "digital.sample_period"),
        ({"actuators.saturation": 0.0}, "actuators.saturation: every entry must be positive"),
        ({"actuators.rate_limit": [1.0, 2.0, 3.0]}, "one value per actuator (2)"),
        ({"actuators.time_constant": 1e-4}, "actuators.time_constant[0]: 0.0001 s is shorter"),
        ({"actuators.anti_windup": "clamp"}, "'none' or 'freeze'"),
    ],
)
def test_bad_options_are_named(overrides, message):
    with pytest.raises(ScenarioError) as err:
        load_scenario("arm2", {"controller.kind": "pid", **overrides}).build()
    assert message in str(err.value)


def test_a_continuous_run_marks_no_sample_saturated(paper_scenario):
    # The monitor is the digital loop's: a law's own stop value (its last out slot) must not
    # land in it, and a continuous run's actuators are ideal.
    short = paper_scenario.with_overrides({"simulation.horizon": 1.0})
    ds = run_scenario(short)
    assert compute_metrics(ds)["saturated_fraction"] == 0.0


def test_the_paper_circle_is_not_feasible_for_cybership_ii_and_the_slow_one_is():
    # The force exact tracking needs on the true ship, against its own thrusters' limits:
    # surge and sway of 9.4 N and 8.1 N on the paper's circle (R = 5 m, 1 m/s) at steady
    # state, and 0.59 N and 1.09 N at 0.3 m/s, by eq. (29) with the 1.2 x CyberShip II model.
    for rate, surge, sway, feasible in ((0.2, 9.447, 8.098, False), (0.06, 0.5888, 1.094, True)):
        scenario = load_scenario("paper_usv_real", {"reference.angular_rate": rate})
        plant, reference, _ = scenario.build()
        check = check_reference(plant, reference, plant.metadata["actuator_limits"], 100.0)
        assert check.peak[:2] == pytest.approx([surge, sway], rel=1e-3)
        assert check.feasible is feasible
        assert ("not feasible" in check.message()) is not feasible
    # On a circle at constant speed the body-frame need is constant: u = r, v = 0, and the
    # surge force balances the damping X(u) and the Coriolis term of the turn.
    u, r = 5.0 * 0.06, 0.06
    coeffs = load_ship_coefficients("cybership2")
    d = -np.array([coeffs.damping[k] for k in ("X_u", "X_absu_u", "X_uuu")]) * 1.2
    m22, m23 = (coeffs.mass_matrix() * 1.2)[1, 1:]
    surge = d[0] * u + d[1] * u * u + d[2] * u**3 - (m22 * 0.0 + m23 * r) * r
    assert check.force[500, 0] == pytest.approx(surge, rel=1e-9)


def test_a_real_scenario_under_the_plants_limits_warns_when_it_cannot_follow():
    # What run_scenario asks before it runs (no run needed to prove the check).
    scenario = load_scenario("paper_usv_real", {"reference.angular_rate": 0.2})
    plant, reference, controller = scenario.build()
    with pytest.warns(FeasibilityWarning, match="surge up to 9.45 N"):
        note = reference_feasibility(plant, reference, controller, 100.0)
    assert "not feasible" in note
    slow = load_scenario("paper_usv_real").build()
    assert reference_feasibility(*slow, 200.0).endswith(": feasible")
    # Without saturation there is nothing to check.
    ideal = load_scenario("paper_usv").build()
    assert reference_feasibility(*ideal, 1.0) is None


def test_the_sea_state_campaign_varies_the_real_options():
    # Its runs are paper_usv_real with their own current, sea and noise seed: each builds, as
    # a campaign's worker builds it.
    from pathlib import Path

    from eltrack.campaign import load_campaign

    spec = Path(__file__).parents[1] / "examples/campaign_sea_states.toml"
    campaign = load_campaign(spec)
    seen = []
    for i in range(3):
        scenario = campaign.scenario_for(i)
        plant, _, controller = scenario.build()
        assert controller.metadata["digital"]["sensors"]["seed"] == scenario.sensors.seed
        seen.append((scenario.plant.waves.hs, scenario.plant.current.speed))
        assert 0.0 <= seen[-1][0] <= 0.02 and 0.0 <= seen[-1][1] <= 0.08
    assert len(set(seen)) == 3

"""The sensors of a digital controller (eltrack.reality.Sensors): noise, bias, quantisation,
delay and the velocity estimate, each against a computation of its own.

The runs are the two-link arm under PID sampled at 5 ms with a one-sample measurement delay:
one compiled loop for the file (the delay sizes the loop's state).
"""

from __future__ import annotations

import numpy as np
import pytest
from hand_loop import rk4_held
from rounding import assert_close
from scipy import signal, stats

from eltrack import ControllerStepper, load_scenario, simulate
from eltrack.reality import DigitalControl, Sensors, digital_controller
from eltrack.reality.noise import gaussian, uniform
from eltrack.scenario import ScenarioError
from eltrack.sim.batch import simulate_batch
from eltrack.sim.closed_loop import build_closed_loop
from eltrack.sim.simulate import run_loop

DT = 1e-3
TS = 5e-3
M = 5
HORIZON = 0.5


@pytest.fixture(scope="module")
def arm():
    return load_scenario("arm2", {"controller.kind": "pid"}).build()


def test_the_draws_are_standard_normal_and_independent():
    draws = np.array([[gaussian(11, j, i) for i in range(4)] for j in range(5000)])
    assert stats.kstest(draws.ravel(), "norm").pvalue > 1e-3
    # Streams and successive samples uncorrelated (|r| of 20000 pairs: 0.014 is 2 sigma).
    corr = np.corrcoef(np.hstack([draws[1:], draws[:-1]]).T)
    assert np.abs(corr - np.eye(8)).max() < 0.05
    u = np.array([uniform(0, j, 0) for j in range(20000)])
    assert u.min() > 0.0 and u.max() < 1.0
    assert stats.kstest(u, "uniform").pvalue > 1e-3
    # Another seed, other draws.
    assert gaussian(12, 0, 0) != gaussian(11, 0, 0)


def _hand_loop(arm, sensors: Sensors):
    # The sampled loop stepped by hand: measurement (R8), ring of delay + 1 samples (R9),
    # differentiator (R10), the stepper's law, RK4 of the arm in numpy.
    plant, reference, pid = arm
    stepper = ControllerStepper(pid, reference, dt=TS)
    table = sensors.arrays(2)
    phi, gamma = sensors.filter_matrices(TS)
    phi = phi.reshape(2, 2)
    x = plant.initial_state.copy()
    filt = np.array([x[:2].copy(), np.zeros(2)])
    ring = []
    positions = [x[:2].copy()]
    for j in range(round(HORIZON / TS)):
        p, v = x[:2], x[2:]
        pm = p + table[2] + table[0] * np.array([gaussian(sensors.seed, j, i) for i in (0, 1)])
        vm = v + table[3] + table[1] * np.array([gaussian(sensors.seed, j, i) for i in (2, 3)])
        for arr, step in ((pm, table[4]), (vm, table[5])):
            on = step > 0
            arr[on] = np.round(arr[on] / step[on]) * step[on]
        ring.append((pm, vm))
        pm, vm = ring[max(j - sensors.delay, 0)]
        if sensors.velocity == "estimated":
            vm = filt[1].copy()
            filt = phi @ filt + np.outer(gamma, pm)
        tau = stepper.step(j * TS, pm, vm)
        for i in range(M):
            x = rk4_held(plant, (j * M + i) * DT, x, tau, DT)
            positions.append(x[:2].copy())
    return np.array(positions), ring


CASES = {
    "noise, bias, delay": Sensors(
        position_noise=[2e-3, 1e-3], velocity_noise=0.02, position_bias=[0.01, -0.005],
        velocity_bias=0.01, delay=1, seed=5,
    ),
    "estimate, quantised": Sensors(
        position_noise=5e-4, position_step=1e-3, velocity="estimated", filter_bandwidth=150.0,
        delay=1, seed=9,
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", list(CASES))
def test_the_law_sees_what_the_sensors_give(arm, case):
    plant, reference, pid = arm
    sensors = CASES[case]
    controller = digital_controller(pid, plant, DigitalControl(TS), sensors=sensors)
    ds = simulate(plant, reference, controller, dt=DT, horizon=HORIZON, record_every=1)
    assert ds.attrs["status"] == "ok"
    positions, ring = _hand_loop(arm, sensors)
    # The compiled loop and numpy with the same draws: rounding (tests/rounding.py); the
    # quantiser's rounding to a multiple of the step is exact on both sides.
    assert_close(ds.p.values, positions)
    # Sample j's measurement, in the ring slot j mod 2 of the record at its step.
    recorded = ds.measurements.values
    for j in range(0, len(ring), 7):
        assert_close(recorded[j * M, j % 2, 0], ring[j][0])
        assert_close(recorded[j * M, j % 2, 1], ring[j][1])
    if sensors.velocity == "estimated":
        measured = recorded[::M, 0, 0]
        assert np.allclose(measured / 1e-3, np.round(measured / 1e-3), atol=1e-9)


def test_the_differentiator_is_the_exact_discretisation_and_follows_a_ramp():
    sensors = Sensors(filter_bandwidth=40.0, filter_damping=0.8)
    phi, gamma = sensors.filter_matrices(TS)
    w, z = 40.0, 0.8
    a = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    b = np.array([[0.0], [w * w]])
    ad, bd, *_ = signal.cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), TS, method="zoh")
    np.testing.assert_allclose(phi.reshape(2, 2), ad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gamma, bd.ravel(), rtol=1e-12, atol=1e-15)
    # At rest on a constant position: the estimate is that position and zero velocity, the
    # continuous filter's DC gains, which the hold keeps exactly.
    rest = np.linalg.solve(np.eye(2) - ad, bd.ravel())
    np.testing.assert_allclose(rest, [1.0, 0.0], atol=1e-12)
    # A ramp p = 0.3 t sampled and held: the estimate settles at the slope, but for the
    # staircase's ripple (0.33 % here, at ω Ts = 0.2).
    state = np.zeros(2)
    for j in range(400):
        state = ad @ state + bd.ravel() * 0.3 * j * TS
    assert state[1] == pytest.approx(0.3, rel=5e-3)


def test_seeded_noise_repeats_in_any_batch(arm):
    plant, reference, pid = arm
    make = lambda seed: digital_controller(  # noqa: E731
        pid, plant, DigitalControl(TS), sensors=Sensors(position_noise=1e-3, delay=1, seed=seed)
    )
    runs, timings = simulate_batch(
        [(plant, reference, make(s)) for s in (1, 2, 1)], DT, HORIZON, record_every=1
    )
    assert timings.groups == 1
    # One kernel, one seed: the same bits in any row; another seed, another run.
    np.testing.assert_array_equal(runs[0].rec_y, runs[2].rec_y)
    assert not np.array_equal(runs[0].rec_y, runs[1].rec_y)
    again, _ = simulate_batch([(plant, reference, make(1))], DT, HORIZON, record_every=1)
    np.testing.assert_array_equal(again[0].rec_y, runs[0].rec_y)


def test_noise_does_not_depend_on_the_stretches_a_run_is_stepped_in(arm):
    # The driver runs in stretches (progress, Ctrl-C); counter-based draws carry no state
    # between them: one stretch or seven, the same kernel gives the same bits.
    plant, reference, pid = arm
    controller = digital_controller(
        pid, plant, DigitalControl(TS), sensors=Sensors(velocity_noise=0.01, delay=1, seed=4)
    )
    loop = build_closed_loop(plant, reference, controller)
    one = run_loop(loop, plant, reference, controller, DT, 500, 1, chunks=1)
    seven = run_loop(loop, plant, reference, controller, DT, 500, 1, chunks=7)
    np.testing.assert_array_equal(one.y, seven.y)
    np.testing.assert_array_equal(one.acc, seven.acc)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"sensors.position_noise": -1.0}, "sensors.position_noise: must be non-negative"),
        ({"sensors.velocity_noise": [0.1, 0.2, 0.3]}, "one value per coordinate (2)"),
        ({"sensors.delay": 1.5}, "sensors.delay"),
        ({"sensors.velocity": "estimated"}, "needs digital.sample_period"),
        ({"sensors.filter_bandwidth": 0.0}, "sensors.filter_bandwidth"),
    ],
)
def test_bad_sensor_options_are_named(overrides, message):
    with pytest.raises(ScenarioError) as err:
        load_scenario("arm2", {"controller.kind": "pid", **overrides}).build()
    assert message in str(err.value)

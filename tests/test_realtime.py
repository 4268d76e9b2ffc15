"""The sample-by-sample controller against the simulator, and its input checks."""

from __future__ import annotations

import numpy as np
import pytest
from rounding import assert_close

from eltrack import load_scenario, ranb_controller, simulate
from eltrack.sim.stepper import ControllerStepper, ControllerStoppedError


def test_first_force_equals_the_law(controller, plant, reference):
    stepper = ControllerStepper(controller, reference, dt=1e-3)
    p, v = plant.generalized(plant.initial_state)
    tau = stepper.step(0.0, p, v)
    status, expected, rates, _ = controller.evaluate(
        0.0, p, v, np.concatenate(reference(0.0)), controller.initial_state
    )
    assert status == 0
    np.testing.assert_allclose(tau, expected, rtol=1e-15)
    np.testing.assert_allclose(stepper.state, controller.initial_state + 1e-3 * rates, rtol=1e-15)


def test_a_user_loop_tracks_like_the_simulator(controller, plant, reference):
    # A user's loop: measure, ask for the force, hold it for one sample while the plant moves
    # (the plant integrated here by RK4 with the force held). With the force held over the
    # sample instead of re-evaluated at each RK4 stage, and Euler estimates, the loop still
    # tracks the circle; it is compared with the simulator's continuous-time law.
    dt, steps = 1e-3, 10_000
    stepper = ControllerStepper(controller, reference, dt)
    x = plant.initial_state.copy()
    errors = []
    for k in range(steps):
        t = k * dt
        p, v = plant.generalized(x)
        tau = stepper.step(t, p, v)
        k1 = plant.derivative(t, x, tau)
        k2 = plant.derivative(t + dt / 2, x + dt / 2 * k1, tau)
        k3 = plant.derivative(t + dt / 2, x + dt / 2 * k2, tau)
        k4 = plant.derivative(t + dt, x + dt * k3, tau)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        errors.append(np.linalg.norm(stepper.errors[0]))
    ds = simulate(plant, reference, controller, dt=dt, horizon=steps * dt, record_every=1)
    sim_err = np.linalg.norm(ds.z1.values, axis=1)[:steps]
    late = slice(steps // 2, steps)
    assert np.sqrt(np.mean(np.square(errors[late]))) < 5e-3
    np.testing.assert_allclose(np.asarray(errors)[late], sim_err[late], atol=2e-3)


def test_bad_measurements_are_named(controller, reference):
    stepper = ControllerStepper(controller, reference, dt=1e-3)
    with pytest.raises(ValueError, match="p is not finite"):
        stepper.step(0.0, [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"v: expected 3 entries, got shape \(2,\)"):
        stepper.step(0.0, [5.0, 0.0, 0.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="t is not finite"):
        stepper.step(float("nan"), [5.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="t must be a number, got None"):
        stepper.step(None, [5.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="dt must be positive"):
        ControllerStepper(controller, reference, dt=0.0)
    with pytest.raises(ValueError, match="dt must be a number, got 'fast'"):
        ControllerStepper(controller, reference, dt="fast")
    # Each step advances the estimates by dt: a sample given twice, or out of order, is an
    # error, and leaves them as they were.
    stepper.step(0.0, [5.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    before = stepper.state.copy()
    for t in (0.0, -1e-3):
        with pytest.raises(ValueError, match=f"t = {t:g} s is not after the previous step's"):
            stepper.step(t, [5.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(stepper.state, before)
    stepper.step(1e-3, [5.0, 0.0, 0.0], [0.0, 0.0, 0.0])


def test_plant_helpers_check_their_arguments(plant):
    # The compiled kernels index without bounds checks: a short vector is refused, by name.
    from eltrack.sim.stepper import ControllerStepper

    with pytest.raises(ValueError, match=r"x: expected 6 entries, got shape \(2,\)"):
        plant.derivative(0.0, np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match=r"tau: expected 3 entries"):
        plant.derivative(0.0, plant.initial_state, np.zeros(2))
    with pytest.raises(ValueError, match=r"x: expected 6 entries"):
        plant.generalized(np.zeros(2))
    with pytest.raises(ValueError, match=r"p: expected 3 entries"):
        plant.el_matrices(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match=r"tau: expected 3 entries"):
        ControllerStepper.actuator_force(plant, plant.initial_state, [1.0, 2.0])


def test_stop_is_an_exception_that_keeps_the_estimates(plant, network, reference):
    ctrl = ranb_controller(
        3, network, C2_hat_init=plant.nominal_inverse_inertia, lambda_tau_init=1.0
    )
    stepper = ControllerStepper(ctrl, reference, dt=1e-3)
    before = stepper.state.copy()
    with pytest.raises(ControllerStoppedError, match="loop gain"):
        stepper.step(0.0, [5.0, 0.0, np.pi / 2], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(stepper.state, before)


def _polar_arm(scale: float):
    # The polar arm of examples/user_plant.py in plain numpy, its inertia scaled.
    def inertia(p):
        return scale * np.array([[0.5 + 2.0 * p[1] ** 2, 0.0], [0.0, 2.0]])

    def coriolis(p, v):
        return np.array([[2.0 * p[1] * v[1], 2.0 * p[1] * v[0]], [-2.0 * p[1] * v[0], 0.0]])

    def gravity(p):
        return np.array([19.62 * p[1] * np.cos(p[0]), 19.62 * np.sin(p[0])])

    return inertia, coriolis, gravity


def test_each_numpy_model_steps_with_its_own_computed_torque():
    # Computed torque over a user's numpy model: one compiled (and disk-cached) kernel serves
    # every such model, each run finding its own model by the key in its parameters.
    from eltrack import computed_torque_controller, el_plant, sinusoid_reference
    from eltrack._jit.specialize import cacheable

    reference = sinusoid_reference(offset=[0.3, 0.8], amplitude=[0.5, 0.2],
                                   angular_frequency=[0.7, 1.1])  # fmt: skip
    plant = el_plant(*_polar_arm(1.0), initial_position=[0.3, 0.8])
    p, v = np.array([0.7, 0.8]), np.array([0.1, -0.2])
    kernels = set()
    for scale in (10.0, 1.0):
        inertia, coriolis, gravity = _polar_arm(scale)
        model = el_plant(inertia, coriolis, gravity, initial_position=[0.3, 0.8])
        controller = computed_torque_controller(plant, model=model)
        assert cacheable((controller.kernel,))
        kernels.add(controller.kernel)
        pd, vd, ad = reference(1.0)
        _, tau, _, _ = controller.evaluate(1.0, p, v, np.concatenate([pd, vd, ad]),
                                           controller.initial_state)  # fmt: skip
        stepped = ControllerStepper(controller, reference, dt=1e-3).step(1.0, p, v)
        assert_close(stepped, tau)  # the stepper's own compilation (rounding.py)
        # The law of this model, in numpy: D (a_d - Kp e - Kd e') + V v + G.
        Kp, Kd = np.array(controller.metadata["Kp"]), np.array(controller.metadata["Kd"])
        a = ad - Kp @ (p - pd) - Kd @ (v - vd)
        expected = inertia(p) @ a + coriolis(p, v) @ v + gravity(p)
        np.testing.assert_allclose(tau, expected, rtol=1e-13)
    assert len(kernels) == 1


def test_a_numpy_model_that_raises_inside_the_law_stops_the_step_with_its_error():
    from eltrack import computed_torque_controller, el_plant, sinusoid_reference

    reference = sinusoid_reference(offset=[0.3, 0.8], amplitude=[0.5, 0.2],
                                   angular_frequency=[0.7, 1.1])  # fmt: skip
    inertia, coriolis, gravity = _polar_arm(1.0)

    def bounded_gravity(p):
        if p[0] > 1.0:
            raise RuntimeError(f"no gravity table beyond 1 rad ({p[0]:.2f})")
        return gravity(p)

    model = el_plant(inertia, coriolis, bounded_gravity, initial_position=[0.3, 0.8])
    controller = computed_torque_controller(model)
    stepper = ControllerStepper(controller, reference, dt=1e-3)
    stepper.step(1.0, np.array([0.7, 0.8]), np.zeros(2))
    before = stepper.state
    message = r"t = 1.001 s: a model raised: RuntimeError: no gravity table beyond 1 rad \(1.20\)"
    with pytest.raises(ControllerStoppedError, match=message) as info:
        stepper.step(1.001, np.array([1.2, 0.8]), np.zeros(2))
    assert isinstance(info.value.__cause__, RuntimeError)
    np.testing.assert_array_equal(stepper.state, before)
    # The same model evaluated from Python raises the model's own exception.
    with pytest.raises(RuntimeError, match="no gravity table beyond 1 rad"):
        model.el_matrices(np.array([1.2, 0.8]), np.zeros(2))
    with pytest.raises(RuntimeError, match="no gravity table beyond 1 rad"):
        model.derivative(0.0, [1.2, 0.8, 0.0, 0.0], np.zeros(2))


def test_the_state_is_set_by_value_and_checked_and_reset_starts_again(controller, reference):
    stepper = ControllerStepper(controller, reference, dt=1e-3)
    assert np.all(np.isnan(stepper.errors[0]))  # no step yet
    p, v = np.array([5.0, 0.0, np.pi / 2]), np.array([0.0, 1.0, 0.0])
    first = stepper.step(0.0, p, v)
    after_one = stepper.state
    # A copy: writing into it changes nothing; assigning copies in, after the checks.
    after_one[0] += 1.0
    assert stepper.state[0] == after_one[0] - 1.0
    buffer = np.zeros(controller.state_size + 50)
    for bad, message in (
        (buffer[:18], rf"state: expected {controller.state_size} entries"),
        (np.full(controller.state_size, np.nan), "state is not finite"),
        ("estimates", "state: expected"),
    ):
        with pytest.raises(ValueError, match=message):
            stepper.state = bad
    assert not buffer.any()  # never written through
    for attribute in ("controller", "reference"):
        with pytest.raises(AttributeError):
            setattr(stepper, attribute, None)
    for bad_dt in (-1e-3, 0.0, True, "0.001"):
        with pytest.raises(ValueError, match="dt must be"):
            stepper.dt = bad_dt
    # reset: the initial estimates and any time again; the same first step, bit for bit.
    stepper.reset()
    np.testing.assert_array_equal(stepper.state, controller.initial_state)
    np.testing.assert_array_equal(stepper.step(0.0, p, v), first)
    # An int64 state is converted by value, not read as float64 bytes.
    stepper.reset(np.round(controller.initial_state).astype(np.int64))
    np.testing.assert_array_equal(stepper.state, np.round(controller.initial_state))


def test_measurements_and_times_that_are_not_real_numbers_are_refused(controller, reference):
    stepper = ControllerStepper(controller, reference, dt=1e-3)
    v = [0.0, 0.0, 0.0]
    for bad in ([5 + 1j, 0, 0], {"x": 5}, ["a", "b", "c"]):
        with pytest.raises(ValueError, match="p: expected 3 real numbers"):
            stepper.step(0.0, bad, v)
    for bad_t in ("0.5", True, [0.0]):
        with pytest.raises(ValueError, match="t must be a number"):
            stepper.step(bad_t, [5.0, 0.0, 0.0], v)


def test_a_force_that_is_not_finite_is_named_by_its_value(controller, reference):
    stepper = ControllerStepper(controller, reference, dt=1e-3)
    with pytest.raises(ControllerStoppedError, match=r"control not finite \(value \["):
        stepper.step(0.0, [1e308, 0.0, 0.0], [0.0, 0.0, 0.0])


def test_a_step_that_would_make_an_estimate_infinite_stops_and_keeps_them():
    # gamma_d = 1e308, 45 m off the circle, dt = 1 s: lambda_d's Euler step overflows. The
    # simulator stops such a step ("state not finite"); so does the stepper, before the
    # estimates change, rather than return a force and keep an infinite lambda_d.
    scenario = load_scenario("paper_usv", {"controller.gamma_d": 1e308})
    _, reference, controller = scenario.build()
    stepper = ControllerStepper(controller, reference, dt=1.0)
    before = stepper.state
    with pytest.raises(ControllerStoppedError, match=r"t = 0 s: state not finite \(value inf\)"):
        stepper.step(0.0, [50.0, 0.0, np.pi / 2], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(stepper.state, before)


def test_a_plain_python_kernel_is_refused_by_name(controller, reference):
    import dataclasses

    python_law = dataclasses.replace(controller, kernel=controller.kernel.py_func)
    with pytest.raises(ValueError, match="the controller's kernel is a plain Python function"):
        ControllerStepper(python_law, reference, dt=1e-3)


def test_the_control_loop_example_runs_and_tracks():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, str(root / "examples" / "control_loop.py"), "--horizon", "2"],
        capture_output=True, text=True, check=True, cwd=root,
    )  # fmt: skip
    lines = out.stdout.splitlines()
    assert lines[0].startswith("2000 samples of 1 ms")
    rms = float(lines[1].split()[-2])
    assert 0.0 < rms < 0.01  # millimetres, as the simulated run

"""The compiled closed loop: integrator order, solve_ivp cross-check, metrics, clean stops."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numba import njit
from rounding import assert_close
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from eltrack import load_scenario, ranb_controller, simulate
from eltrack.controllers.base import MONITORS
from eltrack.controllers.computed_torque import computed_torque_controller
from eltrack.controllers.gain_rules import input_scale
from eltrack.controllers.pid import pid_controller
from eltrack.plants.el import el_plant
from eltrack.plants.usv import usv_rhs
from eltrack.result import make_dataset
from eltrack.sim.closed_loop import build_closed_loop
from eltrack.sim.rk4 import make_rk4_step
from eltrack.status import LOOP_GAIN, NONFINITE_CONTROL, NONFINITE_STATE, OK

A = np.array([[0.0, 1.0, 0.0], [-4.0, -0.3, 0.5], [0.0, 0.0, -1.0]])


@njit
def _linear(t, y, ydot, args):
    (mat,) = args
    for i in range(3):
        s = 0.0
        for j in range(3):
            s += mat[i, j] * y[j]
        ydot[i] = s + np.cos(t) * (i == 2)
    return 0


def _solve_linear(dt: float) -> float:
    step = make_rk4_step(_linear)
    y = np.array([1.0, 0.0, 0.5])
    k1, work, y_new = np.zeros(3), np.zeros((4, 3)), np.zeros(3)
    n = int(round(2.0 / dt))
    for k in range(n):
        _linear(k * dt, y, k1, (A,))
        step(k * dt, y, dt, k1, (A,), work, y_new)
        y[:] = y_new
    return y


def _exact_linear(t: float) -> np.ndarray:
    # y' = A y + b cos t with b = e3: y(t) = e^{At} y0 + Re[(iI - A)^-1 (e^{it} I - e^{At}) b].
    b = np.array([0.0, 0.0, 1.0])
    y0 = np.array([1.0, 0.0, 0.5])
    resolvent = np.linalg.solve(1j * np.eye(3) - A, (np.exp(1j * t) * np.eye(3) - expm(A * t)) @ b)
    return expm(A * t) @ y0 + resolvent.real


def test_rk4_is_fourth_order():
    exact = _exact_linear(2.0)
    errors = [np.linalg.norm(_solve_linear(dt) - exact) for dt in (0.1, 0.05, 0.025)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 3.85) & (orders < 4.15)), orders


@pytest.fixture(scope="module")
def short_run(plant, reference, controller):
    return simulate(plant, reference, controller, dt=1e-3, horizon=20.0, record_every=1)


def test_closed_loop_matches_solve_ivp(plant, reference, controller, short_run):
    loop = build_closed_loop(plant, reference, controller)
    ny = loop.ny
    scratch = np.zeros(loop.scratch_size)
    aux = np.zeros(loop.layout.size)
    args = (plant.params, reference.params, controller.params, scratch, aux)

    def f(t, y):
        ydot = np.empty(ny)
        assert loop.rhs(t, np.ascontiguousarray(y), ydot, args) == OK
        return ydot

    y0 = np.concatenate([plant.initial_state, controller.initial_state])
    sol = solve_ivp(
        f,
        (0.0, 20.0),
        y0,
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
        t_eval=short_run.time.values[::500],
    )
    assert sol.success
    eta_rk4 = short_run.eta.values[::500]
    assert np.max(np.abs(sol.y[:3].T - eta_rk4)) < 1e-5


def _late_mask(ds):
    return ds.time.values >= ds.attrs["late_start"] - 1e-12


def test_parameters_of_any_numeric_array_are_read_as_their_values():
    # The driver reads parameters through float64 views of their memory: an int, float32 or
    # strided array handed to a component must be taken as its values, not its bytes.
    sc = load_scenario("paper_usv", {"simulation.horizon": 0.2})
    plant, reference, controller = sc.build()
    rounded = plant.params.astype(np.float32)
    odd = (
        dataclasses.replace(plant, params=rounded),
        dataclasses.replace(reference, params=np.repeat(reference.params, 2)[::2]),
        dataclasses.replace(controller, params=np.repeat(controller.params, 2)[::2]),
    )
    plain = (
        dataclasses.replace(plant, params=rounded.astype(np.float64)),
        reference,
        controller,
    )
    assert all(c.params.dtype == np.float64 and c.params.flags.c_contiguous for c in odd)
    got = simulate(*odd, dt=1e-3, horizon=0.2)
    expected = simulate(*plain, dt=1e-3, horizon=0.2)
    assert got.attrs["status_code"] == OK
    np.testing.assert_array_equal(got["eta"].values, expected["eta"].values)


def test_a_run_stopped_before_the_window_reports_it_empty():
    from eltrack import compute_metrics, load_scenario, run_scenario

    ds = run_scenario(
        load_scenario("paper_usv", {"simulation.horizon": 1.0, "controller.gamma_tau": 5e-3})
    )
    assert ds.attrs["status"].startswith("stopped at t = 0.004 s: loop gain")
    m = compute_metrics(ds)
    # The window [0.5 s, T] never opened: an empty interval, no late metric, and the rule
    # names the stop rather than an interval ending before it starts.
    assert m["window"]["start"] == m["window"]["end"] == 0.5
    assert m["window"]["samples"] == 0
    assert m["window"]["rule"].endswith("; empty: the run stopped at 0.004 s, before the window")
    assert m["rms_z1"] is None and m["max_z1"] is None and m["tv_tau_per_s"] is None
    np.testing.assert_allclose(m["max_z1_all"], np.linalg.norm(ds.z1.values, axis=1).max())


def test_kernel_metrics_equal_metrics_of_the_full_series(short_run):
    from eltrack import compute_metrics

    ds = short_run
    m = compute_metrics(ds)
    late = _late_mask(ds)
    z1 = np.linalg.norm(ds.z1.values, axis=1)
    u = ds.tau_actuator.values
    window = ds.time.values[late][-1] - ds.attrs["late_start"]
    # T = 20 s is not past the 20 s start: the window is the last half of the run.
    assert m["window"]["start"] == 10.0
    assert m["window"]["rule"] == "last half of the run (T <= 20 s)"
    np.testing.assert_allclose(m["rms_z1"], np.sqrt(np.mean(z1[late] ** 2)), rtol=1e-12)
    np.testing.assert_allclose(m["max_z1"], z1[late].max(), rtol=1e-15)
    np.testing.assert_allclose(m["max_z1_all"], z1.max(), rtol=1e-15)
    np.testing.assert_allclose(m["max_abs_tau"], np.abs(u).max(axis=0), rtol=1e-15)
    np.testing.assert_allclose(m["max_abs_tau_late"], np.abs(u[late]).max(axis=0), rtol=1e-15)
    tv = np.abs(np.diff(u[late], axis=0)).sum(axis=0) / window
    np.testing.assert_allclose(m["tv_tau_per_s"], tv, rtol=1e-10)
    z2 = np.linalg.norm(ds.z2.values, axis=1)
    np.testing.assert_allclose(m["adapting_fraction"], np.mean(z2 > 0.35), rtol=1e-15)
    W = np.linalg.norm(ds.W_hat.values, axis=1)
    np.testing.assert_allclose([m["W_hat_norm_final"], m["W_hat_norm_max"]], [W[-1], W.max()])
    C2 = np.linalg.norm(ds.C2_hat.values.reshape(len(ds.time), -1), axis=1)
    np.testing.assert_allclose(m["C2_hat_norm_max"], C2.max(), rtol=1e-14)
    np.testing.assert_allclose(m["lambda_tau_final"], ds.lambda_tau.values[-1], rtol=1e-15)
    np.testing.assert_allclose(m["loop_gain_max"], ds.loop_gain.values.max(), rtol=1e-15)


def test_closed_loop_error_identity(short_run, plant):
    # Along the run, z2' (finite differences) = -z1 - K2 z2 + Ψ + W_d + C̃1 v - C̃2 tau for any
    # constant C1, C2 with W_d := v' - C2 tau + C1 v (eq. 6).
    ds = short_run
    dt = ds.attrs["dt"]
    C2 = plant.nominal_inverse_inertia  # M0^-1, eq. (5)
    C1 = np.diag([0.5, 1.0, 2.0])
    z1, z2, v, tau = ds.z1.values, ds.z2.values, ds.v.values, ds.tau.values
    C1h = ds.C1_hat.values
    C2h = ds.C2_hat.values
    sigma = 0.35
    k = np.arange(5000, 19000, 997)
    z2dot = (z2[k + 1] - z2[k - 1]) / (2 * dt)
    vdot = (v[k + 1] - v[k - 1]) / (2 * dt)
    for row, i in enumerate(k):
        Psi = -z2[i] / (np.linalg.norm(z2[i]) + sigma) * ds.robust_gain.values[i]
        Wd = vdot[row] - C2 @ tau[i] + C1 @ v[i]
        rhs = -z1[i] - 27.0 * z2[i] + Psi + Wd + (C1h[i] - C1) @ v[i] - (C2h[i] - C2) @ tau[i]
        np.testing.assert_allclose(z2dot[row], rhs, atol=2e-5)


def test_interpreted_execution_gives_the_compiled_result(plant, reference, controller):
    a = simulate(plant, reference, controller, dt=1e-3, horizon=0.05, record_every=1)
    b = simulate(
        plant, reference, controller, dt=1e-3, horizon=0.05, record_every=1, compiled=False
    )
    np.testing.assert_allclose(b.eta.values, a.eta.values, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(b.tau.values, a.tau.values, rtol=1e-11, atol=1e-11)


@njit
def _allocating_ship_rhs(t, x, tau, params, xdot):
    # A user's kernel may allocate: the closed loop must keep numba's runtime for it.
    force = np.empty(3)
    for i in range(3):
        force[i] = tau[i]
    usv_rhs(t, x, force, params, xdot)


def test_a_user_kernel_that_allocates_runs_and_agrees_with_the_built_in(plant, reference):
    # The built-in ship is compiled without the runtime and from a stack copy of its state; a
    # user's kernel with a view and the runtime. Same arithmetic, two compilations: the same
    # numbers to rounding (tests/rounding.py). The plant's kernel is the subject, so any law
    # serves: PID with the default gains, the cheapest closed loop to compile.
    controller = pid_controller(3, B=input_scale("nominal", plant.nominal_inverse_inertia, 3))
    user = dataclasses.replace(plant, rhs=_allocating_ship_rhs)
    a = simulate(plant, reference, controller, dt=1e-3, horizon=0.2, record_every=1)
    b = simulate(user, reference, controller, dt=1e-3, horizon=0.2, record_every=1)
    assert a.attrs["status"] == b.attrs["status"] == "ok"
    assert_close(b.eta.values, a.eta.values)
    assert_close(b.tau.values, a.tau.values)


def test_a_built_in_controller_over_a_users_model_keeps_the_runtime():
    # Computed torque is eltrack's own inlined kernel, but it calls its model's views: over a
    # user's interpreted model those call the model back and allocate, which needs numba's
    # runtime.
    arm = load_scenario("arm2")
    plant, reference, _ = arm.build()
    nominal = plant.nominal

    def inertia(p):
        out = np.empty(4)
        nominal.inertia(np.asarray(p, float), nominal.params, out)
        return out.reshape(2, 2)

    def coriolis(p, v):
        out = np.empty(4)
        nominal.coriolis(np.asarray(p, float), np.asarray(v, float), nominal.params, out)
        return out.reshape(2, 2)

    def gravity(p):
        out = np.empty(2)
        nominal.gravity(np.asarray(p, float), nominal.params, out)
        return out

    model = el_plant(inertia, coriolis, gravity, [0.0, 0.0], compiled=False)
    users = computed_torque_controller(plant, model=model)
    built_in = computed_torque_controller(plant)
    a = simulate(plant, reference, built_in, dt=1e-3, horizon=0.05, record_every=1)
    b = simulate(plant, reference, users, dt=1e-3, horizon=0.05, record_every=1)
    assert b.attrs["status"] == "ok"
    assert build_closed_loop(plant, reference, users).rhs.targetoptions["_nrt"] is True
    assert build_closed_loop(plant, reference, built_in).rhs.targetoptions["_nrt"] is False
    np.testing.assert_allclose(b.tau.values, a.tau.values, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("record_every", [1, 7])
def test_loop_gain_stop_keeps_every_sample_until_then(plant, reference, network, record_every):
    # A fast-growing λ̂_τ (eq. 20) drives |f| = λ̂_τ |Ĉ2^-1 z2| / (|z2| + σ) through 1.
    ctrl = ranb_controller(3, network, C2_hat_init=plant.nominal_inverse_inertia, gamma_tau=4e-3)
    ds = simulate(plant, reference, ctrl, dt=1e-3, horizon=5.0, record_every=record_every)
    assert ds.attrs["status_code"] == LOOP_GAIN
    t_stop = ds.attrs["stop_time"]
    assert 0.0 < t_stop < 5.0
    assert "loop gain" in ds.attrs["status"] and f"{t_stop:.10g}" in ds.attrs["status"]
    assert ds.attrs["fault_value"] >= 1.0
    assert ds.time.values[-1] == pytest.approx(t_stop)
    assert np.all(np.isfinite(ds.eta.values))
    lg = ds.loop_gain.values
    assert lg[-1] < 1.0 and lg[-1] > 0.5  # the last kept sample was still valid, and close


def test_a_finished_run_keeps_its_horizon_sample(plant, reference, controller):
    # 1.005 s is no multiple of 10 steps: the horizon's sample is kept after the regular ones,
    # the same as in a run that records every step, in one run and in a batch alike.
    from eltrack.sim.batch import simulate_batch

    every = simulate(plant, reference, controller, dt=1e-3, horizon=1.005, record_every=1)
    tenth = simulate(plant, reference, controller, dt=1e-3, horizon=1.005, record_every=10)
    assert tenth.time.values[-2] == pytest.approx(1.0) and tenth.time.values[-1] == 1005 * 1e-3
    kept = every.isel(time=[*range(0, 1001, 10), 1005])
    for name in ("eta", "nu", "tau", "C2_hat", "W_hat"):
        np.testing.assert_array_equal(tenth[name].values, kept[name].values)
    (run,), _ = simulate_batch([(plant, reference, controller)], 1e-3, 1.005, 10, 20.0, 1)
    layout = build_closed_loop(plant, reference, controller).layout
    batched = make_dataset(run.raw(), plant, reference, controller, layout)
    for name in ("time", "eta", "nu", "tau", "C2_hat", "W_hat"):
        assert_close(batched[name].values, tenth[name].values, err_msg=name)


def test_divergence_stops_with_a_reason(plant, reference, controller):
    ds = simulate(plant, reference, controller, dt=0.25, horizon=50.0, record_every=1)
    assert ds.attrs["status_code"] != OK
    assert ds.attrs["stop_time"] < 50.0
    assert ds.attrs["status"].startswith("stopped at t = ")
    assert np.all(np.isfinite(ds.eta.values))
    # Where: in the step after the last valid sample, which the run keeps.
    stop = ds.attrs["stop_time"]
    assert ds.time.values[-1] == stop
    assert ds.attrs["status"].endswith(f"(to t = {stop + 0.25:.10g} s); the initial state passes")


def test_a_stop_in_the_first_step_says_the_initial_state_passes():
    # dt = 0.1 s: the law passes at the initial state, but not at the first step's stages.
    sc = load_scenario("paper_usv", {"simulation.dt": 0.1, "simulation.horizon": 1.0})
    ds = simulate(*sc.build(), dt=0.1, horizon=1.0)
    assert ds.attrs["stop_time"] == 0.0 and ds.sizes["time"] == 1
    assert ds.attrs["status"].endswith(
        "in the first RK4 step (to t = 0.1 s); the initial state passes"
    )
    assert simulate(*sc.build(), dt=0.05, horizon=1.0).attrs["status"] == "ok"


def test_a_control_that_is_not_finite_is_reported_with_its_value():
    # K2 = 1e308: the law's first force overflows at t = 0.
    sc = load_scenario("paper_usv", {"controller.K2": 1e308, "simulation.horizon": 0.1})
    ds = simulate(*sc.build(), dt=1e-3, horizon=0.1)
    assert ds.attrs["status_code"] == NONFINITE_CONTROL
    assert ds.attrs["stop_time"] == 0.0
    assert not np.isfinite(ds.attrs["fault_value"])
    # At t = 0 itself: nothing was kept, and the status says so.
    assert ds.sizes["time"] == 0
    assert ds.attrs["status"].endswith(f"(value {ds.attrs['fault_value']}) at the initial state")
    # No sample, no metric: not forces and norms of 0 (the accumulators' start).
    from eltrack import compute_metrics
    from eltrack.metrics import run_metrics
    from eltrack.sim.batch import simulate_batch

    (batch,), _ = simulate_batch([sc.build()], 1e-3, 0.1)
    for metrics in (compute_metrics(ds), run_metrics(batch)):
        assert metrics["max_abs_tau"] is None and metrics["max_z1_all"] is None
        assert metrics["C2_hat_norm_final"] is None and metrics["loop_gain_max"] is None


def test_a_force_that_is_not_finite_at_an_rk4_stage_is_named_as_such():
    # gamma_d = 1e200: the first step's rate of lambda_d overflows at its second stage, and the
    # force with it; fed on, the infinite rate of eq. (18) made the next stage's Ĉ2 look
    # singular ("C2_hat singular (value 0)").
    sc = load_scenario("paper_usv", {"controller.gamma_d": 1e200, "simulation.horizon": 0.1})
    ds = simulate(*sc.build(), dt=1e-3, horizon=0.1)
    assert ds.attrs["status_code"] == NONFINITE_CONTROL
    assert ds.attrs["stop_time"] == 0.0 and ds.sizes["time"] == 1
    assert np.isinf(ds.attrs["fault_value"])
    assert "control not finite (value -inf) in the first RK4 step" in ds.attrs["status"]


def test_monitor_layout_is_stable():
    # Results and accumulators index the monitors by position: a new one goes at the end.
    assert MONITORS[-3:] == ("loop_gain", "robust_gain", "saturated")
    assert NONFINITE_STATE != OK


def test_guarded_law_runs_where_the_faithful_law_stops(plant, reference, network):
    kwargs = dict(C2_hat_init=plant.nominal_inverse_inertia, gamma_tau=4e-3)
    faithful = simulate(
        plant,
        reference,
        ranb_controller(3, network, **kwargs),
        dt=1e-3,
        horizon=3.0,
        record_every=10,
    )
    guarded = simulate(
        plant,
        reference,
        ranb_controller(3, network, loop_guard=0.9, **kwargs),
        dt=1e-3,
        horizon=3.0,
        record_every=10,
    )
    assert faithful.attrs["status_code"] == LOOP_GAIN
    assert guarded.attrs["status"] == "ok"
    assert np.max(guarded.loop_gain.values) <= 0.9 + 1e-12


def test_the_step_count_rule_is_the_simulators_own():
    from eltrack.sim.simulate import steps_for

    assert steps_for(100.0, 1e-3) == 100_000
    with pytest.raises(ValueError, match=r"is inf steps; at most 1e\+12"):
        steps_for(1e308, 1e-3)
    with pytest.raises(ValueError, match="horizon: 1.0005 is not a positive multiple of dt"):
        steps_for(1.0005, 1e-3)


def test_the_record_size_is_what_a_run_records(monkeypatch):
    # One count of the recorded bytes (sim.record.record_bytes) for the run's own limit and
    # the scenario's precheck, which counted 6n + nu + 9 aux values a sample where the kernel
    # records 8n + nu + 9 (p and v ride along).
    from eltrack import Scenario, ScenarioError
    from eltrack.sim import simulate as simulate_module
    from eltrack.sim.record import AuxLayout, record_bytes
    from eltrack.sim.simulate import run

    sc = load_scenario("paper_usv", {"simulation.horizon": 0.5, "simulation.record_every": 7})
    plant, reference, controller = sc.build()
    n, nu = plant.n, plant.actuator_size
    assert AuxLayout(n, nu).size == 8 * n + nu + len(MONITORS) + 1
    needed = record_bytes(n, nu, plant.state_size, controller.state_size, 500, 7)
    raw = run(plant, reference, controller, dt=1e-3, horizon=0.5, record_every=7)
    # The arrays the driver allocated (what the records are views of).
    assert raw.y.base is not None and raw.aux.base is not None
    assert raw.y.base.nbytes + raw.aux.base.nbytes == needed
    # Both checks refuse one byte over their limit and accept it exactly.
    monkeypatch.setitem(Scenario.build.__globals__, "MAX_RECORD_BYTES", needed - 1)
    with pytest.raises(ScenarioError, match="simulation.record_every: the recorded series"):
        sc.build()
    monkeypatch.setitem(Scenario.build.__globals__, "MAX_RECORD_BYTES", needed)
    sc.build()
    monkeypatch.setattr(simulate_module, "MAX_RECORD_BYTES", needed - 1)
    with pytest.raises(ValueError, match="simulation.record_every: the recorded series"):
        run(plant, reference, controller, dt=1e-3, horizon=0.5, record_every=7)

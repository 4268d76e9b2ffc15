"""Euler-Lagrange plants: the built-in two-link arm, user plants (numpy and compiled), the
sinusoid reference, scenario kinds ``arm2`` and ``python``, and their errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from free_motion import free_motion
from numba import njit
from rounding import assert_close
from typer.testing import CliRunner

from eltrack import (
    ScenarioError,
    el_plant,
    load_scenario,
    pid_controller,
    run_scenario,
    sinusoid_reference,
)
from eltrack.cli import app
from eltrack.controllers.gain_rules import input_scale
from eltrack.plants.arm2 import arm2_plant, load_arm_parameters
from eltrack.plants.user import load_user_module

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "user_plant.py"


# --- an independent model of the arm: centre-of-mass Jacobians ---------------------------


def _com_jacobians(arm, q):
    """Linear (2x2) and angular (1x2) Jacobians of both centres of mass, x right, y up."""
    q1, q2 = q
    a2 = q1 + q2 - arm.delta  # the load's centre of mass sits at -delta from link 2
    J1 = np.array([[-arm.lc1 * math.sin(q1), 0.0], [arm.lc1 * math.cos(q1), 0.0]])
    J2 = np.array(
        [
            [-arm.l1 * math.sin(q1) - arm.lce * math.sin(a2), -arm.lce * math.sin(a2)],
            [arm.l1 * math.cos(q1) + arm.lce * math.cos(a2), arm.lce * math.cos(a2)],
        ]
    )
    return J1, J2, np.array([[1.0, 0.0]]), np.array([[1.0, 1.0]])


def _physics(arm, q, f1=1.0, f2=1.0):
    """``D`` and ``G`` from the Jacobians, masses and inertias scaled per link."""
    J1, J2, W1, W2 = _com_jacobians(arm, q)
    m1, I1, me, Ie = arm.m1 * f1, arm.I1 * f1, arm.me * f2, arm.Ie * f2
    D = m1 * J1.T @ J1 + I1 * W1.T @ W1 + me * J2.T @ J2 + Ie * W2.T @ W2
    G = arm.g * (m1 * J1[1] + me * J2[1])
    return D, G


def _potential(arm, q, f1=1.0, f2=1.0):
    q1, q2 = q
    y1 = arm.lc1 * math.sin(q1)
    y2 = arm.l1 * math.sin(q1) + arm.lce * math.sin(q1 + q2 - arm.delta)
    return arm.g * (arm.m1 * f1 * y1 + arm.me * f2 * y2)


def _christoffel(inertia, p, v, h=1e-6):
    """``V_kj = sum_i c_ijk v_i`` from central differences of D (Spong et al., Ch. 7)."""
    n = p.shape[0]
    dD = np.empty((n, n, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        dD[i] = (inertia(p + e) - inertia(p - e)) / (2 * h)
    V = np.zeros((n, n))
    for k in range(n):
        for j in range(n):
            V[k, j] = sum(0.5 * (dD[i, k, j] + dD[j, k, i] - dD[k, i, j]) * v[i] for i in range(n))
    return V


def test_arm_data_are_the_cited_book_values():
    arm = load_arm_parameters("arm2")
    # Slotine and Li (1991), Sec. 9.2: m1 = 1, l1 = 1, me = 2, delta_e = 30 deg, I1 = 0.12,
    # lc1 = 0.5, Ie = 0.25, lce = 0.6.
    assert (arm.m1, arm.l1, arm.me, arm.I1, arm.lc1, arm.Ie, arm.lce) == (
        1.0,
        1.0,
        2.0,
        0.12,
        0.5,
        0.25,
        0.6,
    )
    assert arm.delta == pytest.approx(math.pi / 6, abs=1e-15)


@pytest.mark.parametrize("factors", [(1.0, 1.0), (1.2, 0.8)])
def test_arm_matches_an_independent_derivation(factors, rng):
    arm = load_arm_parameters()
    plant = arm2_plant(link_mass_factors=factors)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 2)
        v = rng.normal(size=2)
        D, V, G = plant.el_matrices(q, v)
        D_ref, G_ref = _physics(arm, q, *factors)
        np.testing.assert_allclose(D, D_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(G, G_ref, rtol=0, atol=1e-12)
        V_ref = _christoffel(lambda p: _physics(arm, p, *factors)[0], q, v)
        np.testing.assert_allclose(V, V_ref, rtol=0, atol=1e-8)


def test_arm_rhs_is_equation_1(rng):
    plant = arm2_plant(
        link_mass_factors=(1.1, 0.9),
        viscous_friction=(0.3, 0.2),
        disturbance_offset=(0.2, -0.1),
        disturbance_sin=(0.5, 0.0),
        disturbance_cos=(0.0, 0.3),
        disturbance_frequency=(2.0, 1.5),
    )
    for _ in range(20):
        x = rng.normal(size=4)
        tau = rng.normal(scale=10, size=2)
        t = rng.uniform(0, 20)
        D, V, G = plant.el_matrices(x[:2], x[2:])
        d = np.array([0.2 + 0.5 * math.sin(2 * t), -0.1 + 0.3 * math.cos(1.5 * t)])
        # Eq. (1): D q'' + V v + G + d = tau; V carries the friction on its diagonal.
        accel = np.linalg.solve(D, tau - V @ x[2:] - G - d)
        np.testing.assert_allclose(plant.derivative(t, x, tau), np.r_[x[2:], accel], atol=1e-12)
        # The nominal model is the book's arm: no factors, no friction, no disturbance.
        np.testing.assert_allclose(
            plant.nominal.derivative(t, x, tau), arm2_plant().derivative(0.0, x, tau), atol=0
        )


# --- properties every EL plant must have --------------------------------------------------


def _example_plants():
    module = load_user_module(str(EXAMPLE))
    return {
        "arm2": arm2_plant(link_mass_factors=(1.2, 0.8)),
        "example_compiled": module.make_plant(compiled=True),
        "example_numpy": module.make_plant(compiled=False),
    }


@pytest.fixture(scope="module")
def plants():
    return _example_plants()


@pytest.mark.parametrize("name", ["arm2", "example_compiled", "example_numpy"])
def test_inertia_spd_and_passivity(plants, name, rng):
    plant = plants[name]
    n = plant.n
    for _ in range(20):
        p = rng.uniform(-1.5, 1.5, n)
        v = rng.normal(size=n)
        D, V, _ = plant.el_matrices(p, v)
        np.testing.assert_allclose(D, D.T, rtol=0, atol=1e-14)
        assert np.linalg.eigvalsh(D)[0] > 0.0
        # D' = dD/dp . v by a central difference along v; N = D' - 2V must be skew.
        h = 1e-6
        D_dot = (plant.el_matrices(p + h * v, v)[0] - plant.el_matrices(p - h * v, v)[0]) / (2 * h)
        N = D_dot - 2.0 * V
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-7 * max(1.0, np.abs(D).max()))


def test_friction_is_the_symmetric_part_of_passivity(rng):
    # With viscous friction B in V, (D' - 2V) + (D' - 2V)^T = -4B exactly.
    B = np.diag([0.3, 0.2])
    plant = arm2_plant(viscous_friction=tuple(np.diag(B)))
    p = rng.normal(size=2)
    v = rng.normal(size=2)
    h = 1e-6
    D, V, _ = plant.el_matrices(p, v)
    D_dot = (plant.el_matrices(p + h * v, v)[0] - plant.el_matrices(p - h * v, v)[0]) / (2 * h)
    N = D_dot - 2.0 * V
    np.testing.assert_allclose(N + N.T, -4.0 * B, atol=1e-7)


def test_arm_conserves_energy_with_fourth_order_error():
    arm = load_arm_parameters()
    plant = arm2_plant(link_mass_factors=(1.2, 0.8))
    n = plant.n

    def energy(x):
        D = plant.el_matrices(x[:n], x[n:])[0]
        return 0.5 * x[n:] @ D @ x[n:] + _potential(arm, x[:n], 1.2, 0.8)

    # Released at rest from the horizontal: the arm falls and swings through about 2 m/s.
    x0 = [0.0, 0.0, 0.0, 0.0]
    horizon = 2.0
    drift = []
    for dt in (0.01, 0.005):
        states = free_motion(plant, x0, dt, round(horizon / dt))
        e = np.array([energy(x) for x in states])
        assert np.ptp(states[:, 0]) > 1.0  # it moved
        drift.append(np.max(np.abs(e - e[0])))
    # RK4: the error falls as dt^4, so halving dt divides the drift by about 16.
    order = math.log2(drift[0] / drift[1])
    assert 3.5 < order < 4.5, (drift, order)
    # And it is small against the arm's energy scale m g l (about 29 J).
    assert drift[1] < 1e-6 * arm.g * (arm.m1 + arm.me) * arm.l1


# --- user plants: the generic EL plant in both forms ------------------------------------


def test_generic_plant_solves_equation_1_like_the_closed_form_arm(rng):
    arm = load_arm_parameters()
    builtin = arm2_plant()

    def inertia(p):
        return _physics(arm, p)[0]

    def gravity(p):
        return _physics(arm, p)[1]

    def coriolis(p, v):
        D, V, G = builtin.el_matrices(p, v)
        return V

    user = el_plant(
        inertia,
        coriolis,
        gravity,
        [0.3, -0.2],
        disturbance_sin=[0.4, 0.1],
        disturbance_frequency=[2.0, 3.0],
    )
    assert user.metadata["compiled"] is False
    for _ in range(10):
        x = rng.normal(size=4)
        tau = rng.normal(scale=10, size=2)
        t = rng.uniform(0, 10)
        d = np.array([0.4 * math.sin(2 * t), 0.1 * math.sin(3 * t)])
        expected = builtin.derivative(t, x, tau + (-d))  # d enters as -d (eq. 1)
        np.testing.assert_allclose(user.derivative(t, x, tau), expected, rtol=1e-12, atol=1e-12)
        nominal = user.nominal.derivative(t, x, tau)
        np.testing.assert_allclose(nominal, builtin.derivative(t, x, tau), atol=1e-12)


def test_example_runs_compiled_and_numpy_with_the_same_result():
    module = load_user_module(str(EXAMPLE))
    compiled = module.run(compiled=True, horizon=3.0)
    interpreted = module.run(compiled=False, horizon=3.0)
    assert compiled.attrs["status"] == interpreted.attrs["status"] == "ok"
    scale = float(np.abs(compiled.tau).max())
    np.testing.assert_allclose(interpreted.p, compiled.p, rtol=0, atol=1e-10)
    np.testing.assert_allclose(interpreted.tau, compiled.tau, rtol=0, atol=1e-10 * scale)
    # The law tracks: after the transient |z1| stays within 2 sigma / k1 (see arm2 below).
    z1 = np.linalg.norm(compiled.z1.values, axis=1)
    assert z1[compiled.time.values >= 2.0].max() < 2 * 0.05 / 10.0


def test_a_model_that_raises_keeps_the_run_before_it(arm_network):
    # A user's numpy gravity model fails part-way (an interpolation table left behind, say):
    # the run stops with the exception in its status and keeps what came before, exactly as
    # the same run without the failure had it.
    from eltrack import compute_metrics, ranb_controller, simulate
    from eltrack.status import MODEL_RAISED

    module = load_user_module(str(EXAMPLE))
    calls = {"n": 0, "limit": None}

    def gravity(p):
        calls["n"] += 1
        if calls["limit"] is not None and calls["n"] > calls["limit"]:
            raise RuntimeError("gravity table ends at r = 0.9 m")
        return module.gravity(p)

    plant = el_plant(module.inertia, module.coriolis, gravity, initial_position=[0.3, 0.8])
    reference = sinusoid_reference(**module.REFERENCE)
    # The example's law and network: the compiled loop of the example's numpy form.
    controller = ranb_controller(2, arm_network, K1=10.0, K2=40.0, sigma=0.05, Gamma_W=10.0,
                                 C2_hat_init=plant.nominal_inverse_inertia)  # fmt: skip
    every = simulate(plant, reference, controller, dt=1e-3, horizon=2.0, record_every=1)
    calls.update(n=0)
    whole = simulate(plant, reference, controller, dt=1e-3, horizon=2.0, record_every=10)
    assert whole.attrs["status"] == "ok"
    # Four calls of the model per RK4 step (one per stage), and one per stretch of steps.
    assert calls["n"] == 4 * 2000 + 51
    calls.update(n=0, limit=int(0.6 * calls["n"]))
    cut = simulate(plant, reference, controller, dt=1e-3, horizon=2.0, record_every=10)
    assert cut.attrs["status_code"] == MODEL_RAISED
    # It stops in the step in which the model raised, 60 % of the way.
    stop = cut.attrs["stop_time"]
    assert 1.15 < stop < 1.25 and stop == cut.time.values[-1]
    assert cut.attrs["status"] == (
        f"stopped at t = {stop:.10g} s: a model raised in the RK4 step to t = "
        f"{stop + 1e-3:.10g} s: RuntimeError: gravity table ends at r = 0.9 m"
    )
    # Kept: every sample before the step in which it raised, the last step before it
    # included (a stop keeps its last moment), bit for bit.
    kept = whole.sel(time=cut.time[:-1])
    last = every.isel(time=round(stop / 1e-3))
    for name in ("p", "v", "tau", "C2_hat", "W_hat"):
        np.testing.assert_array_equal(cut[name].values[:-1], kept[name].values)
        np.testing.assert_array_equal(cut[name].values[-1], last[name].values)
    assert compute_metrics(cut)["rms_z1"] is not None


def test_compiled_plant_needs_jitted_functions():
    def D(p):
        return np.eye(1)

    def V(p, v):
        return np.zeros((1, 1))

    def G(p):
        return np.zeros(1)

    with pytest.raises(ValueError, match="not compiled: inertia, coriolis, gravity"):
        el_plant(D, V, G, [0.0], compiled=True)
    jitted = el_plant(njit(D), njit(V), njit(G), [0.0])
    assert jitted.metadata["compiled"] is True
    # A free unit mass: p'' = tau.
    np.testing.assert_allclose(jitted.derivative(0.0, [0.0, 2.0], [3.0]), [2.0, 3.0])


def _unit(p):
    return np.eye(2)


def _zero_v(p, v):
    return np.zeros((2, 2))


def _zero_g(p):
    return np.zeros(2)


@pytest.mark.parametrize(
    ("inertia", "coriolis", "gravity", "message"),
    [
        (
            lambda p: np.array([[1.0, 2.0], [2.0, 1.0]]),
            _zero_v,
            _zero_g,
            "inertia D\\(p\\) at the initial state is not positive definite",
        ),
        (
            lambda p: np.array([[1.0, 0.5], [0.0, 1.0]]),
            _zero_v,
            _zero_g,
            "inertia D\\(p\\) at the initial state is not symmetric",
        ),
        (lambda p: np.eye(3), _zero_v, _zero_g, "inertia D\\(p\\) .* has shape \\(3, 3\\)"),
        (_unit, lambda p, v: np.zeros(2), _zero_g, "coriolis V\\(p, v\\) .* shape \\(2,\\)"),
        (_unit, _zero_v, lambda p: np.array([np.nan, 0.0]), "gravity G\\(p\\) .* not finite"),
        (_unit, _zero_v, lambda p: "up", "gravity G\\(p\\) .* not an array of real numbers"),
        (
            lambda p: np.array([[1 + 1j, 0], [0, 1]]),
            _zero_v,
            _zero_g,
            "inertia D\\(p\\) .* not an array of real numbers",
        ),
        (_unit, _zero_v, lambda p: 1 / 0, "gravity: calling it .* failed: division by zero"),
        # A forgotten return: named, not taken for the next term (V = I is positive definite).
        (lambda p: None, lambda p, v: np.eye(2), _zero_g, "inertia D\\(p\\) .* returned None"),
        (_unit, _zero_v, lambda p: None, "gravity G\\(p\\) .* returned None"),
    ],
)
def test_bad_user_models_are_named(inertia, coriolis, gravity, message):
    with pytest.raises(ValueError, match=message):
        el_plant(inertia, coriolis, gravity, [0.1, 0.2])


def test_a_disturbance_that_returns_nothing_is_named():
    with pytest.raises(ValueError, match="disturbance d\\(t\\) .* returned None"):
        el_plant(_unit, _zero_v, _zero_g, [0.1, 0.2], disturbance=lambda t: None)


def test_bad_plant_settings_are_named():
    with pytest.raises(ValueError, match="mass_factor must be positive"):
        el_plant(_unit, _zero_v, _zero_g, [0.0, 0.0], mass_factor=0.0)
    with pytest.raises(ValueError, match="gravity_factor must be non-negative"):
        el_plant(_unit, _zero_v, _zero_g, [0.0, 0.0], gravity_factor=-1.0)
    with pytest.raises(ValueError, match="initial_velocity: has 3 entries"):
        el_plant(_unit, _zero_v, _zero_g, [0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="disturbance.sin_amplitude: has 1 entries"):
        el_plant(_unit, _zero_v, _zero_g, [0.0, 0.0], disturbance_sin=[1.0])
    with pytest.raises(ValueError, match="coordinates: has 1 entries"):
        el_plant(_unit, _zero_v, _zero_g, [0.0, 0.0], coordinates=["a"])
    with pytest.raises(ValueError, match=r"initial_position: must be a vector, .* shape \(1, 2\)"):
        el_plant(_unit, _zero_v, _zero_g, [[0.3, 0.8]])


def test_inertia_that_loses_definiteness_stops_the_state():
    # D(p) = diag(1 - p1, 1) is positive definite only for p1 < 1: past it there is no
    # acceleration, and the plant says so with NaN (the simulator stops on it).
    plant = el_plant(lambda p: np.diag([1.0 - p[0], 1.0]), _zero_v, _zero_g, [0.0, 0.0])
    assert np.all(np.isfinite(plant.derivative(0.0, [0.5, 0.0, 0.0, 0.0], [1.0, 1.0])))
    assert np.all(np.isnan(plant.derivative(0.0, [1.5, 0.0, 0.0, 0.0], [1.0, 1.0])[2:]))
    # A run stopped there (NONFINITE_PLANT) is told why: D(1.5) = diag(-0.5, 1).
    assert plant.explain_nonfinite(0.25, [1.5, 0.0, 0.0, 0.0]) == (
        "inertia D(p) is not positive definite at t = 0.25 s (p = [1.5, 0.0], v = [0.0, 0.0]) "
        "(smallest eigenvalue -0.5): no acceleration solves eq. (1)"
    )


# --- the sinusoid reference -----------------------------------------------------------------


def test_sinusoid_reference_derivatives(rng):
    ref = sinusoid_reference([0.1, -0.2, 0.0], [0.5, 0.3, 1.0], [0.8, 1.3, 2.0], [0.0, 0.5, 1.0])
    h = 1e-5
    for t in rng.uniform(0, 20, 10):
        p, dp, ddp = ref(t)
        np.testing.assert_allclose(
            p,
            [
                0.1 + 0.5 * math.sin(0.8 * t),
                -0.2 + 0.3 * math.sin(1.3 * t + 0.5),
                math.sin(2 * t + 1),
            ],
            atol=1e-15,
        )
        np.testing.assert_allclose(dp, (ref(t + h)[0] - ref(t - h)[0]) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(ddp, (ref(t + h)[1] - ref(t - h)[1]) / (2 * h), atol=1e-9)
    with pytest.raises(ValueError, match="amplitude: has 2 entries, offset has 3"):
        sinusoid_reference([0.0, 0.0, 0.0], [1.0, 1.0], [1.0, 1.0, 1.0])


# --- scenarios -------------------------------------------------------------------------------


def test_arm2_scenario_tracks_within_the_stated_bound():
    scenario = load_scenario("arm2")
    ds = run_scenario(scenario)
    assert ds.attrs["status"] == "ok"
    ctrl = scenario.controller
    late = ds.time.values >= scenario.simulation.late_start
    z1 = np.linalg.norm(ds.z1.values, axis=1)
    z2 = np.linalg.norm(ds.z2.values, axis=1)
    # Stated bound: once adapted, the dead zone keeps |z2| within 2 sigma, and z1' = -K1 z1 + z2
    # (eqs. 11-14) makes |z1| at most sup|z2| / k1: so |z1| <= 2 sigma / k1 = 10 mrad.
    bound = 2.0 * ctrl.sigma / ctrl.K1
    assert z1[late].max() <= bound
    assert z2[late].max() <= 2.0 * ctrl.sigma
    # The start is a real transient (v(0) = 0 against the reference's rate), not a free ride.
    assert z1.max() > 2 * bound
    # The true arm differs from the model: the first link heavier, the load lighter.
    plant, _, _ = scenario.build()
    assert plant.metadata["link_mass_factors"] == [1.2, 0.8]


def test_arm2_scenario_starts_on_the_reference():
    plant, reference, _ = load_scenario("arm2").build()
    np.testing.assert_allclose(plant.initial_state[:2], reference(0.0)[0], atol=1e-15)


def test_python_kind_builds_the_example(monkeypatch):
    monkeypatch.chdir(EXAMPLE.parents[1])
    scenario = load_scenario(EXAMPLE.with_suffix(".toml"))
    plant, reference, controller = scenario.build()
    assert (plant.n, reference.n, controller.n) == (2, 2, 2)
    assert plant.coordinates == ("theta", "r") and plant.metadata["compiled"] is False
    jitted = scenario.with_overrides(
        {
            "plant.inertia": "inertia_jit",
            "plant.coriolis": "coriolis_jit",
            "plant.gravity": "gravity_jit",
            "plant.disturbance_function": "disturbance_jit",
        }
    ).build()[0]
    assert jitted.metadata["compiled"] is True
    x = np.array([0.4, 0.9, 0.1, -0.2])
    np.testing.assert_allclose(
        jitted.derivative(1.0, x, [1.0, 2.0]), plant.derivative(1.0, x, [1.0, 2.0]), rtol=1e-13
    )


def test_python_kind_factory(tmp_path, monkeypatch):
    module = tmp_path / "my_arm.py"
    module.write_text(
        "from eltrack import arm2_plant\n\n"
        "def make(friction=0.0):\n"
        "    return arm2_plant(viscous_friction=(friction, friction))\n"
    )
    monkeypatch.chdir(tmp_path)
    base = load_scenario("arm2")
    scenario = base.with_overrides(
        {
            "plant": {
                "kind": "python",
                "module": "my_arm.py",
                "factory": "make",
                "options": {"friction": 0.5},
            }
        }
    )
    plant, _, _ = scenario.build()
    assert plant.name == "arm2" and plant.metadata["viscous_friction"] == [0.5, 0.5]
    with pytest.raises(ScenarioError, match="plant.initial_position: not used with plant.factory"):
        base.with_overrides(
            {
                "plant": {
                    "kind": "python",
                    "module": "my_arm.py",
                    "factory": "make",
                    "initial_position": [0.0, 0.0],
                }
            }
        ).build()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            {"reference.offset": [0.0, 0.0, 0.0]},
            "reference.offset: has 3 entries, the plant has 2 coordinates",
        ),
        ({"controller.K1": [1.0, 2.0, 3.0]}, "controller.K1: expected 2 diagonal entries"),
        (
            {"plant.disturbance.offset": [1.0]},
            "plant.disturbance.offset: has 1 entries, the plant has 2 coordinates",
        ),
        ({"plant.initial_position": [0.0]}, "plant.initial_position: .*needs 2 entries"),
        ({"plant.link_mass_factors": [1.0, -1.0]}, "plant.link_mass_factors: must be positive"),
        (
            {"plant": {"kind": "python", "module": "no_such_file.py"}},
            r"plant.module: file not found: no_such_file.py \(a relative path is read from the "
            r"working directory, /",
        ),
        (
            {"plant": {"kind": "python", "module": "no_such_module_anywhere"}},
            "plant.module: cannot import 'no_such_module_anywhere'",
        ),
        (
            {
                "plant": {
                    "kind": "python",
                    "module": str(EXAMPLE),
                    "inertia": "nope",
                    "initial_position": [0.0, 0.5],
                }
            },
            "plant.inertia: .*user_plant.py has no function 'nope'",
        ),
        ({"plant": {"kind": "python", "module": str(EXAMPLE)}}, "plant.initial_position: needed"),
    ],
)
def test_scenario_errors_name_the_key(overrides, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario("arm2").with_overrides(overrides).build()


def test_cli_reports_a_bad_plant_in_one_line(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "import numpy as np\n"
        "def inertia(p):\n    return np.array([[1.0, 2.0], [2.0, 1.0]])\n"
        "def coriolis(p, v):\n    return np.zeros((2, 2))\n"
        "def gravity(p):\n    return np.zeros(2)\n"
    )
    result = CliRunner().invoke(
        app,
        [
            "run",
            "arm2",
            "--out",
            str(tmp_path / "out"),
            "--set",
            "plant.kind=python",
            "--set",
            f"plant.module={bad}",
            "--set",
            "plant.initial_position=[0.0, 0.0]",
        ],
    )
    # (Switching plant.kind resets the plant table, so the arm's keys do not carry over.)
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1
    assert "plant: inertia D(p) at the initial state is not positive definite" in lines[0]
    assert not (tmp_path / "out").exists()


# The two forms of the same arm, compiled (module level, so that numba caches what they
# compile into).
@njit
def _returned_inertia(p):
    return np.array([[2.0 + math.cos(p[1]), 0.5], [0.5, 1.0]])


@njit
def _written_inertia(p, D):
    D[0, 0] = 2.0 + math.cos(p[1])
    D[0, 1] = 0.5
    D[1, 0] = 0.5
    D[1, 1] = 1.0


@njit
def _returned_coriolis(p, v):
    return np.array([[0.0, -0.5 * math.sin(p[1]) * v[1]], [0.0, 0.0]])


@njit
def _written_coriolis(p, v, V):
    V[:] = 0.0
    V[0, 1] = -0.5 * math.sin(p[1]) * v[1]


@njit
def _returned_gravity(p):
    return np.array([3.0 * math.cos(p[0]), 0.0])


@njit
def _written_gravity(p, G):
    G[0] = 3.0 * math.cos(p[0])
    G[1] = 0.0


def test_inplace_form_is_the_same_plant(rng):
    inertia, coriolis, gravity = _returned_inertia, _returned_coriolis, _returned_gravity
    inertia_into, coriolis_into = _written_inertia, _written_coriolis
    gravity_into = _written_gravity
    returned = el_plant(inertia, coriolis, gravity, [0.1, 0.2], mass_factor=1.1)
    written = el_plant(inertia_into, coriolis_into, gravity_into, [0.1, 0.2], mass_factor=1.1)
    assert (returned.metadata["form"], written.metadata["form"]) == ("return", "inplace")
    for _ in range(10):
        x = rng.normal(size=4)
        tau = rng.normal(size=2)
        # Two forms, two compilations of the same arithmetic (tests/rounding.py).
        assert_close(written.derivative(0.0, x, tau), returned.derivative(0.0, x, tau))
        for a, b in zip(
            written.el_matrices(x[:2], x[2:]), returned.el_matrices(x[:2], x[2:]), strict=True
        ):
            assert_close(a, b)
    with pytest.raises(
        ValueError,
        match=r"gravity takes one argument more than inertia and coriolis: .* gravity\(p, out\)\)",
    ):
        el_plant(inertia, coriolis, gravity_into, [0.1, 0.2])

    def half_written(p, D):
        D[0, 0] = 1.0  # the other entries stay unwritten

    with pytest.raises(ValueError, match="inertia D\\(p\\) at the initial state is not finite"):
        el_plant(half_written, lambda p, v, V: V.fill(0.0), lambda p, G: G.fill(0.0), [0.0, 0.0])


def test_urdf_kind_without_pinocchio_says_how_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pinocchio", None)  # makes ``import pinocchio`` fail
    with pytest.raises(ScenarioError, match=r"needs Pinocchio .* pip install 'eltrack\[urdf\]'"):
        load_scenario("urdf_panda").build()


def _dense_inertia(p):
    # Full (non-diagonal) D: the uncertainty factor must scale the solve, not its rows.
    return np.array(
        [
            [3.0 + math.cos(p[1]), 1.0 + 0.2 * math.sin(p[0]), 0.3],
            [1.0 + 0.2 * math.sin(p[0]), 2.0, 0.4 * math.cos(p[2])],
            [0.3, 0.4 * math.cos(p[2]), 1.5],
        ]
    )


def _dense_coriolis(p, v):
    return np.array(
        [[0.1 * v[1], -0.2 * v[0], 0.0], [0.2 * v[0], 0.0, 0.3 * v[2]], [0.0, -0.3 * v[2], 0.05]]
    )


def _dense_gravity(p):
    return np.array([9.81 * math.cos(p[0]), 2.0 * math.sin(p[1]), 0.5])


@pytest.mark.parametrize("compiled", [False, True])
def test_uncertainty_factors_scale_equation_1_exactly(rng, compiled):
    fns = (_dense_inertia, _dense_coriolis, _dense_gravity)
    if compiled:
        fns = tuple(njit(f) for f in fns)
    f_d, f_v, f_g = 1.2, 0.7, 1.3
    plant = el_plant(
        *fns, [0.1, 0.2, 0.3], mass_factor=f_d, coriolis_factor=f_v, gravity_factor=f_g
    )
    for _ in range(10):
        x = rng.normal(size=6)
        tau = rng.normal(scale=5.0, size=3)
        p, v = x[:3], x[3:]
        force = tau - f_v * _dense_coriolis(p, v) @ v - f_g * _dense_gravity(p)
        expected = np.linalg.solve(f_d * _dense_inertia(p), force)
        np.testing.assert_allclose(plant.derivative(0.0, x, tau)[3:], expected, rtol=1e-12)


def _arm_pid(plant):
    """The arm2 scenario's PID baseline (its [baselines.pid] gains, B = D(p(0)) of the model).

    For tests whose subject is the plant or the driver: what they prove holds under any law,
    and this one's compiled loop costs a fraction of the paper's law's.
    """
    B = input_scale("nominal", plant.nominal_inverse_inertia, 2)
    return pid_controller(2, Kp=901.0, Ki=4010.0, Kd=60.0, B=B)


# Functions that go wrong once the arm passes 0.55 rad (module level: numba caches their runs).
@njit
def _inertia_3x3_later(p):
    if p[0] > 0.55:
        return 7.0 * np.eye(3)
    return np.array([[0.5 + 2.0 * p[1] * p[1], 0.0], [0.0, 2.0]])


@njit
def _gravity_short_later(p):
    if p[0] > 0.55:
        return np.zeros(1)
    return np.array([19.62 * p[1] * np.cos(p[0]), 19.62 * np.sin(p[0])])


def test_a_compiled_model_that_goes_wrong_mid_run_stops_the_run():
    # The initial check cannot see what a compiled function returns later: an array of
    # another shape must stop the run, not be read out of bounds.
    from eltrack import compute_metrics, simulate, simulate_batch
    from eltrack.metrics import run_metrics
    from eltrack.status import MODEL_RAISED, OK

    module = load_user_module(str(EXAMPLE))
    inertia_3x3_later, gravity_short_later = _inertia_3x3_later, _gravity_short_later
    D, V, G = module.inertia_jit, module.coriolis_jit, module.gravity_jit
    cases = [
        ((inertia_3x3_later, V, G), MODEL_RAISED, "inertia returned an array of the wrong shape"),
        ((D, V, gravity_short_later), MODEL_RAISED, "gravity returned an array of the wrong shape"),
    ]
    reference = sinusoid_reference(**module.REFERENCE)
    for terms, code, message in cases:
        plant = el_plant(*terms, initial_position=[0.3, 0.8])
        controller = _arm_pid(plant)
        ds = simulate(plant, reference, controller, dt=1e-3, horizon=2.0, record_every=10)
        assert ds.attrs["status_code"] == code and message in ds.attrs["status"], terms
        assert "between t = " in ds.attrs["status"]  # the stretch of steps it unwound
        # theta passes 0.55 rad about 0.76 s in (0.3 + 0.5 sin 0.7 t).
        assert 0.6 < ds.attrs["stop_time"] < 0.9
    # In a threaded batch the raise ends the slice of runs it came in; the group then runs
    # one at a time: the raising run is the single run's, and a run that stays below
    # 0.55 rad is not lost.
    calm = sinusoid_reference([0.3, 0.8], [0.1, 0.2], [0.7, 1.1])
    runs = [(plant, calm, controller), (plant, reference, controller)]
    out, _ = simulate_batch(runs, 1e-3, 2.0, record_every=10, threads=2)
    assert [r.status for r in out] == [OK, code]
    assert out[1].stop_time == ds.attrs["stop_time"] and message in out[1].error
    alone = simulate(plant, calm, controller, dt=1e-3, horizon=2.0, record_every=10)
    # The batch kernel and the single-run driver: two compilations (tests/rounding.py).
    assert_close(run_metrics(out[0])["rms_z1"], compute_metrics(alone)["rms_z1"])


@njit
def _gravity_nan_past_055(p):
    # The example's gravity (examples/user_plant.py), NaN once theta passes 0.55 rad.
    if p[0] > 0.55:
        return np.array([np.nan, 0.0])
    return np.array([19.62 * p[1] * np.cos(p[0]), 19.62 * np.sin(p[0])])


@pytest.mark.parametrize("compiled", [False, True])
def test_a_plant_function_that_returns_nan_mid_run_is_named(compiled, arm_network):
    # Fed on through the rate, the NaN would reach the law at the next RK4 stage and read as
    # "control not finite": the run stops at the stage that called the function, naming it,
    # that stage's time and state, and what it returned.
    import re

    from eltrack import ranb_controller, simulate, simulate_batch
    from eltrack.status import NONFINITE_PLANT

    module = load_user_module(str(EXAMPLE))
    gravity = _gravity_nan_past_055 if compiled else _gravity_nan_past_055.py_func
    D, V = (module.inertia_jit, module.coriolis_jit) if compiled else (module.inertia,
                                                                      module.coriolis)  # fmt: skip
    plant = el_plant(D, V, gravity, initial_position=[0.3, 0.8])
    assert plant.metadata["compiled"] is compiled
    # The numpy form under the example's law and network (its compiled loop); the compiled
    # form under PID, whose control of a NaN state is as NaN as the law's: either law reads
    # the fed-on NaN as "control not finite", so the check of the plant's functions is what
    # this test sees.
    if compiled:
        controller = _arm_pid(plant)
    else:
        controller = ranb_controller(2, arm_network, K1=10.0, K2=40.0, sigma=0.05,
                                     C2_hat_init=plant.nominal_inverse_inertia)  # fmt: skip
    reference = sinusoid_reference(**module.REFERENCE)
    ds = simulate(plant, reference, controller, dt=1e-3, horizon=2.0, record_every=10)
    assert ds.attrs["status_code"] == NONFINITE_PLANT
    stop = ds.attrs["stop_time"]
    # theta passes 0.55 rad about 0.76 s in (0.3 + 0.5 sin 0.7 t).
    assert 0.6 < stop < 0.9 and ds.time.values[-1] == stop
    found = re.fullmatch(
        rf"stopped at t = {stop:.10g} s: plant not finite: gravity G\(p\) returned "
        r"\[nan, 0\.0\] at t = (\S+) s \(p = \[(\S+), \S+\], v = \[\S+, \S+\]\)",
        ds.attrs["status"],
    )
    assert found, ds.attrs["status"]
    t_stage, theta_stage = float(found[1]), float(found[2])
    # The stage lies in the RK4 step after the last valid sample, past the threshold; that
    # sample's own evaluation was still below it.
    assert stop < t_stage <= stop + 1e-3 + 1e-12
    assert theta_stage > 0.55 >= float(ds.p.values[-1, 0])
    assert np.isnan(ds.attrs["fault_value"])
    if not compiled:
        # A batch words it the same way (the same compiled driver, so the same stage).
        (run,), _ = simulate_batch([(plant, reference, controller)], 1e-3, 2.0, threads=1)
        assert run.status == NONFINITE_PLANT and run.stop_time == stop
        assert ds.attrs["status"].endswith(run.error)


def test_a_disturbance_that_returns_nan_mid_run_is_named(arm_network):
    # d(t) is no function of the state: NaN from t = 0.5 s on, where D, V and G are finite.
    from eltrack import ranb_controller, simulate
    from eltrack.status import NONFINITE_PLANT

    module = load_user_module(str(EXAMPLE))

    def disturbance(t):
        return np.array([np.nan, 0.0]) if t >= 0.5 else module.disturbance(t)

    plant = el_plant(module.inertia, module.coriolis, module.gravity, [0.3, 0.8],
                     disturbance=disturbance)  # fmt: skip
    controller = ranb_controller(2, arm_network, K1=10.0, K2=40.0, sigma=0.05,
                                 C2_hat_init=plant.nominal_inverse_inertia)  # fmt: skip
    reference = sinusoid_reference(**module.REFERENCE)
    ds = simulate(plant, reference, controller, dt=1e-3, horizon=2.0, record_every=10)
    assert ds.attrs["status_code"] == NONFINITE_PLANT
    # The first stage at t >= 0.5 s is the sample at 0.5 s itself: the run keeps 0.499 s.
    assert ds.attrs["stop_time"] == pytest.approx(0.499, abs=1e-12)
    assert ds.attrs["status"].startswith(
        "stopped at t = 0.499 s: plant not finite: disturbance d(t) returned [nan, 0.0] at "
        "t = 0.5 s (p = ["
    )


def test_an_evaluate_that_skips_a_term_later_stops_the_run(arm_network):
    # A PythonModel of the user's own whose evaluate stops writing G once theta > 0.55: the
    # buffer it fills is NaN at every call, so the run stops instead of reading stale memory.
    from eltrack import ranb_controller, simulate
    from eltrack.plants.el import PythonModel, model_plant
    from eltrack.status import NONFINITE_STATE

    module = load_user_module(str(EXAMPLE))

    class Forgetful(PythonModel):
        n = 2
        name = "forgetful"

        def evaluate(self, t, x, buf):
            p, v = np.array(x[:2]), np.array(x[2:4])
            buf[:4] = module.inertia(p).ravel()
            buf[4:6] = module.coriolis(p, v) @ v
            if p[0] <= 0.55:
                buf[6:8] = module.gravity(p)
            buf[8:10] = 0.0

        def inertia(self, p):
            return module.inertia(p)

        def coriolis(self, p, v):
            return module.coriolis(p, v)

        def gravity(self, p):
            return module.gravity(p)

    plant = model_plant(Forgetful(), [0.3, 0.8])
    controller = ranb_controller(2, arm_network, K1=10.0, K2=40.0, sigma=0.05,
                                 C2_hat_init=plant.nominal_inverse_inertia)  # fmt: skip
    reference = sinusoid_reference(**module.REFERENCE)
    ds = simulate(plant, reference, controller, dt=1e-3, horizon=2.0, record_every=10)
    # D, V and G alone are finite there (its evaluate, not a function, leaves the NaN): the
    # rate's NaN is the state's.
    assert ds.attrs["status_code"] == NONFINITE_STATE
    assert 0.6 < ds.attrs["stop_time"] < 0.9


def test_a_compiled_function_that_does_not_compile_says_why():
    @njit
    def inertia(p):
        return np.eye(2) * p.no_such_attribute

    with pytest.raises(ValueError, match="inertia: calling it .* Unknown attribute 'no_such_attr"):
        el_plant(inertia, njit(_zero_v), njit(_zero_g), [0.0, 0.0])


def test_a_python_model_that_overrides_disturbance_is_disturbed():
    # Implementing disturbance() is enough (docs/plants.md); no flag to set as well.
    from eltrack.plants.el import PythonModel, model_plant

    class Pushed(PythonModel):
        n = 1
        name = "pushed"

        def inertia(self, p):
            return np.array([[2.0]])

        def coriolis(self, p, v):
            return np.array([[0.0]])

        def gravity(self, p):
            return np.array([0.0])

        def disturbance(self, t):
            return np.array([5.0])

    plant = model_plant(Pushed(), [0.0])
    # D v' = tau - d (eq. 1): with tau = 0 the push decelerates, v' = -5 / 2.
    assert plant.derivative(0.0, [0.0, 0.0], [0.0])[1] == pytest.approx(-2.5, rel=1e-14)
    quiet = Pushed()
    quiet.has_disturbance = False  # an explicit setting still wins
    assert model_plant(quiet, [0.0]).derivative(0.0, [0.0, 0.0], [0.0])[1] == 0.0


_CACHE_PROBE = """
import json, sys
from eltrack import load_scenario
from eltrack.sim.closed_loop import build_closed_loop
from eltrack.sim.simulate import run_loop

scenario = load_scenario(sys.argv[1], {"simulation.horizon": 0.01})
plant, reference, controller = scenario.build()
loop = build_closed_loop(plant, reference, controller)
raw = run_loop(loop, plant, reference, controller, 1e-3, 10)
stats = loop.advance.stats
print(json.dumps({"status": raw.status, "hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values())}))
"""


def test_the_closed_loop_over_any_numpy_model_is_compiled_once_and_cached_on_disk():
    # The kernels that call a Python model back are the same for every model (its key is in
    # the plant's parameters): two different models share one composition, and a process
    # after the first loads the compiled loop from numba's disk cache.
    import json
    import subprocess
    import sys

    from eltrack.sim.batch_kernel import _disk_cached
    from eltrack.sim.closed_loop import build_closed_loop

    module = load_user_module(str(EXAMPLE))
    scenario = load_scenario(EXAMPLE.with_suffix(".toml"))
    _, reference, controller = scenario.build()
    loops = []
    for scale in (1.0, 3.0):
        plant = el_plant(lambda p, s=scale: s * module.inertia(p), module.coriolis,
                         module.gravity, initial_position=[0.3, 0.8])  # fmt: skip
        loops.append(build_closed_loop(plant, reference, controller))
    assert all(_disk_cached(loop.advance) for loop in loops)
    assert loops[0].advance.py_func.__qualname__ == loops[1].advance.py_func.__qualname__
    root = EXAMPLE.parents[1]
    probes = [
        json.loads(
            subprocess.run(
                [sys.executable, "-c", _CACHE_PROBE, "examples/user_plant.toml"],
                cwd=root, capture_output=True, text=True, check=True, timeout=600,
            ).stdout
        )
        for _ in range(2)
    ]  # fmt: skip
    assert probes[1] == {"status": 0, "hits": 1, "misses": 0}, probes


def test_a_keyboard_interrupt_inside_a_numpy_model_goes_on_up(arm_network):
    # A second Ctrl-C lands in whatever Python code the main thread runs, a model's included:
    # it is not the model's failure, and it stops the caller as it would anywhere else.
    from eltrack import ranb_controller, simulate

    module = load_user_module(str(EXAMPLE))
    calls = {"n": 0}

    def gravity(p):
        calls["n"] += 1
        if calls["n"] > 500:
            raise KeyboardInterrupt
        return module.gravity(p)

    plant = el_plant(module.inertia, module.coriolis, gravity, initial_position=[0.3, 0.8])
    # The example's law and network: the same compiled loop as its numpy form.
    controller = ranb_controller(2, arm_network, K1=10.0, K2=40.0, sigma=0.05, Gamma_W=10.0,
                                 C2_hat_init=plant.nominal_inverse_inertia)  # fmt: skip
    reference = sinusoid_reference(**module.REFERENCE)
    with pytest.raises(KeyboardInterrupt):
        simulate(plant, reference, controller, dt=1e-3, horizon=1.0, record_every=10)
    assert 500 < calls["n"] < 520


def test_a_numpy_plant_carried_to_another_process_fails_cleanly_there():
    # The plant's parameters name its model by a random key, which names no model in another
    # process: its kernels then stop with an error that says so, never call the wrong model.
    import pickle
    import subprocess
    import sys

    module = load_user_module(str(EXAMPLE))
    plant = el_plant(module.inertia, module.coriolis, module.gravity, initial_position=[0.3, 0.8])
    here = plant.derivative(0.0, plant.initial_state, np.zeros(2))
    p0 = np.array([0.3, 0.8])  # at rest, no force: D v' = -G
    np.testing.assert_allclose(
        here[2:], np.linalg.solve(module.inertia(p0), -module.gravity(p0)), rtol=1e-14
    )
    there = subprocess.run(
        [sys.executable, "-c", "import pickle, sys, numpy as np; p = pickle.load(sys.stdin.buffer)"
         "; p.derivative(0.0, p.initial_state, np.zeros(2))"],
        input=pickle.dumps(plant), capture_output=True, timeout=600,
    )  # fmt: skip
    assert there.returncode == 1
    assert b"RuntimeError: no Python model has the key " in there.stderr
    assert b"the parameters came from another process" in there.stderr


def test_a_copy_of_a_numpy_plant_outlives_the_plant_it_came_from():
    # Every plant over a Python model holds it (copies and replace() go through the
    # constructor), and the model goes with the last of them.
    import copy
    import dataclasses
    import gc

    from eltrack._jit import bridge

    module = load_user_module(str(EXAMPLE))
    plant = el_plant(module.inertia, module.coriolis, module.gravity, initial_position=[0.3, 0.8])
    key = int(plant.params[-1])
    x = plant.initial_state.copy()
    expected = plant.derivative(0.0, x, np.array([0.5, -0.2]))
    deep = copy.deepcopy(plant)
    del plant
    gc.collect()
    np.testing.assert_array_equal(deep.derivative(0.0, x, np.array([0.5, -0.2])), expected)
    # replace() shares the nominal twin; copy.copy() goes through the constructor as well.
    replaced = dataclasses.replace(copy.copy(deep), name="renamed")
    del deep
    gc.collect()
    np.testing.assert_array_equal(replaced.derivative(0.0, x, np.array([0.5, -0.2])), expected)
    assert key in bridge._models
    del replaced
    gc.collect()
    assert key not in bridge._models


def test_a_controller_keeps_its_numpy_model_and_the_views_check_shapes():
    # Computed torque copies its model plant's parameters (with the model's key): the model
    # lives as long as the controller, not only as long as the plant it was built from. The
    # EL view of a numpy model checks each term's shape, as the right-hand side does.
    import gc

    from eltrack import computed_torque_controller, simulate

    module = load_user_module(str(EXAMPLE))
    plant = el_plant(module.inertia, module.coriolis, module.gravity, initial_position=[0.3, 0.8],
                     mass_factor=1.2)  # fmt: skip
    controller = computed_torque_controller(plant, model=plant.nominal)
    del plant
    gc.collect()
    other = el_plant(module.inertia, module.coriolis, module.gravity, initial_position=[0.3, 0.8])
    reference = sinusoid_reference(**module.REFERENCE)
    ds = simulate(other, reference, controller, dt=1e-3, horizon=0.2)
    assert ds.attrs["status"] == "ok"
    # The same law over a live plant's nominal model (the same functions): the same run.
    again = simulate(other, reference, computed_torque_controller(other), dt=1e-3, horizon=0.2)
    np.testing.assert_array_equal(ds.tau.values, again.tau.values)

    def short_gravity(p):
        return module.gravity(p) if p[0] < 0.5 else module.gravity(p)[:1]

    wrong = el_plant(module.inertia, module.coriolis, short_gravity, initial_position=[0.3, 0.8])
    with pytest.raises(ValueError, match=r"gravity returned shape \(1,\) at p = \[0.6 0.8\], "):
        wrong.el_matrices(np.array([0.6, 0.8]), np.zeros(2))

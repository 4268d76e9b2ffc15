"""The baselines: their equations, the gain rule, tracking bounds, chattering; the harder
scenarios and the figure-eight reference."""

from __future__ import annotations

import numpy as np
import pytest
from reference_model import M0, Ship, circle, rotation

from eltrack import simulate, usv_plant
from eltrack.controllers import computed_torque, pid, sliding_mode
from eltrack.controllers.computed_torque import computed_torque_controller
from eltrack.controllers.gain_rules import (
    backstepping_polynomial,
    input_scale,
    matched_pd_gains,
    matched_pid_gains,
    matched_sliding_gains,
)
from eltrack.controllers.pid import pid_controller
from eltrack.controllers.sliding_mode import sliding_mode_controller, switching_gain_rule
from eltrack.references import circle_reference, figure_eight_reference
from eltrack.scenario import RanbControllerConfig, ScenarioError, load_scenario

K1, K2 = 6.0, 27.0
DT = 1e-3
OWN_SCENARIOS = (
    "paper_usv",
    "usv_model_error_50",
    "usv_disturbance_5x",
    "usv_low_gain",
    "usv_figure_eight",
    "usv_offset_start",
)


@pytest.fixture(scope="module")
def nominal():
    """CyberShip II with its nominal parameters and no disturbance (``plant.nominal``)."""
    return usv_plant().nominal


@pytest.fixture(scope="module")
def B(nominal):
    return input_scale("nominal", nominal.nominal_inverse_inertia, 3)


@pytest.fixture(scope="module")
def ref():
    return circle_reference()


def _late(ds, start):
    return ds.time.values >= start


# --- the gain rule -------------------------------------------------------------------------


@pytest.mark.parametrize(("k1", "k2"), [(6.0, 27.0), (1.0, 3.0), (0.7, 11.0)])
def test_gain_rule_reproduces_the_paper_polynomial(k1, k2):
    # The paper's nominal error system z1' = -k1 z1 + z2, z2' = -z1 - k2 z2 (law 16 with
    # exact estimates), its characteristic polynomial from the eigenvalues.
    paper = np.poly(np.linalg.eigvals(np.array([[-k1, 1.0], [-1.0, -k2]])))
    np.testing.assert_allclose(backstepping_polynomial(k1, k2), paper, rtol=1e-12)
    pd = matched_pd_gains(k1, k2)
    np.testing.assert_allclose([1.0, pd["Kd"], pd["Kp"]], paper, rtol=1e-12)
    # PID: companion matrix of e''' = -Kd e'' - Kp e' - Ki e must have the paper's poles
    # and one more at -k1.
    g = matched_pid_gains(k1, k2)
    companion = np.array([[0, 1, 0], [0, 0, 1], [-g["Ki"], -g["Kp"], -g["Kd"]]], float)
    np.testing.assert_allclose(
        np.poly(np.linalg.eigvals(companion)).real, np.polymul(paper, [1.0, k1]), rtol=1e-9
    )
    # Sliding mode: with s = e' + L e and s' = -K s - e, the (e, s) system is the paper's.
    sm = matched_sliding_gains(k1, k2)
    es = np.array([[-sm["Lambda"], 1.0], [-1.0, -sm["K"]]])
    np.testing.assert_allclose(np.poly(np.linalg.eigvals(es)), paper, rtol=1e-12)


def test_builtin_scenarios_follow_the_gain_rule():
    for name in OWN_SCENARIOS:
        sc = load_scenario(name)
        assert isinstance(sc.controller, RanbControllerConfig)
        k1, k2 = float(sc.controller.K1), float(sc.controller.K2)
        base = sc.baselines
        for got, want in (
            ({"Kp": base.pid.Kp, "Ki": base.pid.Ki, "Kd": base.pid.Kd}, matched_pid_gains(k1, k2)),
            (
                {"Kp": base.computed_torque.Kp, "Kd": base.computed_torque.Kd},
                matched_pd_gains(k1, k2),
            ),
            (
                {"Lambda": base.sliding_mode.Lambda, "K": base.sliding_mode.K},
                matched_sliding_gains(k1, k2),
            ),
        ):
            assert got == pytest.approx(want, rel=1e-12), name
        plant, reference, _ = sc.build()
        B = input_scale("nominal", plant.nominal_inverse_inertia, 3)
        eta, _ = switching_gain_rule(
            plant.nominal, reference, B, sc.simulation.horizon, base.sliding_mode.Lambda
        )
        # The files state the rule's value to two significant digits.
        np.testing.assert_allclose(base.sliding_mode.switching_gain, eta, rtol=0.03)


# --- the laws against their equations --------------------------------------------------------


def test_pid_law_matches_its_equation(B, rng):
    Kp, Ki, Kd = np.diag([300.0, 200.0, 100.0]), 900.0, 39.0
    ctrl = pid_controller(3, Kp=np.diag(Kp), Ki=Ki, Kd=Kd, B=B)
    for _ in range(5):
        p, v, xi = rng.normal(size=(3, 3))
        ref = rng.normal(size=9)
        status, tau, sdot, out = ctrl.evaluate(0.3, p, v, ref, xi)
        e, de = p - ref[:3], v - ref[3:6]
        want = B @ (ref[6:] - Kp @ e - Ki * xi - Kd * de)
        assert status == 0
        np.testing.assert_allclose(tau, want, rtol=1e-13, atol=1e-11)
        np.testing.assert_allclose(sdot, e, rtol=0, atol=0)
        np.testing.assert_allclose(out[:6], np.concatenate([e, de]), rtol=0, atol=0)
        assert np.all(np.isnan(out[6:-1])) and out[-1] == 0.0


@pytest.mark.parametrize("switching", ["sign", "saturation"])
def test_sliding_mode_law_matches_its_equation(B, rng, switching):
    eta = np.array([0.5, 0.4, 0.3])
    ctrl = sliding_mode_controller(3, eta, switching=switching, Lambda=K1, K=K2, B=B)
    phi = eta / K1
    for _ in range(20):
        p, v = rng.normal(scale=0.05, size=(2, 3))
        ref = rng.normal(scale=0.05, size=9)
        status, tau, _, out = ctrl.evaluate(0.0, p, v, ref, np.zeros(0))
        e, de = p - ref[:3], v - ref[3:6]
        s = de + K1 * e
        sw = np.sign(s) if switching == "sign" else np.clip(s / phi, -1.0, 1.0)
        want = B @ (ref[6:] - K1 * de - K2 * s - e - eta * sw)
        assert status == 0
        np.testing.assert_allclose(tau, want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out[3:6], s, rtol=1e-14, atol=1e-15)


def test_computed_torque_produces_the_commanded_acceleration(rng):
    # On the exact model the law makes p'' = p_d'' - Kd e' - Kp e: checked against the
    # independent numpy ship of tests/reference_model.py (eq. 29, J^T virtual work).
    true = usv_plant(disturbance_offset=(0, 0, 0), disturbance_sin=(0, 0, 0),
                     disturbance_cos=(0, 0, 0))  # fmt: skip
    ship = Ship(with_disturbance=False)
    ctrl = computed_torque_controller(true, Kp=163.0, Kd=33.0, model=true)
    for _ in range(5):
        x = np.concatenate([rng.normal(size=2), rng.uniform(-3, 3, 1), rng.normal(size=3)])
        p, v = true.generalized(x)
        ref = rng.normal(size=9)
        status, tau, _, _ = ctrl.evaluate(0.0, p, v, ref, np.zeros(0))
        assert status == 0
        xdot = ship.rhs(0.0, x, tau)
        psi, r = x[2], x[5]
        dJ = np.array([[-np.sin(psi), -np.cos(psi), 0], [np.cos(psi), -np.sin(psi), 0], [0, 0, 0]])
        pddot = rotation(psi) @ xdot[3:] + r * dJ @ x[3:]
        want = ref[6:] - 33.0 * (v - ref[3:6]) - 163.0 * (p - ref[:3])
        np.testing.assert_allclose(pddot, want, rtol=1e-10, atol=1e-10)


def test_computed_torque_uses_the_nominal_model_by_default():
    plant = usv_plant()
    ctrl = computed_torque_controller(plant)
    np.testing.assert_array_equal(ctrl.params[-plant.params.size :], plant.nominal.params)
    assert computed_torque_controller(plant).kernel is ctrl.kernel  # one compilation


# --- one layout per vector ---------------------------------------------------------------------


def test_each_baseline_packs_its_parameters_by_its_layout(B):
    # The builder's vector read back by block name gives what was passed in, and the work and
    # state sizes are the layouts'.
    Kp = np.diag([300.0, 200.0, 100.0])
    ctrl = pid_controller(3, Kp=np.diag(Kp), Ki=900.0, Kd=39.0, B=B, feedforward=False)
    blocks = pid.params_layout(3).unpack(ctrl.params)
    assert blocks["n"] == 3 and blocks["feedforward"] == 0.0
    np.testing.assert_array_equal(blocks["Kp"], Kp)
    np.testing.assert_array_equal(blocks["Ki"], 900.0 * np.eye(3))
    np.testing.assert_array_equal(blocks["Kd"], 39.0 * np.eye(3))
    np.testing.assert_array_equal(blocks["B"], B)
    assert ctrl.params.size == pid.params_layout(3).size == 2 + 4 * 9
    assert ctrl.work_size == pid.work_layout(3).size == 4 * 3
    assert [(b.name, b.shape) for b in ctrl.state_blocks] == [("z1_integral", (3,))]

    eta, phi = np.array([0.5, 0.4, 0.3]), np.array([0.1, 0.2, 0.3])
    ctrl = sliding_mode_controller(3, eta, phi, switching="saturation", Lambda=K1, K=K2, B=B)
    blocks = sliding_mode.params_layout(3).unpack(ctrl.params)
    assert blocks["switching"] == sliding_mode.SWITCHING.index("saturation")
    np.testing.assert_array_equal(blocks["Lambda"], K1 * np.eye(3))
    np.testing.assert_array_equal(blocks["K"], K2 * np.eye(3))
    np.testing.assert_array_equal(blocks["eta"], eta)
    np.testing.assert_array_equal(blocks["phi"], phi)
    assert ctrl.work_size == sliding_mode.work_layout(3).size

    plant = usv_plant()
    ctrl = computed_torque_controller(plant, Kp=163.0, Kd=33.0)
    blocks = computed_torque.params_layout(3, plant.params.size).unpack(ctrl.params)
    np.testing.assert_array_equal(blocks["Kp"], 163.0 * np.eye(3))
    np.testing.assert_array_equal(blocks["model"], plant.nominal.params)
    assert ctrl.work_size == computed_torque.work_layout(3).size == 2 * 9 + 2 * 3


def test_each_baseline_kernel_reads_its_layout_s_offsets_as_constants():
    # One specialized copy per n, its offsets bound from the same layouts the builders pack.
    for module, kernel in ((pid, pid.pid_kernel), (sliding_mode, sliding_mode.sliding_mode_kernel)):
        assert kernel(3) is kernel(3) and kernel(2) is not kernel(3)
        for n in (2, 3):
            space = kernel(n).py_func.__globals__
            assert space["N"] == n
            for name, offset in module.params_layout(n).offsets.items():
                assert space[f"P_{name.upper()}"] == offset
            for name, offset in module.work_layout(n).offsets.items():
                assert space[f"W_{name.upper()}"] == offset
    plant = usv_plant()
    space = computed_torque_controller(plant).kernel.py_func.__globals__
    layout = computed_torque.params_layout(3, plant.params.size)
    assert space["P_MODEL"] == layout.offsets["model"] and space["P_KD"] == layout.offsets["Kd"]


@pytest.mark.parametrize("n", [1, 2])
def test_pid_law_matches_its_equation_for_other_sizes(n, rng):
    # The kernel specialized per n against the numpy statement of the law (different
    # compilations of the same sums: a tolerance, not bitwise).
    Kp, Ki, Kd = np.diag(np.arange(1.0, n + 1) * 100.0), 50.0, 20.0
    Bm = np.eye(n) + 0.1 * np.ones((n, n))
    ctrl = pid_controller(n, Kp=np.diag(Kp), Ki=Ki, Kd=Kd, B=Bm)
    p, v, xi = rng.normal(size=(3, n))
    ref = rng.normal(size=3 * n)
    status, tau, sdot, out = ctrl.evaluate(0.0, p, v, ref, xi)
    e, de = p - ref[:n], v - ref[n : 2 * n]
    assert status == 0
    want = Bm @ (ref[2 * n :] - Kp @ e - Ki * xi - Kd * de)
    np.testing.assert_allclose(tau, want, rtol=1e-13, atol=1e-11)
    np.testing.assert_array_equal(sdot, e)
    np.testing.assert_array_equal(out[: 2 * n], np.concatenate([e, de]))


# --- closed loops -------------------------------------------------------------------------------


def test_computed_torque_with_exact_model_tracks_to_numerical_precision(ref):
    # Without disturbance and with the exact model (here the 1.2x plant itself), the error
    # obeys e'' + Kd e' + Kp e = 0 exactly: from e(0) = 0, e'(0) = -p_d'(0) it is
    # e(t) = e'(0) (exp(r1 t) - exp(r2 t)) / (r1 - r2). What is left is RK4's O(dt^4) error:
    # halving dt must shrink the deviation about 16 times.
    plant = usv_plant(disturbance_offset=(0, 0, 0), disturbance_sin=(0, 0, 0),
                      disturbance_cos=(0, 0, 0))  # fmt: skip
    Kp, Kd = 163.0, 33.0
    r1, r2 = np.roots([1.0, Kd, Kp])
    ctrl = computed_torque_controller(plant, Kp=Kp, Kd=Kd, model=plant)
    deviation = {}
    for dt in (DT, DT / 2):
        ds = simulate(plant, ref, ctrl, dt=dt, horizon=8.0, record_every=int(round(DT / dt)))
        assert ds.attrs["status"] == "ok"
        t = ds.time.values[:, None]
        analytic = -circle(0.0)[1] * (np.exp(r1 * t) - np.exp(r2 * t)) / (r1 - r2)
        deviation[dt] = np.max(np.abs(ds.z1.values - analytic))
        if dt == DT:
            assert np.max(np.abs(ds.z1.values)) > 1e-2  # a real transient, not a flat zero
            assert np.max(np.abs(ds.z1.values[t[:, 0] >= 6.0])) < 1e-11
    assert deviation[DT] < 1e-9
    assert deviation[DT] / deviation[DT / 2] > 10.0


def _reference_perturbation_bound(nominal, B, times):
    """max_t |w(t)| with w = (D^-1 B - I) p_d'' - D^-1 (V p_d' + G) on the circle."""
    w = []
    for t in times:
        pd, vd, ad = circle(t)
        D, V, G = nominal.el_matrices(pd, vd)
        w.append((np.linalg.solve(D, B) - np.eye(3)) @ ad - np.linalg.solve(D, V @ vd + G))
    return np.array(w)


def test_pid_tracks_the_circle_within_its_linear_prediction(nominal, B, ref):
    # Along the circle the perturbation w seen by a model-free law is constant in the body
    # frame: in earth coordinates its planar part rotates at w0 = 0.2 rad/s, its yaw part is
    # constant. The PID loop e''' + Kd e'' + Kp e' + Ki e = w' passes the rotating part with
    # the gain |E(j w0)| = w0 / |Ki - Kd w0^2 + j (Kp w0 - w0^3)| and removes the constant
    # part. The gain is distorted by D^-1 B (eigenvalues within [0.76, 1.31] for the ship),
    # hence the factor-2 band around the prediction.
    g = matched_pid_gains(K1, K2)
    ctrl = pid_controller(3, Kp=g["Kp"], Ki=g["Ki"], Kd=g["Kd"], B=B)
    ds = simulate(nominal, ref, ctrl, dt=DT, horizon=12.0, record_every=10)
    assert ds.attrs["status"] == "ok"
    w = _reference_perturbation_bound(nominal, B, np.linspace(0.0, 30.0, 61))
    w_planar = np.max(np.linalg.norm(w[:, :2], axis=1))
    w0 = 0.2
    gain = w0 / abs(g["Ki"] - g["Kd"] * w0**2 + 1j * (g["Kp"] * w0 - w0**3))
    late = np.linalg.norm(ds.z1.values[_late(ds, 8.0)], axis=1)
    assert 0.5 * gain * w_planar <= late.max() <= 2.0 * gain * w_planar


def test_pd_without_integral_settles_at_w_over_kp(nominal, B, ref):
    # Without the integral the steady-state error is |w| / |Kp - w0^2 + j Kd w0| (planar
    # part) plus |w_yaw| / Kp (constant part): again within the gain distortion band.
    g = matched_pd_gains(K1, K2)
    ctrl = pid_controller(3, Kp=g["Kp"], Ki=0.0, Kd=g["Kd"], B=B)
    ds = simulate(nominal, ref, ctrl, dt=DT, horizon=4.0, record_every=10)
    w = _reference_perturbation_bound(nominal, B, np.linspace(0.0, 30.0, 61))
    w0 = 0.2
    planar = np.max(np.linalg.norm(w[:, :2], axis=1)) / abs(g["Kp"] - w0**2 + 1j * g["Kd"] * w0)
    yaw = np.max(np.abs(w[:, 2])) / g["Kp"]
    pred = np.hypot(planar, yaw)
    late = np.linalg.norm(ds.z1.values[_late(ds, 2.0)], axis=1)
    assert 0.5 * pred <= late.max() <= 2.0 * pred


@pytest.fixture(scope="module")
def sliding_runs(nominal, B, ref):
    eta, phi = switching_gain_rule(nominal, ref, B, 30.0, K1)
    runs = {}
    for switching in ("sign", "saturation"):
        ctrl = sliding_mode_controller(3, eta, switching=switching, Lambda=K1, K=K2, B=B)
        runs[switching] = simulate(nominal, ref, ctrl, dt=DT, horizon=4.0, record_every=1)
    return eta, phi, runs


def test_sliding_mode_stays_in_its_boundary_layer(sliding_runs):
    # Slotine and Li §7.2: once s is inside |s_i| <= phi_i, it stays there (eta exceeds the
    # perturbation), and then |e_i| <= phi_i / Lambda.
    _, phi, runs = sliding_runs
    ds = runs["saturation"]
    assert ds.attrs["status"] == "ok"
    late = _late(ds, 2.0)
    assert np.all(np.abs(ds.z2.values[late]) <= phi)
    assert np.all(np.abs(ds.z1.values[late]) <= phi / K1)


def test_sign_switching_chatters_more_and_tracks_tighter(sliding_runs):
    from eltrack import compute_metrics

    _, phi, runs = sliding_runs
    sign, sat = compute_metrics(runs["sign"]), compute_metrics(runs["saturation"])
    assert sign["status"] == sat["status"] == "ok"
    # The chattering index of notes §7: every component at least ten times larger.
    assert np.all(np.array(sign["tv_tau_per_s"]) > 10.0 * np.array(sat["tv_tau_per_s"]))
    # Ideal sliding: s is held near 0, far inside the boundary layer, so e is smaller.
    late = _late(runs["sign"], 2.0)
    assert np.max(np.abs(runs["sign"].z2.values[late])) < 0.1 * phi.min()
    assert sign["max_z1"] < sat["max_z1"]


# --- scenarios --------------------------------------------------------------------------------


def test_switching_the_controller_kind_takes_the_baseline_table():
    sc = load_scenario("usv_low_gain", {"controller.kind": "pid"})
    assert sc.controller.kind == "pid" and sc.controller.Kp == 8.0  # [baselines.pid]
    sc = load_scenario("paper_usv", {"controller.Kd": 50.0, "controller.kind": "pid"})
    assert sc.controller.Kd == 50.0 and sc.controller.Ki == 978.0
    again = sc.with_overrides({"controller.kind": "sliding_mode", "controller.switching": "sign"})
    assert again.controller.switching == "sign" and again.controller.K == 27.0
    plant, _, ctrl = again.build()
    assert ctrl.name == "sliding_mode_sign"


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"baselines.pid.Kp": -1.0}, "baselines.pid.Kp"),
        ({"baselines.sliding_mode.wrong": 1.0}, "baselines.sliding_mode.wrong"),
        ({"controller.kind": "pid", "controller.Kp": [1.0, 2.0]}, "controller"),
        ({"reference.kind": "figure_eight", "reference.angular_rate": 0.0}, "reference"),
    ],
)
def test_bad_baseline_input_names_the_key(overrides, key):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario("paper_usv", overrides).build()


def test_harder_scenarios_differ_from_the_paper_where_they_say():
    paper = load_scenario("paper_usv").model_dump()
    changed = {
        "usv_model_error_50": {"plant"},
        "usv_disturbance_5x": {"plant"},
        "usv_low_gain": {"controller", "baselines"},
        "usv_figure_eight": {"plant", "reference", "baselines"},
        "usv_offset_start": {"plant"},
    }
    # How densely a scenario stores its series is not part of the experiment.
    paper["simulation"]["record_every"] = None
    for name, sections in changed.items():
        data = load_scenario(name).model_dump()
        data["simulation"]["record_every"] = None
        diff = {k for k in paper if k not in ("name", "description") and data[k] != paper[k]}
        assert diff == sections, name


def test_figure_eight_derivatives_and_heading():
    ref = figure_eight_reference(6.0, 3.0, 0.1, (1.0, -2.0))
    t = np.linspace(0.0, 130.0, 2601)
    s = ref.sample(t)
    h = 1e-5
    for tk in (0.0, 7.3, 15.7, 23.6, 47.1, 101.0):
        p0, v0, a0 = ref(tk)
        pp, vp, _ = ref(tk + h)
        pm, vm, _ = ref(tk - h)
        np.testing.assert_allclose((pp - pm) / (2 * h), v0, atol=1e-8)
        np.testing.assert_allclose((vp - vm) / (2 * h), a0, atol=1e-8)
    np.testing.assert_allclose(s[:, 0, 0], 1.0 + 6.0 * np.sin(0.1 * t), atol=1e-14)
    np.testing.assert_allclose(s[:, 0, 1], -2.0 + 3.0 * np.sin(0.2 * t), atol=1e-14)
    # Heading is the path tangent, continuous (no 2 pi jumps) over several figures.
    tangent = np.arctan2(s[:, 1, 1], s[:, 1, 0])
    assert np.max(np.abs(np.angle(np.exp(1j * (tangent - s[:, 0, 2]))))) < 1e-12
    assert np.max(np.abs(np.diff(s[:, 0, 2]))) < 0.05
    assert s[0, 0, 2] == pytest.approx(np.arctan(2 * 3.0 / 6.0))


@pytest.mark.parametrize("bad", [{"x_amplitude": 0.0}, {"y_amplitude": -1.0},
                                 {"angular_rate": 0.0}])  # fmt: skip
def test_figure_eight_rejects_nonpositive_sizes(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        figure_eight_reference(**bad)


def test_nominal_scale_is_the_inverse_of_the_laws_prior(nominal):
    B = input_scale("nominal", nominal.nominal_inverse_inertia, 3)
    np.testing.assert_allclose(B, M0, rtol=1e-12)
    with pytest.raises(ValueError, match="input_scale"):
        input_scale("guess", nominal.nominal_inverse_inertia, 3)


@pytest.mark.parametrize(
    "B", [0.0, -1.0, np.diag([1.0, 1.0, 0.0]), np.array([[1.0, 3.0], [3.0, 1.0]])]
)
def test_an_input_scale_that_is_no_inertia_is_refused(B):
    n = np.shape(B)[0] if np.ndim(B) else 3
    makers = (
        lambda B: pid_controller(n, B=B),
        lambda B: sliding_mode_controller(n, switching_gain=1.0, B=B),
    )
    for make in makers:
        with pytest.raises(ValueError, match="B: its symmetric part must be positive definite"):
            make(B)
    # An inertia estimate need not be symmetric: its symmetric part must be definite.
    skew = np.array([[2.0, 1.0], [0.0, 2.0]])
    pid_controller(2, B=skew)
    sliding_mode_controller(2, switching_gain=1.0, B=skew)
    pid_controller(3, B=M0)

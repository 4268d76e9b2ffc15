"""The paper's law (16) and adaptive laws (17)-(21) against a direct numpy statement."""

from __future__ import annotations

import numpy as np
import pytest
from reference_model import paper_law
from rounding import assert_close

from eltrack.controllers.base import MONITORS
from eltrack.controllers.ranb import loop_root, ranb_controller
from eltrack.status import LOOP_GAIN, OK, SINGULAR_C2

N = 3
Q = 50


def _random_state(rng, plant):
    C1 = rng.normal(scale=0.3, size=(3, 3))
    C2 = plant.nominal_inverse_inertia + rng.normal(scale=0.005, size=(3, 3))
    W = rng.uniform(0, 0.5, size=Q)
    lam_tau = rng.uniform(0, 0.01)
    lam_d = rng.uniform(0, 0.5)
    return C1, C2, W, lam_tau, lam_d


def _evaluate(controller, t, p, v, ref, C1, C2, W, lam_tau, lam_d):
    state = np.concatenate([C1.ravel(), C2.ravel(), W, [lam_tau, lam_d]])
    return controller.evaluate(t, p, v, np.concatenate(ref), state)


@pytest.mark.parametrize("scale", [0.05, 1.0])
def test_law_and_rates_match_equations(controller, plant, network, reference, rng, scale):
    law = paper_law(network.centers)
    for _ in range(25):
        t = rng.uniform(0, 100)
        ref = reference(t)
        p = ref[0] + rng.normal(scale=scale, size=3)
        v = ref[1] + rng.normal(scale=scale, size=3)
        C1, C2, W, lt, ld = _random_state(rng, plant)
        status, tau, rates, out = _evaluate(controller, t, p, v, ref, C1, C2, W, lt, ld)
        assert status == OK
        tau_ref, (dC1, dC2, dW, dlt, dld), z1, z2, Psi, _, h = law.evaluate(
            p, v, ref, C1, C2, W, lt, ld
        )
        np.testing.assert_allclose(out[:3], z1, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(out[3:6], z2, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-10, atol=1e-9)
        expected = np.concatenate([dC1.ravel(), dC2.ravel(), dW, [dlt, dld]])
        np.testing.assert_allclose(rates, expected, rtol=1e-10, atol=1e-13)
        mon = dict(zip(MONITORS, out[6 : 6 + len(MONITORS)], strict=False))
        assert mon["adapting"] == float(np.linalg.norm(z2) > 0.35)
        np.testing.assert_allclose(
            mon["robust_gain"], lt * np.linalg.norm(tau_ref) + W @ h + ld, rtol=1e-10
        )


def test_loop_is_solved_exactly(controller, plant, network, reference, rng):
    # Ĉ2 tau = -z1 + Ω + Ĉ1 v - K2 z2 + Ψ(|tau|) must hold with the |tau| of the output.
    for _ in range(50):
        t = rng.uniform(0, 100)
        ref = reference(t)
        p = ref[0] + rng.normal(size=3)
        v = ref[1] + rng.normal(size=3)
        C1, C2, W, _, ld = _random_state(rng, plant)
        lt = rng.uniform(0, 0.02)
        status, tau, _, out = _evaluate(controller, t, p, v, ref, C1, C2, W, lt, ld)
        assert status == OK
        z1, z2 = out[:3], out[3:6]
        K1, K2 = 6 * np.eye(3), 27 * np.eye(3)
        Omega = -K1 @ z2 + K1 @ K1 @ z1 + ref[2]
        h = network.features(np.concatenate([p, v]))
        Psi = -z2 / (np.linalg.norm(z2) + 0.35) * (lt * np.linalg.norm(tau) + W @ h + ld)
        residual = C2 @ tau - (-z1 + Omega + C1 @ v - K2 @ z2 + Psi)
        assert np.linalg.norm(residual) <= 1e-12 * (1 + np.linalg.norm(C2 @ tau))


def _at_z2(rng, reference, scale, low, high):
    """A time, its reference, and a state p, v whose z2 (K1 = 6) has |z2| in [low, high)."""
    t = rng.uniform(0, 100)
    ref = reference(t)
    p = ref[0] + rng.normal(scale=scale, size=3)
    alpha = -6.0 * (p - ref[0]) + ref[1]
    direction = rng.normal(size=3)
    return t, ref, p, alpha + direction / np.linalg.norm(direction) * rng.uniform(low, high)


def test_rates_vanish_inside_dead_zone(controller, plant, reference, rng):
    for _ in range(20):
        t, ref, p, v = _at_z2(rng, reference, 0.5, 0.0, 0.35)
        C1, C2, W, lt, ld = _random_state(rng, plant)
        status, _, rates, out = _evaluate(controller, t, p, v, ref, C1, C2, W, lt, ld)
        assert status == OK and np.linalg.norm(out[3:6]) <= 0.35
        assert np.all(rates == 0.0)


def test_loop_root_solves_the_quadratic(rng):
    for _ in range(2000):
        e = rng.normal(size=3) * 10 ** rng.uniform(-6, 3)
        f = rng.normal(size=3)
        f *= rng.uniform(0, 0.999) / np.linalg.norm(f)
        s, fn = loop_root(e @ e, e @ f, f @ f)
        assert abs(fn - np.linalg.norm(f)) < 1e-15
        assert s >= 0
        assert abs(np.linalg.norm(e + f * s) - s) <= 1e-13 * max(s, 1e-300)


def test_loop_gain_at_or_above_one_is_an_error(controller, plant, reference):
    ref = reference(0.0)
    p, v = ref[0].copy(), np.zeros(3)
    C1, C2 = np.zeros((3, 3)), plant.nominal_inverse_inertia
    # |f| = λ̂_τ |Ĉ2^-1 z2| / (|z2| + σ); with λ̂_τ = 1 it is far above 1.
    status, _, _, out = _evaluate(controller, 0.0, p, v, ref, C1, C2, np.zeros(Q), 1.0, 0.0)
    assert status == LOOP_GAIN
    z2 = out[3:6]
    expected = np.linalg.norm(np.linalg.solve(C2, z2)) / (np.linalg.norm(z2) + 0.35)
    np.testing.assert_allclose(out[-1], expected, rtol=1e-12)


def test_singular_estimate_is_an_error(controller, reference):
    ref = reference(0.0)
    C2 = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]) * 0.01
    status, _, _, out = _evaluate(
        controller, 0.0, ref[0], np.zeros(3), ref, np.zeros((3, 3)), C2, np.zeros(Q), 0.0, 0.0
    )
    assert status == SINGULAR_C2
    assert out[-1] < 1e-12


def test_without_psi_the_law_is_the_certainty_equivalent_part(plant, network, reference, rng):
    ctrl = ranb_controller(3, network, C2_hat_init=plant.nominal_inverse_inertia, use_psi=False)
    law = paper_law(network.centers)
    ref = reference(1.0)
    p = ref[0] + rng.normal(size=3)
    v = ref[1] + rng.normal(size=3)
    C1, C2, W, lt, ld = _random_state(rng, plant)
    status, tau, _, out = _evaluate(ctrl, 1.0, p, v, ref, C1, C2, W, lt, ld)
    _, _, z1, z2, _, Omega, _ = law.evaluate(p, v, ref, C1, C2, W, lt, ld)
    np.testing.assert_allclose(tau, np.linalg.solve(C2, -z1 + Omega + C1 @ v - 27 * z2), rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sigma": 0.0}, "sigma"),
        ({"sigma": -1.0}, "sigma"),
        ({"K1": -6.0}, "K1"),
        ({"K2": [27.0, 0.0, 27.0]}, "K2"),
        ({"gamma_tau": 0.0}, "gamma_tau"),
        ({"C2_hat_init": np.zeros((3, 3))}, "singular"),
        ({"C2_hat_init": 1e308 * np.eye(3)}, "too large for the law's float64 inverse"),
        ({"C2_hat_init": np.full((3, 3), np.nan)}, "C2_hat_init"),
        ({"Gamma_W": -7.0}, "Gamma_W"),
        ({"sigma": [0.1]}, "sigma must be a number"),
        ({"sigma": None}, "sigma must be a number"),
        ({"lambda_tau_init": [1.0, 2.0]}, "lambda_tau_init must be a number"),
        ({"lambda_tau_init": -1.0}, "lambda_tau_init must be finite and at least 0, got -1.0"),
        ({"lambda_d_init": -5.0}, "lambda_d_init must be finite and at least 0"),
        ({"lambda_d_init": np.inf}, "lambda_d_init must be finite"),
        ({"rcond_min": np.nan}, "rcond_min must be in"),
        ({"leakage": -0.1}, "leakage must be 0"),
        ({"c2_bound": -0.1}, "c2_bound must be 0"),
        ({"c2_bound": 1.0}, "c2_bound must be 0"),
    ],
)
def test_bad_gains_are_rejected(network, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ranb_controller(3, network, **kwargs)


def test_loop_guard_projects_lambda_tau_in_psi_only(plant, network, reference, rng):
    # The guarded variant (notes §5): Ψ uses min(λ̂_τ, g/|b|), so |f| <= g, and the force
    # satisfies the law (16) with that value in place of λ̂_τ.
    guard = 0.9
    ctrl = ranb_controller(3, network, C2_hat_init=plant.nominal_inverse_inertia, loop_guard=guard)
    for _ in range(20):
        t = rng.uniform(0, 100)
        ref = reference(t)
        p = ref[0] + rng.normal(size=3)
        v = ref[1] + rng.normal(size=3)
        C1, C2, W, _, ld = _random_state(rng, plant)
        lt = rng.uniform(0.5, 5.0)  # far beyond |f| = 1 for the unguarded law
        status, tau, rates, out = _evaluate(ctrl, t, p, v, ref, C1, C2, W, lt, ld)
        assert status == OK
        z1, z2 = out[:3], out[3:6]
        b = -np.linalg.solve(C2, z2) / (np.linalg.norm(z2) + 0.35)
        used = min(lt, guard / np.linalg.norm(b))
        np.testing.assert_allclose(
            out[6 + MONITORS.index("loop_gain")], used * np.linalg.norm(b), rtol=1e-12
        )
        h = network.features(np.concatenate([p, v]))
        Omega = -6.0 * z2 + 36.0 * z1 + ref[2]
        Psi = -z2 / (np.linalg.norm(z2) + 0.35) * (used * np.linalg.norm(tau) + W @ h + ld)
        residual = C2 @ tau - (-z1 + Omega + C1 @ v - 27.0 * z2 + Psi)
        assert np.linalg.norm(residual) <= 1e-10 * (1 + np.linalg.norm(C2 @ tau))
        # λ̂_τ keeps adapting by (20) with the real |tau|.
        if np.linalg.norm(z2) > 0.35:
            np.testing.assert_allclose(rates[-2], 1e-3 * np.linalg.norm(z2) * np.linalg.norm(tau))
    with pytest.raises(ValueError, match="loop_guard"):
        ranb_controller(3, network, loop_guard=1.0)


def test_kept_inverse_follows_the_estimate(controller, plant, reference, rng):
    """One work array across calls (as in a run) gives the forces of fresh work each time,
    whether Ĉ2 changes between the calls or not, singular Ĉ2 included."""
    n = controller.n
    work = np.zeros(controller.work_size)

    def force(state, p, v, ref, w):
        tau = np.empty(n)
        sdot = np.empty(controller.state_size)
        out = np.empty(controller.out_size)
        status = controller.kernel(1.0, p, v, ref, state, controller.params, w, tau, sdot, out)
        return status, tau, out[-1]

    ref = np.concatenate(reference(1.0))
    p = ref[:3] + 0.1
    v = ref[3:6] - 0.2
    C1, C2, W, lt, ld = _random_state(rng, plant)
    states = []
    for C2_k in (C2, C2, C2 + 1e-3 * rng.normal(size=(3, 3)), np.zeros((3, 3)), C2):
        states.append(np.concatenate([C1.ravel(), C2_k.ravel(), W, [lt, ld]]))
    for state in states:
        kept = force(state, p, v, ref, work)
        fresh = force(state, p, v, ref, np.zeros(controller.work_size))
        assert kept[0] == fresh[0]
        if kept[0] == OK:
            np.testing.assert_array_equal(kept[1], fresh[1])
        else:
            assert kept[0] == SINGULAR_C2 and kept[2] == fresh[2]


def _spd(rng, n, scale):
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T + n * np.eye(n))


@pytest.mark.parametrize("z2_scale", [0.05, 3.0])  # inside the dead-zone, and outside it
def test_leakage_adds_ioannous_sigma_modification_to_every_rate(
    plant, network, reference, rng, z2_scale
):
    # -σ_L Γ (θ̂ - θ̂(0)) on each estimate, with its own (here full, non-diagonal) rate Γ,
    # on top of the paper's rates: zero inside the dead-zone, (17)-(21) outside.
    G1, G2 = _spd(rng, 3, 1e-4), _spd(rng, 3, 2e-4)
    GW = rng.uniform(1.0, 10.0, size=Q)
    init = dict(
        C1_hat_init=rng.normal(scale=0.1, size=(3, 3)),
        C2_hat_init=plant.nominal_inverse_inertia + rng.normal(scale=0.002, size=(3, 3)),
        W_hat_init=rng.uniform(0, 0.1, size=Q),
        lambda_tau_init=0.002,
        lambda_d_init=0.05,
    )
    gains = dict(Gamma_C1=G1, Gamma_C2=G2, Gamma_W=GW, gamma_tau=2e-3, gamma_d=5e-4, **init)
    leak = 0.3
    paper = ranb_controller(3, network, **gains)
    leaky = ranb_controller(3, network, leakage=leak, **gains)
    for _ in range(20):
        t, ref, p, v = _at_z2(rng, reference, 0.2, 0.5 * z2_scale, z2_scale)
        C1, C2, W, lt, ld = _random_state(rng, plant)
        s0, tau0, rates0, out0 = _evaluate(paper, t, p, v, ref, C1, C2, W, lt, ld)
        s1, tau1, rates1, out1 = _evaluate(leaky, t, p, v, ref, C1, C2, W, lt, ld)
        assert s0 == s1 == OK
        assert_close(tau1, tau0)  # the force is the paper's (two compilations: rounding.py)
        assert (np.linalg.norm(out0[3:6]) > 0.35) == (z2_scale > 0.35)
        leakage = -leak * np.concatenate(
            [
                (G1 @ (C1 - init["C1_hat_init"])).ravel(),
                (G2 @ (C2 - init["C2_hat_init"])).ravel(),
                GW * (W - init["W_hat_init"]),
                [2e-3 * (lt - 0.002), 5e-4 * (ld - 0.05)],
            ]
        )
        np.testing.assert_allclose(rates1, rates0 + leakage, rtol=1e-12, atol=1e-18)


def test_leakage_holds_the_estimates_near_their_start_on_the_paper_run():
    from eltrack import compute_metrics, load_scenario, run_scenario

    runs = {
        leak: compute_metrics(
            run_scenario(
                load_scenario("paper_usv", {"simulation.horizon": 40.0, "controller.leakage": leak})
            )
        )
        for leak in (0.0, 0.5)
    }
    paper, leaky = runs[0.0], runs[0.5]
    assert leaky["status"] == paper["status"] == "ok"
    # Ŵ(0) = 0. The paper's law adapts in the first seconds only, then keeps its weights (the
    # dead-zone); with the leakage they decay at σ_L Γ_W = 3.5 /s from then on, to nothing by
    # 40 s, while the tracking stays within millimetres.
    assert paper["W_hat_norm_final"] > 0.005
    assert leaky["W_hat_norm_final"] < 1e-9 * paper["W_hat_norm_final"]
    assert leaky["W_hat_norm_max"] < paper["W_hat_norm_max"]
    assert leaky["rms_z1"] < 2 * paper["rms_z1"] < 0.01


def _delta(C20, C2):
    """Δ = Ĉ2(0)^-1 (Ĉ2 - Ĉ2(0)), the quantity c2_bound bounds."""
    return np.linalg.solve(C20, C2 - C20)


@pytest.mark.parametrize("radius", [0.3, 0.49, 0.5])  # below the band, in it, on the bound
def test_c2_bound_projects_the_rate_of_c2_only(plant, network, reference, rng, radius):
    # Lavretsky and Wise's projection with Γ_C2 (full, not diagonal) as its metric, against a
    # direct numpy statement: with f = (1.1 |Δ|^2 - ρ^2) / (0.1 ρ^2) and G = A^T Δ
    # (A = Ĉ2(0)^-1), an outward rate Y becomes Y - f <G, Y> / <G, Γ G> Γ G where f > 0.
    rho = 0.5
    C20 = plant.nominal_inverse_inertia
    G2 = _spd(rng, 3, 2e-4)
    plain = ranb_controller(3, network, C2_hat_init=C20, Gamma_C2=G2)
    projected = ranb_controller(3, network, C2_hat_init=C20, Gamma_C2=G2, c2_bound=rho)
    A = np.linalg.inv(C20)
    outward = 0
    for _ in range(12):
        t, ref, p, v = _at_z2(rng, reference, 0.2, 1.0, 3.0)
        D = rng.normal(size=(3, 3))
        C2 = C20 + C20 @ (D * radius / np.linalg.norm(D))
        C1, _, W, lt, ld = _random_state(rng, plant)
        s0, tau0, r0, _ = _evaluate(plain, t, p, v, ref, C1, C2, W, lt, ld)
        s1, tau1, r1, _ = _evaluate(projected, t, p, v, ref, C1, C2, W, lt, ld)
        assert s0 == s1 == OK
        # Inside the bound the law is the paper's; the two kernels are two compilations.
        assert_close(tau1, tau0)
        assert_close(np.delete(r1, range(9, 18)), np.delete(r0, range(9, 18)))
        Y = r0[9:18].reshape(3, 3)
        G = A.T @ _delta(C20, C2)
        f = (1.1 * np.sum(_delta(C20, C2) ** 2) - rho**2) / (0.1 * rho**2)
        expected = Y
        if f > 0 and np.sum(G * Y) > 0:
            outward += 1
            expected = Y - f * np.sum(G * Y) / np.sum(G * (G2 @ G)) * (G2 @ G)
        rate = r1[9:18].reshape(3, 3)
        np.testing.assert_allclose(rate, expected, rtol=0, atol=1e-12 * np.abs(Y).max())
        if radius == rho:
            # On the bound no rate points out: |Δ| cannot grow (to round-off).
            assert np.sum(G * rate) <= 1e-12 * np.abs(G).max() * np.abs(Y).max()
    assert radius == 0.3 or outward > 0


def test_c2_bound_clips_the_estimate_the_law_inverts(plant, network, reference, rng):
    # Beyond the bound (a fixed step's overshoot), the law inverts Ĉ2(0) (I + ρ Δ/|Δ|): where
    # the raw estimate is singular the law still has a force, the paper's law with the
    # clipped estimate.
    rho = 0.8
    C20 = plant.nominal_inverse_inertia
    plain = ranb_controller(3, network, C2_hat_init=C20)
    projected = ranb_controller(3, network, C2_hat_init=C20, c2_bound=rho)
    t, ref, p, v = _at_z2(rng, reference, 0.2, 1.0, 3.0)
    C1, _, W, lt, ld = _random_state(rng, plant)
    D = np.diag([-1.0, 0.3, 0.0])  # I + Δ singular, |Δ|_F > ρ
    C2 = C20 + C20 @ D
    status, _, _, _ = _evaluate(plain, t, p, v, ref, C1, C2, W, lt, ld)
    assert status == SINGULAR_C2
    status, tau, _, _ = _evaluate(projected, t, p, v, ref, C1, C2, W, lt, ld)
    assert status == OK
    clipped = C20 + C20 @ (D * rho / np.linalg.norm(D))
    s_ref, tau_ref, _, _ = _evaluate(plain, t, p, v, ref, C1, clipped, W, lt, ld)
    assert s_ref == OK
    np.testing.assert_allclose(tau, tau_ref, rtol=1e-12)


def test_c2_bound_carries_the_guarded_law_through_the_offset_start():
    # Started 0.7 m off the reference, the law with the loop guard alone is stopped when Ĉ2
    # becomes singular (docs/design.md: at 15.2 s with g = 0.9); with c2_bound the same run
    # ends, |Δ| stays within ρ at every sample and the tracking settles to millimetres.
    from eltrack import compute_metrics, load_scenario, run_scenario

    base = {"simulation.horizon": 30.0, "controller.loop_guard": 0.9}
    guard_only = compute_metrics(run_scenario(load_scenario("usv_offset_start", base)))
    assert "C2_hat singular" in guard_only["status"]
    rho = 0.8
    ds = run_scenario(load_scenario("usv_offset_start", {**base, "controller.c2_bound": rho}))
    metrics = compute_metrics(ds)
    assert metrics["status"] == "ok"
    C2 = ds["C2_hat"].values
    delta = np.linalg.solve(C2[0], C2 - C2[0])
    assert np.sqrt((delta**2).sum(axis=(1, 2))).max() <= rho
    assert metrics["rms_z1"] < 0.005


def test_c2_bound_leaves_the_paper_run_as_it_is():
    # On the paper's run Ĉ2 moves by a few parts in a thousand of its own size (Γ_C2 = 1e-4),
    # far inside any bound: the run is the paper's, to the rounding of another compilation.
    from eltrack import load_scenario, run_scenario

    runs = [
        run_scenario(
            load_scenario("paper_usv", {"simulation.horizon": 20.0, "controller.c2_bound": rho})
        )
        for rho in (0.0, 0.5)
    ]
    for name in ("p", "tau", "C2_hat", "W_hat"):
        assert_close(runs[1][name].values, runs[0][name].values, err_msg=name)

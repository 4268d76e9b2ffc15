"""Ocean current and wave loads on the ship (docs/equations.md E1-E10)."""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pytest
from free_motion import free_motion
from rounding import assert_close
from scipy.integrate import quad

from eltrack import load_scenario
from eltrack.plants.current import OceanCurrent
from eltrack.plants.usv import (
    current_at,
    load_ship_coefficients,
    nominal_matrices,
    usv_environment_rhs,
    usv_plant,
    usv_rhs,
    wave_elevation_at,
    wave_load_at,
)
from eltrack.plants.waves import GRAVITY, Waves, jonswap
from eltrack.scenario import ScenarioError
from eltrack.sim.closed_loop import build_closed_loop
from eltrack.sim.simulate import run_loop

QUIET = dict(disturbance_offset=(0, 0, 0), disturbance_sin=(0, 0, 0), disturbance_cos=(0, 0, 0))
SEA = dict(hs=0.03, tp=1.0, heading=0.4, seed=3)  # 2 m, 8.4 s at full scale (Froude, 1:70)


def _rotation(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --- current ------------------------------------------------------------------------------


def test_an_unpowered_ship_drifts_to_the_current_velocity_over_ground():
    # With tau = 0 and no other load, the damping brings nu_r to rest (eq. E2): the ship moves
    # with the water, eta' -> v_c and r -> 0, whatever heading it settles on.
    speed, direction = 0.2, 0.7
    plant = usv_plant(current=OceanCurrent(speed=speed, direction=direction), **QUIET)
    x = free_motion(plant, plant.initial_state, 0.05, 12_000)[-1]  # 600 s; surge decays in ~40 s
    eta_dot = plant.derivative(600.0, x, np.zeros(3))[:3]
    expected = [speed * math.cos(direction), speed * math.sin(direction), 0.0]
    np.testing.assert_allclose(eta_dot, expected, rtol=0, atol=1e-7)


def test_holding_station_in_a_current_takes_the_drag_of_the_relative_velocity(rng):
    # At rest over ground (nu = 0) the water passes at nu_r = -nu_c; the force that holds the
    # ship is (C(nu_r) + D(nu_r)) nu_r with the true plant's factors (numpy, nominal_matrices).
    coeffs = load_ship_coefficients()
    for _ in range(5):
        speed, direction, psi = rng.uniform(0.05, 0.5), rng.uniform(-np.pi, np.pi), rng.normal()
        plant = usv_plant(current=OceanCurrent(speed=speed, direction=direction), **QUIET)
        nu_c = _rotation(psi).T @ [speed * math.cos(direction), speed * math.sin(direction), 0]
        _, C, D = nominal_matrices(coeffs, -nu_c)
        tau_b = (1.2 * C + 1.2 * D) @ -nu_c
        x = np.array([1.0, 2.0, psi, 0.0, 0.0, 0.0])
        xdot = plant.derivative(3.0, x, _rotation(psi) @ tau_b)  # the law's earth-frame force
        np.testing.assert_allclose(xdot, 0.0, atol=1e-13)
        # Without that force the ship accelerates along the current.
        assert plant.derivative(3.0, x, np.zeros(3))[3:5] @ nu_c[:2] > 0.0


def test_a_ship_turning_in_a_varying_current_feels_only_its_yaw_rate():
    # Over ground nu = nu_c(t) + (0, 0, r): the water passes at nu_r = (0, 0, r), so
    # nu' = -M^-1 (C + D)(nu_r) nu_r + d/dt (J(psi)^T v_c(t)) (eqs. E2, E3). The rate of nu_c
    # by a central difference inside one grid cell, where v_c is linear in t (the rotation's
    # O(h^2) truncation is 3e-13 at h = 1e-5, its rounding 2e-12); C and D by numpy
    # (nominal_matrices) with the true plant's factors.
    current = OceanCurrent(0.2, 1.0, time_constant=5.0, speed_std=0.05, direction_std=0.3)
    plant = usv_plant(current=current, **QUIET)
    r, t, h = 0.3, 7.3, 1e-5  # grid step 0.25 s: t +- h in the cell [7.25, 7.5]
    psi = 0.4

    def nu_c(time: float) -> np.ndarray:
        return _rotation(psi + r * (time - t)).T @ [*current_at(plant, time), 0.0]

    coeffs = load_ship_coefficients()
    nu_r = np.array([0.0, 0.0, r])
    _, C, D = nominal_matrices(coeffs, nu_r)
    hydro = np.linalg.solve(1.2 * coeffs.mass_matrix(), -(1.2 * C + 1.2 * D) @ nu_r)
    water = (nu_c(t + h) - nu_c(t - h)) / (2 * h)
    x = np.array([0.0, 0.0, psi, *nu_c(t)[:2], r])
    np.testing.assert_allclose(plant.derivative(t, x, np.zeros(3))[3:], hydro + water, atol=1e-10)
    assert np.linalg.norm(water[:2] - r * np.array([nu_c(t)[1], -nu_c(t)[0]])) > 1e-3  # v_c' > 0


def test_gauss_markov_current_has_its_stationary_std_and_correlation_time():
    # A long realisation (1e5 s, 5000 time constants): its sample std and lag-T correlation
    # are within ~1.5 % (one sigma) of the process's sigma and e^-1; 6 % is four sigmas.
    current = OceanCurrent(
        0.3, 0.0, time_constant=20.0, speed_std=0.05, direction_std=0.2, seed=7, horizon=1e5
    )
    t, speed, direction = current.speed_and_direction()
    lag = int(round(20.0 / (t[1] - t[0])))
    for series, std in ((speed - 0.3, 0.05), (direction, 0.2)):
        assert series.std() == pytest.approx(std, rel=0.06)
        corr = np.corrcoef(series[:-lag], series[lag:])[0, 1]
        assert corr == pytest.approx(math.exp(-1.0), abs=0.06)


def test_the_kernel_interpolates_the_drawn_current_linearly():
    current = OceanCurrent(0.2, 0.5, time_constant=4.0, speed_std=0.05, direction_std=0.2)
    plant = usv_plant(current=current)
    t, speed, direction = current.speed_and_direction()
    vx, vy = speed * np.cos(direction), speed * np.sin(direction)
    for time in (0.0, 3.3, 17.71, 999.99, 2000.0):
        expected = [np.interp(time, t, vx), np.interp(time, t, vy)]
        np.testing.assert_allclose(current_at(plant, time), expected, rtol=1e-12, atol=1e-15)


# --- waves --------------------------------------------------------------------------------


def _dnv_jonswap(w: float, waves: Waves) -> float:
    """JONSWAP as DNV-RP-C205 (3.5.5) writes it, one frequency at a time."""
    wp = 2 * math.pi / waves.tp
    sigma = 0.07 if w <= wp else 0.09
    pm = 5 / 16 * waves.hs**2 * wp**4 / w**5 * math.exp(-1.25 * (wp / w) ** 4)
    peak = math.exp(-((w - wp) ** 2) / (2 * sigma**2 * wp**2))
    return (1 - 0.287 * math.log(waves.gamma)) * pm * waves.gamma**peak


def _spectrum_area(waves: Waves, lo: float = 0.0, hi: float = np.inf) -> float:
    # Split at the peak, where the width sigma changes; below 0.05 w_p and above 50 w_p the
    # spectrum holds less than 1e-9 of its area.
    wp = 2 * math.pi / waves.tp
    pieces = [(max(lo, 0.05 * wp), min(hi, wp)), (max(lo, wp), min(hi, 50 * wp))]
    return sum(
        quad(_dnv_jonswap, a, b, args=(waves,), limit=200, epsabs=0, epsrel=1e-11)[0]
        for a, b in pieces
        if b > a
    )


def test_jonswap_area_is_hs_squared_over_16():
    # DNV's normalisation 1 - 0.287 ln(gamma) is exact for gamma = 1 and within 2 % to 7.
    for gamma, tol in ((1.0, 1e-6), (3.3, 5e-3), (7.0, 2e-2)):
        waves = Waves(hs=0.05, tp=1.3, gamma=gamma)
        assert _spectrum_area(waves) == pytest.approx(0.05**2 / 16, rel=tol)
        w = np.linspace(2.0, 12.0, 7)
        expected = [_dnv_jonswap(x, waves) for x in w]
        np.testing.assert_allclose(jonswap(w, 0.05, 1.3, gamma), expected, rtol=1e-13)


@pytest.mark.parametrize("components", [20, 100])
def test_realised_wave_elevation_variance_is_the_spectrum_integral(components):
    waves = Waves(components=components, **SEA)
    plant = usv_plant(waves=waves)
    _, amplitude, _ = waves.realisation()
    wp = waves.peak_frequency
    # The components carry the band's energy exactly (Simpson per band: 1e-4 at N = 20).
    assert np.sum(amplitude**2 / 2) == pytest.approx(_spectrum_area(waves, 0.5 * wp, 4 * wp), 1e-4)
    # The kernel's elevation over 2000 s (2000 peak periods): its sample variance differs from
    # sum a_i^2/2 by cross terms a_i a_j sinc((w_i - w_j) T) / 2 (under 0.5 % for neighbours
    # one band apart over this record), and the band [0.5, 4] w_p holds all but 0.3 % of the
    # spectrum: within 1.5 % of its integral over all frequencies.
    t = np.arange(0.0, 2000.0, 0.05)
    zeta = np.array([wave_elevation_at(plant, s, (0.7, -1.2)) for s in t])
    assert zeta.var() == pytest.approx(_spectrum_area(waves), rel=0.015)
    assert abs(zeta.mean()) < 0.01 * zeta.std()


def _box_pressure_load(waves: Waves, hull, t: float, x: np.ndarray) -> np.ndarray:
    """The incident wave's dynamic pressure integrated over the box's wetted faces by
    Gauss-Legendre quadrature (body frame, x forward, y starboard, z down)."""
    omega, amplitude, phase = waves.realisation()
    nodes, weights = np.polynomial.legendre.leggauss(40)
    L, B, T = hull.length, hull.beam, hull.draft
    rho_g = hull.density * GRAVITY
    cpsi, spsi = math.cos(x[2]), math.sin(x[2])
    cb, sb = math.cos(waves.heading), math.sin(waves.heading)

    def pressure(xb, yb, z):
        xe = x[0] + xb * cpsi - yb * spsi
        ye = x[1] + xb * spsi + yb * cpsi
        total = 0.0
        for w, a, ph in zip(omega, amplitude, phase, strict=True):
            k = w**2 / GRAVITY
            total = total + rho_g * a * np.exp(-k * z) * np.cos(
                w * t - k * (xe * cb + ye * sb) + ph
            )
        return total

    def face(f, half):  # integral over [-half, half] x [0, T]
        s, z = np.meshgrid(half * nodes, 0.5 * T * (nodes + 1))
        w = np.outer(0.5 * T * weights, half * weights)
        return float(np.sum(w * f(s, z)))

    X = face(lambda y, z: pressure(-L / 2, y, z) - pressure(L / 2, y, z), B / 2)
    Y = face(lambda xb, z: pressure(xb, -B / 2, z) - pressure(xb, B / 2, z), L / 2)
    N = face(lambda xb, z: xb * (pressure(xb, -B / 2, z) - pressure(xb, B / 2, z)), L / 2)
    N -= face(lambda y, z: y * (pressure(-L / 2, y, z) - pressure(L / 2, y, z)), B / 2)
    return np.array([X, Y, N])


@pytest.mark.parametrize("psi", [0.0, 0.4 - math.pi / 2, 1.3, -2.5])  # head, beam, oblique
def test_first_order_load_is_the_froude_krylov_pressure_integral(psi):
    hull = load_ship_coefficients().hull
    waves = Waves(components=3, drift=False, **SEA)
    plant = usv_plant(waves=waves)
    for t in (0.0, 1.7, 40.2):
        x = np.array([0.8, -2.0, psi, 0.0, 0.0, 0.0])
        expected = _box_pressure_load(waves, hull, t, x)
        # Closed form (eq. E8) against quadrature: rounding and the quadrature's 1e-12.
        np.testing.assert_allclose(
            wave_load_at(plant, t, x), expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max()
        )


def test_drift_force_is_newmans_double_sum_along_the_waves():
    # Newman (1974) with T_ij = sqrt(T_ii T_jj), T_ii = rho g R_i^2 / 2 per unit of width
    # (eq. E10): the double sum over the component pairs, along the waves' direction.
    hull = load_ship_coefficients().hull
    waves = Waves(components=12, **SEA)
    with_drift = usv_plant(waves=waves)
    first_order = usv_plant(waves=Waves(components=12, drift=False, **SEA))
    omega, a, phase = waves.realisation()
    k = omega**2 / GRAVITY
    Tii = 0.5 * hull.density * GRAVITY * (1 - np.exp(-2 * k * hull.draft))
    for t, psi in ((0.0, 0.2), (13.1, 2.0), (77.7, -1.0)):
        x = np.array([1.5, 0.5, psi, 0.0, 0.0, 0.0])
        chi = waves.heading - psi
        width = hull.beam * abs(math.cos(chi)) + hull.length * abs(math.sin(chi))
        theta = omega * t - k * (x[0] * math.cos(waves.heading) + x[1] * math.sin(waves.heading))
        theta = theta + phase
        pairs = (
            np.outer(a, a) * np.sqrt(np.outer(Tii, Tii)) * np.cos(np.subtract.outer(theta, theta))
        )
        drift = width * pairs.sum()
        expected = [drift * math.cos(chi), drift * math.sin(chi), 0.0]
        difference = wave_load_at(with_drift, t, x) - wave_load_at(first_order, t, x)
        np.testing.assert_allclose(difference, expected, rtol=1e-9, atol=1e-12)
        assert drift > 0.0


def test_waves_enter_the_dynamics_as_a_body_frame_load(plant, rng):
    waves_plant = usv_plant(waves=Waves(**SEA))
    mass = 1.2 * load_ship_coefficients().mass_matrix()
    for _ in range(3):
        x, tau, t = rng.normal(size=6), rng.normal(size=3), rng.uniform(0, 100)
        extra = waves_plant.derivative(t, x, tau) - plant.derivative(t, x, tau)
        np.testing.assert_allclose(mass @ extra[3:], wave_load_at(waves_plant, t, x), rtol=1e-9)
        np.testing.assert_array_equal(extra[:3], 0.0)


# --- options, seeds, errors ----------------------------------------------------------------


def test_without_the_tables_the_plant_is_the_papers(paper_scenario, plant):
    built = paper_scenario.build()[0]
    assert built.rhs is usv_rhs
    np.testing.assert_array_equal(built.params, plant.params)
    assert "current" not in paper_scenario.to_toml() and "waves" not in paper_scenario.to_toml()
    on = paper_scenario.with_overrides({"plant.current.speed": 0.1})
    assert on.build()[0].rhs is usv_environment_rhs
    assert (
        load_scenario("paper_usv", {"plant.waves.hs": 0.02}).build()[0].rhs is usv_environment_rhs
    )


def test_a_seed_gives_one_realisation_and_another_seed_another():
    def params(seed: int) -> np.ndarray:
        sc = load_scenario(
            "paper_usv",
            {
                "plant.current": {
                    "speed": 0.1,
                    "time_constant": 5.0,
                    "speed_std": 0.02,
                    "seed": seed,
                },  # fmt: skip
                "plant.waves": {"hs": 0.02, "tp": 0.9, "seed": seed},
            },
        )
        return sc.build()[0].params

    np.testing.assert_array_equal(params(4), params(4))
    assert params(4).shape == params(5).shape and not np.array_equal(params(4), params(5))


@pytest.mark.parametrize(
    ("key", "value", "named"),
    [
        ("plant.waves.hs", -0.1, "plant.waves.hs"),
        ("plant.waves.tp", 0.0, "plant.waves.tp"),
        ("plant.waves.components", 0, "plant.waves.components"),
        ("plant.current.speed", math.inf, "plant.current.speed"),
        ("plant.current.speed", math.nan, "plant.current.speed"),
        ("plant.current.direction", math.inf, "plant.current.direction"),
        ("plant.current.speed_std", 0.1, "plant.current.time_constant"),
    ],
)
def test_bad_values_are_errors_naming_the_key(key, value, named):
    with pytest.raises(ScenarioError, match=named.replace(".", r"\.")):
        load_scenario("paper_usv", {key: value}).build()


def test_python_api_refuses_bad_values_by_name(tmp_path):
    with pytest.raises(ValueError, match=r"current\.speed"):
        OceanCurrent(speed=math.nan)
    with pytest.raises(ValueError, match=r"waves\.hs"):
        Waves(hs=-1.0)
    with pytest.raises(ValueError, match=r"waves\.seed"):
        Waves(hs=0.1, seed=-2)
    # Waves need the hull's length and beam; a ship file without them says so.
    shipped = resources.files("eltrack.plants") / "data" / "cybership2.toml"
    lines = shipped.read_text().split("\n[hull]")[0].splitlines()
    path = tmp_path / "hull_less.toml"
    path.write_text("\n".join(lines))
    usv_plant(parameters=path, current=OceanCurrent(speed=0.1))  # a current needs no hull
    with pytest.raises(ValueError, match=r"\[hull\]"):
        usv_plant(parameters=path, waves=Waves(hs=0.02))
    path.write_text("\n".join([*lines, "[hull]", "length = 1.0", "beam = -0.2"]))
    with pytest.raises(ValueError, match=r"hull\.beam"):
        usv_plant(parameters=path)


# --- the closed loop ------------------------------------------------------------------------


def _run(plant, reference, controller, chunks: int = 50):
    loop = build_closed_loop(plant, reference, controller)
    return run_loop(loop, plant, reference, controller, 1e-3, 1500, 50, chunks=chunks)


def test_closed_loop_in_a_current_and_waves_repeats_bit_for_bit(reference, plant):
    # Under PID: the plant's kernel is what is tested, and the law's compile would be most of
    # the test's time (the ship under PID is the baselines' composition).
    controller = load_scenario("paper_usv", {"controller.kind": "pid"}).build()[2]
    still = usv_plant(current=OceanCurrent())  # the environment's kernel, no current, no waves
    sea = usv_plant(
        current=OceanCurrent(0.15, 2.0, time_constant=10.0, speed_std=0.03, direction_std=0.1),
        waves=Waves(**SEA),
    )
    # The environment's kernel with nothing in the water is eq. (29): the paper plant's run to
    # rounding (two compilations, tests/rounding.py).
    paper, calm = _run(plant, reference, controller), _run(still, reference, controller)
    assert_close(calm.y, paper.y)
    # One kernel, one realisation: another chunking of the run gives the same bits.
    a, b = _run(sea, reference, controller, 1), _run(sea, reference, controller, 7)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.aux, b.aux)
    # And the sea does move the ship: its state departs from the calm run's.
    assert np.abs(a.y[-1, :6] - calm.y[-1, :6]).max() > 1e-4

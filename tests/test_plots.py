"""The figures: what they draw, for any number of coordinates."""

from __future__ import annotations

import numpy as np
import pytest

from eltrack import load_scenario, run_scenario
from eltrack.plots import plot_trajectory


@pytest.fixture(scope="module")
def short_run():
    return run_scenario(load_scenario("paper_usv", {"simulation.horizon": 1.0}))


def _curves(ax):
    return {line.get_label(): np.asarray(line.get_xydata()) for line in ax.get_lines()}


def test_the_trajectory_is_the_plane_of_the_first_two_coordinates(short_run):
    ds = short_run
    (ax,) = plot_trajectory(ds)[1]
    curves = _curves(ax)
    np.testing.assert_array_equal(curves["actual"][:, 0], ds.p.isel(coord=0).values)
    np.testing.assert_array_equal(curves["actual"][:, 1], ds.p.isel(coord=1).values)
    np.testing.assert_array_equal(curves["reference"][:, 1], ds.p_d.isel(coord=1).values)


def test_with_one_coordinate_the_trajectory_is_its_phase_portrait(short_run):
    # A plant with one coordinate (a pendulum, a single joint) has no plane of two
    # coordinates: the figure shows the coordinate against its rate.
    one = short_run.isel(coord=[2])
    (ax,) = plot_trajectory(one)[1]
    curves = _curves(ax)
    np.testing.assert_array_equal(curves["actual"][:, 0], one.p.isel(coord=0).values)
    np.testing.assert_array_equal(curves["actual"][:, 1], one.v.isel(coord=0).values)
    np.testing.assert_array_equal(curves["reference"][:, 1], one.p_d_dot.isel(coord=0).values)
    assert ax.get_ylabel().startswith(f"d{one.coord.values[0]}/dt")


def test_figures_a_result_cannot_have_are_not_left_from_an_earlier_run(short_run, tmp_path):
    from eltrack.plots import PAPER_FIGURES, figures_for, save_paper_figures

    save_paper_figures(short_run, tmp_path)
    # Every figure but the internal dynamics of a vessel steered by a point of it.
    assert figures_for(short_run) == [n for n in PAPER_FIGURES if n != "fig9_internal_dynamics"]
    assert len(list(tmp_path.glob("fig*.png"))) == len(PAPER_FIGURES) - 1
    pid = run_scenario(
        load_scenario("paper_usv", {"simulation.horizon": 1.0, "controller.kind": "pid"})
    )
    drawn = {p.stem for p in save_paper_figures(pid, tmp_path)}
    on_disk = {p.stem for p in tmp_path.glob("fig*")}
    assert on_disk == drawn and "fig5_C_hat" not in on_disk  # a PID has no Ĉ
    # Drawing some figures by name leaves the others alone (a campaign's figure tasks).
    save_paper_figures(short_run, tmp_path, ["fig5_C_hat"])
    assert {p.stem for p in tmp_path.glob("fig*")} == drawn | {"fig5_C_hat"}


def test_figures_name_units_and_say_when_a_run_stopped(short_run, tmp_path):
    from eltrack.plots import plot_positions, plot_velocities, save_paper_figures, stop_note

    _, axes = plot_positions(short_run)
    assert [ax.get_ylabel() for ax in axes] == ["x [m]", "y [m]", "psi [rad]"]
    _, axes = plot_velocities(short_run)
    assert [ax.get_ylabel() for ax in axes[:, 1]] == ["u [m/s]", "v [m/s]", "r [rad/s]"]
    stopped = run_scenario(
        load_scenario("paper_usv", {"simulation.horizon": 1.0, "controller.gamma_tau": 5e-3})
    )
    assert stop_note(short_run) is None
    assert stop_note(stopped) == f"run {stopped.attrs['status']}"  # each figure's suptitle
    assert save_paper_figures(stopped, tmp_path)
    # A run with one sample (stopped at t = 0) has nothing to draw.
    assert save_paper_figures(stopped.isel(time=[0]), tmp_path / "one") == []


def test_fig5_draws_each_entry_on_its_own_axis_with_its_unit(short_run):
    import xarray as xr

    from eltrack.plots import plot_C_hat

    ds = short_run
    _, axes = plot_C_hat(ds)
    # The ship: Ĉ1's 3 x 3 block at left, Ĉ2's at right, one curve per axis.
    assert axes.shape == (3, 6) and all(len(ax.get_lines()) == 1 for ax in axes.flat)
    for i in range(3):
        for j in range(3):
            np.testing.assert_array_equal(axes[i, j].get_lines()[0].get_ydata(),
                                          ds.C1_hat.values[:, i, j])  # fmt: skip
            np.testing.assert_array_equal(axes[i, 3 + j].get_lines()[0].get_ydata(),
                                          ds.C2_hat.values[:, i, j])  # fmt: skip
    # Ĉ1 in 1/s; Ĉ2[i, j] coordinate i's acceleration per unit of force j: m/s^2 per N is
    # 1/kg, m/s^2 per N m (x against the yaw moment) 1/(kg m), rad/s^2 per N m 1/(kg m^2).
    assert axes[1, 2].get_ylabel() == "Ĉ1[2,3] [1/s]"
    assert axes[0, 3].get_ylabel() == "Ĉ2[1,1] [1/kg]"
    assert axes[0, 5].get_ylabel() == "Ĉ2[1,3] [1/(kg m)]"
    assert axes[2, 3].get_ylabel() == "Ĉ2[3,1] [1/(kg m)]"
    assert axes[2, 5].get_ylabel() == "Ĉ2[3,3] [1/(kg m^2)]"
    t = np.linspace(0.0, 1.0, 5)
    four = xr.Dataset(
        {name: (("time", "row", "col"), np.random.default_rng(0).normal(size=(5, 4, 4)))
         for name in ("C1_hat", "C2_hat")},
        coords={"time": t},
    )  # fmt: skip
    # Beyond three coordinates, the diagonals: one column per estimate.
    _, axes = plot_C_hat(four)
    assert axes.shape == (4, 2)
    for col, name in enumerate(("C1_hat", "C2_hat")):
        for i in range(4):
            (line,) = axes[i, col].get_lines()
            assert line.get_label().endswith(f"[{i + 1},{i + 1}]")
            np.testing.assert_array_equal(line.get_ydata(), four[name].values[:, i, i])


def test_every_axis_of_every_figure_states_its_unit(short_run):
    import re

    from eltrack.plots import PAPER_FIGURES, figures_for

    unit = re.compile(r"\[[^\]]+\]$")
    for name, (draw, _) in PAPER_FIGURES.items():
        if name not in figures_for(short_run):
            continue
        _, axes = draw(short_run)
        for ax in np.ravel(axes):
            assert unit.search(ax.get_ylabel()), (name, ax.get_ylabel())
            if ax.get_subplotspec().is_last_row():
                assert unit.search(ax.get_xlabel()), (name, ax.get_xlabel())


def test_the_estimates_units_follow_the_coordinates(short_run):
    from eltrack.plots import estimate_units

    ship = estimate_units(short_run)
    # Ψ's bracket (eq. 16) is an acceleration: over x, y, psi one of m/s^2 and rad/s^2.
    assert ship["lambda_d"] == ship["W_hat_norm"] == "m/s^2, rad/s^2"
    assert ship["lambda_tau"] == "(m/s^2, rad/s^2) per (N, N m)"
    arm = run_scenario(load_scenario("arm2", {"simulation.horizon": 0.01}))
    units = estimate_units(arm)
    assert units["lambda_d"] == "rad/s^2" and units["lambda_tau"] == "rad/s^2 per N m"
    assert units["C2_hat[1,2]"] == "1/(kg m^2)"


def test_fig4_shows_the_start_up_peak_and_the_steady_forces(short_run):
    from eltrack.plots import plot_control

    ds = short_run
    _, axes = plot_control(ds)
    assert axes.shape == (3, 2)
    window = ds.time.values >= ds.attrs["late_start"]
    for j in range(3):
        force = ds.tau_actuator.isel(actuator=j).values
        np.testing.assert_array_equal(axes[j, 0].get_lines()[0].get_ydata(), force)
        # Right: the steady-state window alone, on a linear axis scaled to it.
        right = axes[j, 1].get_lines()[0]
        np.testing.assert_array_equal(right.get_xdata(), ds.time.values[window])
        assert axes[j, 1].get_yscale() == "linear"
        low, high = axes[j, 1].get_ylim()
        assert low <= force[window].min() and force[window].max() <= high
        assert high - low < 2 * (np.ptp(force[window]) + 1e-9)
    # The surge force's 1123 N at t = 0 is over a hundred times its steady level: symmetric
    # log at left. The sway force's peak is within its decade: linear.
    surge = np.abs(ds.tau_actuator.isel(actuator=0).values)
    assert surge.max() > 100 * np.median(surge[window])
    assert axes[0, 0].get_yscale() == "symlog"
    assert axes[1, 0].get_yscale() == "linear"


def test_fig8_names_the_units_its_norms_mix(short_run):
    from eltrack.plots import plot_tracking_error

    (ax,) = plot_tracking_error(short_run)[1]
    # (The unit on a line of its own where it is long.)
    assert " ".join(ax.get_ylabel().split()) == "error norm [m, rad | m/s, rad/s]"
    labels = [line.get_label() for line in ax.get_lines()]
    assert labels[:2] == ["‖z1‖ [m, rad]", "‖z2‖ [m/s, rad/s]"]
    z1 = np.linalg.norm(short_run.z1.values, axis=1)
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), np.maximum(z1, 1e-12))


def test_units_are_one_string_with_the_components_listed_beside(short_run, tmp_path):
    from eltrack import load_dataset, save_dataset
    from eltrack.result import component_units

    ds = short_run
    # xarray's own label reads `units` as one string: "[m, m, rad]", not a list's repr.
    line = ds.z1.plot.line(x="time")[0]
    assert " ".join(line.axes.get_ylabel().split()).endswith("[m, m, rad]")  # xarray wraps it
    line.axes.figure.clf()
    assert component_units(ds.z1, 3) == ["m", "m", "rad"]
    # A unit shared by every component is stated once; the list is kept beside it.
    arm = run_scenario(load_scenario("arm2", {"simulation.horizon": 0.1}))
    assert arm.p.attrs["units"] == "rad" and component_units(arm.p, 2) == ["rad", "rad"]
    # Through the file, and for a file of an earlier eltrack, whose list was under `units`.
    save_dataset(ds, tmp_path / "r.nc")
    again = load_dataset(tmp_path / "r.nc")
    assert component_units(again.tau_actuator, 3) == ["N", "N", "N m"]
    old = ds.z1.copy()
    old.attrs = {"units": ["m", "m", "rad"]}
    assert component_units(old, 3) == ["m", "m", "rad"]
    assert component_units(ds.z1, 2) == ["", ""]  # a list that does not fit: no units


def test_the_sweep_figure_explains_its_colours_and_styles_in_legends():
    from eltrack.studies.sweep import sweep

    base = load_scenario("paper_usv", {"simulation.horizon": 1.0})
    # 5e-3 stops the run within the second (the loop gain reaches 1): one red line.
    result = sweep(base, "controller.gamma_tau", [1e-3, 5e-3])
    assert [pt.metrics["status"] == "ok" for pt in result.points] == [True, False]
    _, axes = result.plot()
    left = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert "run stopped" in left and left.count("run stopped") == 1
    legend = axes[1].get_legend()
    assert legend.get_title().get_text() == "controller.gamma_tau"
    right = [t.get_text() for t in legend.get_texts()]
    assert right == ["0.001", "0.005", "|z|", "bound (27)", "window start"]
    # Each value's colour is its legend entry's.
    lines = {line.get_label(): line for line in axes[1].get_lines()}
    for handle, text in zip(legend.legend_handles[:2], right[:2], strict=True):
        assert handle.get_color() == lines[text].get_color()

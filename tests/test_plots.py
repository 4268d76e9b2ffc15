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
    from eltrack.plots import PAPER_FIGURES, save_paper_figures

    save_paper_figures(short_run, tmp_path)
    assert len(list(tmp_path.glob("fig*.png"))) == len(PAPER_FIGURES)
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


def test_fig5_draws_every_entry_up_to_three_coordinates_and_the_diagonal_beyond(short_run):
    import xarray as xr

    from eltrack.plots import plot_C_hat

    _, axes = plot_C_hat(short_run)
    assert [len(ax.get_lines()) for ax in axes] == [9, 9]
    t = np.linspace(0.0, 1.0, 5)
    four = xr.Dataset(
        {name: (("time", "row", "col"), np.random.default_rng(0).normal(size=(5, 4, 4)))
         for name in ("C1_hat", "C2_hat")},
        coords={"time": t},
    )  # fmt: skip
    _, axes = plot_C_hat(four)
    for ax, name in zip(axes, ("C1_hat", "C2_hat"), strict=True):
        lines = ax.get_lines()
        assert [line.get_label()[-5:] for line in lines] == [f"[{i},{i}]" for i in range(1, 5)]
        np.testing.assert_array_equal(lines[2].get_ydata(), four[name].values[:, 2, 2])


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

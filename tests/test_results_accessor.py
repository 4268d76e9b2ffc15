"""``ds.eltrack``: a result's metrics, figures and files from the Dataset itself."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from eltrack import compute_metrics, load_dataset, load_scenario, run_scenario


@pytest.fixture(scope="module")
def short_run():
    return run_scenario(load_scenario("paper_usv", {"simulation.horizon": 0.5}))


def test_metrics_are_compute_metrics(short_run):
    metrics = short_run.eltrack.metrics()
    expected = compute_metrics(short_run)
    # The same function of the same accumulators and series: equal, not only close.
    assert metrics == expected and metrics["rms_z1"] is not None


def test_plot_returns_the_figure_and_axes_it_drew(short_run):
    from matplotlib.figure import Figure

    fig, axes = short_run.eltrack.plot()
    assert isinstance(fig, Figure) and axes.shape == (3,)
    # The default is the position response: each coordinate against its reference.
    for ax, c in zip(axes, short_run.coord.values, strict=True):
        curves = {line.get_label(): line.get_ydata() for line in ax.get_lines()}
        np.testing.assert_array_equal(curves["actual"], short_run.p.sel(coord=c).values)
        np.testing.assert_array_equal(curves["reference"], short_run.p_d.sel(coord=c).values)
    _, by_file_name = short_run.eltrack.plot("fig8_tracking_error")
    _, by_short_name = short_run.eltrack.plot("tracking_error")
    np.testing.assert_array_equal(by_file_name[0].get_lines()[0].get_ydata(),
                                  by_short_name[0].get_lines()[0].get_ydata())  # fmt: skip


def test_plot_thins_long_series_unless_told_not_to(short_run):
    (ax,) = short_run.eltrack.plot("weight_norm", max_points=51)[1]
    assert len(ax.get_lines()[0].get_xdata()) == 51
    (ax,) = short_run.eltrack.plot("weight_norm", max_points=None)[1]
    assert len(ax.get_lines()[0].get_xdata()) == short_run.sizes["time"] == 501


def test_plot_refuses_a_figure_the_result_cannot_have(short_run):
    with pytest.raises(ValueError, match="no figure 'bode'; the figures are: trajectory"):
        short_run.eltrack.plot("bode")
    pid = run_scenario(load_scenario("paper_usv", {"simulation.horizon": 0.05,
                                                   "controller.kind": "pid"}))  # fmt: skip
    with pytest.raises(ValueError, match=r"fig5_C_hat: the result has no C1_hat, C2_hat \(pid\)"):
        pid.eltrack.plot("C_hat")


def test_save_writes_what_a_run_folder_holds(short_run, tmp_path):
    folder = short_run.eltrack.save(tmp_path / "run")
    assert folder == tmp_path / "run"
    again = load_dataset(folder / "results.nc")
    for name in short_run.data_vars:
        # float64 through NetCDF: the same bits.
        np.testing.assert_array_equal(again[name].values, short_run[name].values)
    assert (
        json.loads((folder / "metrics.json").read_text())["rms_z1"]
        == compute_metrics(short_run)["rms_z1"]
    )
    assert len(list(folder.glob("fig*.png"))) == 8 and len(list(folder.glob("fig*.svg"))) == 8
    bare = short_run.eltrack.save(tmp_path / "data", figures=False)
    assert sorted(p.name for p in bare.iterdir()) == ["metrics.json", "results.nc"]


def test_a_name_of_eltrack_that_brings_xarray_in_registers_the_accessor():
    # A fresh process: `import eltrack` alone imports no xarray (the command line's start);
    # the first name that does registers ds.eltrack.
    code = (
        "import eltrack, sys\n"
        "assert 'xarray' not in sys.modules\n"
        "eltrack.load_dataset\n"
        "import xarray as xr\n"
        "print(type(xr.Dataset().eltrack).__name__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)  # fmt: skip
    assert out.stdout.strip() == "ResultAccessor"

"""The command line: reproduce writes every file; bad input exits 2 with one named line."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from eltrack import load_dataset
from eltrack.cli import app
from eltrack.metrics import METRIC_NAMES

runner = CliRunner()

FIGURES = [
    "fig1_trajectory",
    "fig2_position",
    "fig3_velocity",
    "fig4_control_inputs",
    "fig5_C_hat",
    "fig6_lambda",
    "fig7_weight_norm",
    "fig8_tracking_error",
]


def _text(result) -> str:
    out = result.output
    with contextlib.suppress(ValueError, AttributeError):
        out += result.stderr
    return out


def test_reproduce_writes_every_file(tmp_path):
    out = tmp_path / "paper"
    result = runner.invoke(app, ["reproduce", "--out", str(out)])
    assert result.exit_code == 0, _text(result)
    for name in FIGURES:
        for ext in ("png", "svg"):
            path = out / f"{name}.{ext}"
            assert path.stat().st_size > 1000, path
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (*METRIC_NAMES, "status", "n_steps", "sim_wall_s"):
        assert key in metrics, key
    assert metrics["status"] == "ok" and metrics["n_steps"] == 100_000
    # The paper's mixed ‖z1‖ (2.5 mm and mrad together) and its parts as docs/metrics.md
    # states them: 2.0 mm of position, 1.5 mrad of heading.
    assert round(metrics["rms_z1"], 4) == 0.0025
    assert round(metrics["rms_z1_position"], 4) == 0.0020
    assert round(metrics["rms_z1_heading"], 4) == 0.0015
    ds = load_dataset(out / "results.nc")
    for var in (
        "eta",
        "nu",
        "p_d",
        "p_d_dot",
        "p_d_ddot",
        "tau",
        "tau_actuator",
        "z1",
        "z2",
        "C1_hat",
        "C2_hat",
        "W_hat",
        "lambda_tau",
        "lambda_d",
        "loop_gain",
    ):
        assert var in ds, var
    assert ds.time.values[-1] == pytest.approx(100.0)
    assert "[controller]" in ds.attrs["scenario"]
    # Units as stored in results.nc: the ship's x, y (m) and heading (rad), one string for
    # CF readers and plot labels, and the list per component.
    assert ds.z1.attrs["units"] == "m, m, rad"
    assert list(ds.z1.attrs["component_units"]) == ["m", "m", "rad"]
    assert list(ds.z2.attrs["component_units"]) == ["m/s", "m/s", "rad/s"]
    assert list(ds.p_d_dot.attrs["component_units"]) == ["m/s", "m/s", "rad/s"]
    assert list(ds.p_d_ddot.attrs["component_units"]) == ["m/s^2", "m/s^2", "rad/s^2"]
    assert list(ds.tau_actuator.attrs["component_units"]) == ["N", "N", "N m"]
    assert ds.tau.attrs["units"] == "N, N, N m"
    assert ds.loop_gain.attrs["units"] == "1" and "units" not in ds.C2_hat.attrs
    assert all(isinstance(ds[v].attrs.get("units", ""), str) for v in ds.variables)
    assert not list(out.glob(".*tmp")), "temporary files left behind"
    assert not (out / "INCOMPLETE").exists()
    assert "rms_z1" in result.output


def test_run_with_overrides_and_scenarios_listing(tmp_path):
    result = runner.invoke(app, ["scenarios"])
    assert result.exit_code == 0 and "paper_usv" in result.output
    out = tmp_path / "short"
    result = runner.invoke(
        app,
        [
            "run",
            "paper_usv",
            "--out",
            str(out),
            "--set",
            "simulation.horizon=2",
            "--set",
            "controller.sigma=0.2",
            "--no-figures",
        ],
    )
    assert result.exit_code == 0, _text(result)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n_steps"] == 2000
    assert "no figures (--no-figures)" in " ".join(_text(result).split())
    assert "sigma = 0.2" in load_dataset(out / "results.nc").attrs["scenario"]


def test_a_result_file_runs_its_scenario_again_bit_for_bit(tmp_path):
    import numpy as np

    first = tmp_path / "first"
    args = ["--set", "simulation.horizon=0.5", "--set", "controller.sigma=0.2"]
    result = runner.invoke(app, ["run", "paper_usv", "--out", str(first), *args, "--no-figures"])
    assert result.exit_code == 0, _text(result)
    again = tmp_path / "again"
    result = runner.invoke(
        app, ["run", str(first / "results.nc"), "--out", str(again), "--no-figures"]
    )
    assert result.exit_code == 0, _text(result)
    old, new = load_dataset(first / "results.nc"), load_dataset(again / "results.nc")
    assert set(old.data_vars) == set(new.data_vars)
    # The same compiled kernel on the same machine: the same bits.
    for name in old.variables:
        np.testing.assert_array_equal(old[name].values, new[name].values, err_msg=name)
    np.testing.assert_array_equal(old.attrs["accumulators"], new.attrs["accumulators"])
    assert old.attrs["scenario"] == new.attrs["scenario"]
    # --set applies on top of the result's scenario.
    short = tmp_path / "short"
    result = runner.invoke(app, ["run", str(first / "results.nc"), "--out", str(short),
                                 "--set", "simulation.horizon=0.25", "--no-figures"])  # fmt: skip
    assert result.exit_code == 0, _text(result)
    ds = load_dataset(short / "results.nc")
    assert ds.attrs["n_steps"] == 250 and "sigma = 0.2" in ds.attrs["scenario"]


def test_a_result_file_that_cannot_be_run_again_exits_2(tmp_path):
    import xarray as xr

    bare = tmp_path / "bare.nc"
    xr.Dataset({"a": ("x", [1.0, 2.0])}).to_netcdf(bare, engine="h5netcdf")
    result = runner.invoke(app, ["run", str(bare)])
    assert result.exit_code == 2 and "carries no scenario" in _text(result)
    text = tmp_path / "text.nc"
    text.write_text("not NetCDF")
    result = runner.invoke(app, ["run", str(text)])
    assert result.exit_code == 2 and "not a result eltrack can read" in _text(result)
    result = runner.invoke(app, ["run", str(tmp_path / "missing.nc")])
    assert result.exit_code == 2 and "file not found" in _text(result)
    assert "Traceback" not in _text(result)


def test_an_unknown_scenario_name_suggests_the_closest_built_in():
    result = runner.invoke(app, ["run", "paper_usvv"])
    assert result.exit_code == 2
    assert "did you mean 'paper_usv' or 'paper_usv_real'?" in _text(result)
    result = runner.invoke(app, ["compare", "usv_figure_8"])
    assert result.exit_code == 2 and "did you mean 'usv_figure_eight'" in _text(result)
    # Nothing close: the list of built-in names only.
    result = runner.invoke(app, ["run", "zzzz"])
    assert result.exit_code == 2 and "did you mean" not in _text(result)
    assert "built-in: arm2, paper_usv" in _text(result)


def test_version():
    from importlib.metadata import version

    import eltrack

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"eltrack {eltrack.__version__}"
    assert eltrack.__version__ == version("eltrack")  # the installed distribution's


def test_no_figures_writes_the_data_and_leaves_no_earlier_figure(tmp_path):
    # A folder that holds an earlier run's figures: without figures this run's folder must not
    # keep them beside data they were not drawn from.
    out = tmp_path / "run"
    out.mkdir()
    for name in FIGURES:
        (out / f"{name}.png").write_bytes(b"an earlier run's figure")
    args = ["run", "paper_usv", "--out", str(out), "--set", "simulation.horizon=0.2"]
    result = runner.invoke(app, [*args, "--no-figures"])
    assert result.exit_code == 0, _text(result)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "results.nc"]
    assert json.loads((out / "metrics.json").read_text())["n_steps"] == 200


def test_a_run_with_overrides_does_not_replace_the_scenarios_own_folder(tmp_path, monkeypatch):
    from eltrack.cli import _default_folder

    monkeypatch.chdir(tmp_path)
    args = ["run", "paper_usv", "--set", "simulation.horizon=0.5", "--set", "simulation.dt=0.01"]
    result = runner.invoke(app, [*args, "--no-figures"])
    assert result.exit_code == 0, _text(result)
    # Not out/paper_usv, where `reproduce` writes the paper's run.
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["paper_usv_horizon=0.5_dt=0.01"]
    assert _default_folder(Path("out"), "a", {}) == Path("out/a")
    assert _default_folder(Path("o"), "a", {"name": "a", "x.K1": [6, 6.5], "b": "c d/e"}) == Path(
        "o/a_K1=6,6.5_b=c-d-e"
    )
    many = {f"k{i}": 1.0 for i in range(40)}
    long = _default_folder(Path("o"), "a", many)
    assert len(long.name) == 89 and long != _default_folder(Path("o"), "a", {**many, "k39": 2.0})


def test_stopped_run_keeps_its_files_and_exits_1(tmp_path):
    out = tmp_path / "stopped"
    result = runner.invoke(
        app,
        [
            "run",
            "paper_usv",
            "--out",
            str(out),
            "--set",
            "simulation.horizon=2",
            "--set",
            "controller.gamma_tau=4e-3",
        ],
    )
    assert result.exit_code == 1, _text(result)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"].startswith("stopped at t = ") and "loop gain" in metrics["status"]
    assert (out / "results.nc").exists() and (out / "fig1_trajectory.png").exists()
    # Mid-run: the step after the last sample kept is named, with no word on the step size.
    last = load_dataset(out / "results.nc").time.values[-1]
    assert 0.0 < last < 2.0
    assert metrics["status"].endswith(
        f"in the RK4 step to t = {round(last / 1e-3 + 1) * 1e-3:.10g} s"
    )


def test_a_write_that_fails_ends_with_one_line_and_exit_1(tmp_path, monkeypatch):
    # A full disk, at the figures: the data file is whole, the folder marked incomplete (no
    # metrics.json saying "ok" beside figures that are not there), the command says so.
    import errno

    import eltrack.plots.paper

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(eltrack.plots.paper, "save_figure", full)
    out = tmp_path / "full"
    result = runner.invoke(app, ["run", "paper_usv", "--out", str(out),
                                 "--set", "simulation.horizon=0.5"])  # fmt: skip
    assert result.exit_code == 1, _text(result)
    text = " ".join(_text(result).split())
    assert "No space left on device" in text and "Traceback" not in text
    assert f"{out / 'INCOMPLETE'} marks the folder incomplete" in text
    assert load_dataset(out / "results.nc").attrs["status"] == "ok"
    assert (out / "INCOMPLETE").is_file() and not (out / "metrics.json").exists()


BAD = [
    (["--set", "controller.nonsense=1"], "controller.nonsense: unknown key"),
    (["--set", 'controller.sigma="high"'], "controller.sigma"),
    (["--set", "controller.K2=0"], "controller.K2"),
    (["--set", "controller.sigma=-0.35"], "controller.sigma"),
    (["--set", "simulation.dt=0"], "simulation.dt"),
    (["--set", "simulation.horizon=1.0005"], "simulation.horizon"),
    (["--set", "controller.C2_hat_init=[[1,2,3],[2,4,6],[0,0,1]]"], "C2_hat_init"),
    (["--set", "plant.initial_position=[nan, 0, 0]"], "plant.initial_position"),
    (["--set", "controller.gamma_d=inf"], "controller.gamma_d"),
    (["--set", "novalue"], "expected KEY=VALUE"),
    (["--set", "controller.rbf.nodes=1000000000"], "controller.rbf.nodes"),
    (
        ["--set", "simulation.horizon=1e7", "--set", "simulation.record_every=1"],
        "simulation.record_every: the recorded series would need",
    ),
    (["--out", "/dev/null/x", "--set", "simulation.horizon=1"], "--out /dev/null/x: cannot write"),
    (["--set", "simulation.horizon=1e308"], "is inf steps; at most 1e+12"),
    (["--set", "simulation.horizon=1", "--set", "simulation.dt=1e-320"], "simulation.horizon"),
    (["--set", "controller.rbf.seed=-1"], "controller.rbf.seed"),
    (["--set", "plant.initial_position[1]=0.5"], "a list is set whole"),
    (
        ["--set", "controller.rbf.position_box=[-1e308, 1e308]"],
        "RBF box: the bounds and the box's size must be finite",
    ),
]


@pytest.mark.parametrize(("args", "message"), BAD)
def test_bad_input_exits_2_with_one_named_line(args, message):
    result = runner.invoke(app, ["run", "paper_usv", *args])
    text = _text(result)
    assert result.exit_code == 2, text
    assert message in text
    assert "Traceback" not in text


@pytest.mark.parametrize(
    "command",
    [
        ["reproduce"],
        ["run", "paper_usv"],
        ["compare", "paper_usv"],
        ["sweep", "paper_usv", "--param", "controller.sigma", "--values", "0.1"],
        ["campaign", "examples/campaign_paper.toml"],
    ],
)
def test_an_empty_out_folder_is_refused_not_taken_for_the_working_directory(
    command, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, [*command, "--out", ""])
    assert result.exit_code == 2, _text(result)
    assert "an empty folder name" in _text(result) and "--out" in _text(result)
    assert list(tmp_path.iterdir()) == []


def test_bad_ship_parameter_files_exit_2(tmp_path):
    source = Path(__file__).parents[1] / "src/eltrack/plants/data/cybership2.toml"
    negative = tmp_path / "negative.toml"
    negative.write_text(source.read_text().replace("I_z = 1.76", "I_z = -100.0"))
    result = runner.invoke(app, ["run", "paper_usv", "--set", f"plant.parameters='{negative}'"])
    assert result.exit_code == 2 and "not positive definite" in _text(result)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(source.read_text().replace("m = 23.8", "m = [23.8]"))
    result = runner.invoke(app, ["run", "paper_usv", "--set", f"plant.parameters='{wrong}'"])
    assert result.exit_code == 2 and "not a number" in _text(result)
    assert "Traceback" not in _text(result)


def test_bad_files_exit_2(tmp_path):
    result = runner.invoke(app, ["run", str(tmp_path / "missing.toml")])
    assert result.exit_code == 2 and "file not found" in _text(result)
    result = runner.invoke(app, ["run", str(tmp_path)])
    assert result.exit_code == 2 and "is a folder, not a scenario file" in _text(result)
    bad = tmp_path / "broken.toml"
    bad.write_text("name = 'x'\n[controller\n")
    result = runner.invoke(app, ["run", str(bad)])
    assert result.exit_code == 2 and "malformed TOML" in _text(result)


def test_installed_command_exits_2_without_traceback(tmp_path):
    exe = Path(sys.executable).parent / "eltrack"
    proc = subprocess.run(
        [str(exe), "run", str(tmp_path / "none.toml")], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    assert "file not found" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout


PENDULUM = """
import os
import signal

import numpy as np

PRESSED = []


def inertia(p):
    return np.array([[0.5]])


def coriolis(p, v):
    return np.zeros((1, 1))


def gravity(p):
    return np.array([4.9 * np.sin(p[0])])


def disturbance(t):
    # The user presses Ctrl-C once the run is 1 s in.
    if t >= 1.0 and not PRESSED:
        PRESSED.append(t)
        os.kill(os.getpid(), signal.SIGINT)
    return np.zeros(1)
"""

PENDULUM_SCENARIO = """
name = "pendulum"
[plant]
kind = "python"
module = "{module}"
inertia = "inertia"
coriolis = "coriolis"
gravity = "gravity"
disturbance_function = "disturbance"
coordinates = ["theta"]
initial_position = [0.2]
[reference]
kind = "sinusoid"
offset = [0.2]
amplitude = [0.3]
angular_frequency = [1.0]
[controller]
kind = "ranb"
[controller.rbf]
nodes = 10
position_box = [-1.0, 1.0]
velocity_box = [-1.0, 1.0]
[simulation]
dt = 0.001
horizon = 3.0
record_every = 10
"""


def _interrupted_command(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    # The installed command, interrupted by SIGINT 1 s into its first run (sent by the
    # plant's own model, so the moment does not depend on the machine's speed).
    tmp_path.mkdir(exist_ok=True)
    module = tmp_path / "pendulum.py"
    module.write_text(PENDULUM)
    scenario = tmp_path / "pendulum.toml"
    scenario.write_text(PENDULUM_SCENARIO.format(module=module))
    exe = Path(sys.executable).parent / "eltrack"
    command = [str(exe), args[0], str(scenario), "--out", str(tmp_path / "out"), *args[1:]]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 130, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    return proc


def _stop_time(status: str) -> float:
    assert status.endswith(": interrupted"), status
    stop = float(status.removeprefix("stopped at t = ").split(" s:")[0])
    # The stretch of steps under way (a fiftieth of the 3001) ends the run.
    assert 1.0 <= stop < 1.0 + 3.0 / 50 + 1e-3
    return stop


def test_ctrl_c_during_a_run_writes_what_it_did_and_exits_130(tmp_path):
    proc = _interrupted_command(tmp_path, "run")
    out = tmp_path / "out"
    metrics = json.loads((out / "metrics.json").read_text())
    stop = _stop_time(metrics["status"])
    assert f"interrupted at t = {stop:g} s of 3 s" in proc.stderr
    ds = load_dataset(out / "results.nc")
    # The last step taken is the last sample kept.
    assert ds.time.values[-1] == ds.attrs["stop_time"] == pytest.approx(stop, abs=1e-6)
    assert ds.attrs["status"] == metrics["status"]
    assert all((out / f"{name}.png").exists() for name in FIGURES)
    assert not (out / "INCOMPLETE").exists()


def test_ctrl_c_during_compare_and_sweep_writes_the_runs_done(tmp_path):
    proc = _interrupted_command(tmp_path / "c", "compare", "--controllers", "ranb,pid")
    assert "interrupted during ranb, after 0 of 2 controllers" in proc.stderr
    runs = json.loads((tmp_path / "c/out/comparison.json").read_text())["runs"]
    assert [r["controller"] for r in runs] == ["ranb"]
    _stop_time(runs[0]["status"])
    assert (tmp_path / "c/out/comparison_z1.png").exists()
    proc = _interrupted_command(
        tmp_path / "s", "sweep", "--param", "controller.sigma", "--values", "0.05,0.1"
    )
    assert "interrupted at controller.sigma = 0.05, after 0 of 2 values" in proc.stderr
    points = json.loads((tmp_path / "s/out/sweep.json").read_text())["points"]
    assert [p["value"] for p in points] == [0.05]
    _stop_time(points[0]["status"])


# --- Ctrl-C while a run's folder is written, or while its kernel compiles ------------------

SHORT = ["--set", "simulation.horizon=1", "--set", "simulation.record_every=10"]


def _ctrl_c_after_the_first_figure(monkeypatch):
    """Press Ctrl-C once the first figure is drawn (between two files of the write)."""
    import signal

    from eltrack import report

    draw = report.save_paper_figures
    drawn = []

    def draw_then_press(ds, folder, names=None):
        paths = draw(ds, folder, names)
        drawn.append(names)
        if len(drawn) == 1:
            signal.raise_signal(signal.SIGINT)
        return paths

    monkeypatch.setattr(report, "save_paper_figures", draw_then_press)
    return drawn


def test_an_interrupted_write_is_marked_incomplete_and_a_rerun_replaces_it(tmp_path, monkeypatch):
    from eltrack import load_scenario, run_scenario
    from eltrack.interrupts import Interrupted
    from eltrack.report import INCOMPLETE, write_run_folder

    ds = run_scenario(
        load_scenario("paper_usv", {"simulation.horizon": 1.0, "simulation.record_every": 10})
    )
    out = tmp_path / "run"
    metrics, figures = write_run_folder(ds, out)
    complete = {p.name for p in out.iterdir()}
    assert complete == {"results.nc", "metrics.json"} | {
        f"{name}.{ext}" for name in FIGURES for ext in ("png", "svg")
    }
    assert sorted(figures) == sorted(
        out / name for name in complete if name.endswith((".png", ".svg"))
    )
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(metrics))

    drawn = _ctrl_c_after_the_first_figure(monkeypatch)
    with pytest.raises(Interrupted) as stop:
        write_run_folder(ds, out)
    # Stopped before the second figure: the earlier run's metrics.json, which would say
    # "ok" beside this write's files, is gone, and the mark says what happened.
    assert drawn == [("fig1_trajectory",)]
    assert [p.name for p in stop.value.result] == [
        "results.nc",
        "fig1_trajectory.png",
        "fig1_trajectory.svg",
    ]
    assert not (out / "metrics.json").exists()
    assert "Run the same command again" in (out / INCOMPLETE).read_text()
    assert load_dataset(out / "results.nc").attrs["status"] == "ok"

    monkeypatch.undo()
    write_run_folder(ds, out)
    assert {p.name for p in out.iterdir()} == complete


def test_ctrl_c_while_run_writes_its_folder_says_it_is_incomplete(tmp_path, monkeypatch):
    from eltrack import report

    out = tmp_path / "run"
    _ctrl_c_after_the_first_figure(monkeypatch)
    result = runner.invoke(app, ["run", "paper_usv", "--out", str(out), *SHORT])
    text = " ".join(_text(result).split())
    assert result.exit_code == 130, text
    assert f"interrupted while writing {out} before its next file: the folder is incomplete" in text
    assert f"({out / 'INCOMPLETE'} says so, and it has no metrics.json)" in text
    assert "run the same command again to replace it" in text
    assert (out / "INCOMPLETE").exists() and not (out / "metrics.json").exists()

    # A second Ctrl-C, raised in the middle of a file: the same, the file absent.
    def pressed_twice(ds, path):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "save_dataset", pressed_twice)
    result = runner.invoke(app, ["run", "paper_usv", "--out", str(out), *SHORT])
    assert result.exit_code == 130
    assert f"interrupted while writing {out}: the folder is incomplete" in " ".join(
        _text(result).split()
    )
    monkeypatch.undo()
    result = runner.invoke(app, ["run", "paper_usv", "--out", str(out), *SHORT])
    assert result.exit_code == 0, _text(result)
    assert not (out / "INCOMPLETE").exists()
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"


def test_ctrl_c_during_the_compilation_says_nothing_was_simulated(tmp_path, monkeypatch):
    from eltrack.sim import simulate

    def compiling(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(simulate, "compile_driver", compiling)
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", "paper_usv", "--out", str(out), *SHORT])
    assert result.exit_code == 130
    assert (
        "interrupted while the closed loop was being compiled: nothing was simulated or written"
        in " ".join(_text(result).split())
    )
    assert not out.exists()

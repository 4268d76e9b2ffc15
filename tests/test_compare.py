"""``compare`` and ``sweep``: the rows, the files, the theorem check, stopped runs, the CLI."""

from __future__ import annotations

import contextlib
import csv
import io
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from eltrack.cli import app
from eltrack.metrics import METRIC_NAMES
from eltrack.nn.rbf import RBFNetwork
from eltrack.scenario import ScenarioError, load_scenario
from eltrack.studies.compare import (
    CONTROLLERS,
    compare,
    comparison_scenario,
    comparison_scenarios,
    parse_controller_names,
)
from eltrack.studies.sweep import THEOREM_COLUMNS, parse_values, sweep

runner = CliRunner()
SHORT = {"simulation.horizon": 2.0, "simulation.record_every": 1}


def _text(result) -> str:
    out = result.output
    with contextlib.suppress(ValueError, AttributeError):
        out += result.stderr
    return out


@pytest.fixture(scope="module")
def comparison():
    # A PID whose derivative gain puts a pole at -1e5 rad/s: far outside RK4's stability
    # region at dt = 1 ms (|lambda dt| = 100 > 2.8), so that run must blow up and stop.
    sc = load_scenario("paper_usv", {**SHORT, "baselines.pid.Kd": 1e5})
    return compare(sc, "ranb,ranb_no_network,adaptive_backstepping,pid,sliding_mode_sign")


def test_controllers_are_the_law_its_ablations_and_the_baselines():
    sc = load_scenario("paper_usv")
    flags = {
        name: (cfg.adapt, cfg.use_network, cfg.use_psi)
        for name in ("ranb", "ranb_no_adapt", "ranb_no_network", "ranb_no_psi")
        for cfg in [comparison_scenario(sc, name).controller]
    }
    assert flags == {
        "ranb": (True, True, True),
        "ranb_no_adapt": (False, True, True),
        "ranb_no_network": (True, False, True),
        "ranb_no_psi": (True, True, False),
    }
    # Only the switch differs from the scenario's own law.
    base = sc.controller.model_dump()
    ablated = comparison_scenario(sc, "ranb_no_psi").controller.model_dump()
    assert {k for k in base if base[k] != ablated[k]} == {"use_psi"}
    kinds = {name: comparison_scenario(sc, name).controller.kind for name in CONTROLLERS}
    assert kinds["pid"] == "pid" and kinds["computed_torque"] == "computed_torque"
    assert comparison_scenario(sc, "sliding_mode_sign").controller.switching == "sign"
    assert comparison_scenario(sc, "sliding_mode_sat").controller.switching == "saturation"
    assert parse_controller_names(None) == list(CONTROLLERS)
    assert parse_controller_names(" pid, ranb ,pid") == ["pid", "ranb"]
    for nothing in (",", "", " , "):
        with pytest.raises(ScenarioError, match="names no controller"):
            parse_controller_names(nothing)
    with pytest.raises(ScenarioError, match="--controllers: unknown controller 'nope' \\(known"):
        parse_controller_names("pid,nope")
    with pytest.raises(ScenarioError, match="'ranb_no_pis'; did you mean 'ranb_no_psi'\\?"):
        parse_controller_names("ranb_no_pis")


def test_a_diverging_controller_is_a_row_with_its_status(comparison):
    rows = {r["controller"]: r for r in comparison.rows()}
    assert list(rows) == ["ranb", "ranb_no_network", "adaptive_backstepping", "pid",
                          "sliding_mode_sign"]  # fmt: skip
    assert rows["pid"]["status"].startswith("stopped at t = ")
    assert (
        "state not finite" in rows["pid"]["status"]
        or "control not finite" in (rows["pid"]["status"])
    )
    for name in ("ranb", "ranb_no_network", "adaptive_backstepping", "sliding_mode_sign"):
        assert rows[name]["status"] == "ok", name


def test_the_same_law_under_two_names_gives_the_same_row(comparison):
    rows = {r["controller"]: r for r in comparison.rows()}
    a, b = rows["ranb_no_network"], rows["adaptive_backstepping"]
    assert {k: a[k] for k in METRIC_NAMES} == {k: b[k] for k in METRIC_NAMES}


def test_rows_carry_the_metrics_of_their_run(comparison):
    # Cross-check the pipeline: with every sample recorded, rms_z1 and max_abs_tau_late from
    # the in-kernel accumulators equal a direct numpy evaluation of the Dataset.
    for run in comparison.runs:
        if run.status != "ok":
            continue
        ds = run.dataset
        late = ds.time.values >= float(ds.attrs["late_start"])
        z1 = np.linalg.norm(ds.z1.values[late], axis=1)
        assert run.metrics["rms_z1"] == pytest.approx(np.sqrt(np.mean(z1**2)), rel=1e-12)
        np.testing.assert_allclose(
            run.metrics["max_abs_tau_late"],
            np.max(np.abs(ds.tau_actuator.values[late]), axis=0),
            rtol=1e-14,
        )
        assert ds.attrs["controller"] == run.name
        # The fraction of steps the law adapted: from the recorded monitor for the paper's
        # law; none (null) for a controller that has no adaptation at all.
        adapting = run.metrics["adapting_fraction"]
        if run.name.startswith("ranb") or run.name == "adaptive_backstepping":
            assert adapting == pytest.approx(ds.adapting.values.mean(), abs=1e-3)
        else:
            assert adapting is None and np.isnan(ds.adapting.values).all()


def test_compare_writes_its_files(comparison, tmp_path):
    paths = comparison.write(tmp_path)
    for name in ("comparison.csv", "comparison.md", "comparison.json"):
        assert (tmp_path / name) in paths
    for name in ("comparison_z1", "comparison_forces"):
        for ext in ("png", "svg"):
            assert (tmp_path / f"{name}.{ext}").stat().st_size > 1000
    rows = list(csv.DictReader(io.StringIO((tmp_path / "comparison.csv").read_text())))
    assert [r["controller"] for r in rows] == [r.name for r in comparison.runs]
    header = rows[0].keys()
    for key in ("rms_z1", "rms_z1_position", "rms_z1_heading", "max_z1", "max_z1_all",
                "adapting_fraction", "status",
                "max_abs_tau_surge", "tv_tau_per_s_yaw", "lambda_tau_final"):  # fmt: skip
        assert key in header, key
    ranb = next(r for r in rows if r["controller"] == "ranb")
    assert float(ranb["rms_z1"]) == comparison.runs[0].metrics["rms_z1"]  # full precision
    smc = next(r for r in rows if r["controller"] == "sliding_mode_sign")
    assert smc["lambda_tau_final"] == ""  # a monitor the baseline does not have
    md = (tmp_path / "comparison.md").read_text()
    assert "| rms_z1 | rms_z1_position | rms_z1_heading | max_z1 |" in md
    for run in comparison.runs:
        assert md.count(f"| {run.name} |") == 2  # one row in each of the two tables
    data = json.loads((tmp_path / "comparison.json").read_text())
    assert [r["controller"] for r in data["runs"]] == [r.name for r in comparison.runs]


def test_a_controller_the_plant_has_no_model_for_is_a_row(tmp_path, monkeypatch):
    # A user's plant without a nominal model: computed torque does not apply to it.
    (tmp_path / "bare.py").write_text(
        "import dataclasses\nfrom eltrack import usv_plant\n\n"
        "def make():\n    return dataclasses.replace(usv_plant(), nominal=None)\n"
    )
    monkeypatch.chdir(tmp_path)
    sc = load_scenario(
        "paper_usv", {**SHORT, "plant": {"kind": "python", "module": "bare.py", "factory": "make"}}
    )
    result = compare(sc, ["computed_torque", "pid"])
    status = {r.name: r.status for r in result.runs}
    assert status["computed_torque"].startswith("not built: controller: plant 'usv' has no nominal")
    assert status["pid"] == "ok"
    assert result.runs[0].dataset is None
    assert all(result.rows()[0][k] is None for k in METRIC_NAMES)


def test_a_prepared_comparison_is_not_prepared_again(monkeypatch):
    # The command checks the controllers before it runs them and hands over what it checked:
    # each controller is then built once for its run, not again for the check.
    sc = load_scenario("paper_usv", {**SHORT, "simulation.horizon": 0.05})
    names = ["ranb", "pid"]
    prepared = comparison_scenarios(sc, names)
    direct = compare(sc, names)

    def unprepared(*args, **kwargs):
        raise AssertionError("prepared again")

    monkeypatch.setattr("eltrack.studies.compare.comparison_scenarios", unprepared)
    again = compare(sc, names, prepared=prepared)
    assert [r.name for r in again.runs] == names
    assert again.rows() == direct.rows()
    with pytest.raises(ValueError, match="prepared: holds no scenario for computed_torque"):
        compare(sc, ["ranb", "computed_torque"], prepared=prepared)


@pytest.mark.parametrize(
    ("gravity", "why"), [("raises", "raised RuntimeError: beyond the rail"), ("nan", "not finite")]
)
def test_a_model_that_fails_along_the_reference_makes_the_sliding_modes_rows(
    tmp_path, gravity, why
):
    # The switching gain's rule evaluates the nominal model along p_d(t), where this one
    # fails (r > 0.95 m): the sliding modes are rows that say so, the others run.
    from pathlib import Path

    root = Path(__file__).parents[1]
    module = tmp_path / "rail.py"
    module.write_text(
        (root / "examples/user_plant.py").read_text()
        + "\n\ndef rail(p):\n    if p[1] > 0.95:\n"
        + ("        raise RuntimeError('beyond the rail')\n" if gravity == "raises" else
           "        return np.array([np.nan, 0.0])\n")
        + "    return gravity(p)\n"
    )  # fmt: skip
    sc = load_scenario(
        root / "examples/user_plant.toml",
        {"plant.module": str(module), "plant.gravity": "rail", "simulation.horizon": 1.0,
         "reference.amplitude": [0.5, 0.3]},
    )  # fmt: skip
    from eltrack.studies.compare import comparison_scenarios

    _, _, built = comparison_scenarios(sc, ["pid", "sliding_mode_sat", "sliding_mode_sign"])
    for name in ("sliding_mode_sat", "sliding_mode_sign"):
        assert str(built[name]).startswith("baselines.sliding_mode.switching_gain: its rule")
        assert why in str(built[name])
    assert not isinstance(built["pid"], Exception)
    # A comparison without a sliding mode does not evaluate the rule at all.
    _, filled, _ = comparison_scenarios(sc, ["pid"])
    assert filled["sliding_mode"] == ["Lambda", "K"]
    if gravity == "raises":
        # Run once: the sliding modes are rows that say so, the PID runs (and meets the rail
        # itself, at about 0.48 s: a row of its own).
        status = {r.name: r.status for r in compare(sc, ["pid", "sliding_mode_sat"]).runs}
        assert status["sliding_mode_sat"] == f"not built: {built['sliding_mode_sat']}"
        assert status["pid"].startswith("stopped at t = 0.4"), status["pid"]


@pytest.mark.parametrize(
    ("override", "controller", "message"),
    [
        ({"baselines.sliding_mode.switching_gain": [1, 2]}, "sliding_mode_sat", "switching_gain"),
        ({"baselines.pid.input_scale": 0.0}, "pid", "input_scale"),
    ],
)
def test_a_wrong_baseline_value_is_bad_input_before_any_run(override, controller, message):
    sc = load_scenario("paper_usv", {**SHORT, **override})
    # Named where it is written: the baseline's table, not the [controller] it runs as.
    table = next(iter(override)).rsplit(".", 1)[0]
    with pytest.raises(ScenarioError, match=rf"^{controller}: {table}\.{message}"):
        compare(sc, ["ranb", controller], progress=lambda *a: pytest.fail("a run started"))


def test_the_terminal_table_shows_the_chattering_index_beside_accuracy(comparison):
    # At every width the chattering index sits next to the accuracy columns, with each run's
    # own value: sign switching's small error comes with a force that switches, on screen.
    from eltrack.tables import format_value

    def headers(table):
        return [str(c.header) for c in table.columns]

    for width in (80, None, 200):
        table = comparison.table(width)
        names = headers(table)
        at = names.index("tv_tau_per_s")
        assert names[at - 1] == "max_z1_all" and names[0] == "controller"
        assert names[-1] == "status"
        cells = list(table.columns[at]._cells)
        assert cells == [format_value(run.metrics["tv_tau_per_s"], 3) for run in comparison.runs]
    tv = {run.name: sum(run.metrics["tv_tau_per_s"] or [0.0]) for run in comparison.runs}
    assert tv["sliding_mode_sign"] > 10 * tv["ranb"]  # the column tells the switching law apart
    # Below 160 columns the per-actuator steady-state peak is left to comparison.md.
    assert "max_abs_tau_late" in headers(comparison.table(200))
    assert "max_abs_tau_late" not in headers(comparison.table(80))


def test_the_terminal_table_keeps_names_whole_on_a_narrow_terminal():
    from rich.console import Console

    from eltrack.result import short_status
    from eltrack.tables import rich_table

    names = ["ranb_no_adapt", "ranb_no_network", "ranb_no_psi", "adaptive_backstepping"]
    stop = "stopped at t = 0 s: loop gain |f| >= 1 (value 1.64) in the first RK4 step (to t = 1 s)"
    rows = [{"controller": n, "rms_z1": 0.0024962, "status": stop} for n in names]
    console = Console(width=40, record=True)
    console.print(rich_table(rows, ["controller", "rms_z1", "status"], "t", 3))
    text = console.export_text()
    assert all(name in text for name in names), text
    assert short_status(stop) == "stopped at t = 0 s: loop gain |f| >= 1"
    raised = "stopped at t = 1 s: a model raised between t = 1 s and 2 s (the run ...): E: x"
    assert short_status(raised) == "stopped at t = 1 s: a model raised"
    raised = "stopped at t = 1 s: a model raised in the RK4 step to t = 1.001 s: E: x"
    assert short_status(raised) == "stopped at t = 1 s: a model raised"
    raised = "stopped at t = 0 s: a model raised at the initial state: E: x"
    assert short_status(raised) == "stopped at t = 0 s: a model raised"
    assert short_status("ok") == "ok"


def test_cli_compare(tmp_path):
    out = tmp_path / "cmp"
    args = ["compare", "paper_usv", "--controllers", "pid,sliding_mode_sat", "--out", str(out),
            "--set", "simulation.horizon=1.0"]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, _text(result)
    assert (out / "comparison.csv").is_file() and (out / "comparison_z1.png").is_file()
    bad = runner.invoke(app, ["compare", "paper_usv", "--controllers", "pid,nope"])
    assert bad.exit_code == 2
    assert "--controllers: unknown controller 'nope'" in _text(bad)
    assert "Traceback" not in _text(bad)
    args = ["compare", "paper_usv", "--controllers", "pid", "--out", str(tmp_path / "b"),
            "--set", "baselines.pid.input_scale=0"]  # fmt: skip
    bad = runner.invoke(app, args)
    assert bad.exit_code == 2, _text(bad)
    assert (
        _text(bad).startswith("error: pid: baselines.pid.input_scale:")
        and not (tmp_path / "b").exists()
    )


# --- sweep -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sigma_sweep():
    return sweep(load_scenario("paper_usv", SHORT), "controller.sigma", [0.02, 0.35])


def test_theorem_check_matches_an_independent_evaluation(sigma_sweep):
    # Recompute Δ(σ) of eq. (26) from the recorded estimates with the network's own numpy
    # features: λ̂_τ |τ| + Ŵᵀh(Z) + λ̂_d, then the bound of eq. (27) and |z| = |[z1; z2]|.
    for pt in sigma_sweep.points:
        ds, cfg = pt.dataset, pt.scenario.controller
        net = cfg.rbf.build(3)
        assert isinstance(net, RBFNetwork)
        Z = np.concatenate([ds.p.values, ds.v.values], axis=1)
        h = np.array([net.features(z) for z in Z])
        bracket = (
            ds.lambda_tau.values * np.linalg.norm(ds.tau.values, axis=1)
            + np.sum(ds.W_hat.values * h, axis=1)
            + ds.lambda_d.values
        )
        np.testing.assert_allclose(ds.robust_gain.values, bracket, rtol=1e-10, atol=1e-14)
        late = ds.time.values >= float(ds.attrs["late_start"])
        bound = np.sqrt(cfg.sigma * bracket[late] / 6.0)
        z = np.hypot(np.linalg.norm(ds.z1.values[late], axis=1),
                     np.linalg.norm(ds.z2.values[late], axis=1))  # fmt: skip
        th = pt.theorem
        assert th["sigma"] == cfg.sigma and th["lambda_min_K"] == 6.0
        assert th["z_late_max"] == pytest.approx(z.max(), rel=1e-12)
        assert th["bound_late_mean"] == pytest.approx(bound.mean(), rel=1e-9)
        assert th["bound_late_max"] == pytest.approx(bound.max(), rel=1e-9)
        assert th["within_bound_fraction"] == pytest.approx(np.mean(z <= bound))
    assert set(THEOREM_COLUMNS) <= set(sigma_sweep.rows()[0])


def test_sweep_writes_its_files(sigma_sweep, tmp_path):
    sigma_sweep.write(tmp_path)
    rows = list(csv.DictReader(io.StringIO((tmp_path / "sweep.csv").read_text())))
    assert [float(r["controller.sigma"]) for r in rows] == [0.02, 0.35]
    assert {"rms_z1", "rms_z1_position", "z_late_max", "bound_late_max", "status"} <= set(rows[0])
    assert (tmp_path / "sweep.png").stat().st_size > 1000
    assert (tmp_path / "sweep.svg").is_file()
    assert "| 0.35 |" in (tmp_path / "sweep.md").read_text()


def test_sweep_of_a_baseline_has_no_theorem_columns():
    sc = load_scenario("paper_usv", {**SHORT, "controller.kind": "pid"})
    result = sweep(sc, "controller.Kp", [100.0, 361.0])
    assert not result.has_theorem
    assert "z_late_max" not in result.columns()
    # A stiffer loop tracks tighter: the linear steady state scales like 1/Kp.
    rms = [pt.metrics["rms_z1"] for pt in result.points]
    assert rms[1] < rms[0]


def test_parse_values():
    assert parse_values("0.1, 0.35,1") == [0.1, 0.35, 1]
    assert parse_values("[5.0, 0.0, 1.0],[6.0, 0.0, 1.0]") == [[5.0, 0.0, 1.0], [6.0, 0.0, 1.0]]
    assert parse_values("sign,saturation") == ["sign", "saturation"]
    assert parse_values("true,false") == [True, False]
    # Words mixed with numbers: the numbers stay numbers (an error then names the word).
    assert parse_values("0.1,abc") == [0.1, "abc"]
    with pytest.raises(ScenarioError, match="--values"):
        parse_values(" ")


def test_cli_sweep(tmp_path):
    out = tmp_path / "sw"
    args = ["sweep", "paper_usv", "--param", "controller.sigma", "--values", "0.1,0.35",
            "--out", str(out), "--set", "simulation.horizon=1.0"]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, _text(result)
    assert (out / "sweep.csv").is_file() and (out / "sweep.png").is_file()
    assert "and the sweep figure" in " ".join(_text(result).split())
    # Every run stopped at its initial state: nothing to draw, and the earlier figure goes.
    args = ["sweep", "paper_usv", "--param", "controller.lambda_tau_init", "--values", "1e6,2e6",
            "--out", str(out), "--set", "simulation.horizon=1.0"]  # fmt: skip
    result = runner.invoke(app, args)
    assert "no figure (no run has a sample to draw)" in " ".join(_text(result).split())
    assert not (out / "sweep.png").exists() and not (out / "sweep.svg").exists()
    for bad_args, message in (
        (["--param", "controller.sigma", "--values", "-1"], "controller.sigma"),
        (["--param", "controller.nope", "--values", "1"], "controller.nope: unknown key"),
        (["--param", "controller.sigma.", "--values", "1"], "--param controller.sigma.: malformed"),
        (
            ["--param", "controller.sigma", "--values", "0.1", "--set", "controller.sigma=0.2"],
            "--set controller.sigma: the sweep varies this key (--param)",
        ),
    ):
        bad = runner.invoke(app, ["sweep", "paper_usv", *bad_args])
        assert bad.exit_code == 2, _text(bad)
        assert message in _text(bad) and "Traceback" not in _text(bad)


def test_unstated_baseline_gains_follow_the_rule_for_the_scenarios_own_gains(tmp_path):
    from eltrack.controllers.gain_rules import input_scale, matched_pid_gains
    from eltrack.controllers.sliding_mode import switching_gain_rule
    from eltrack.studies.compare import matched_baselines

    paper = load_scenario("paper_usv").to_toml()
    text = paper.split("[baselines")[0]  # the paper's scenario without its baseline tables
    text += "\n[baselines.computed_torque]\nKp = 50.0\n"
    path = tmp_path / "no_tables.toml"
    path.write_text(text)
    sc = load_scenario(path, {"controller.K1": 10.0, "controller.K2": 40.0})
    baselines, filled = matched_baselines(sc)
    assert baselines.pid.model_dump(include={"Kp", "Ki", "Kd"}) == matched_pid_gains(10, 40)
    assert baselines.computed_torque.Kp == 50.0  # stated: kept
    assert baselines.computed_torque.Kd == 50.0 and filled["computed_torque"] == ["Kd"]
    assert (baselines.sliding_mode.Lambda, baselines.sliding_mode.K) == (10.0, 40.0)
    plant, reference, _ = sc.build()
    B = input_scale("nominal", plant.nominal_inverse_inertia, 3)
    eta, _ = switching_gain_rule(plant.nominal, reference, B, 100.0, 10.0)
    np.testing.assert_allclose(baselines.sliding_mode.switching_gain, eta, rtol=1e-12)
    # Overrides keep the distinction between stated and unstated keys.
    again = matched_baselines(sc.with_overrides({"simulation.horizon": 100.0}))[1]
    assert again == filled
    # The paper's file states every gain: nothing is filled in.
    assert not any(matched_baselines(load_scenario("paper_usv"))[1].values())
    # The scenario as results.nc stores it (to_toml) keeps the distinction too: reloaded, it
    # compares with the same gains, not with the defaults written out.
    copy = tmp_path / "stored.toml"
    copy.write_text(sc.to_toml())
    reloaded = load_scenario(copy)
    assert reloaded == sc
    assert matched_baselines(reloaded) == (baselines, filled)


def test_with_overrides_keeps_the_kind_of_a_programmatic_section():
    from eltrack.scenario import PidControllerConfig, Scenario

    sc = Scenario(controller=PidControllerConfig(Kp=3.0))
    again = sc.with_overrides({"simulation.horizon": 2.0})
    assert again.controller == sc.controller and again.simulation.horizon == 2.0


def test_sweep_keeps_list_values_whole_and_names_its_steps(tmp_path):
    sc = load_scenario("paper_usv", {"simulation.horizon": 0.5})
    result = sweep(sc, "controller.K1", [6.0, [6.0, 6.0, 4.0], [[6, 0, 0], [0, 6, 0], [0, 0, 6]]])
    rows = list(csv.DictReader(io.StringIO(result.to_csv())))
    assert [json.loads(r["controller.K1"]) for r in rows] == [
        6.0, [6.0, 6.0, 4.0], [[6, 0, 0], [0, 6, 0], [0, 0, 6]]
    ]  # fmt: skip
    # A scalar K1 = 6 and the matrix 6 I are the same law.
    assert rows[0]["rms_z1"] == rows[2]["rms_z1"] != rows[1]["rms_z1"]
    steps = sweep(sc, "simulation.horizon", np.array([0.25, 0.5]))  # numpy values, as numbers
    assert [pt.value for pt in steps.points] == [0.25, 0.5]
    assert "(T and dt as each row sets them)" in steps.to_markdown()
    assert "(T = 0.5 s, dt = 0.001 s)" in result.to_markdown()
    written = steps.write(tmp_path, figures=False)
    assert json.loads((tmp_path / "sweep.json").read_text()) and len(written) >= 3


def test_a_chattering_law_is_told_from_the_others_by_its_total_variation():
    from eltrack.studies.comparison import _chattering

    # The paper run's figures: the laws' forces vary at 0.3-0.4 N/s, the sign switching's at
    # thousands.
    assert _chattering({0: 0.38, 1: 0.39, 2: 0.35, 3: 2900.0, 4: 0.0}) == {3}
    assert _chattering({0: 0.38, 1: 3.0, 2: 0.35}) == set()  # eight times: not chattering
    assert _chattering({0: 1.0, 1: 1e4}) == set()  # two runs: no median to speak of


def test_a_comparison_with_nothing_to_draw_leaves_no_earlier_figures(tmp_path):
    sc = load_scenario("paper_usv", {**SHORT, "controller.lambda_tau_init": 1e6})
    result = compare(sc, ["ranb"])
    assert result.runs[0].dataset.sizes["time"] == 0  # stopped at its initial state
    for ext in ("png", "svg"):
        (tmp_path / f"comparison_z1.{ext}").write_text("an earlier comparison's")
    written = result.write(tmp_path)
    assert not list(tmp_path.glob("comparison_*.png")) and not list(tmp_path.glob("*.svg"))
    assert {p.name for p in written} == {"comparison.csv", "comparison.md", "comparison.json"}

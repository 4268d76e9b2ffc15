"""The registry of controller kinds: a kind defined here, in one file, runs through the scenario,
``run_scenario``, the CLI's ``run`` and ``compare``; the layouts of the paper's law."""

from __future__ import annotations

from typing import Literal

import numpy as np
import pytest
from numba import njit
from pydantic import field_validator
from typer.testing import CliRunner

import eltrack
from eltrack._jit.linalg import matvec_at
from eltrack.cli import app
from eltrack.controllers.base import MONITORS, Controller
from eltrack.controllers.gain_rules import input_scale_for, matched_pd_gains
from eltrack.controllers.layout import Layout
from eltrack.controllers.ranb_params import params_layout, state_layout, work_layout
from eltrack.controllers.registry import (
    ControllerConfig,
    ControllerKind,
    Gain,
    controller_kind,
    controller_kinds,
    positive_gain,
    register,
    unregister,
)
from eltrack.nn.rbf import RBFNetwork, padded_nodes
from eltrack.scenario import ScenarioError, load_scenario
from eltrack.status import OK
from eltrack.studies.compare import CONTROLLERS, compare

runner = CliRunner()
SHORT = {"simulation.horizon": 0.5, "simulation.record_every": 1}


# --- a baseline in one file: kernel, table, declaration --------------------------------------


@njit(cache=True)
def toy_pd_kernel(t, p, v, ref, cs, params, work, tau, cs_dot, out):
    """tau = B (p_d'' - Kd (v - p_d') - Kp (p - p_d)); params = [n, Kp, Kd, B (n x n)]."""
    n = int(params[0])
    for i in range(n):
        out[i] = p[i] - ref[i]
        out[n + i] = v[i] - ref[n + i]
        work[i] = ref[2 * n + i] - params[2] * out[n + i] - params[1] * out[i]
    matvec_at(params, 3, work, 0, tau, 0, n)
    for j in range(len(MONITORS)):
        out[2 * n + j] = np.nan
    out[2 * n + len(MONITORS)] = 0.0
    return OK


class ToyPdConfig(ControllerConfig):
    """PD with acceleration feed-forward through the nominal inertia."""

    kind: Literal["toy_pd"] = "toy_pd"
    Kp: Gain = 4.0
    Kd: Gain = 4.0

    _check = field_validator("Kp", "Kd")(positive_gain)

    def build(self, plant):
        B = input_scale_for("nominal", plant)
        params = np.concatenate([[plant.n, self.Kp, self.Kd], B.ravel()])
        return Controller("toy_pd", plant.n, params, toy_pd_kernel, np.zeros(0), plant.n)


TOY = ControllerKind(ToyPdConfig, "a PD law for the test", gain_rule=matched_pd_gains)


@pytest.fixture
def toy():
    register(TOY)
    yield TOY
    unregister("toy_pd")


def test_a_registered_kind_runs_from_a_scenario_and_its_force_is_its_law(toy):
    sc = load_scenario("paper_usv", {**SHORT, "controller.kind": "toy_pd", "controller.Kp": 9.0})
    assert isinstance(sc.controller, ToyPdConfig) and sc.controller.Kp == 9.0
    # Written out and read back, the scenario keeps its kind (the results' attribute).
    assert eltrack.Scenario.model_validate(sc.model_dump()) == sc
    ds = eltrack.run_scenario(sc)
    assert ds.attrs["status_code"] == OK and ds.attrs["n_steps"] == 500
    plant, reference, _ = sc.build()
    # The force at t = 0 from the law's equation with numpy, against the compiled run.
    p0, v0 = plant.initial_state[:3], plant.initial_state[3:6]
    pd, vd, ad = reference.sample(np.array([0.0]))[0]
    B = np.linalg.inv(plant.nominal_inverse_inertia)
    expected = B @ (ad - 4.0 * (v0 - vd) - 9.0 * (p0 - pd))
    np.testing.assert_allclose(ds.tau.values[0], expected, rtol=1e-12)


def test_a_registered_kind_runs_through_the_cli(toy, tmp_path):
    import xarray as xr

    out = tmp_path / "run"
    args = ["run", "paper_usv", "--out", str(out), "--set", "controller.kind=toy_pd",
            "--set", "simulation.horizon=0.5"]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    with xr.open_dataset(out / "results.nc") as ds:
        assert ds.attrs["status_code"] == OK
        assert 'kind = "toy_pd"' in ds.attrs["scenario"]


def test_a_registered_baseline_is_a_row_of_compare_with_gains_by_its_rule(toy, tmp_path):
    assert "toy_pd" in CONTROLLERS and controller_kinds()[-1] is TOY
    sc = load_scenario("paper_usv", {**SHORT, "controller.K1": 2.0, "controller.K2": 3.0})
    result = compare(sc, ["ranb", "toy_pd"])
    assert [run.name for run in result.runs] == ["ranb", "toy_pd"]
    assert result.runs[1].status == "ok" and result.runs[1].dataset is not None
    # Unstated gains follow the kind's rule for the scenario's own K1, K2.
    table = result.baselines.table("toy_pd")
    assert (table.Kp, table.Kd) == (1.0 + 2.0 * 3.0, 2.0 + 3.0)
    assert result.filled["toy_pd"] == ["Kp", "Kd"]
    assert "`toy_pd`: Kp = 7, Kd = 5 (by the rule: Kp, Kd)" in result.to_markdown()
    # A stated gain is kept: [baselines.toy_pd] in a scenario file.
    path = tmp_path / "s.toml"
    path.write_text("[simulation]\nhorizon = 0.5\n\n[baselines.toy_pd]\nKp = 50.0\n")
    stated = compare(load_scenario(path), ["toy_pd"]).baselines.table("toy_pd")
    assert (stated.Kp, stated.Kd) == (50.0, 33.0)
    args = ["compare", "paper_usv", "--controllers", "toy_pd", "--out", str(tmp_path / "cmp"),
            "--set", "simulation.horizon=0.5"]  # fmt: skip
    cli = runner.invoke(app, args)
    assert cli.exit_code == 0, cli.output
    assert "toy_pd" in (tmp_path / "cmp" / "comparison.csv").read_text()


def test_an_unknown_kind_suggests_the_nearest(toy):
    with pytest.raises(
        ScenarioError, match=r"controller: unknown kind 'toy_dp'; did you mean 'toy_pd'\?"
    ):
        load_scenario("paper_usv", {"controller.kind": "toy_dp"})
    with pytest.raises(
        ScenarioError, match=r"baselines.toy_pd.Kpp: unknown key; did you mean 'Kp'\?"
    ):
        load_scenario("paper_usv", {"baselines.toy_pd.Kpp": 1.0})
    unregister("toy_pd")
    with pytest.raises(ScenarioError, match="unknown kind 'toy_pd'"):
        load_scenario("paper_usv", {"controller.kind": "toy_pd"})
    with pytest.raises(ValueError, match="unknown kind 'toy_pd'"):
        controller_kind("toy_pd")


def test_a_kind_or_a_row_is_registered_once(toy):
    with pytest.raises(ValueError, match="registered already"):
        register(TOY)

    class Other(ToyPdConfig):
        kind: Literal["toy_other"] = "toy_other"

    from eltrack.controllers.registry import Variant

    clash = ControllerKind(Other, "clash", variants=(Variant("pid", "a second pid row"),))
    with pytest.raises(ValueError, match="comparison row 'pid' is taken"):
        register(clash)
    assert "toy_other" not in {k.name for k in controller_kinds()}


# --- layouts ----------------------------------------------------------------------------------


def test_a_layout_packs_and_unpacks_by_name():
    layout = Layout([("a", ()), ("M", (2, 3)), ("w", (4,))])
    assert layout.size == 11 and layout.offsets == {"a": 0, "M": 1, "w": 7}
    M = np.arange(6.0).reshape(2, 3)
    vec = layout.pack({"a": 5.0, "M": M, "w": [1, 2, 3, 4]})
    np.testing.assert_array_equal(vec, [5.0, *range(6), 1, 2, 3, 4])
    rows = np.vstack([vec, 2 * vec])
    blocks = layout.unpack(rows)
    np.testing.assert_array_equal(blocks["M"][1], 2 * M)
    assert blocks["a"].shape == (2,) and blocks["w"].shape == (2, 4)
    assert layout.constants("P_") == {"P_A": 0, "P_M": 1, "P_W": 7, "P_SIZE": 11}
    with pytest.raises(ValueError, match="needs 4 entries"):
        layout.pack({"a": 1.0, "M": M, "w": [1, 2]})
    with pytest.raises(ValueError, match="missing blocks"):
        layout.pack({"a": 1.0})


def test_the_laws_vectors_follow_their_layouts():
    # The builder's vectors, read back by the layouts, hold what was given: the kernel's
    # offsets come from the same layouts (tests/test_ranb.py checks the law's numbers).
    n, q = 3, 5
    rng = np.random.default_rng(1)
    network = RBFNetwork(rng.normal(size=(q, 2 * n)), np.full(q, 2.0))
    C2 = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    ctrl = eltrack.ranb_controller(n, network, K1=[1.0, 2.0, 3.0], C2_hat_init=C2, sigma=0.2,
                                   W_hat_init=0.5, lambda_d_init=0.25)  # fmt: skip
    params = params_layout(n, q).unpack(ctrl.params)
    np.testing.assert_array_equal(params["K1"], np.diag([1.0, 2.0, 3.0]))
    assert (params["n"], params["q"], params["sigma"]) == (n, q, 0.2)
    np.testing.assert_array_equal(params["centers"][:, :q], network.centers.T)
    assert params["centers"].shape == (2 * n, padded_nodes(q))
    np.testing.assert_allclose(params["C2_init_inverse"], np.linalg.inv(C2), rtol=1e-12)
    state = state_layout(n, q).unpack(ctrl.initial_state)
    np.testing.assert_array_equal(state["C2_hat"], C2)
    assert state["lambda_d"] == 0.25 and np.all(state["W_hat"] == 0.5)
    np.testing.assert_array_equal(params["initial_state"], ctrl.initial_state)
    assert ctrl.work_size == work_layout(n, q).size == 6 * n + 5 * n * n + 1 + padded_nodes(q)
    blocks = ctrl.unpack_state(ctrl.initial_state[None, :])
    assert list(blocks) == list(state_layout(n, q).shapes)
    np.testing.assert_array_equal(blocks["C2_hat"][0], C2)

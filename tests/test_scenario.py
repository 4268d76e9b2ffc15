"""Scenario files: the built-in paper scenario, overrides, round trips, validation errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eltrack.scenario import (
    Scenario,
    ScenarioError,
    builtin_scenarios,
    load_scenario,
    parse_overrides,
)


def test_paper_scenario_holds_the_paper_and_notes_values(paper_scenario):
    s = paper_scenario
    assert s.plant.kind == "usv" and s.plant.mass_factor == 1.2
    assert s.plant.initial_position == [5.0, 0.0, math.pi / 2]
    assert s.controller.K1 == 6.0 and s.controller.K2 == 27.0 and s.controller.sigma == 0.35
    assert s.controller.Gamma_W == 7.0 and s.controller.gamma_tau == 1e-3
    assert s.controller.rbf.nodes == 50 and s.controller.rbf.width == 3.0
    assert s.simulation.dt == 1e-3 and s.simulation.horizon == 100.0
    plant, reference, controller = s.build()
    np.testing.assert_allclose(
        controller.initial_state[9:18], plant.nominal_inverse_inertia.ravel()
    )
    assert "paper_usv" in builtin_scenarios()


def test_toml_round_trip(paper_scenario, tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text(paper_scenario.to_toml())
    assert load_scenario(path) == paper_scenario


def test_overrides_parse_toml_values():
    assert parse_overrides(["controller.sigma=0.1", "a.b=[1, 2]", "x=true", "name=hello"]) == {
        "controller.sigma": 0.1,
        "a.b": [1, 2],
        "x": True,
        "name": "hello",
    }
    s = load_scenario(
        "paper_usv", parse_overrides(["controller.sigma=0.1", "simulation.horizon=10"])
    )
    assert s.controller.sigma == 0.1 and s.simulation.horizon == 10.0
    # What starts like a list, a table or a string and does not parse is a typo, not a word.
    with pytest.raises(ScenarioError, match=r"--set controller.K1: '\[6, 6' is not a TOML value"):
        parse_overrides(["controller.K1=[6, 6"])
    with pytest.raises(ScenarioError, match="holds more than one value"):
        parse_overrides(["controller.sigma=0.1\nx = 2"])


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"controller.bogus": 1}, "controller.bogus: unknown key"),
        ({"controller.sigma": "abc"}, "controller.sigma"),
        ({"controller.sigma": 0.0}, "controller.sigma"),
        ({"controller.sigma": -0.1}, "controller.sigma"),
        ({"controller.K1": -6.0}, "controller.K1"),
        ({"controller.K2": [27.0, -1.0, 27.0]}, "controller.K2"),
        ({"simulation.dt": 0.0}, "simulation.dt"),
        ({"simulation.dt": -1e-3}, "simulation.dt"),
        ({"simulation.horizon": float("nan")}, "simulation.horizon"),
        ({"plant.mass_factor": float("nan")}, "plant.mass_factor"),
        (
            {"controller.kind": "nonsense"},
            "unknown kind 'nonsense' (the kinds: 'ranb', 'pid', 'computed_torque', 'sliding_mode')",
        ),
        ({"reference.kind": "x"}, "reference: unknown kind 'x' (the kinds: 'circle', "),
        (
            {"controller.lambda_tau_init": -1.0},
            "controller.lambda_tau_init: Input should be greater",
        ),
        ({"controller.lambda_d_init": -5.0}, "controller.lambda_d_init: Input should be greater"),
        # A value of several allowed shapes: the message is the shape's own, not the first
        # alternative's ("should be 'nominal'" for a matrix with a NaN).
        ({"controller.K1": float("nan")}, "controller.K1: Input should be a finite number"),
        ({"controller.K1": [6.0, float("inf"), 6.0]}, "controller.K1.1: Input should be a finite"),
        (
            {"controller.C2_hat_init": [[float("nan"), 0, 0], [0, 1, 0], [0, 0, 1]]},
            "controller.C2_hat_init.0.0: Input should be a finite number",
        ),
        ({"simulation.record_every": 2**64}, "simulation.record_every: Input should be less"),
        # A value no alternative takes: each says what it would have taken.
        (
            {"controller.C2_hat_init": "zero"},
            "controller.C2_hat_init: Input should be 'nominal' or a valid list (got 'zero')",
        ),
        ({"name": "/tmp/elsewhere"}, "name: must be a plain name"),
        ({"name": ".."}, "name: must be a plain name"),
    ],
)
def test_bad_values_name_their_key(overrides, message):
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_scenario("paper_usv", overrides)


def test_a_section_set_whole_as_a_table_keeps_its_kind():
    # `--set 'controller={sigma=0.1}'`: the table replaces the section (its other keys take
    # their defaults), and the section keeps its kind, the tag of its union.
    panda = load_scenario("urdf_panda", {"controller": {"sigma": 0.2}, "plant": {"urdf": "panda"}})
    assert (panda.controller.kind, panda.controller.sigma) == ("ranb", 0.2)
    assert panda.plant.kind == "urdf"
    paper = load_scenario("paper_usv")
    replaced = paper.with_overrides({"reference": {"radius": 3.0}})
    assert replaced.reference.kind == "circle" and replaced.reference.radius == 3.0
    switched = paper.with_overrides({"controller": {"kind": "pid"}})
    assert switched.controller.kind == "pid"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"simulation.horizon": 1.0005, "simulation.dt": 0.001}, "simulation.horizon"),
        (
            {"controller.C2_hat_init": [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0, 0, 1.0]]},
            "C2_hat_init is singular",
        ),
        ({"controller.K1": [6.0, 6.0]}, "controller.K1"),
        ({"plant.parameters": "/nonexistent/ship.toml"}, "plant"),
        ({"plant.parameters": __file__}, "plant.parameters: .*not a TOML file of ship parameters"),
        # Finite factors whose model overflows: named before any run, not a stopped run.
        ({"plant.mass_factor": 1e308}, "plant: the usv plant's parameters are not finite"),
    ],
)
def test_inconsistent_scenarios_fail_at_build(overrides, message):
    s = load_scenario("paper_usv", overrides)
    with pytest.raises(ScenarioError, match=message):
        s.build()


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\nkind = 'usv'")
    with pytest.raises(ScenarioError, match="malformed TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="no such file or built-in"):
        load_scenario("not_a_scenario")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match=r"latin.toml: not UTF-8 text \(byte 0xe9"):
        load_scenario(latin)
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b'\xef\xbb\xbfname = "with_bom"\n')
    assert load_scenario(bom).name == "with_bom"  # an editor's byte-order mark is skipped
    # A section without a kind is of its default's kind: the real problem is named.
    partial = tmp_path / "partial.toml"
    partial.write_text("[controller]\nsigma = nan\n")
    with pytest.raises(ScenarioError, match="controller.sigma: Input should be a finite"):
        load_scenario(partial)
    partial.write_text("[controller]\nsigma = 0.2\n[plant]\nmass_factor = 2.0\n")
    sc = load_scenario(partial)
    assert (sc.controller.kind, sc.controller.sigma, sc.plant.mass_factor) == ("ranb", 0.2, 2.0)


def test_a_file_without_a_name_is_named_for_itself(tmp_path):
    path = tmp_path / "my_ship.toml"
    path.write_text("")
    sc = load_scenario(path)
    assert sc.name == "my_ship"
    assert sc == Scenario(name="my_ship")  # every other value the default
    path.write_text('name = "given"\n')
    assert load_scenario(path).name == "given"


def test_defaults_are_the_paper():
    # Every paper and notes §5 value is a default; only the decimation of the stored series
    # (not a parameter of the experiment) differs: the paper scenario keeps every sample.
    paper = load_scenario("paper_usv", {"simulation.record_every": 10})
    assert Scenario() == paper.model_copy(update={"name": "scenario", "description": ""})


def test_a_key_of_a_section_the_file_leaves_out_overrides_its_default(tmp_path):
    # The section has its defaults, kind included: a key set in it keeps that kind.
    path = tmp_path / "short.toml"
    path.write_text("[simulation]\nhorizon = 1.0\n")
    sc = load_scenario(path, {"controller.sigma": 0.1, "plant.mass_factor": 1.5})
    assert sc.controller.kind == "ranb" and sc.controller.sigma == 0.1
    assert sc.plant.kind == "usv" and sc.plant.mass_factor == 1.5
    again = load_scenario(path).with_overrides({"reference.radius": 2.0})
    assert again.reference.kind == "circle" and again.reference.radius == 2.0
    # A kind set with it still replaces the default's.
    pid = load_scenario(path, {"controller.kind": "pid", "controller.Kp": 100.0})
    assert pid.controller.kind == "pid" and pid.controller.Kp == 100.0


def test_a_built_in_name_is_the_built_in_whatever_the_folder_holds(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "arm2").mkdir()  # what `eltrack compare arm2 --out arm2` leaves
    assert load_scenario("arm2").plant.kind == "arm2"
    (tmp_path / "paper_usv").write_text('name = "mine"\n')
    assert load_scenario("paper_usv").name == "paper_usv"
    assert load_scenario("./paper_usv").name == "mine"  # a file of that name, by its path
    with pytest.raises(ScenarioError, match="arm2: is a folder"):
        load_scenario("./arm2")
    # The same for the parameter sets the built-ins name (plant.parameters = "arm2").
    (tmp_path / "cybership2").mkdir()
    assert load_scenario("arm2").build()[0].n == 2
    assert load_scenario("paper_usv").build()[0].n == 3


def test_numpy_values_are_taken_as_the_numbers_and_lists_they_hold():
    # A value from np.linspace or np.arange in a user's loop, or an array for a vector.
    sc = load_scenario(
        "paper_usv",
        {
            "controller.rbf.nodes": np.int64(10),
            "plant.initial_position": np.array([5.0, 0.1, 1.5]),
            "controller.use_network": np.bool_(False),
        },
    )
    assert sc.controller.rbf.nodes == 10 and sc.controller.use_network is False
    assert sc.plant.initial_position == [5.0, 0.1, 1.5]
    gains = sc.with_overrides({"controller.K1": np.linspace(6.0, 7.0, 3)}).controller.K1
    assert gains == [6.0, 6.5, 7.0]


def test_a_scenario_is_read_from_a_pipe(tmp_path):
    # `eltrack run <(generate-scenario)`: the shell passes a pipe, not a regular file.
    import os
    import threading

    fifo = tmp_path / "scenario"
    os.mkfifo(fifo)
    # A daemon: should the scenario never be read, the writer blocks in its open for ever.
    writer = threading.Thread(target=fifo.write_text, args=('name = "piped"\n',), daemon=True)
    writer.start()
    try:
        assert load_scenario(str(fifo)).name == "piped"
    finally:
        writer.join(timeout=10)
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(str(tmp_path / "none.toml"))
    # A path that reads on for ever is refused at a size no scenario has.
    with pytest.raises(ScenarioError, match="/dev/zero: over 16 MB, not a TOML file"):
        load_scenario("/dev/zero")


def test_a_relative_path_in_a_file_is_relative_to_that_files_folder(tmp_path, monkeypatch):
    # One rule for every path key: the folder of the file that names it, not the working
    # directory; names (a shipped set, a robot, an importable module) stay names.
    from importlib import resources

    folder = tmp_path / "study"
    (folder / "ships").mkdir(parents=True)
    shipped = resources.files("eltrack") / "plants" / "data" / "cybership2.toml"
    (folder / "ships" / "mine.toml").write_text(shipped.read_text())
    (folder / "usv.toml").write_text('[plant]\nparameters = "ships/mine.toml"\n')
    (folder / "python.toml").write_text(
        '[plant]\nkind = "python"\nmodule = "my_plant.py"\ninitial_position = [0.0]\n'
    )
    (folder / "robot.toml").write_text('[plant]\nkind = "urdf"\nurdf = "../arm.urdf"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    usv = load_scenario("../study/usv.toml")
    assert usv.plant.parameters == str(folder / "ships" / "mine.toml")
    assert usv.plant.build().n == 3  # found from another working directory
    assert load_scenario(folder / "python.toml").plant.module == str(folder / "my_plant.py")
    assert load_scenario(folder / "robot.toml").plant.urdf == str(tmp_path / "arm.urdf")
    # Written out (a result's attribute), the path stays the file it named.
    copy = tmp_path / "copy.toml"
    copy.write_text(usv.to_toml())
    assert load_scenario(copy).plant.parameters == usv.plant.parameters
    for name in ("cybership2", "package.module", "example-robot-data:robots/x.urdf", "/abs/x.py"):
        key = "module" if "." in name or name.startswith("/") else "parameters"
        kind = "python" if key == "module" else "usv"
        (folder / "named.toml").write_text(f'[plant]\nkind = "{kind}"\n{key} = "{name}"\n')
        assert getattr(load_scenario(folder / "named.toml").plant, key) == name
    # A path on the command line is the command line's: relative to the working directory.
    given = load_scenario(folder / "usv.toml", {"plant.parameters": "ships/mine.toml"})
    assert given.plant.parameters == "ships/mine.toml"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"controller.sigmaa": 0.1}, "controller.sigmaa: unknown key; did you mean 'sigma'?"),
        ({"controller.rbf.nodez": 5}, "controller.rbf.nodez: unknown key; did you mean 'nodes'?"),
        ({"plant.mass_facto": 1.0}, "plant.mass_facto: unknown key; did you mean 'mass_factor'?"),
        ({"simulatoin.dt": 0.1}, "simulatoin: unknown key; did you mean 'simulation'?"),
        ({"baselines.pdi.Kp": 1.0}, "baselines.pdi: unknown key; did you mean 'pid'?"),
        ({"baselines.sliding_mode.Lamda": 1.0}, "unknown key; did you mean 'Lambda'?"),
        ({"controller.kind": "pdi"}, "controller: unknown kind 'pdi'; did you mean 'pid'?"),
        ({"reference.kind": "circel"}, "reference: unknown kind 'circel'; did you mean 'circle'?"),
    ],
)
def test_a_misspelt_key_or_kind_gets_the_nearest_suggested(overrides, message):
    with pytest.raises(ScenarioError) as caught:
        load_scenario("paper_usv", overrides)
    assert message in str(caught.value)


def test_a_key_near_no_known_one_gets_no_guess():
    with pytest.raises(ScenarioError) as caught:
        load_scenario("paper_usv", {"controller.zzz": 1.0})
    assert str(caught.value) == "paper_usv (built-in): controller.zzz: unknown key"


def test_a_misspelt_key_in_a_file_or_an_unknown_scenario_gets_a_suggestion(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text("[controller]\nsgima = 0.2\n")
    with pytest.raises(ScenarioError, match=r"typo.toml: controller.sgima: unknown key; did you "
                                            r"mean 'sigma'\?"):  # fmt: skip
        load_scenario(path)
    with pytest.raises(ScenarioError, match=r"paper_usb: .*; did you mean 'paper_usv'\?"):
        load_scenario("paper_usb")

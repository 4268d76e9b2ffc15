"""A user's plant module: loaded by path with its folder importable, or by name; the errors
say where eltrack looked."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from eltrack import load_scenario
from eltrack.plants.user import load_user_module

PLANT = """
import numpy as np

from pendulum_constants import LENGTH, MASS


def inertia(p):
    return np.array([[MASS * LENGTH**2]])


def coriolis(p, v):
    return np.zeros((1, 1))


def gravity(p):
    return np.array([MASS * 9.81 * LENGTH * np.sin(p[0])])
"""

CONSTANTS = "MASS = 2.0\nLENGTH = 0.5\n"


@pytest.fixture()
def restored_path(monkeypatch):
    # Loading a file puts its folder on sys.path; each test gets the path back as it was.
    monkeypatch.setattr(sys, "path", list(sys.path))
    yield
    for name in [m for m in sys.modules if m.startswith(("pendulum_", "eltrack_user_"))]:
        sys.modules.pop(name, None)


def test_a_module_loaded_by_path_imports_the_file_beside_it(tmp_path, restored_path):
    (tmp_path / "pendulum_plant.py").write_text(PLANT)
    (tmp_path / "pendulum_constants.py").write_text(CONSTANTS)
    module = load_user_module(str(tmp_path / "pendulum_plant.py"))
    # 2 kg at 0.5 m: D = m l^2 = 0.5, G(0.3) = m g l sin(0.3).
    np.testing.assert_array_equal(module.inertia(np.zeros(1)), [[0.5]])
    assert module.gravity(np.array([0.3]))[0] == pytest.approx(2.0 * 9.81 * 0.5 * np.sin(0.3))
    assert str(tmp_path) in sys.path


def test_a_scenario_builds_a_plant_whose_module_imports_a_sibling(tmp_path, restored_path):
    (tmp_path / "pendulum_plant.py").write_text(PLANT)
    (tmp_path / "pendulum_constants.py").write_text(CONSTANTS)
    scenario = tmp_path / "pendulum.toml"
    scenario.write_text(
        f"""
[plant]
kind = "python"
module = "{tmp_path / "pendulum_plant.py"}"
inertia = "inertia"
coriolis = "coriolis"
gravity = "gravity"
coordinates = ["theta"]
initial_position = [0.2]
[reference]
kind = "sinusoid"
offset = [0.0]
amplitude = [0.3]
angular_frequency = [1.0]
[controller]
kind = "pid"
"""
    )
    plant, _, _ = load_scenario(scenario).build()
    assert plant.n == 1 and plant.coordinates == ("theta",)


def test_a_module_name_not_found_names_the_folders_searched(restored_path):
    with pytest.raises(ValueError) as info:
        load_user_module("no_such_eltrack_plant_module")
    text = str(info.value)
    assert "cannot import 'no_such_eltrack_plant_module': no module of that name" in text
    assert "searched" in text and sys.path[-1] in text
    assert "ending in .py" in text


def test_a_missing_import_inside_a_named_module_is_named_as_such(tmp_path, restored_path):
    # The module is found; what it imports is not: the message says that, not "not found".
    (tmp_path / "pendulum_broken.py").write_text("import pendulum_absent_dependency\n")
    sys.path.insert(0, str(tmp_path))
    with pytest.raises(ValueError) as info:
        load_user_module("pendulum_broken")
    text = str(info.value)
    assert "cannot import 'pendulum_broken': importing it failed" in text
    assert "pendulum_absent_dependency" in text and "searched" not in text


def test_a_named_module_that_raises_while_importing_is_one_error(tmp_path, restored_path):
    (tmp_path / "pendulum_raises.py").write_text("raise RuntimeError('no licence')\n")
    sys.path.insert(0, str(tmp_path))
    with pytest.raises(ValueError, match="RuntimeError: no licence"):
        load_user_module("pendulum_raises")

"""Scenario files: TOML validated into typed, frozen objects, with errors that name the key.

A scenario fixes everything a run needs: the plant and its uncertainty, the disturbance, the
reference, the controller with every gain and its network, and the simulation settings. Every
value the paper fixes or notes §5 defaults is a key (see ``scenarios/paper_usv.toml``).

Each section's ``kind`` selects its model class, and each model knows how to build its
component: the plant and reference tables are here (:mod:`.sections`), the controller tables
with their laws (the registry of :mod:`eltrack.controllers.registry`). :mod:`.model` holds the
whole scenario, :mod:`.overrides` the dotted keys of ``--set``, :mod:`.loading` the files.
"""

from ..controllers.computed_torque import ComputedTorqueControllerConfig
from ..controllers.pid import PidControllerConfig
from ..controllers.ranb_config import RanbControllerConfig, RBFConfig
from ..controllers.sliding_mode import SlidingModeControllerConfig
from .errors import NotApplicableError, ScenarioError
from .loading import MAX_TOML_BYTES, builtin_scenarios, load_scenario, parse_toml, read_text
from .model import BaselinesConfig, Scenario, SimulationConfig
from .overrides import parse_overrides, python_value
from .sections import (
    Arm2PlantConfig,
    CircleReferenceConfig,
    Disturbance,
    FigureEightReferenceConfig,
    JointDisturbance,
    PythonPlantConfig,
    SinusoidReferenceConfig,
    UrdfPlantConfig,
    UsvPlantConfig,
)

__all__ = [
    "MAX_TOML_BYTES",
    "Arm2PlantConfig",
    "BaselinesConfig",
    "CircleReferenceConfig",
    "ComputedTorqueControllerConfig",
    "Disturbance",
    "FigureEightReferenceConfig",
    "JointDisturbance",
    "NotApplicableError",
    "PidControllerConfig",
    "PythonPlantConfig",
    "RBFConfig",
    "RanbControllerConfig",
    "Scenario",
    "ScenarioError",
    "SimulationConfig",
    "SinusoidReferenceConfig",
    "SlidingModeControllerConfig",
    "UrdfPlantConfig",
    "UsvPlantConfig",
    "builtin_scenarios",
    "load_scenario",
    "parse_overrides",
    "parse_toml",
    "python_value",
    "read_text",
]

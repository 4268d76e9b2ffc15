"""eltrack: robust adaptive neural-network backstepping tracking of Euler-Lagrange systems.

The public API, re-exported explicitly. Data flows one way: scenario -> plant, reference,
controller -> simulator -> result (xarray Dataset) -> metrics, plots.

A result Dataset answers for itself through ``ds.eltrack`` (:mod:`eltrack.accessor`:
``.metrics()``, ``.plot()``, ``.save()``), registered once any name below has imported xarray.

The names below are imported on first use (PEP 562): ``import eltrack``, and the ``eltrack``
command before it knows which command it runs, then cost milliseconds instead of the second
that importing numba, xarray and Dask takes. That second matters to ``eltrack campaign``,
which starts its workers' fork server first (:mod:`eltrack.campaign.forkserver`) so that the
workers' imports run beside the command's own.
"""

from __future__ import annotations

import sys

# Not even ``typing`` at import: the command's entry (eltrack.__main__) turns a Ctrl-C into
# its exit status only once this package is imported. Type checkers read the constant by name.
TYPE_CHECKING = False

__version__ = "0.1.0"

# Public name -> (module, name in it). The TYPE_CHECKING imports below list the same pairs for
# type checkers and editors, and __all__ names them again; a test keeps the three equal.
_EXPORTS: dict[str, tuple[str, str]] = {
    "Campaign": (".campaign.spec", "Campaign"),
    "CampaignError": (".campaign.spec", "CampaignError"),
    "CampaignRun": (".campaign.session", "CampaignRun"),
    "Comparison": (".studies.comparison", "Comparison"),
    "Controller": (".controllers.base", "Controller"),
    "ControllerStepper": (".sim.stepper", "ControllerStepper"),
    "ControllerStoppedError": (".sim.stepper", "ControllerStoppedError"),
    "Plant": (".plants.base", "Plant"),
    "PythonModel": (".plants.el", "PythonModel"),
    "RBFNetwork": (".nn.rbf", "RBFNetwork"),
    "Reference": (".references", "Reference"),
    "ResultAccessor": (".accessor", "ResultAccessor"),
    "Scenario": (".scenario", "Scenario"),
    "ScenarioError": (".scenario", "ScenarioError"),
    "SmoothnessWarning": (".references", "SmoothnessWarning"),
    "SimulationInterrupted": (".experiment", "SimulationInterrupted"),
    "Sweep": (".studies.sweep", "Sweep"),
    "arm2_plant": (".plants.arm2", "arm2_plant"),
    "circle_reference": (".references", "circle_reference"),
    "compute_metrics": (".metrics", "compute_metrics"),
    "computed_torque_controller": (".controllers.computed_torque", "computed_torque_controller"),
    "csv_reference": (".references", "csv_reference"),
    "el_plant": (".plants.el", "el_plant"),
    "figure_eight_reference": (".references", "figure_eight_reference"),
    "line_turn_reference": (".references", "line_turn_reference"),
    "load_campaign": (".campaign.spec", "load_campaign"),
    "load_dataset": (".result", "load_dataset"),
    "load_scenario": (".scenario", "load_scenario"),
    "model_plant": (".plants.el", "model_plant"),
    "open_campaign": (".campaign.store", "open_campaign"),
    "pid_controller": (".controllers.pid", "pid_controller"),
    "python_reference": (".references", "python_reference"),
    "ranb_controller": (".controllers.ranb", "ranb_controller"),
    "run_campaign": (".campaign.run", "run_campaign"),
    "run_comparison": (".studies.compare", "compare"),
    "run_scenario": (".experiment", "run_scenario"),
    "run_sweep": (".studies.sweep", "sweep"),
    "save_dataset": (".result", "save_dataset"),
    "save_paper_figures": (".plots", "save_paper_figures"),
    "simulate": (".experiment", "simulate"),
    "simulate_batch": (".sim.batch", "simulate_batch"),
    "sinusoid_reference": (".references", "sinusoid_reference"),
    "sliding_mode_controller": (".controllers.sliding_mode", "sliding_mode_controller"),
    "spline_reference": (".references", "spline_reference"),
    "urdf_plant": (".plants.urdf", "urdf_plant"),
    "usv_hand_plant": (".plants.usv_hand", "usv_hand_plant"),
    "usv_plant": (".plants.usv", "usv_plant"),
    "waypoint_reference": (".references", "waypoint_reference"),
}

__all__ = [
    "Campaign",
    "CampaignError",
    "CampaignRun",
    "Comparison",
    "Controller",
    "ControllerStepper",
    "ControllerStoppedError",
    "Plant",
    "PythonModel",
    "RBFNetwork",
    "Reference",
    "ResultAccessor",
    "Scenario",
    "ScenarioError",
    "SimulationInterrupted",
    "SmoothnessWarning",
    "Sweep",
    "arm2_plant",
    "circle_reference",
    "compute_metrics",
    "computed_torque_controller",
    "csv_reference",
    "el_plant",
    "figure_eight_reference",
    "line_turn_reference",
    "load_campaign",
    "load_dataset",
    "load_scenario",
    "model_plant",
    "open_campaign",
    "pid_controller",
    "python_reference",
    "ranb_controller",
    "run_campaign",
    "run_comparison",
    "run_scenario",
    "run_sweep",
    "save_dataset",
    "save_paper_figures",
    "simulate",
    "simulate_batch",
    "sinusoid_reference",
    "sliding_mode_controller",
    "spline_reference",
    "urdf_plant",
    "usv_hand_plant",
    "usv_plant",
    "waypoint_reference",
]


def __getattr__(name: str) -> object:
    import importlib

    if name in _EXPORTS:
        module, attribute = _EXPORTS[name]
        value = getattr(importlib.import_module(module, __name__), attribute)
        globals()[name] = value
        if "xarray" in sys.modules and f"{__name__}.accessor" not in sys.modules:
            # ds.eltrack from the moment a result can exist in this process: the accessor's
            # module registers it (it imports xarray, which `import eltrack` alone does not).
            importlib.import_module(".accessor", __name__)
        return value
    if not name.startswith("__"):
        # A submodule used as an attribute after a plain ``import eltrack``
        # (``eltrack.campaign.LOCAL_CLUSTER_CONFIG``), as when the package imported them all.
        try:
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


if TYPE_CHECKING:
    from .accessor import ResultAccessor as ResultAccessor
    from .campaign.run import run_campaign as run_campaign
    from .campaign.session import CampaignRun as CampaignRun
    from .campaign.spec import Campaign as Campaign
    from .campaign.spec import CampaignError as CampaignError
    from .campaign.spec import load_campaign as load_campaign
    from .campaign.store import open_campaign as open_campaign
    from .controllers.base import Controller as Controller
    from .controllers.computed_torque import (
        computed_torque_controller as computed_torque_controller,
    )
    from .controllers.pid import pid_controller as pid_controller
    from .controllers.ranb import ranb_controller as ranb_controller
    from .controllers.sliding_mode import sliding_mode_controller as sliding_mode_controller
    from .experiment import SimulationInterrupted as SimulationInterrupted
    from .experiment import run_scenario as run_scenario
    from .experiment import simulate as simulate
    from .metrics import compute_metrics as compute_metrics
    from .nn.rbf import RBFNetwork as RBFNetwork
    from .plants.arm2 import arm2_plant as arm2_plant
    from .plants.base import Plant as Plant
    from .plants.el import PythonModel as PythonModel
    from .plants.el import el_plant as el_plant
    from .plants.el import model_plant as model_plant
    from .plants.urdf import urdf_plant as urdf_plant
    from .plants.usv import usv_plant as usv_plant
    from .plants.usv_hand import usv_hand_plant as usv_hand_plant
    from .plots import save_paper_figures as save_paper_figures
    from .references import Reference as Reference
    from .references import SmoothnessWarning as SmoothnessWarning
    from .references import circle_reference as circle_reference
    from .references import csv_reference as csv_reference
    from .references import figure_eight_reference as figure_eight_reference
    from .references import line_turn_reference as line_turn_reference
    from .references import python_reference as python_reference
    from .references import sinusoid_reference as sinusoid_reference
    from .references import spline_reference as spline_reference
    from .references import waypoint_reference as waypoint_reference
    from .result import load_dataset as load_dataset
    from .result import save_dataset as save_dataset
    from .scenario import Scenario as Scenario
    from .scenario import ScenarioError as ScenarioError
    from .scenario import load_scenario as load_scenario
    from .sim.batch import simulate_batch as simulate_batch
    from .sim.stepper import ControllerStepper as ControllerStepper
    from .sim.stepper import ControllerStoppedError as ControllerStoppedError
    from .studies.compare import compare as run_comparison
    from .studies.comparison import Comparison as Comparison
    from .studies.sweep import Sweep as Sweep
    from .studies.sweep import sweep as run_sweep

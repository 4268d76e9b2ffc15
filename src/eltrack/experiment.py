"""A scenario, built and simulated: the step from configuration to result."""

from __future__ import annotations

from collections.abc import Callable

import xarray as xr

from .scenario import Scenario
from .sim.simulate import SimulationInterrupted, simulate

__all__ = ["run_scenario"]


def run_scenario(
    scenario: Scenario,
    progress: Callable[[float], None] | None = None,
    compiled: bool | None = None,
) -> xr.Dataset:
    """Build a scenario's plant, reference and controller and simulate it.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario (:func:`eltrack.load_scenario`).
    progress : callable, optional
        Called with the completed fraction while the simulation runs.
    compiled : bool, optional
        Force compiled or interpreted execution.

    Returns
    -------
    xarray.Dataset
        The result, with the scenario as TOML text in ``attrs["scenario"]``.

    Raises
    ------
    SimulationInterrupted
        On Ctrl-C while the run steps; its ``dataset`` is the run so far, attributes included.
    """
    plant, reference, controller = scenario.build()
    sim = scenario.simulation
    try:
        ds = simulate(
            plant,
            reference,
            controller,
            dt=sim.dt,
            horizon=sim.horizon,
            record_every=sim.record_every,
            late_start=sim.late_start,
            progress=progress,
            compiled=compiled,
        )
    except SimulationInterrupted as stop:
        _describe(stop.dataset, scenario)
        raise
    return _describe(ds, scenario)


def _describe(ds: xr.Dataset, scenario: Scenario) -> xr.Dataset:
    ds.attrs["scenario"] = scenario.to_toml()
    ds.attrs["scenario_name"] = scenario.name
    return ds

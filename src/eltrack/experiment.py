"""A run from components or from a scenario, simulated and made a result Dataset.

The layer above the simulator and the result: :func:`simulate` composes
:func:`eltrack.sim.simulate.run` (a raw run) with :func:`eltrack.result.make_dataset`, and
:func:`run_scenario` builds a scenario's components first.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from .controllers.base import Controller
from .interrupts import Interrupted
from .plants.base import Plant
from .reality import FeasibilityWarning, check_reference, digital_options
from .references import Reference
from .result import make_dataset
from .sim.simulate import run

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["SimulationInterrupted", "run_scenario", "simulate"]


class SimulationInterrupted(Interrupted):
    """Ctrl-C during :func:`simulate`: the run stopped, and what it had done is kept.

    A KeyboardInterrupt, so a user's loop over runs stops as it would without eltrack; the
    Dataset of the steps taken so far (status ``"stopped at t = ... s: interrupted"``, or
    ``"ok"`` when the run had just finished) is its ``dataset`` (and ``result``) attribute.

    Parameters
    ----------
    dataset : xarray.Dataset
        The run up to the interrupt.
    """

    def __init__(self, dataset: xr.Dataset) -> None:
        super().__init__(dataset, str(dataset.attrs.get("status", "interrupted")))

    @property
    def dataset(self) -> xr.Dataset:
        """The run up to the interrupt."""
        return self.result


def simulate(
    plant: Plant,
    reference: Reference,
    controller: Controller,
    dt: float = 1e-3,
    horizon: float = 100.0,
    record_every: int = 1,
    late_start: float = 20.0,
    progress: Callable[[float], None] | None = None,
    compiled: bool | None = None,
) -> xr.Dataset:
    """Simulate the closed loop with fixed-step RK4 and return the result Dataset.

    Parameters
    ----------
    plant, reference, controller
        The components (see :mod:`eltrack.plants`, :mod:`eltrack.references`,
        :mod:`eltrack.controllers`).
    dt : float
        Step size in seconds.
    horizon : float
        Final time T; a positive multiple of ``dt``.
    record_every : int
        Keep every k-th sample in the series (metrics still see every step).
    late_start : float
        Start of the steady-state metric window (notes §7).
    progress : callable, optional
        Called with the completed fraction after each chunk of steps.
    compiled : bool, optional
        Force compiled or interpreted execution (default: compiled when possible).

    Returns
    -------
    xarray.Dataset
        See :func:`eltrack.result.make_dataset`. A run that stopped early (singular Ĉ2, loop
        gain, non-finite state, a plant function's value not finite) keeps every sample up
        to the stop; ``attrs["status"]`` says why.

    Raises
    ------
    SimulationInterrupted
        On Ctrl-C while the steps run (from the main thread): the run stops at the end of the
        stretch of steps under way (a fiftieth of the run, at most 100 000 steps), and the
        exception carries its Dataset. A second Ctrl-C once the first was seen raises a plain
        KeyboardInterrupt at once.
    """
    raw = run(
        plant, reference, controller, dt, horizon, record_every, late_start, progress, compiled
    )
    ds = make_dataset(raw, plant, reference, controller)
    if raw.interrupted:
        raise SimulationInterrupted(ds)
    return ds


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
    note = reference_feasibility(plant, reference, controller, sim.horizon)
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
        _describe(stop.dataset, scenario, note)
        raise
    return _describe(ds, scenario, note)


def reference_feasibility(
    plant: Plant, reference: Reference, controller: Controller, horizon: float
) -> str | None:
    """For a controller under actuator saturation, whether the reference is feasible.

    Returns the verdict of :func:`eltrack.reality.check_reference` over the horizon, after
    warning (:class:`~eltrack.reality.FeasibilityWarning`) when it is not; None without
    saturation or for a plant without the EL view the check needs.
    """
    options = digital_options(controller)
    if options is None or all(v is None for v in options["saturation"]):
        return None
    if plant.inertia is None or plant.native is None:
        return None
    limits = [np.inf if v is None else v for v in options["saturation"]]
    check = check_reference(plant, reference, limits, horizon)
    if not check.feasible:
        warnings.warn(FeasibilityWarning(check.message()), stacklevel=2)
    return check.message()


def _describe(ds: xr.Dataset, scenario: Scenario, note: str | None = None) -> xr.Dataset:
    ds.attrs["scenario"] = scenario.to_toml()
    ds.attrs["scenario_name"] = scenario.name
    if note is not None:
        ds.attrs["feasibility"] = note
    return ds

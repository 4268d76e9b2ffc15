"""What a table of several runs reads from the first run that has a result."""

from __future__ import annotations

from collections.abc import Iterable

import xarray as xr

from ..internal_dynamics import INTERNAL_METRICS, has_internal_dynamics
from ..metrics import METRIC_NAMES, metric_names, z1_units

__all__ = ["actuator_names", "table_metric_names"]


def _first(datasets: Iterable[xr.Dataset | None]) -> xr.Dataset | None:
    return next((ds for ds in datasets if ds is not None), None)


def actuator_names(datasets: Iterable[xr.Dataset | None]) -> list[str]:
    """Names of the actuator components of the first result (none without a result)."""
    ds = _first(datasets)
    return [] if ds is None else [str(a) for a in ds.actuator.values]


def table_metric_names(datasets: Iterable[xr.Dataset | None]) -> tuple[str, ...]:
    """:data:`~eltrack.metrics.METRIC_NAMES` with the per-unit RMS of z1 of the first
    result's plant (a run that stopped before its first sample has none to read), and the
    internal-dynamics metrics of a vessel steered by a point of it."""
    ds = _first(datasets)
    if ds is None:
        return METRIC_NAMES
    names = metric_names(z1_units(ds))
    return (*names, *INTERNAL_METRICS) if has_internal_dynamics(ds) else names

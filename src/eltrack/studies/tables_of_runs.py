"""What a table of several runs reads from the first run that has a result."""

from __future__ import annotations

from collections.abc import Iterable

import xarray as xr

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
    result's plant (a run that stopped before its first sample has none to read)."""
    ds = _first(datasets)
    return METRIC_NAMES if ds is None else metric_names(z1_units(ds))

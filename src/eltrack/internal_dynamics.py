"""What an output leaves free: a vessel's heading and sway when the law steers a point of it
(docs/underactuated.md), read from a result.

The hand position (plants/usv_hand.py) is two coordinates; the heading ``psi``, the sway speed
``v`` and the yaw rate ``r`` are internal states that no coordinate commands. Along a path
the heading settles, if it is stable, at an offset from the path tangent
``chi_d = atan2(y_d', x_d')``; these numbers say whether it did, in their units.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

__all__ = ["INTERNAL_METRICS", "has_internal_dynamics", "heading_error", "internal_metrics"]

INTERNAL_METRICS = (
    "heading_error_mean_late",
    "heading_error_max_late",
    "heading_error_max",
    "sway_speed_max_late",
    "yaw_rate_max_late",
)
"""The metrics :func:`internal_metrics` gives (docs/metrics.md): rad, rad, rad, m/s, rad/s."""


def has_internal_dynamics(ds: xr.Dataset) -> bool:
    """Whether ``ds`` is a vessel run whose heading is not one of the law's coordinates."""
    return "eta" in ds and "nu" in ds and "psi" not in [str(c) for c in ds.coord.values]


def heading_error(ds: xr.Dataset) -> xr.DataArray:
    """``psi - chi_d`` wrapped to ``(-pi, pi]``: the heading against the reference path's
    tangent (rad); NaN where the reference does not move (its tangent is not defined)."""
    psi = ds.eta.sel(eta_component="psi").values
    vd = ds.p_d_dot.values
    speed = np.hypot(vd[:, 0], vd[:, 1])
    chi = np.arctan2(vd[:, 1], vd[:, 0])
    err = np.angle(np.exp(1j * (psi - chi)))
    err = np.where(speed > 1e-9, err, np.nan)
    return xr.DataArray(
        err,
        coords={"time": ds.time},
        dims="time",
        name="heading_error",
        attrs={"units": "rad", "long_name": "heading against the path tangent"},
    )


def _late_max(values: np.ndarray, late: np.ndarray) -> float | None:
    finite = values[late & np.isfinite(values)]
    return float(np.max(np.abs(finite))) if finite.size else None


def internal_metrics(ds: xr.Dataset) -> dict[str, Any]:
    """The internal dynamics' numbers of a vessel run (:data:`INTERNAL_METRICS`).

    From the recorded samples (a decimated record gives its samples' extremes): the heading
    error's mean and largest magnitude over the late window (``late_start`` to the end, as the
    tracking metrics), its largest over the whole run, and the largest sway speed and yaw rate
    over the late window. None where the window holds no sample (a run that stopped early).
    """
    err = heading_error(ds).values
    time = ds.time.values
    late = time >= float(ds.attrs.get("late_start", 0.0))
    v = ds.nu.sel(nu_component="v").values
    r = ds.nu.sel(nu_component="r").values
    window = err[late & np.isfinite(err)]
    everywhere = err[np.isfinite(err)]
    return {
        "heading_error_mean_late": float(np.mean(window)) if window.size else None,
        "heading_error_max_late": _late_max(err, late),
        "heading_error_max": float(np.max(np.abs(everywhere))) if everywhere.size else None,
        "sway_speed_max_late": _late_max(v, late),
        "yaw_rate_max_late": _late_max(r, late),
    }

"""A vessel's hull along its track, and the internal dynamics an output leaves free.

The hull is drawn from the plant's parameter set (its ``[hull]`` length and beam) as a pointed
outline at the body origin, turned by the heading: the heading of a vessel whose law steers a
point ahead of it (plants/usv_hand.py) shows only so.
"""

from __future__ import annotations

import tomllib
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from ..internal_dynamics import heading_error
from ..plants.usv import load_ship_coefficients
from .base import label, legend_outside, subplots

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["draw_hulls", "hull_size", "plot_internal_dynamics"]


def hull_size(ds: xr.Dataset) -> tuple[float, float]:
    """Length and beam (m) of the result's vessel: its parameter set's ``[hull]`` table, or,
    without one, a hull 1/25 of the track's extent (4:1 length to beam)."""
    try:
        plant = tomllib.loads(str(ds.attrs["scenario"]))["plant"]
        hull = load_ship_coefficients(plant.get("parameters", "cybership2")).hull
    except (KeyError, ValueError, FileNotFoundError, tomllib.TOMLDecodeError):
        hull = None
    if hull is not None:
        return hull.length, hull.beam
    eta = ds.eta.values
    extent = float(np.nanmax(np.ptp(eta[:, :2], axis=0))) if eta.size else 1.0
    length = max(extent, 1e-3) / 25.0
    return length, length / 4.0


def _outline(length: float, beam: float) -> np.ndarray:
    # Body-frame corners: a pointed bow from three quarters of the length forward.
    half, b = 0.5 * length, 0.5 * beam
    return np.array([[half, 0.0], [0.25 * length, b], [-half, b], [-half, -b], [0.25 * length, -b]])


def draw_hulls(ax: Any, ds: xr.Dataset, count: int = 12) -> None:
    """The hull at the start and at up to ``count`` places evenly spaced along the track's last
    lap (at most the length of a circle across the track's extent, so that the laps of a
    periodic track do not stack them), two hull lengths apart at least, on an axis in the
    earth frame's metres."""
    # Imported here, as plots.base imports Figure: a process that only simulates never
    # loads matplotlib.
    from matplotlib.patches import Polygon

    if ds.sizes.get("time", 0) < 2:
        return
    length, beam = hull_size(ds)
    corners = _outline(length, beam)
    eta = ds.eta.values
    step = np.hypot(*np.diff(eta[:, :2], axis=0).T)
    along = np.concatenate([[0.0], np.cumsum(np.where(np.isfinite(step), step, 0.0))])
    # Equal distances, not equal times: a slow start or a stop does not stack the hulls.
    extent = float(np.nanmax(np.ptp(eta[:, :2], axis=0)))
    lap = min(along[-1], np.pi * extent)
    places = int(np.clip(lap / (2.0 * length), 1, count))
    spacing = lap / places
    marks = along[-1] - spacing * np.arange(places)
    rows = np.searchsorted(along, np.concatenate([[0.0], marks])).clip(0, len(along) - 1)
    for i, j in enumerate(rows):
        x, y, psi = eta[j]
        if not np.all(np.isfinite(eta[j])):
            continue
        c, s = np.cos(psi), np.sin(psi)
        points = corners @ np.array([[c, s], [-s, c]]) + [x, y]
        ax.add_patch(
            Polygon(
                points,
                closed=True,
                facecolor="C2",
                edgecolor="C2",
                alpha=0.35,
                label=f"hull, every {spacing:.3g} m of the last lap" if i == 0 else None,
            )
        )


def plot_internal_dynamics(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """The heading against the path tangent, the sway speed and the yaw rate over the run."""
    fig, axes = subplots(3, 1, figsize=(7, 6.0), sharex=True, constrained_layout=True)
    err = heading_error(ds)
    axes[0].plot(ds.time, err, color="C0", lw=1.0, label="psi - chi_d")
    axes[0].axhline(0.0, color="0.5", lw=0.6)
    axes[0].set_ylabel(label("heading error", "rad"))
    axes[1].plot(ds.time, ds.nu.sel(nu_component="v"), color="C1", lw=1.0, label="v")
    axes[1].set_ylabel(label("sway speed v", "m/s"))
    axes[2].plot(ds.time, ds.nu.sel(nu_component="r"), color="C2", lw=1.0, label="r")
    axes[2].set_ylabel(label("yaw rate r", "rad/s"))
    legend_outside(axes[0])
    axes[0].set_title("Internal dynamics: heading against the path tangent, sway, yaw rate")
    axes[-1].set_xlabel("time [s]")
    return fig, np.asarray(axes)

"""What every figure of eltrack shares: figures made without pyplot, labels with units,
thinning for drawing, and writing PNG and SVG whole or not at all."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from ..atomic import atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "label",
    "legend_outside",
    "remove_figure",
    "save_figure",
    "stop_note",
    "subplots",
    "thin",
    "units_text",
]


def subplots(
    nrows: int = 1,
    ncols: int = 1,
    figsize: tuple[float, float] = (7.0, 4.0),
    constrained_layout: bool = True,
    **kwargs: Any,
) -> tuple[Figure, Any]:
    """A figure and its axes, made without pyplot.

    eltrack never touches pyplot's global state or the user's backend: its figures are plain
    ``Figure`` objects that save themselves (PNG through Agg, SVG through the SVG backend).
    """
    # Imported here, not with the module: a process that only simulates (a campaign worker,
    # the batch API) then never loads matplotlib (0.4 s).
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained" if constrained_layout else None)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def units_text(units: Sequence[str]) -> str:
    """The distinct units of ``units`` in order, joined: ``"m, rad"`` for a ship's (m, m, rad).

    The unit of a norm over components of several units, which is no single unit: the label
    names what it mixes.
    """
    return ", ".join(dict.fromkeys(u for u in units if u))


def label(name: str, unit: str) -> str:
    """``"name [unit]"``, or ``name`` alone for a quantity without a unit.

    A long unit (a mixed one, ``(m/s^2, rad/s^2) per (N, N m)``) goes on a line of its own,
    where beside the name it would run past the figure's edge.
    """
    if not unit:
        return name
    return f"{name}\n[{unit}]" if len(name) + len(unit) > 28 else f"{name} [{unit}]"


def legend_outside(ax: Any, **kwargs: Any) -> None:
    """A legend beside the axes, not on them: inside, it covers some curve on some plant."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kwargs)


def save_figure(
    fig: Figure, folder: str | Path, name: str, formats: tuple[str, ...] = ("png", "svg")
) -> list[Path]:
    """Write ``fig`` as ``folder/name.<format>`` for each format, each whole or not at all."""
    paths = []
    for fmt in formats:
        path = Path(folder) / f"{name}.{fmt}"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=130)
        paths.append(path)
        # The layout found for the first format holds for the others: solving it again took
        # a third of the figures' time.
        fig.set_layout_engine("none")
    return paths


def remove_figure(folder: str | Path, name: str, formats: tuple[str, ...] = ("png", "svg")) -> None:
    """Remove ``folder/name.<format>``: a figure this result does not have must not be left
    from an earlier one in the same folder, beside files that do not match it."""
    for fmt in formats:
        (Path(folder) / f"{name}.{fmt}").unlink(missing_ok=True)


def thin(ds: xr.Dataset, max_points: int = 10_001) -> xr.Dataset:
    """Every k-th sample, k chosen so that at most ``max_points`` remain, the last one kept.

    Figures of a full 1 ms series would put 100 001 points in every SVG curve; the data
    files keep every sample, the figures draw a thinned copy.
    """
    n = ds.sizes.get("time", 0)
    if n <= max_points:
        return ds
    stride = -(-(n - 1) // (max_points - 1))
    index = np.unique(np.append(np.arange(0, n, stride), n - 1))
    return ds.isel(time=index)


def stop_note(ds: xr.Dataset) -> str | None:
    """``"run stopped at t = ...: why"`` for a run that stopped early, else None."""
    status = str(ds.attrs.get("status", "ok"))
    return None if status == "ok" else f"run {status}"

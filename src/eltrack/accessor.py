"""``ds.eltrack``: a result Dataset's own metrics, figures and files.

In the way python-control's response objects carry ``.plot()``, a result computed by eltrack
(or read back with :func:`eltrack.load_dataset`) answers for itself::

    ds = eltrack.run_scenario(eltrack.load_scenario("paper_usv"))
    ds.eltrack.metrics()["rms_z1"]
    fig, axes = ds.eltrack.plot("tracking_error")
    ds.eltrack.save("out/paper_usv")

The accessor is registered with xarray when this module is imported; ``eltrack`` imports it
as soon as any of its names has brought xarray in (``import eltrack`` alone imports neither,
so that the command line starts in milliseconds).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from .metrics import compute_metrics
from .plots import PAPER_FIGURES, thin
from .report import write_run_folder

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["ResultAccessor"]


def _figure_name(name: str) -> str:
    # "tracking_error" or "fig8_tracking_error": the file name without its "figN_".
    if name in PAPER_FIGURES:
        return name
    by_short = {key.split("_", 1)[1]: key for key in PAPER_FIGURES}
    if name in by_short:
        return by_short[name]
    known = ", ".join(by_short)
    raise ValueError(f"no figure {name!r}; the figures are: {known}")


@xr.register_dataset_accessor("eltrack")
class ResultAccessor:
    """The ``eltrack`` namespace of a result Dataset (``ds.eltrack``).

    Parameters
    ----------
    ds : xarray.Dataset
        A result of :func:`eltrack.simulate`, :func:`eltrack.run_scenario` or
        :func:`eltrack.load_dataset`.
    """

    def __init__(self, ds: xr.Dataset) -> None:
        self._ds = ds

    def metrics(self) -> dict[str, Any]:
        """The run's metrics (docs/metrics.md), as :func:`eltrack.compute_metrics` gives them.

        Returns
        -------
        dict
            What ``metrics.json`` holds: every metric, the window, ``status``, ``n_steps``.
        """
        return compute_metrics(self._ds)

    def plot(
        self, figure: str = "position", max_points: int | None = 10_001
    ) -> tuple[Figure, np.ndarray]:
        """Draw one of the run's figures and return it for the caller to adjust.

        Parameters
        ----------
        figure : str
            A name of :data:`eltrack.plots.PAPER_FIGURES`, with or without its ``figN_``:
            ``trajectory``, ``position`` (the default), ``velocity``, ``control_inputs``,
            ``C_hat``, ``lambda``, ``weight_norm``, ``tracking_error``.
        max_points : int or None
            Draw at most this many samples per curve (:func:`eltrack.plots.thin`, as the
            saved figures are); ``None`` draws every sample.

        Returns
        -------
        figure : matplotlib.figure.Figure
            Made without pyplot; ``figure.savefig(...)`` writes it, and in a notebook it
            shows as the cell's value.
        axes : numpy.ndarray
            Its axes.

        Raises
        ------
        ValueError
            An unknown figure, or one this result cannot have (a baseline has no Ĉ).
        """
        name = _figure_name(figure)
        draw, needs = PAPER_FIGURES[name]
        missing = [v for v in needs if v not in self._ds]
        if missing:
            controller = self._ds.attrs.get("controller", "this controller")
            raise ValueError(f"{name}: the result has no {', '.join(missing)} ({controller})")
        ds = self._ds if max_points is None else thin(self._ds, max_points)
        return draw(ds)

    def save(self, folder: str | Path, figures: bool = True) -> Path:
        """Write what a run's folder holds: ``results.nc``, ``metrics.json`` and the figures
        (PNG and SVG), as ``eltrack run`` does.

        Parameters
        ----------
        folder : str or Path
            Created if missing; files of the same names are replaced, each whole. The folder
            is marked incomplete while it is written, as ``eltrack run`` marks it
            (:func:`eltrack.report.write_run_folder`).
        figures : bool
            Draw the figures too (a few seconds); ``False`` writes the two data files and
            leaves no earlier run's figure in the folder.

        Returns
        -------
        Path
            ``folder``.
        """
        write_run_folder(self._ds, folder, figures)
        return Path(folder)

"""What a run leaves behind: the Dataset on disk, its metrics, its figures, a summary table."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import xarray as xr
from rich.table import Table

from .atomic import atomic_path
from .interrupts import Interrupted, stop_requests
from .metrics import compute_metrics, write_json
from .plots import PAPER_FIGURES, remove_figure, save_paper_figures, thin
from .result import save_dataset

__all__ = ["INCOMPLETE", "metrics_table", "write_run", "write_run_folder"]

INCOMPLETE = "INCOMPLETE"
"""The file that marks a run's folder whose files are not all written (see
:func:`write_run_folder`)."""

_INCOMPLETE_TEXT = """\
This folder's files were being written when the command stopped (Ctrl-C, a full disk): some
are missing, and metrics.json is written last, so it is not here. Each file that is here is
whole. Run the same command again to write the folder anew; this file goes once it is done.
"""


def write_run(
    ds: xr.Dataset,
    out_dir: str | Path,
    figures: bool | Sequence[str] = True,
    data: bool = True,
) -> dict[str, Any]:
    """Write ``results.nc``, ``metrics.json`` and the figures of one run into ``out_dir``.

    Everything computed is written even when the run stopped early; the metrics say so in
    ``status``. ``figures`` is all of them, none, or the names of some
    (:data:`eltrack.plots.PAPER_FIGURES`); ``data=False`` leaves out the two files, for a
    process that draws a share of the figures while another writes them. Returns the metrics
    (empty without ``data``: they are computed from the full series, which a process drawing
    figures may not have).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics: dict[str, Any] = {}
    if data:
        metrics = compute_metrics(ds)
        save_dataset(ds, out / "results.nc")
        write_json(metrics, out / "metrics.json")
    if figures:
        save_paper_figures(ds, out, None if figures is True else figures)
    return metrics


def write_run_folder(
    ds: xr.Dataset, out_dir: str | Path, figures: bool = True
) -> tuple[dict[str, Any], list[Path]]:
    """Write a run's folder: ``results.nc``, the figures, then ``metrics.json``.

    The folder is marked incomplete (a file :data:`INCOMPLETE`, which says so) before the
    first file and the mark is removed after the last, and an earlier ``metrics.json`` is
    removed first: a folder with a ``metrics.json`` and no mark holds one run, whole, and
    writing it again replaces whatever an interrupted write left (a figure the run cannot
    have is removed, :func:`eltrack.plots.save_paper_figures`). A first Ctrl-C during the
    write is noted and the write stops before its next file (:mod:`eltrack.interrupts`).

    Parameters
    ----------
    ds : xarray.Dataset
        The run.
    out_dir : str or Path
        The folder.
    figures : bool
        Draw the figures (a few seconds for a short run); without them the folder holds no
        figure at all, an earlier run's included, so none can be taken for this run's.

    Returns
    -------
    metrics : dict
        The run's metrics, as ``metrics.json`` holds them.
    figures : list of Path
        The figure files written.

    Raises
    ------
    eltrack.interrupts.Interrupted
        Ctrl-C: the files written so far are its ``result``; the mark stays.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / INCOMPLETE) as tmp:
        tmp.write_text(_INCOMPLETE_TEXT)
    (out / "metrics.json").unlink(missing_ok=True)
    metrics = compute_metrics(ds)
    written: list[Path] = []
    drawn: list[Path] = []
    with stop_requests() as stop_requested:

        def next_file() -> None:
            if stop_requested():
                raise Interrupted(written, f"while writing {out}")

        save_dataset(ds, out / "results.nc")
        written.append(out / "results.nc")
        thinned = thin(ds) if figures else ds
        for name in PAPER_FIGURES:
            next_file()
            if not figures:
                remove_figure(out, name)
                continue
            paths = save_paper_figures(thinned, out, (name,))
            drawn += paths
            written += paths
        next_file()
        write_json(metrics, out / "metrics.json")
        written.append(out / "metrics.json")
    (out / INCOMPLETE).unlink()
    return metrics, drawn


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return ", ".join(_fmt(v) for v in value)
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def metrics_table(metrics: dict[str, Any], title: str = "metrics") -> Table:
    """A two-column rich table of a metrics dict (notes §7 names)."""
    table = Table(title=title, show_header=True, header_style="bold")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, value in metrics.items():
        if key == "window":
            value = f"[{value['start']:g} s, {value['end']:g} s]"
        table.add_row(key, _fmt(value))
    return table

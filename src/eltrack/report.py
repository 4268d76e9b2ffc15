"""What a run leaves behind: the Dataset on disk, its metrics, its figures, a summary table."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import xarray as xr
from rich.table import Table

from .metrics import compute_metrics, write_json
from .plots import save_paper_figures
from .result import save_dataset

__all__ = ["write_run", "metrics_table"]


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

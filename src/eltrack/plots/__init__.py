"""Figures of results, all in one place: the shared machinery (:mod:`.base`) and the
paper's figures of one run (:mod:`.paper`). The comparison's and the sweep's figures are
drawn by their own studies with these tools."""

from __future__ import annotations

from .base import (
    label,
    legend_outside,
    remove_figure,
    save_figure,
    stop_note,
    subplots,
    thin,
    units_text,
)
from .paper import (
    PAPER_FIGURES,
    estimate_units,
    figures_for,
    plot_C_hat,
    plot_control,
    plot_internal_dynamics,
    plot_lambda,
    plot_positions,
    plot_tracking_error,
    plot_trajectory,
    plot_velocities,
    plot_weight_norm,
    save_paper_figures,
)

__all__ = [
    "PAPER_FIGURES",
    "estimate_units",
    "figures_for",
    "label",
    "legend_outside",
    "plot_C_hat",
    "plot_control",
    "plot_internal_dynamics",
    "plot_lambda",
    "plot_positions",
    "plot_tracking_error",
    "plot_trajectory",
    "plot_velocities",
    "plot_weight_norm",
    "remove_figure",
    "save_figure",
    "save_paper_figures",
    "stop_note",
    "subplots",
    "thin",
    "units_text",
]

"""The result of ``eltrack compare``: one run per controller, its tables and overlay figures.

The terminal table puts the chattering index ``tv_tau_per_s`` (notes §7: the total variation
of each actuator force per second) beside the tracking accuracy: a switching law's small
error comes with a force that switches, and the table shows both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr
from rich.table import Table

from ..controllers.registry import controller_kind, controller_kinds
from ..metrics import METRIC_NAMES, write_json
from ..plots import remove_figure, save_figure, subplots
from ..result import component_units
from ..scenario import BaselinesConfig, Scenario
from ..tables import format_value, rich_table, to_csv, to_markdown, write_text
from .tables_of_runs import actuator_names, table_metric_names

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Comparison", "ControllerRun", "failed_metrics"]

_TRACKING = ("rms_z1", "max_z1", "max_z1_all", "max_abs_tau", "max_abs_tau_late", "tv_tau_per_s")
_ESTIMATES = tuple(m for m in METRIC_NAMES if m not in _TRACKING)


def rule_keys(kind: str) -> tuple[str, ...]:
    """The keys of baseline ``kind`` that its rules set (the gain rule's, then the plant
    rule's)."""
    declared = controller_kind(kind)
    keys = tuple(declared.gain_rule(1.0, 1.0)) if declared.gain_rule is not None else ()
    return keys + declared.plant_rule_keys


def _gains_note(baselines: BaselinesConfig, filled: dict[str, list[str]]) -> str:
    lines = []
    for kind in controller_kinds():
        if not kind.baseline:
            continue
        cfg = baselines.table(kind.name)
        text = ", ".join(f"{k} = {format_value(getattr(cfg, k), 3)}" for k in rule_keys(kind.name))
        done = filled.get(kind.name, [])
        rule = f" (by the rule: {', '.join(done)})" if done else ""
        lines.append(f"- `{kind.name}`: {text}{rule}")
    return "Baseline gains:\n\n" + "\n".join(lines) + "\n\n"


@dataclass
class ControllerRun:
    """One controller's run in a comparison.

    Attributes
    ----------
    name : str
        The comparison's name of the controller.
    metrics : dict
        The notes §7 metrics and ``status`` (:func:`eltrack.compute_metrics`).
    dataset : xarray.Dataset or None
        The result; None when the controller could not be built.
    """

    name: str
    metrics: dict[str, Any]
    dataset: xr.Dataset | None = None

    @property
    def status(self) -> str:
        """``"ok"``, or why the run stopped or could not start."""
        return str(self.metrics.get("status", "ok"))


@dataclass
class Comparison:
    """The runs of several controllers on one scenario: tables and overlay figures.

    Attributes
    ----------
    scenario : Scenario
        The scenario every controller ran on.
    runs : list of ControllerRun
        In the order requested.
    """

    scenario: Scenario
    runs: list[ControllerRun] = field(default_factory=list)
    baselines: BaselinesConfig | None = None
    filled: dict[str, list[str]] = field(default_factory=dict)

    @property
    def actuators(self) -> list[str]:
        """Names of the actuator components (from the first run that has a result)."""
        return actuator_names(run.dataset for run in self.runs)

    @property
    def metric_names(self) -> tuple[str, ...]:
        """The metrics of the table: :data:`~eltrack.metrics.METRIC_NAMES` with the plant's
        per-unit RMS of z1 (from the first run that has a result)."""
        return table_metric_names(run.dataset for run in self.runs)

    def rows(self) -> list[dict[str, Any]]:
        """One dict per controller: ``controller``, the notes §7 metrics, ``status``."""
        out = []
        names = self.metric_names
        for run in self.runs:
            row: dict[str, Any] = {"controller": run.name}
            row.update({k: run.metrics.get(k) for k in names})
            row["status"] = run.status
            out.append(row)
        return out

    def to_csv(self) -> str:
        """The table as CSV, per-component metrics one column per actuator."""
        return to_csv(self.rows(), ("controller", *self.metric_names, "status"), self.actuators)

    def to_markdown(self) -> str:
        """Two Markdown tables: tracking and effort; estimates and monitors."""
        acts = " / ".join(self.actuators)
        sim = self.scenario.simulation
        head = (
            f"Scenario `{self.scenario.name}`: {self.scenario.description}\n\n"
            f"T = {sim.horizon:g} s, dt = {sim.dt:g} s, steady-state window from "
            f"{self.late_start():g} s. Per-component cells are {acts}.\n\n"
        )
        if self.baselines is not None:
            head += _gains_note(self.baselines, self.filled)
        # The per-unit RMS of z1 beside rms_z1, which they split.
        names = tuple(m for m in self.metric_names if m in _TRACKING or m not in METRIC_NAMES)
        tracking = to_markdown(self.rows(), ("controller", *names, "status"))
        estimates = to_markdown(self.rows(), ("controller", *_ESTIMATES))
        return head + tracking + "\n" + estimates

    def late_start(self) -> float:
        """Start of the steady-state window (notes §7)."""
        for run in self.runs:
            if run.dataset is not None:
                return float(run.dataset.attrs["late_start"])
        return float(self.scenario.simulation.late_start)

    def table(self, width: int | None = None) -> Table:
        """A compact rich table for the terminal: accuracy and, beside it, the chattering
        index ``tv_tau_per_s`` (without it a sign-switching law would look best).

        Below ``width`` = 160 columns (the whole table's), the per-actuator steady-state peak
        force is left out, which comparison.md has.
        """
        cols = ["controller", "rms_z1", "max_z1", "max_z1_all", "tv_tau_per_s",
                "max_abs_tau_late", "adapting_fraction", "status"]  # fmt: skip
        if width is not None and width < 160:
            cols = [c for c in cols if c != "max_abs_tau_late"]
        return rich_table(self.rows(), cols, f"{self.scenario.name}: comparison", digits=3)

    def _plotted(self) -> list[tuple[int, ControllerRun]]:
        # Busiest force signals first, so a chattering law is drawn underneath the others.
        runs = [(i, r) for i, r in enumerate(self.runs) if r.dataset is not None]
        return sorted(runs, key=lambda ir: -_total_variation(ir[1]))

    def plot_error(self) -> tuple[Figure, np.ndarray]:
        """Overlay of |z1|(t) for every controller, log scale."""
        fig, ax = subplots(figsize=(9, 4.0), constrained_layout=True)
        late = self.late_start()
        lows, highs = [], []
        for i, run in self._plotted():
            ds = run.dataset
            z1 = np.linalg.norm(ds.z1.values, axis=1)
            ax.semilogy(ds.time, np.maximum(z1, 1e-300), **_style(i), label=run.name)
            window = z1[(ds.time.values >= late) & (z1 > 0)]
            if window.size:
                lows.append(window.min())
            if np.any(np.isfinite(z1)):
                highs.append(np.nanmax(z1))
        if lows and highs:
            # z1(0) may be exactly 0: limit the axis to what the runs show after the start.
            ax.set_ylim(0.3 * min(lows), 2.0 * max(highs))
        ax.axvline(late, color="0.5", ls=":", lw=1.0)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("|z1| = |p - p_d|")
        ax.set_title(f"{self.scenario.name}: tracking error (dotted: start of the window)")
        handles, labels = ax.get_legend_handles_labels()
        order = np.argsort([self._order(name) for name in labels])
        ax.legend([handles[k] for k in order], [labels[k] for k in order], loc="upper left",
                  bbox_to_anchor=(1.01, 1.0), fontsize=7)  # fmt: skip
        return fig, np.array([ax])

    def plot_forces(self) -> tuple[Figure, np.ndarray]:
        """Overlay of each actuator force: the whole run on a symmetric log axis (left, so
        the start-up peak and the steady state both show), the steady-state window on a
        linear axis (right, where chattering shows)."""
        acts = self.actuators
        rows = max(len(acts), 1)
        fig, axes = subplots(rows, 2, figsize=(12, 2.2 * rows + 0.6), sharex="col",
                                 constrained_layout=True, squeeze=False)  # fmt: skip
        late = self.late_start()
        typical = np.zeros(len(acts))
        peak = np.zeros(len(acts))
        plotted = self._plotted()
        chatter = _chattering({i: _total_variation(run) for i, run in plotted})
        # The steady window's axis spans the others: a chattering law's band (the sign
        # switching, tens of newtons wide) would flatten every other curve to a line.
        calm = np.full((len(acts), 2), np.nan)
        for i, run in plotted:
            ds = run.dataset
            units = component_units(ds.tau_actuator, len(acts))
            window = ds.time.values >= late
            style = {**_style(i, 0.7), "alpha": 0.4} if i in chatter else _style(i, 0.7)
            for j, act in enumerate(acts):
                u = ds.tau_actuator.sel(actuator=act).values
                axes[j, 0].plot(ds.time, u, **style, label=run.name)
                axes[j, 1].plot(ds.time.values[window], u[window], **style)
                axes[j, 0].set_ylabel(f"{act} [{units[j]}]")
                steady = u[window][np.isfinite(u[window])]
                if steady.size:
                    typical[j] = max(typical[j], float(np.median(np.abs(steady))))
                    if i not in chatter:
                        calm[j] = (
                            np.fmin(calm[j, 0], steady.min()),
                            np.fmax(calm[j, 1], steady.max()),
                        )
                if np.any(np.isfinite(u)):
                    peak[j] = max(peak[j], float(np.nanmax(np.abs(u))))
        if chatter:
            names = ", ".join(run.name for i, run in plotted if i in chatter)
            for j in range(len(acts)):
                lo, hi = calm[j]
                if np.isfinite(lo) and np.isfinite(hi):
                    pad = 0.25 * (hi - lo) if hi > lo else 0.05 * max(abs(hi), 1e-12)
                    axes[j, 1].set_ylim(lo - pad, hi + pad)
            axes[0, 1].text(
                0.01, 0.98, f"{names}: beyond this axis (whole run at left)",
                transform=axes[0, 1].transAxes, va="top", fontsize=7, color="0.3",
            )  # fmt: skip
        for j in range(len(acts)):
            # The linear band up to the decade above the steady forces: a threshold between
            # decades put the ±0.1 ticks of a 0.66 N m band on top of the 0 tick.
            # Within a decade of it the plain scale shows everything (and a symmetric log
            # scale would have no decade to mark).
            band = 10.0 ** np.ceil(np.log10(max(typical[j], 1e-3)))
            if peak[j] > 10.0 * band:
                axes[j, 0].set_yscale("symlog", linthresh=band)
        axes[0, 0].set_title("whole run (symmetric log where forces span decades)")
        axes[0, 1].set_title(f"steady-state window (t >= {late:g} s)")
        axes[-1, 0].set_xlabel("time [s]")
        axes[-1, 1].set_xlabel("time [s]")
        handles, labels = axes[0, 0].get_legend_handles_labels()
        order = np.argsort([self._order(name) for name in labels])
        axes[0, 1].legend([handles[k] for k in order], [labels[k] for k in order],
                          loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)  # fmt: skip
        return fig, axes

    def _order(self, name: str) -> int:
        return next(i for i, r in enumerate(self.runs) if r.name == name)

    def write(self, out_dir: str | Path, figures: bool = True) -> list[Path]:
        """Write ``comparison.csv``, ``comparison.md``, ``comparison.json`` and the figures
        ``comparison_z1`` and ``comparison_forces`` (PNG and SVG), each whole or not at all."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = [
            write_text(out / "comparison.csv", self.to_csv()),
            write_text(out / "comparison.md", self.to_markdown()),
            write_json(
                {"scenario": self.scenario.name, "runs": [
                    {"controller": r.name, **r.metrics} for r in self.runs
                ]},
                out / "comparison.json",
            ),
        ]  # fmt: skip
        if figures and any(r.dataset is not None and r.dataset.sizes["time"] for r in self.runs):
            fig, _ = self.plot_error()
            paths += save_figure(fig, out, "comparison_z1")
            fig, _ = self.plot_forces()
            paths += save_figure(fig, out, "comparison_forces")
        elif figures:
            # Nothing to draw (no run has a sample).
            remove_figure(out, "comparison_z1")
            remove_figure(out, "comparison_forces")
        return paths


_LINESTYLES = ("-", "--", "-.", ":")


def _style(i: int, lw: float = 1.0) -> dict[str, Any]:
    # Colour and dash both vary, so coinciding curves (the ablations often do) stay visible.
    return {"color": f"C{i % 10}", "ls": _LINESTYLES[(i // 10 + i) % 4], "lw": lw}


def _chattering(tv: dict[int, float]) -> set[int]:
    """The runs whose forces vary over ten times as fast as the median run's (total
    variation per second), among three or more: a switching law's chattering."""
    values = [v for v in tv.values() if v > 0]
    if len(values) < 3:
        return set()
    median = float(np.median(values))
    return {i for i, v in tv.items() if v > 10.0 * median}


def _total_variation(run: ControllerRun) -> float:
    tv = run.metrics.get("tv_tau_per_s")
    if not tv:
        return 0.0
    return float(sum(v for v in tv if v is not None and np.isfinite(v)))


def failed_metrics(name: str, message: str) -> dict[str, Any]:
    """The metrics row of a controller that did not run: every metric missing, ``status``
    saying why."""
    metrics: dict[str, Any] = {k: None for k in METRIC_NAMES}
    metrics.update(status=message, controller=name, n_steps=0, sim_wall_s=0.0)
    return metrics

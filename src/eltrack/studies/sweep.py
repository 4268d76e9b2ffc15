"""One scenario key swept over values: a metric table and a figure along the parameter.

For the paper's law each row also checks the residual set of the theorem: eq. (26)
``V' <= -λ_min(K) |z|^2 + Δ(σ)`` with ``Δ(σ) = σ (λ̂_τ |τ| + Ŵᵀh(Z) + λ̂_d)`` gives the bound
of eq. (27),

    |z(t)| <= b(t) = sqrt(Δ(σ)(t) / λ_min(K)),   z = [z1; z2],
    λ_min(K) = min(λ_min(K1), λ_min(K2)),

once the error has entered that set. The Dataset carries the bracket per sample
(``robust_gain``, :mod:`eltrack.controllers.base`), so b(t) is evaluated along the run, at the
recorded samples of the steady-state window (notes §7), and compared with |z(t)| there.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr
from rich.table import Table

from ..controllers.ranb_config import RanbControllerConfig
from ..experiment import run_scenario
from ..interrupts import Interrupted, kept_on_interrupt
from ..metrics import compute_metrics, write_json
from ..plots import remove_figure, save_figure, subplots
from ..scenario import Scenario, ScenarioError, python_value
from ..tables import format_value, rich_table, to_csv, to_markdown, write_text
from .tables_of_runs import actuator_names, table_metric_names

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["THEOREM_COLUMNS", "Sweep", "SweepPoint", "parse_values", "sweep", "theorem_check"]

THEOREM_COLUMNS = (
    "sigma",
    "lambda_min_K",
    "z_late_max",
    "z2_late_max",
    "bound_late_min",
    "bound_late_mean",
    "bound_late_max",
    "within_bound_fraction",
)
"""Columns of :func:`theorem_check`: the steady-state |z| against the bound of eq. (27)."""


def _word(word: str) -> Any:
    try:
        return tomllib.loads(f"v = {word}")["v"]
    except tomllib.TOMLDecodeError:
        return word


def parse_values(text: str) -> list[Any]:
    """Values of ``--values``: ``0.1,0.2``, ``true,false``, ``[5, 0, 1],[6, 0, 1]`` or words.

    The text is read as the items of one TOML array (so nested lists keep their commas);
    when that fails, as comma-separated words.

    Raises
    ------
    ScenarioError
        No value given.
    """
    text = text.strip()
    if not text:
        raise ScenarioError("--values: needs at least one value")
    try:
        values = tomllib.loads(f"v = [{text}]")["v"]
    except tomllib.TOMLDecodeError:
        # Each word on its own: the numbers stay numbers, so an error names the word at
        # fault (with every word a string, the first value would be blamed).
        values = [_word(s.strip()) for s in text.split(",") if s.strip()]
    if not values:
        raise ScenarioError("--values: needs at least one value")
    return values


def _lambda_min(gain: Any, n: int) -> float:
    arr = np.asarray(gain, dtype=np.float64)
    if arr.ndim == 0:
        return float(arr)
    if arr.ndim == 1:
        return float(np.min(arr))
    return float(np.min(np.linalg.eigvalsh(arr)))


def theorem_check(ds: xr.Dataset, config: Any) -> dict[str, Any]:
    """|z| in the steady-state window against the bound of eq. (27), along the run.

    Parameters
    ----------
    ds : xarray.Dataset
        A result of the paper's law (``z1``, ``z2``, ``robust_gain``).
    config : controller config
        The scenario's controller section; the check applies to kind ``ranb`` only.

    Returns
    -------
    dict
        :data:`THEOREM_COLUMNS`; None everywhere for another controller or an empty window.
        ``within_bound_fraction`` is the share of window samples with ``|z(t)| <= b(t)``.
    """
    out: dict[str, Any] = {k: None for k in THEOREM_COLUMNS}
    if not isinstance(config, RanbControllerConfig):
        return out
    n = ds.sizes["coord"]
    lam = min(_lambda_min(config.K1, n), _lambda_min(config.K2, n))
    out["sigma"] = float(config.sigma)
    out["lambda_min_K"] = lam
    window = ds.time.values >= float(ds.attrs["late_start"])
    if not np.any(window):
        return out
    z1 = ds.z1.values[window]
    z2 = ds.z2.values[window]
    z = np.sqrt(np.sum(z1 * z1, axis=1) + np.sum(z2 * z2, axis=1))
    # Δ(σ) = σ * robust_gain (eq. 26); the bracket is non-negative by construction, a tiny
    # negative value would only come from a negative initial estimate.
    delta = config.sigma * ds.robust_gain.values[window]
    bound = np.sqrt(np.maximum(delta, 0.0) / lam)
    finite = np.isfinite(z) & np.isfinite(bound)
    if not np.any(finite):
        return out
    out["z_late_max"] = float(np.max(z[finite]))
    out["z2_late_max"] = float(np.max(np.linalg.norm(z2[finite], axis=1)))
    out["bound_late_min"] = float(np.min(bound[finite]))
    out["bound_late_mean"] = float(np.mean(bound[finite]))
    out["bound_late_max"] = float(np.max(bound[finite]))
    out["within_bound_fraction"] = float(np.mean(z[finite] <= bound[finite]))
    return out


@dataclass
class SweepPoint:
    """One value of the swept key: its scenario, result, metrics and theorem check."""

    value: Any
    scenario: Scenario
    metrics: dict[str, Any]
    theorem: dict[str, Any]
    dataset: xr.Dataset | None = None


@dataclass
class Sweep:
    """A scenario run along one key.

    Attributes
    ----------
    scenario : Scenario
        The scenario before the sweep.
    key : str
        The dotted scenario key that varies (e.g. ``controller.sigma``).
    points : list of SweepPoint
        One per value, in the order given.
    """

    scenario: Scenario
    key: str
    points: list[SweepPoint] = field(default_factory=list)

    @property
    def actuators(self) -> list[str]:
        """Names of the actuator components."""
        return actuator_names(pt.dataset for pt in self.points)

    @property
    def metric_names(self) -> tuple[str, ...]:
        """The metrics of the table: :data:`~eltrack.metrics.METRIC_NAMES` with the plant's
        per-unit RMS of z1 (from the first point that has a result)."""
        return table_metric_names(pt.dataset for pt in self.points)

    @property
    def has_theorem(self) -> bool:
        """Whether the check of eq. (27) applies (the paper's law ran)."""
        return any(pt.theorem.get("lambda_min_K") is not None for pt in self.points)

    def columns(self) -> tuple[str, ...]:
        """The table's columns: the key, the notes §7 metrics, the theorem check, status."""
        theorem = tuple(c for c in THEOREM_COLUMNS if c != "sigma") if self.has_theorem else ()
        return (self.key, *self.metric_names, *theorem, "status")

    def rows(self) -> list[dict[str, Any]]:
        """One dict per value."""
        out = []
        names = self.metric_names
        for pt in self.points:
            row: dict[str, Any] = {self.key: pt.value}
            row.update({k: pt.metrics.get(k) for k in names})
            row.update(pt.theorem)
            row["status"] = pt.metrics.get("status")
            out.append(row)
        return out

    def to_csv(self) -> str:
        """The table as CSV; a swept value that is a list or a table is one cell, as JSON."""
        # Not expanded per actuator like the metrics: the swept key's entries need not be
        # per actuator (an initial position is per coordinate), nor of one length per row.
        rows = [
            {**row, self.key: json.dumps(row[self.key])}
            if isinstance(row[self.key], (list, tuple, dict))
            else row
            for row in self.rows()
        ]
        return to_csv(rows, self.columns(), self.actuators)

    def to_markdown(self) -> str:
        """A Markdown table of the main columns (the CSV has every metric)."""
        cols = [self.key, "rms_z1", "max_z1", "max_z1_all", "tv_tau_per_s", "adapting_fraction"]
        if self.has_theorem:
            cols += ["z_late_max", "z2_late_max", "bound_late_mean", "bound_late_max",
                     "within_bound_fraction"]  # fmt: skip
        cols.append("status")
        sim = self.scenario.simulation
        if self.key.split(".")[0] == "simulation":
            # The swept key sets the run's own horizon or step: the base scenario's would be
            # wrong for every row.
            steps = "T and dt as each row sets them"
        else:
            steps = f"T = {sim.horizon:g} s, dt = {sim.dt:g} s"
        head = f"Scenario `{self.scenario.name}` swept along `{self.key}` ({steps}).\n\n"
        return head + to_markdown(self.rows(), cols)

    def table(self) -> Table:
        """A compact rich table for the terminal."""
        cols = [self.key, "rms_z1", "max_z1", "adapting_fraction"]
        if self.has_theorem:
            cols += ["z_late_max", "bound_late_mean", "within_bound_fraction"]
        cols.append("status")
        return rich_table(self.rows(), cols, f"{self.scenario.name}: sweep of {self.key}", 3)

    def _numeric_values(self) -> np.ndarray | None:
        try:
            vals = np.array([float(pt.value) for pt in self.points])
        except (TypeError, ValueError):
            return None
        return vals if np.all(np.isfinite(vals)) else None

    def plot(self) -> tuple[Figure, np.ndarray]:
        """Left: steady-state error metrics (and the bound) along the key. Right, for the
        paper's law: |z(t)| and the bound b(t) of eq. (27) for every value."""
        ncols = 2 if self.has_theorem else 1
        fig, axes = subplots(1, ncols, figsize=(6.0 * ncols, 4.2), constrained_layout=True,
                                 squeeze=False)  # fmt: skip
        axes = axes[0]
        ax = axes[0]
        rows = self.rows()
        xs = self._numeric_values()
        labels = [format_value(pt.value, 3) for pt in self.points]
        x = xs if xs is not None else np.arange(len(rows))
        series = [("rms_z1", "RMS |z1| (late)", "o-"), ("max_z1", "max |z1| (late)", "s-")]
        if self.has_theorem:
            series += [
                ("z_late_max", "max |z| (late)", "^-"),
                ("bound_late_mean", "mean bound (27)", "v--"),
                ("bound_late_max", "max bound (27)", "d--"),
            ]
        # Colours fixed and never red: red marks a run that stopped (below).
        colors = ("C0", "C1", "C2", "C4", "C5")
        for (key, label, style), color in zip(series, colors, strict=False):
            y = np.array([np.nan if r.get(key) is None else float(r[key]) for r in rows])
            if np.any(np.isfinite(y) & (y > 0)):
                ax.plot(x, np.where(y > 0, y, np.nan), style, ms=4, label=label, color=color)
        ax.set_yscale("log")
        if xs is not None and np.all(xs > 0) and xs.max() / xs.min() >= 10:
            ax.set_xscale("log")
        if xs is None:
            ax.set_xticks(x, labels, rotation=30, fontsize=7)
        stopped = [xi for xi, r in zip(x, rows, strict=True) if r["status"] != "ok"]
        for k, xi in enumerate(stopped):
            ax.axvline(xi, color="C3", ls=":", lw=1.0, label="_" if k else "run stopped")
        ax.set_xlabel(self.key)
        ax.set_ylabel("error norm")
        ax.set_title("steady state along the parameter")
        if ax.get_legend_handles_labels()[0]:  # nothing to label when every run stopped early
            ax.legend(fontsize=7, loc="best")
        if self.has_theorem:
            ax = axes[1]
            lows: list[float] = []
            highs: list[float] = []
            for i, pt in enumerate(self.points):
                ds = pt.dataset
                if ds is None or ds.sizes["time"] == 0 or pt.theorem["lambda_min_K"] is None:
                    continue
                z = np.sqrt((ds.z1.values**2).sum(1) + (ds.z2.values**2).sum(1))
                delta = pt.theorem["sigma"] * ds.robust_gain.values
                b = np.sqrt(np.maximum(delta, 0.0) / pt.theorem["lambda_min_K"])
                color = f"C{i % 10}"
                ax.semilogy(ds.time, np.maximum(z, 1e-300), color=color, lw=0.9,
                            label=labels[i])  # fmt: skip
                ax.semilogy(ds.time, np.maximum(b, 1e-300), color=color, lw=0.9, ls="--")
                window = ds.time.values >= float(ds.attrs["late_start"])
                for arr in (z[window], b[window]):
                    pos = arr[np.isfinite(arr) & (arr > 0)]
                    if pos.size:
                        lows.append(pos.min())
                        highs.append(pos.max())
            late = next(
                float(p.dataset.attrs["late_start"]) for p in self.points if p.dataset is not None
            )
            ax.axvline(late, color="0.5",
                       ls=":", lw=1.0)  # fmt: skip
            if lows:
                # The bound is 0 until the estimates move: scale the axis to the window.
                ax.set_ylim(0.3 * min(lows), 3.0 * max(highs))
            ax.set_xlabel("time [s]")
            ax.set_ylabel("|z| (solid), bound of eq. (27) (dashed)")
            ax.set_title("error against the residual set along the run")
            # The colours are the values (the legend's title names the key); the line styles
            # are told apart by entries of their own, in grey.
            ax.plot([], [], color="0.3", lw=0.9, label="|z|")
            ax.plot([], [], color="0.3", lw=0.9, ls="--", label="bound (27)")
            ax.plot([], [], color="0.5", lw=1.0, ls=":", label="window start")
            ax.legend(fontsize=6, loc="upper right", ncol=2, title=self.key, title_fontsize=6)
        return fig, axes

    def write(self, out_dir: str | Path, figures: bool = True) -> list[Path]:
        """Write ``sweep.csv``, ``sweep.md``, ``sweep.json`` and the figure ``sweep``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = [
            write_text(out / "sweep.csv", self.to_csv()),
            write_text(out / "sweep.md", self.to_markdown()),
            write_json(
                {"scenario": self.scenario.name, "key": self.key, "points": [
                    {"value": pt.value, **pt.metrics, **pt.theorem} for pt in self.points
                ]},
                out / "sweep.json",
            ),
        ]  # fmt: skip
        # A point with a sample to draw: runs that all stopped at their initial state give
        # an empty axis, and an earlier sweep's figure must not stand beside these tables.
        if figures and any(
            pt.dataset is not None and pt.dataset.sizes["time"] for pt in self.points
        ):
            fig, _ = self.plot()
            paths += save_figure(fig, out, "sweep")
        elif figures:
            remove_figure(out, "sweep")
        return paths


def sweep(
    scenario: Scenario,
    key: str,
    values: Sequence[Any],
    progress: Callable[[Any, float], None] | None = None,
) -> Sweep:
    """Run ``scenario`` once per value of the dotted ``key``.

    Parameters
    ----------
    scenario : Scenario
        The base scenario.
    key : str
        A dotted scenario key (``controller.sigma``, ``plant.mass_factor``, ...).
    values : sequence
        The values, each validated like ``--set key=value``.
    progress : callable, optional
        ``progress(value, fraction)`` while each run proceeds.

    Raises
    ------
    ScenarioError
        No values, or a value the scenario rejects (the message names the key); every value
        is validated before the first run starts.
    eltrack.interrupts.Interrupted
        On Ctrl-C: its ``result`` is the sweep of the values run so far, the last one up to
        the interrupt.
    """
    values = [python_value(v) for v in values]
    if not values:
        raise ScenarioError("--values: needs at least one value")
    scenarios = []
    for value in values:
        sc = scenario.with_overrides({key: value}, label="--param")
        sc.build()
        scenarios.append(sc)
    result = Sweep(scenario, key)
    for value, sc in zip(values, scenarios, strict=True):

        def update(fraction: float, value: Any = value) -> None:
            if progress is not None:
                progress(value, fraction)

        ds, stop = kept_on_interrupt(run_scenario, sc, progress=update)
        result.points.append(
            SweepPoint(value, sc, compute_metrics(ds), theorem_check(ds, sc.controller), ds)
        )
        if stop is not None:
            done = len(result.points) - 1
            raise Interrupted(result, f"at {key} = {value}, after {done} of {len(values)} values")
    return result

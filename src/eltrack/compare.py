"""Run every controller on one scenario and tabulate the notes §7 metrics side by side.

The controllers (docs/baselines.md):

- ``ranb``: the paper's law, as the scenario's ``[controller]`` table sets it;
- ``ranb_no_adapt``, ``ranb_no_network``, ``ranb_no_psi``: ablations of that same law (every
  rate off; Ŵ ≡ 0; Ψ ≡ 0), everything else equal;
- ``ranb_guarded``: that same law with the two guards notes §5 allows (``loop_guard`` and
  ``c2_bound``, :data:`GUARDS` where the scenario leaves them off), a named variant;
- ``adaptive_backstepping``: the law without the network, the "adaptive backstepping" of the
  paper's introduction; by construction the same law as ``ranb_no_network``, listed under its
  own name because the paper names it as an alternative (the two rows must agree);
- ``pid``, ``computed_torque``, ``sliding_mode_sat``, ``sliding_mode_sign``: the baselines,
  with the gains of the scenario's ``[baselines.*]`` tables. A gain the scenario does not state
  follows the rule of :mod:`eltrack.controllers.gain_rules` for the scenario's own K1, K2 (and
  the sliding-mode switching gain the rule of
  :func:`eltrack.controllers.sliding_mode.switching_gain_rule` for its plant and reference),
  so every scenario is compared at the paper's nominal closed loop; ``comparison.md`` lists
  the gains each baseline ran with.

Each controller runs on the same plant, reference, disturbance, step and horizon. A run that
stops (singular Ĉ2, loop gain, non-finite state) is a row with its status; a controller that
cannot be built for the scenario (a model-based law on a plant without an EL view) is a row
saying so. Neither stops the comparison.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr
from rich.table import Table

from .controllers.gain_rules import (
    input_scale,
    matched_pd_gains,
    matched_pid_gains,
    matched_sliding_gains,
)
from .controllers.sliding_mode import switching_gain_rule
from .experiment import run_scenario
from .interrupts import Interrupted, kept_on_interrupt
from .metrics import METRIC_NAMES, compute_metrics, write_json
from .plants.base import Plant
from .plots import remove_figure, save_figure, subplots
from .references import Reference
from .result import component_units
from .scenario import (
    BaselinesConfig,
    NotApplicableError,
    RanbControllerConfig,
    Scenario,
    ScenarioError,
)
from .tables import format_value, rich_table, to_csv, to_markdown, write_text

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "CONTROLLERS",
    "Comparison",
    "ControllerRun",
    "compare",
    "comparison_scenario",
    "comparison_scenarios",
    "matched_baselines",
    "parse_controller_names",
]


def _ranb(scenario: Scenario, **flags: bool) -> RanbControllerConfig:
    base = scenario.controller
    if not isinstance(base, RanbControllerConfig):
        base = RanbControllerConfig()
    return base.model_copy(update=flags)


# The guards' values in ``ranb_guarded`` where the scenario leaves them off: g = 0.9 keeps the
# loop's bounded root (|f| <= 0.9) while leaving λ̂_τ most of its range; ρ = 0.9 keeps Ĉ2⁻¹
# within 1/(1 - ρ) = 10 times Ĉ2(0)⁻¹ and holds the ship's true earth-frame C2 = J M⁻¹ Jᵀ
# inside the projection's inner set at every heading for a true inertia from 0.95 to 1.75
# times M0 (docs/design.md), the paper's 20 % error and the 50 % scenario's included.
# Chosen once from what each guard must allow, not tuned on any scenario.
GUARDS = {"loop_guard": 0.9, "c2_bound": 0.9}


def _guarded(scenario: Scenario) -> RanbControllerConfig:
    base = _ranb(scenario)
    return base.model_copy(
        update={key: getattr(base, key) or value for key, value in GUARDS.items()}
    )


Maker = Callable[[Scenario, BaselinesConfig], Any]

CONTROLLERS: dict[str, tuple[str, Maker]] = {
    "ranb": ("the paper's law (16)-(21)", lambda sc, b: _ranb(sc)),
    "ranb_no_adapt": ("ablation: every adaptive rate off", lambda sc, b: _ranb(sc, adapt=False)),
    "ranb_no_network": (
        "ablation: no network, Ŵ ≡ 0",
        lambda sc, b: _ranb(sc, use_network=False),
    ),
    "ranb_no_psi": ("ablation: no robust term, Ψ ≡ 0", lambda sc, b: _ranb(sc, use_psi=False)),
    "ranb_guarded": (
        "the law with both guards of notes §5: |f| <= 0.9, |Ĉ2(0)⁻¹(Ĉ2 − Ĉ2(0))|_F <= 0.9",
        lambda sc, b: _guarded(sc),
    ),
    "adaptive_backstepping": (
        "adaptive backstepping: the law without the network",
        lambda sc, b: _ranb(sc, use_network=False),
    ),
    "pid": ("PID with acceleration feed-forward", lambda sc, b: b.pid),
    "computed_torque": ("computed torque, nominal model", lambda sc, b: b.computed_torque),
    "sliding_mode_sat": (
        "sliding mode, boundary layer",
        lambda sc, b: b.sliding_mode.model_copy(update={"switching": "saturation"}),
    ),
    "sliding_mode_sign": (
        "sliding mode, sign switching",
        lambda sc, b: b.sliding_mode.model_copy(update={"switching": "sign"}),
    ),
}
"""Every controller ``compare`` knows: name -> (description, maker of its config from the
scenario and its baseline tables)."""

_BASELINE_TABLES = {
    "pid": "pid",
    "computed_torque": "computed_torque",
    "sliding_mode_sat": "sliding_mode",
    "sliding_mode_sign": "sliding_mode",
}
"""The ``[baselines.*]`` table each baseline's gains come from."""

_RULES = (
    ("pid", matched_pid_gains, ("Kp", "Ki", "Kd")),
    ("computed_torque", matched_pd_gains, ("Kp", "Kd")),
    ("sliding_mode", matched_sliding_gains, ("Lambda", "K")),
)


def _diagonal(gain: Any) -> np.ndarray | None:
    """A scalar or diagonal gain as its diagonal (a scalar as one entry); None otherwise."""
    arr = np.asarray(gain, dtype=np.float64)
    if arr.ndim <= 1:
        return np.atleast_1d(arr)
    if np.allclose(arr, np.diag(np.diag(arr))):
        return np.diag(arr).copy()
    return None


def _as_gain(values: np.ndarray) -> float | list[float]:
    return float(values[0]) if np.all(values == values[0]) else [float(v) for v in values]


def matched_baselines(
    scenario: Scenario,
    plant: Plant | None = None,
    reference: Reference | None = None,
    switching: bool = True,
) -> tuple[BaselinesConfig, dict[str, list[str]]]:
    """The scenario's baseline tables, with every gain it does not state set by the rule.

    Parameters
    ----------
    scenario : Scenario
        Its ``[controller]`` table (kind ``ranb``) gives K1, K2; its ``[baselines.*]`` tables
        the gains it states (pydantic's ``model_fields_set``: keys present in the file or in
        an override).
    plant, reference : optional
        The built components, for the sliding-mode switching gain; built when omitted.
    switching : bool
        Set the sliding mode's switching gain by its rule when unstated (it evaluates the
        plant's nominal model along the reference). False leaves it as it is, for a
        comparison that runs no sliding mode.

    Returns
    -------
    baselines : BaselinesConfig
        The tables to run with.
    filled : dict
        Table name -> the keys the rule filled in.

    Raises
    ------
    NotApplicableError
        The switching gain's rule could not be evaluated: the nominal model raised, or gave
        no finite value, along the reference (the sliding mode's rows say so).
    """
    base = scenario.baselines
    ranb = _ranb(scenario)
    k1, k2 = _diagonal(ranb.K1), _diagonal(ranb.K2)
    tables = {name: getattr(base, name) for name, _, _ in _RULES}
    filled: dict[str, list[str]] = {name: [] for name in tables}
    if k1 is not None and k2 is not None:
        k1, k2 = np.broadcast_arrays(k1, k2)
        for name, rule, keys in _RULES:
            cfg = tables[name]
            unset = [k for k in keys if k not in cfg.model_fields_set]
            if not unset:
                continue
            per = [rule(a, b) for a, b in zip(k1, k2, strict=True)]
            update = {k: _as_gain(np.array([g[k] for g in per])) for k in unset}
            tables[name] = cfg.model_copy(update=update)
            filled[name] += unset
    smc = tables["sliding_mode"]
    if switching and "switching_gain" not in smc.model_fields_set:
        if plant is None or reference is None:
            plant, reference, _ = scenario.build()
        model = plant.nominal
        if model is not None and model.inertia is not None:
            B = input_scale(smc.input_scale, plant.nominal_inverse_inertia, plant.n)
            try:
                eta, _ = switching_gain_rule(
                    model, reference, B, scenario.simulation.horizon, np.asarray(smc.Lambda, float)
                )
            except Exception as exc:  # noqa: BLE001 - a user's model may raise anything
                raise NotApplicableError(
                    f"baselines.sliding_mode.switching_gain: its rule evaluates the nominal "
                    f"model along the reference, which raised {type(exc).__name__}: {exc}"
                ) from None
            if not np.all(np.isfinite(eta)):
                raise NotApplicableError(
                    "baselines.sliding_mode.switching_gain: its rule evaluates the nominal "
                    "model along the reference, which gave a value that is not finite"
                )
            tables["sliding_mode"] = smc.model_copy(update={"switching_gain": eta.tolist()})
            filled["sliding_mode"].append("switching_gain")
    return BaselinesConfig(**tables), filled


def _gains_note(baselines: BaselinesConfig, filled: dict[str, list[str]]) -> str:
    lines = []
    for name, _, keys in _RULES:
        cfg = getattr(baselines, name)
        shown = [*keys, "switching_gain"] if name == "sliding_mode" else list(keys)
        text = ", ".join(f"{k} = {format_value(getattr(cfg, k), 3)}" for k in shown)
        rule = f" (by the rule: {', '.join(filled[name])})" if filled[name] else ""
        lines.append(f"- `{name}`: {text}{rule}")
    return "Baseline gains:\n\n" + "\n".join(lines) + "\n\n"


_TRACKING = ("rms_z1", "max_z1", "max_z1_all", "max_abs_tau", "max_abs_tau_late", "tv_tau_per_s")
_ESTIMATES = tuple(m for m in METRIC_NAMES if m not in _TRACKING)


def parse_controller_names(text: str | Sequence[str] | None) -> list[str]:
    """Controller names from ``"a,b,c"`` (or a list); every known controller for ``None``.

    Raises
    ------
    ScenarioError
        An unknown name, or a text that names none (``","``, ``""``); the message lists the
        known ones.
    """
    if text is None:
        return list(CONTROLLERS)
    items = text.split(",") if isinstance(text, str) else list(text)
    odd = [s for s in items if not isinstance(s, str)]
    if odd:
        raise ScenarioError(f"--controllers: a controller is named by a string, got {odd[0]!r}")
    names = [s.strip() for s in items if s.strip()]
    if not names:
        raise ScenarioError(
            f"--controllers: names no controller (known: {', '.join(CONTROLLERS)}; "
            "leave the option out for all of them)"
        )
    unknown = [s for s in names if s not in CONTROLLERS]
    if unknown:
        raise ScenarioError(
            f"--controllers: unknown controller {unknown[0]!r} (known: {', '.join(CONTROLLERS)})"
        )
    return list(dict.fromkeys(names))


def comparison_scenarios(
    scenario: Scenario, names: Sequence[str]
) -> tuple[BaselinesConfig, dict[str, list[str]], dict[str, Scenario | NotApplicableError]]:
    """Every controller's scenario, each built once: what :func:`compare` runs.

    Returns the matched baselines and the gains the rule filled (:func:`matched_baselines`),
    and by name the scenario to run or, for a model-based law on a plant without the model
    it needs, why it does not apply (a row of the comparison).

    Raises
    ------
    ScenarioError
        The plant or the reference cannot be built, or a controller's table has a wrong value
        (the message starts with the controller's name): bad input, before anything runs.
    """
    # The plant and the reference must build, whichever controller runs.
    plant, reference, _ = scenario.build()
    sliding = [n for n in names if _BASELINE_TABLES.get(n) == "sliding_mode"]
    failed: NotApplicableError | None = None
    try:
        baselines, filled = matched_baselines(scenario, plant, reference, bool(sliding))
    except NotApplicableError as exc:
        # The sliding modes' rows say why; the other controllers run.
        failed = exc
        baselines, filled = matched_baselines(scenario, plant, reference, switching=False)
    scenarios: dict[str, Scenario | NotApplicableError] = {}
    for name in names:
        if failed is not None and name in sliding:
            scenarios[name] = failed
            continue
        sc = comparison_scenario(scenario, name, baselines)
        try:
            sc.build()
        except NotApplicableError as exc:
            scenarios[name] = exc
            continue
        except ScenarioError as exc:
            msg = str(exc)
            table = _BASELINE_TABLES.get(name)
            if table is not None and msg.startswith("controller."):
                # The value came from the scenario's [baselines.<table>] (or the rule): named
                # where the user would change it.
                msg = f"baselines.{table}.{msg.removeprefix('controller.')}"
            raise ScenarioError(f"{name}: {msg}") from None
        scenarios[name] = sc
    return baselines, filled, scenarios


def comparison_scenario(
    scenario: Scenario, name: str, baselines: BaselinesConfig | None = None
) -> Scenario:
    """``scenario`` with its controller replaced by the comparison's controller ``name``.

    ``baselines`` defaults to :func:`matched_baselines` of the scenario.
    """
    if name not in CONTROLLERS:
        raise ScenarioError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
    if baselines is None:
        baselines = matched_baselines(scenario)[0]
    config = CONTROLLERS[name][1](scenario, baselines)
    return scenario.model_copy(update={"controller": config})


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
        for run in self.runs:
            if run.dataset is not None:
                return [str(a) for a in run.dataset.actuator.values]
        return []

    def rows(self) -> list[dict[str, Any]]:
        """One dict per controller: ``controller``, the notes §7 metrics, ``status``."""
        out = []
        for run in self.runs:
            row: dict[str, Any] = {"controller": run.name}
            row.update({k: run.metrics.get(k) for k in METRIC_NAMES})
            row["status"] = run.status
            out.append(row)
        return out

    def to_csv(self) -> str:
        """The table as CSV, per-component metrics one column per actuator."""
        return to_csv(self.rows(), ("controller", *METRIC_NAMES, "status"), self.actuators)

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
        tracking = to_markdown(self.rows(), ("controller", *_TRACKING, "status"))
        estimates = to_markdown(self.rows(), ("controller", *_ESTIMATES))
        return head + tracking + "\n" + estimates

    def late_start(self) -> float:
        """Start of the steady-state window (notes §7)."""
        for run in self.runs:
            if run.dataset is not None:
                return float(run.dataset.attrs["late_start"])
        return float(self.scenario.simulation.late_start)

    def table(self, width: int | None = None) -> Table:
        """A compact rich table for the terminal.

        The chattering index ``tv_tau_per_s`` stands beside the accuracy at any width (a
        switching law's small error is bought with it). Below ``width`` = 160 columns, the
        late peak forces are left out, which comparison.md has.
        """
        cols = ["controller", "rms_z1", "max_z1", "max_z1_all", "tv_tau_per_s",
                "max_abs_tau_late", "adapting_fraction", "status"]  # fmt: skip
        if width is not None and width < 160:
            cols.remove("max_abs_tau_late")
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


def _failed_metrics(name: str, message: str) -> dict[str, Any]:
    metrics: dict[str, Any] = {k: None for k in METRIC_NAMES}
    metrics.update(status=message, controller=name, n_steps=0, sim_wall_s=0.0)
    return metrics


def compare(
    scenario: Scenario,
    controllers: Sequence[str] | str | None = None,
    progress: Callable[[str, float], None] | None = None,
    prepared: tuple[BaselinesConfig, dict[str, list[str]], dict[str, Any]] | None = None,
) -> Comparison:
    """Run each controller on ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        The scenario (plant, reference, simulation, baseline gains; its ``[controller]``
        table is the paper's law when it is of kind ``ranb``, else the defaults are).
    controllers : names, optional
        A subset of :data:`CONTROLLERS` (list or comma-separated); default: all of them.
    progress : callable, optional
        ``progress(name, fraction)`` while each controller runs.
    prepared : tuple, optional
        What :func:`comparison_scenarios` returned for this scenario and these controllers,
        when the caller has checked them already: each controller is then not built again
        before its run (a URDF plant's build takes a tenth of a second).

    Returns
    -------
    Comparison
        The runs, in the order requested.

    Raises
    ------
    ScenarioError
        An unknown controller name, or a scenario whose plant or reference cannot be built.
    eltrack.interrupts.Interrupted
        On Ctrl-C: its ``result`` is the comparison of the controllers run so far, the last
        one up to the interrupt.
    """
    names = parse_controller_names(controllers)
    if prepared is None:
        prepared = comparison_scenarios(scenario, names)
    baselines, filled, scenarios = prepared
    missing = [name for name in names if name not in scenarios]
    if missing:
        raise ValueError(f"prepared: holds no scenario for {', '.join(missing)}")
    result = Comparison(scenario, baselines=baselines, filled=filled)
    for name in names:
        sc = scenarios[name]
        if isinstance(sc, NotApplicableError):
            result.runs.append(ControllerRun(name, _failed_metrics(name, f"not built: {sc}")))
            continue

        def update(fraction: float, name: str = name) -> None:
            if progress is not None:
                progress(name, fraction)

        ds, stop = kept_on_interrupt(run_scenario, sc, progress=update)
        ds.attrs["controller"] = name
        result.runs.append(ControllerRun(name, compute_metrics(ds), ds))
        if stop is not None:
            done = len(result.runs) - 1
            raise Interrupted(result, f"during {name}, after {done} of {len(names)} controllers")
    return result

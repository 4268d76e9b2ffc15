"""Run every controller on one scenario and tabulate the notes §7 metrics side by side.

The controllers are the rows of the registered controller kinds (docs/baselines.md), in the
order of registration:

- ``ranb``: the paper's law, as the scenario's ``[controller]`` table sets it, and its
  variants (:mod:`eltrack.controllers.ranb_config`): the ablations ``ranb_no_adapt``,
  ``ranb_no_network``, ``ranb_no_psi``, the guarded ``ranb_guarded`` and
  ``adaptive_backstepping``;
- each baseline kind's rows (``pid``, ``computed_torque``, ``sliding_mode_sat``,
  ``sliding_mode_sign``), with the gains of the scenario's ``[baselines.<kind>]`` table. A
  gain the scenario does not state follows the kind's rule for the scenario's own K1, K2
  (:mod:`eltrack.controllers.gain_rules`; the sliding-mode switching gain
  :func:`eltrack.controllers.sliding_mode.switching_gain_rule` for its plant and reference),
  so every scenario is compared at the paper's nominal closed loop; ``comparison.md`` lists
  the gains each baseline ran with.

Each controller runs on the same plant, reference, disturbance, step and horizon. A run that
stops (singular Ĉ2, loop gain, non-finite state) is a row with its status; a controller that
cannot be built for the scenario (a model-based law on a plant without an EL view) is a row
saying so. Neither stops the comparison.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from ..controllers.ranb_config import RanbControllerConfig
from ..controllers.registry import ControllerKind, Variant, controller_kinds, did_you_mean
from ..experiment import run_scenario
from ..interrupts import Interrupted, kept_on_interrupt
from ..metrics import compute_metrics
from ..plants.base import Plant
from ..references import Reference
from ..scenario import BaselinesConfig, NotApplicableError, Scenario, ScenarioError
from .comparison import Comparison, ControllerRun, failed_metrics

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


def _rows() -> dict[str, tuple[ControllerKind, Variant]]:
    return {variant.name: (kind, variant) for kind in controller_kinds() for variant in kind.rows}


def _law(scenario: Scenario) -> RanbControllerConfig:
    """The paper's law as the scenario sets it (its defaults for a scenario of another kind)."""
    base = scenario.controller
    return base if isinstance(base, RanbControllerConfig) else RanbControllerConfig()


def _table(kind: ControllerKind, scenario: Scenario, baselines: BaselinesConfig) -> Any:
    """The table a kind's rows start from: a baseline's matched table; for the other kinds the
    scenario's ``[controller]`` when of that kind, else the kind's defaults."""
    if kind.baseline:
        return baselines.table(kind.name)
    if scenario.controller.kind == kind.name:
        return scenario.controller
    return kind.config()


Maker = Callable[[Scenario, BaselinesConfig], Any]


class _Controllers(Mapping[str, tuple[str, Maker]]):
    """Every row ``compare`` runs: name -> (description, maker of its table from the scenario
    and its matched baseline tables), read from the registry at each use."""

    def __getitem__(self, name: str) -> tuple[str, Maker]:
        kind, variant = _rows()[name]
        return variant.description, lambda sc, b: variant.make(_table(kind, sc, b))

    def __iter__(self) -> Iterator[str]:
        return iter(_rows())

    def __len__(self) -> int:
        return len(_rows())


CONTROLLERS: Mapping[str, tuple[str, Maker]] = _Controllers()
"""Every controller ``compare`` knows: name -> (description, maker of its config from the
scenario and its baseline tables), in the registry's order."""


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


def _matched(
    scenario: Scenario, plant: Plant | None, reference: Reference | None, plant_rules: set[str]
) -> tuple[BaselinesConfig, dict[str, list[str]], dict[str, NotApplicableError]]:
    """The baseline tables filled by their rules, the keys filled, and by kind why a plant
    rule (of the kinds in ``plant_rules``) could not be evaluated."""
    law = _law(scenario)
    k1, k2 = _diagonal(law.K1), _diagonal(law.K2)
    kinds = [kind for kind in controller_kinds() if kind.baseline]
    tables = {kind.name: scenario.baselines.table(kind.name) for kind in kinds}
    filled: dict[str, list[str]] = {name: [] for name in tables}
    failed: dict[str, NotApplicableError] = {}
    for kind in kinds:
        cfg = tables[kind.name]
        if kind.gain_rule is not None and k1 is not None and k2 is not None:
            per = [kind.gain_rule(a, b) for a, b in zip(*np.broadcast_arrays(k1, k2), strict=True)]
            unset = [k for k in per[0] if k not in cfg.model_fields_set]
            if unset:
                cfg = cfg.model_copy(
                    update={k: _as_gain(np.array([g[k] for g in per])) for k in unset}
                )
                filled[kind.name] += unset
        unset = [k for k in kind.plant_rule_keys if k not in cfg.model_fields_set]
        if kind.plant_rule is not None and kind.name in plant_rules and unset:
            if plant is None or reference is None:
                plant, reference, _ = scenario.build()
            try:
                update = kind.plant_rule(cfg, plant, reference, scenario.simulation.horizon)
            except ValueError as exc:
                failed[kind.name] = NotApplicableError(f"baselines.{kind.name}.{exc}")
            else:
                update = {k: v for k, v in update.items() if k in unset}
                cfg = cfg.model_copy(update=update)
                filled[kind.name] += list(update)
        tables[kind.name] = cfg
    return BaselinesConfig(**tables), filled, failed


def matched_baselines(
    scenario: Scenario,
    plant: Plant | None = None,
    reference: Reference | None = None,
    plant_rules: bool = True,
) -> tuple[BaselinesConfig, dict[str, list[str]]]:
    """The scenario's baseline tables, with every gain it does not state set by the rule.

    Parameters
    ----------
    scenario : Scenario
        Its ``[controller]`` table (kind ``ranb``) gives K1, K2; its ``[baselines.*]`` tables
        the gains it states (pydantic's ``model_fields_set``: keys present in the file or in
        an override).
    plant, reference : optional
        The built components, for the rules that read them (the sliding-mode switching
        gain); built when omitted.
    plant_rules : bool
        Set the gains of the rules that evaluate the plant's nominal model along the
        reference when unstated. False leaves them as they are, for a comparison that runs
        none of those baselines.

    Returns
    -------
    baselines : BaselinesConfig
        The tables to run with.
    filled : dict
        Table name -> the keys the rule filled in.

    Raises
    ------
    NotApplicableError
        A plant rule could not be evaluated: the nominal model raised, or gave no finite
        value, along the reference (that baseline's rows say so in a comparison).
    """
    wanted = {kind.name for kind in controller_kinds()} if plant_rules else set()
    baselines, filled, failed = _matched(scenario, plant, reference, wanted)
    if failed:
        raise next(iter(failed.values()))
    return baselines, filled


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
            f"--controllers: unknown controller {unknown[0]!r}"
            f"{did_you_mean(unknown[0], CONTROLLERS)} (known: {', '.join(CONTROLLERS)})"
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
    rows = _rows()
    wanted = {rows[name][0].name for name in names if name in rows}
    # A plant rule that cannot be evaluated fails its kind's rows; the others run.
    baselines, filled, failed = _matched(scenario, plant, reference, wanted)
    scenarios: dict[str, Scenario | NotApplicableError] = {}
    for name in names:
        kind = rows[name][0]
        if kind.name in failed:
            scenarios[name] = failed[kind.name]
            continue
        sc = comparison_scenario(scenario, name, baselines)
        try:
            sc.build()
        except NotApplicableError as exc:
            scenarios[name] = exc
            continue
        except ScenarioError as exc:
            msg = str(exc)
            if kind.baseline and msg.startswith("controller."):
                # The value came from the scenario's [baselines.<kind>] (or the rule): named
                # where the user would change it.
                msg = f"baselines.{kind.name}.{msg.removeprefix('controller.')}"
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
            result.runs.append(ControllerRun(name, failed_metrics(name, f"not built: {sc}")))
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

"""Campaigns: many runs of one scenario with varied parameters, on Dask.

A campaign spec (TOML) names a base scenario, the parameters to vary by dotted key, each with a
distribution or a grid, the number of runs and a master seed (``docs/campaigns.md``). Run ``i``
draws its values from ``numpy.random.default_rng([seed, i])`` only, so a run's parameters, and
therefore its results, do not depend on how many workers there are, how runs are chunked, or
which runs were done before.

Work goes out in chunks of consecutive runs. A chunk is one task on a Dask worker: the worker
builds each run's plant, reference and controller and simulates the chunk with the batched
kernel (:func:`eltrack.sim.batch.simulate_batch`). The kernel is compiled once per worker
process: numba keeps it in the process, and later chunks reuse it. The client writes each
finished chunk to ``DIR/chunks/`` as it arrives, whole or not at all, so an interrupted
campaign loses at most the chunks in flight; the same command resumes it, after checking that
``DIR`` holds the same campaign.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import os
import re
import socket
import threading
import time
import tomllib
import zipfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import urlparse

import numpy as np
import xarray as xr
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .atomic import atomic_path, check_writable
from .forkserver import start_forkserver
from .interrupts import held_interrupts, interrupts_outside_finalizers
from .metrics import METRIC_NAMES, run_metrics
from .result import make_dataset, status_text
from .scenario import Scenario, ScenarioError, load_scenario, parse_toml, read_text

__all__ = [
    "Campaign",
    "CampaignError",
    "CampaignRun",
    "CampaignSpec",
    "INVALID",
    "LOCAL_CLUSTER_CONFIG",
    "check_folder",
    "load_campaign",
    "open_campaign",
    "run_campaign",
]

INVALID = -1
"""Status code of a run whose sampled parameters make no valid scenario."""

VECTOR_METRICS = ("max_abs_tau", "max_abs_tau_late", "tv_tau_per_s")
SCALAR_METRICS = tuple(m for m in METRIC_NAMES if m not in VECTOR_METRICS)
SERIES_VARIABLES = ("p", "z1", "tau_actuator")
FORMAT = 1


class CampaignError(ValueError):
    """A campaign that cannot be run; the message names the spec, the key and the problem."""


# --- the spec -------------------------------------------------------------------------------


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


# An index without leading zeros: one entry has one spelling (`[1]`, not also `[01]`).
_KEY = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*(\[(0|[1-9]\d*)\])?$")


class _Parameter(_Model):
    key: str

    @model_validator(mode="after")
    def _check_key(self) -> _Parameter:
        if not _KEY.match(self.key):
            raise ValueError(
                f"key {self.key!r}: expected a dotted key like plant.mass_factor "
                "or plant.initial_position[0]"
            )
        return self


class Uniform(_Parameter):
    """Uniform on ``[low, high)``."""

    distribution: Literal["uniform"]
    low: float
    high: float

    @model_validator(mode="after")
    def _check(self) -> Uniform:
        if not self.low < self.high:
            raise ValueError(f"{self.key}: needs low < high")
        with np.errstate(over="ignore"):
            if not np.isfinite(self.high - self.low):
                raise ValueError(f"{self.key}: high - low must be a finite number")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


class Normal(_Parameter):
    """Normal with mean ``mean`` and standard deviation ``std``."""

    distribution: Literal["normal"]
    mean: float
    std: float = Field(gt=0)

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.normal(self.mean, self.std))


class LogUniform(_Parameter):
    """``exp(U(log low, log high))``: uniform in the logarithm, for scale parameters."""

    distribution: Literal["log-uniform"]
    low: float = Field(gt=0)
    high: float = Field(gt=0)

    @model_validator(mode="after")
    def _check(self) -> LogUniform:
        if not self.low < self.high:
            raise ValueError(f"{self.key}: needs low < high")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        return float(np.exp(rng.uniform(math.log(self.low), math.log(self.high))))


class Integer(_Parameter):
    """Uniform on the integers ``low, ..., high`` (both included), e.g. for seeds."""

    distribution: Literal["integer"]
    low: int
    high: int

    @model_validator(mode="after")
    def _check(self) -> Integer:
        if not self.low <= self.high:
            raise ValueError(f"{self.key}: needs low <= high")
        return self

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(self.low, self.high, endpoint=True))


class Choice(_Parameter):
    """One of ``values``, with probabilities proportional to ``weights`` (default: equal)."""

    distribution: Literal["choice"]
    values: list[Any] = Field(min_length=1)
    weights: list[float] | None = None

    @model_validator(mode="after")
    def _check(self) -> Choice:
        if self.weights is not None:
            w = np.asarray(self.weights, float)
            with np.errstate(over="ignore"):
                total = w.sum() if w.ndim == 1 else np.nan
            if w.shape != (len(self.values),) or np.any(w < 0) or not 0 < total < np.inf:
                raise ValueError(
                    f"{self.key}: weights need one non-negative entry per value and a positive sum"
                )
        return self

    def draw(self, rng: np.random.Generator) -> Any:
        if self.weights is None:
            return self.values[int(rng.integers(len(self.values)))]
        w = np.asarray(self.weights, float)
        return self.values[int(rng.choice(len(self.values), p=w / w.sum()))]


class Grid(_Parameter):
    """Every value in turn: the grid keys of a spec span their Cartesian product."""

    distribution: Literal["grid"]
    values: list[Any] = Field(min_length=1)


Parameter = Annotated[
    Uniform | Normal | LogUniform | Integer | Choice | Grid, Field(discriminator="distribution")
]
_RANDOM = (Uniform, Normal, LogUniform, Integer, Choice)
_CONTINUOUS = (Uniform, Normal, LogUniform)


class OutputConfig(_Model):
    """What a campaign keeps beyond the metrics, and how it ranks runs."""

    series_every: int = Field(0, ge=0)
    worst_metric: str = "rms_z1"

    @model_validator(mode="after")
    def _check(self) -> OutputConfig:
        if self.worst_metric not in SCALAR_METRICS:
            raise ValueError(
                f"worst_metric {self.worst_metric!r}: one of {', '.join(SCALAR_METRICS)}"
            )
        return self


class CampaignSpec(_Model):
    """A validated campaign spec (the TOML file, see ``docs/campaigns.md``)."""

    name: str = "campaign"
    description: str = ""
    scenario: str
    runs: int = Field(ge=1)
    seed: int = Field(ge=0)
    chunk_size: int | None = Field(None, ge=1)
    set_: dict[str, Any] = Field(default_factory=dict, alias="set")
    vary: list[Parameter] = Field(default_factory=list)
    output: OutputConfig = OutputConfig()

    @model_validator(mode="after")
    def _unique(self) -> CampaignSpec:
        seen: set[str] = set()
        for p in self.vary:
            base = p.key.split("[")[0]
            if p.key in seen or base in seen:
                raise ValueError(f"{p.key}: varied twice")
            seen.add(p.key)
        whole = {p.key for p in self.vary if "[" not in p.key}
        for p in self.vary:
            if "[" in p.key and p.key.split("[")[0] in whole:
                raise ValueError(f"{p.key}: its list is also varied as a whole")
        return self


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, full + "."))
        else:
            out[full] = value
    return out


def _format_error(err: ValidationError, label: str) -> str:
    first = err.errors()[0]
    loc_parts = []
    for part in first["loc"]:
        if isinstance(part, int) and loc_parts and loc_parts[-1] == "vary":
            loc_parts[-1] = f"vary[{part}]"
        elif isinstance(part, str) and part in _DISTRIBUTIONS:
            continue
        else:
            loc_parts.append(str(part))
    loc = ".".join(loc_parts)
    if first["type"] == "extra_forbidden":
        what = "unknown key"
    elif first["type"] == "union_tag_invalid":
        what = (
            f"unknown distribution {first['input'].get('distribution')!r} "
            f"(one of {', '.join(_DISTRIBUTIONS)})"
        )
    elif first["type"] == "union_tag_not_found":
        what = f"needs a distribution (one of {', '.join(_DISTRIBUTIONS)})"
    else:
        what = first["msg"].removeprefix("Value error, ")
        if "input" in first and not isinstance(first["input"], dict):
            what += f" (got {first['input']!r})"
    return f"{label}: {loc}: {what}" if loc else f"{label}: {what}"


_DISTRIBUTIONS = ("uniform", "normal", "log-uniform", "integer", "choice", "grid")


# --- keys into a scenario -------------------------------------------------------------------


def _split_key(key: str) -> tuple[str, int | None]:
    if key.endswith("]"):
        name, _, index = key[:-1].partition("[")
        return name, int(index)
    return key, None


def _lookup(data: dict[str, Any], key: str) -> Any:
    """The value at a dotted key of a dumped scenario; KeyError names the missing part."""
    name, index = _split_key(key)
    node: Any = data
    for part in name.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(part)
        node = node[part]
    if index is not None:
        if not isinstance(node, list):
            raise KeyError(f"{name} is not a list")
        if index >= len(node):
            raise KeyError(f"{name} has {len(node)} entries")
        node = node[index]
    return node


def _overrides(base: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """Dotted-key overrides for :meth:`Scenario.with_overrides`; list entries become lists."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        name, index = _split_key(key)
        if index is None:
            out[name] = value
            continue
        current = out.get(name)
        if current is None:
            current = list(_lookup(base, name))
            out[name] = current
        current[index] = value
    return out


# --- the campaign ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Campaign:
    """A campaign ready to run: its spec and the base scenario every run starts from.

    Build one with :func:`load_campaign`.

    Attributes
    ----------
    spec : CampaignSpec
        The validated spec (with ``runs`` already overridden when asked).
    scenario : Scenario
        The base scenario, with the spec's ``[set]`` and the caller's overrides applied.
    label : str
        Where the spec came from, for messages.
    text : str
        The spec's TOML text.
    """

    spec: CampaignSpec
    scenario: Scenario
    label: str = "campaign"
    text: str = ""
    _base: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    # A choice or grid value that names a file (a ship parameter set, a URDF, a module), by
    # (key, value): that file, absolute, for workers elsewhere on this machine and for the
    # fingerprint.
    _files: dict[tuple[str, str], Path] = field(default_factory=dict, repr=False, compare=False)

    @property
    def runs(self) -> int:
        """Number of runs."""
        return self.spec.runs

    @property
    def keys(self) -> tuple[str, ...]:
        """The varied keys, in the spec's order."""
        return tuple(p.key for p in self.spec.vary)

    @property
    def grid_points(self) -> int:
        """Number of points of the grid (1 without grid keys)."""
        return math.prod(len(p.values) for p in self.spec.vary if isinstance(p, Grid))

    def parameters(self, index: int) -> dict[str, Any]:
        """The varied values of run ``index``, by key.

        Random values come from ``numpy.random.default_rng([seed, index])``, drawn in the
        spec's order; grid values cycle through the grid, run ``index`` on point
        ``index % grid_points`` (the first grid key varies slowest).
        """
        if index < 0:
            raise ValueError("run index must be non-negative")
        rng = np.random.default_rng([self.spec.seed, index])
        grid = [p for p in self.spec.vary if isinstance(p, Grid)]
        point = index % self.grid_points
        grid_values: dict[str, Any] = {}
        for p in reversed(grid):
            point, j = divmod(point, len(p.values))
            grid_values[p.key] = p.values[j]
        out = {}
        for p in self.spec.vary:
            out[p.key] = grid_values[p.key] if isinstance(p, Grid) else p.draw(rng)
        return out

    def overrides(self, index: int) -> dict[str, Any]:
        """Run ``index`` as dotted-key overrides of the base scenario."""
        values = {
            key: str(self._files[key, value]) if (key, value) in self._files else value
            for key, value in self.parameters(index).items()
        }
        return _overrides(self._base, values)

    def scenario_for(self, index: int) -> Scenario:
        """The scenario of run ``index``; :class:`ScenarioError` when its values are invalid."""
        return self.scenario.with_overrides(self.overrides(index))

    def fingerprint(self) -> dict[str, Any]:
        """What fixes the results of every run: compared before a campaign resumes.

        Neither the number of runs (more runs extend a campaign), nor the chunk size, nor the
        workers change any run's result, so they are not part of it.
        """
        from . import __version__

        return {
            "format": FORMAT,
            "eltrack": __version__,
            "scenario": self.scenario.to_toml(),
            # The content of the files the plant reads: an edited model is another campaign.
            "files": {
                **{
                    key: hashlib.sha256(path.read_bytes()).hexdigest()
                    for key, path in _local_files(self.scenario).items()
                },
                # The files a varied value names, each by its key and value.
                **{
                    f"{key} = {value}": hashlib.sha256(path.read_bytes()).hexdigest()
                    for (key, value), path in sorted(self._files.items())
                },
            },
            "seed": self.spec.seed,
            "vary": [p.model_dump(mode="json") for p in self.spec.vary],
            "series_every": self.spec.output.series_every,
        }


def _local_files(scenario: Scenario) -> dict[str, Path]:
    """The plant settings that name a file (a ship or arm parameter set, a URDF file, a
    user's module): dotted key -> that file, as its loader would find it from here."""
    out = {}
    for name in ("parameters", "urdf", "module"):
        value = getattr(scenario.plant, name, None)
        if isinstance(value, str) and Path(value).expanduser().is_file():
            out[f"plant.{name}"] = Path(value).expanduser().resolve()
    return out


def _check_parameter(
    p: Any, i: int, base: dict[str, Any], scenario: Scenario, label: str
) -> dict[tuple[str, str], Path]:
    """Check one varied parameter against the scenario; returns the files its values name
    (see ``Campaign._files``)."""
    where = f"{label}: vary[{i}] ({p.key})"
    try:
        current = _lookup(base, p.key)
    except KeyError as exc:
        raise CampaignError(f"{where}: the scenario has no such key ({exc.args[0]})") from None
    if isinstance(current, dict):
        raise CampaignError(f"{where}: is a table; vary one of its values")
    if isinstance(current, bool) and not isinstance(p, (Choice, Grid)):
        raise CampaignError(f"{where}: is true/false; use choice or grid")
    if isinstance(current, int) and not isinstance(current, bool) and isinstance(p, _CONTINUOUS):
        raise CampaignError(f"{where}: is an integer; use integer, choice or grid")
    if isinstance(current, (list, str)) and not isinstance(p, (Choice, Grid)):
        kind = "a list" if isinstance(current, list) else "text"
        raise CampaignError(f"{where}: is {kind}; use choice or grid (or index a list entry)")
    files: dict[tuple[str, str], Path] = {}
    # The values to build before anything runs: every value of a choice or a grid; the ends of
    # a range (the largest float below an open upper end), so that a range reaching outside
    # what the key accepts is refused rather than run as invalid runs. A normal has no ends.
    if isinstance(p, (Choice, Grid)):
        values = list(p.values)
    elif isinstance(p, Integer):
        values = [p.low, p.high]
    elif isinstance(p, (Uniform, LogUniform)):
        values = [p.low, float(np.nextafter(p.high, p.low))]
    else:
        values = []
    if values:
        # Built, not only validated: a ship parameter set that does not exist, say, is found
        # here rather than as a campaign of invalid runs.
        for value in values:
            try:
                sc = scenario.with_overrides(_overrides(base, {p.key: value}))
                sc.build()
            except (ScenarioError, ValueError, FileNotFoundError) as exc:
                msg = str(exc).split(": ", 1)[-1] if isinstance(exc, ScenarioError) else str(exc)
                raise CampaignError(f"{where}: value {value!r}: {msg}") from None
            path = _local_files(sc).get(p.key) if isinstance(value, str) else None
            if path is not None:
                files[p.key, value] = path
    return files


def load_campaign(
    source: str | Path,
    runs: int | None = None,
    overrides: dict[str, Any] | None = None,
) -> Campaign:
    """Load and check a campaign spec.

    Parameters
    ----------
    source : str or Path
        The spec's TOML file. A relative ``scenario`` path in it is read relative to the
        spec's folder.
    runs : int, optional
        Override the spec's number of runs.
    overrides : dict, optional
        Dotted keys to values applied to the base scenario (as ``eltrack run --set``), after
        the spec's own ``[set]`` table. A varied key cannot be overridden.

    Raises
    ------
    CampaignError
        Missing file, malformed TOML, unknown or mistyped field, a varied key the scenario
        does not have, a distribution that does not fit the key's type, a bad choice value.
    """
    path = Path(source)
    if path.is_dir():
        raise CampaignError(f"{path}: is a folder, not a campaign spec")
    if not path.is_file():
        raise CampaignError(f"{path}: file not found")
    label = str(path)
    try:
        text = read_text(path, label)
        data = parse_toml(text, label)
    except ScenarioError as exc:
        raise CampaignError(str(exc)) from None
    if runs is not None and runs < 1:
        raise CampaignError(f"--runs {runs}: needs at least one run")
    if "set" in data and not isinstance(data["set"], dict):
        raise CampaignError(f"{label}: set: must be a table of dotted keys")
    if "set" in data:
        data["set"] = _flatten(data["set"])
    try:
        # The file as written, its own run count included, even when --runs replaces it.
        spec = CampaignSpec.model_validate(data)
        if runs is not None:
            spec = CampaignSpec.model_validate({**data, "runs": runs})
    except ValidationError as err:
        raise CampaignError(_format_error(err, label)) from None
    return _campaign(spec, label, text, path.parent, overrides or {})


def _campaign(
    spec: CampaignSpec, label: str, text: str, folder: Path, overrides: dict[str, Any]
) -> Campaign:
    varied = {p.key.split("[")[0] for p in spec.vary}
    for key in spec.set_:
        if key.split("[")[0] in varied:
            raise CampaignError(f"{label}: set: {key}: the campaign varies this key")
    for key in overrides:
        if key.split("[")[0] in varied:
            raise CampaignError(f"--set {key}: the campaign varies this key")
    source = spec.scenario
    if source.endswith(".toml") or "/" in source or os.sep in source:
        scenario_path = Path(source)
        if not scenario_path.is_absolute():
            scenario_path = folder / scenario_path
        source = str(scenario_path)
    merged = {**spec.set_, **overrides}
    try:
        # A malformed key is named where it was written: the spec's [set] or the command's --set.
        scenario = load_scenario(
            source, merged, labels={k: "[set]" for k in spec.set_ if k not in overrides}
        )
        # A file named relative to this working directory is named absolutely for the
        # workers, which may run elsewhere on this machine (a cluster of the user's own).
        absolute = {k: str(p) for k, p in _local_files(scenario).items()}
        if absolute:
            scenario = scenario.with_overrides(absolute)
        scenario.build()
    except ScenarioError as exc:
        raise CampaignError(f"{label}: scenario: {exc}") from None
    base = scenario.model_dump(mode="python")
    files: dict[tuple[str, str], Path] = {}
    for i, p in enumerate(spec.vary):
        files.update(_check_parameter(p, i, base, scenario, label))
    return Campaign(spec=spec, scenario=scenario, label=label, text=text, _base=base, _files=files)


# --- the work of one chunk (runs on a worker) -----------------------------------------------


@dataclass(frozen=True)
class ChunkTask:
    """One chunk of consecutive runs, as sent to a worker.

    Attributes
    ----------
    scenario : dict
        The base scenario (``Scenario.model_dump``).
    runs : tuple of (int, dict)
        Run index and its dotted-key overrides of the base scenario.
    series_every : int
        Keep every k-th sample of ``p``, ``z1`` and the actuator force; 0 keeps none.
    threads : int
        Numba threads for the kernel call.
    """

    scenario: dict[str, Any]
    runs: tuple[tuple[int, dict[str, Any]], ...]
    series_every: int = 0
    threads: int = 1


def _metric_arrays(metrics: list[dict[str, Any] | None], nu: int) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name in SCALAR_METRICS:
        out[name] = np.array(
            [np.nan if m is None or m[name] is None else float(m[name]) for m in metrics]
        )
    for name in VECTOR_METRICS:
        rows = []
        for m in metrics:
            value = None if m is None else m[name]
            rows.append(
                np.full(nu, np.nan)
                if value is None
                else np.array([np.nan if x is None else float(x) for x in value])
            )
        out[name] = np.array(rows).reshape(len(metrics), nu)
    return out


def run_chunk(task: ChunkTask) -> xr.Dataset:
    """Simulate one chunk of runs and return its results (the function a worker runs).

    Each run's scenario is built from the base and its overrides; a run whose values make no
    valid scenario gets status code :data:`INVALID` and its message. The valid runs go through
    :func:`eltrack.sim.batch.simulate_batch`, one kernel call per group of runs that share
    simulation settings and array shapes.

    Returns
    -------
    xarray.Dataset
        Dimension ``run`` (and ``actuator``, ``sample``, ``coord`` as needed): ``status``,
        ``status_code``, ``stop_time``, ``late_start``, ``n_steps``, the metrics; timings in
        ``attrs``.
    """
    from .sim.batch import simulate_batch
    from .sim.closed_loop import build_closed_loop

    start = time.perf_counter()
    base = Scenario.model_validate(task.scenario)
    base_plant = base.build()[0]
    actuators = list(base_plant.actuators)
    coords_names = list(base_plant.coordinates)
    nu = len(actuators)
    n = len(coords_names)
    index = [i for i, _ in task.runs]
    count = len(index)
    status = [""] * count
    code = np.zeros(count, dtype=np.int64)
    stop_time = np.zeros(count)
    late_start = np.full(count, np.nan)
    n_steps = np.zeros(count, dtype=np.int64)
    metrics: list[dict[str, Any] | None] = [None] * count
    series: list[xr.Dataset | None] = [None] * count
    groups: dict[tuple[float, float, float], list[tuple[int, Any]]] = {}
    for j, (_, overrides) in enumerate(task.runs):
        try:
            sc = base.with_overrides(overrides)
            comps = sc.build()
            if list(comps[0].actuators) != actuators:
                raise ScenarioError("the plant's actuators differ from the base scenario's")
        except (ScenarioError, ValueError, FileNotFoundError) as exc:
            status[j] = f"invalid: {exc}"
            code[j] = INVALID
            continue
        sim = sc.simulation
        groups.setdefault((sim.dt, sim.horizon, sim.late_start), []).append((j, comps))
    build_s = time.perf_counter() - start
    compile_s = kernel_s = 0.0
    calls = 0
    for (dt, horizon, late), members in groups.items():
        # A run whose Python model raises is a row of its own (MODEL_RAISED, its metrics up
        # to there): simulate_batch then runs that group one run at a time.
        outcomes, timing = simulate_batch(
            [c for _, c in members], dt, horizon, task.series_every, late, task.threads
        )
        compile_s += timing.compile_s
        kernel_s += timing.wall_s
        calls += timing.groups
        for (j, comps), res in zip(members, outcomes, strict=True):
            code[j] = res.status
            stop_time[j] = res.stop_time
            late_start[j] = res.late_start
            n_steps[j] = max(res.k_done - 1, 0)
            status[j] = status_text(
                res.status, res.stop_time, res.fault_value, res.error, res.k_done, res.dt
            )
            metrics[j] = run_metrics(res)
            if task.series_every:
                loop = build_closed_loop(*comps)
                ds = make_dataset(res.raw(), *comps, loop.layout)
                series[j] = ds[list(SERIES_VARIABLES)]
    data: dict[str, Any] = {
        "status": ("run", np.array(status, dtype=object)),
        "status_code": ("run", code),
        "stop_time": ("run", stop_time, {"units": "s"}),
        "late_start": (
            "run",
            late_start,
            {"units": "s", "long_name": "start of the late metric window (notes §7)"},
        ),
        "n_steps": ("run", n_steps),
    }
    for name, arr in _metric_arrays(metrics, nu).items():
        data[name] = (("run", "actuator") if arr.ndim == 2 else ("run",), arr)
    coords: dict[str, Any] = {
        "run": ("run", np.array(index, dtype=np.int64)),
        "actuator": ("actuator", actuators),
    }
    if task.series_every:
        length = max((s.sizes["time"] for s in series if s is not None), default=0)
        time_arr = np.full((count, length), np.nan)
        arrays = {
            "p": np.full((count, length, n), np.nan),
            "z1": np.full((count, length, n), np.nan),
            "tau_actuator": np.full((count, length, nu), np.nan),
        }
        for j, s in enumerate(series):
            if s is None:
                continue
            k = s.sizes["time"]
            time_arr[j, :k] = s["time"].values
            for name, arr in arrays.items():
                arr[j, :k] = s[name].values
        data["time"] = (("run", "sample"), time_arr, {"units": "s"})
        data["p"] = (("run", "sample", "coord"), arrays["p"])
        data["z1"] = (("run", "sample", "coord"), arrays["z1"])
        data["tau_actuator"] = (("run", "sample", "actuator"), arrays["tau_actuator"])
        coords["sample"] = ("sample", np.arange(length))
        coords["coord"] = ("coord", coords_names)
    attrs = {
        "worker_pid": os.getpid(),
        "worker_host": os.uname().nodename,
        "build_s": build_s,
        "compile_s": compile_s,
        "kernel_s": kernel_s,
        "kernel_calls": calls,
        "threads": task.threads,
        "chunk_s": time.perf_counter() - start,
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def replay_run(scenario: dict[str, Any], run: int | None = None) -> xr.Dataset:
    """Simulate one run with its full series (the scenario's own ``record_every``).

    ``run``, the run's index in its campaign, goes to the result's ``campaign_run``
    attribute.
    """
    from .experiment import run_scenario

    ds = run_scenario(Scenario.model_validate(scenario))
    if run is not None:
        ds.attrs["campaign_run"] = run
    return ds


# matplotlib does not draw from two threads of a process at once (a worker with many threads).
_DRAWING = threading.Lock()


def write_replay_figure(ds: xr.Dataset, folder: str, name: str) -> None:
    """Draw one of :data:`eltrack.plots.PAPER_FIGURES` of a replayed run into ``folder``.

    ``ds`` may be the run thinned for figures (:func:`eltrack.plots.thin`): a figure task
    then receives a tenth of the full series.
    """
    from .report import write_run

    with _DRAWING:
        write_run(ds, folder, figures=[name], data=False)


# --- the client side ------------------------------------------------------------------------

# Seven digits or more: zero-padded to seven, as _chunk_path writes them.
_CHUNK_FILE = re.compile(r"^runs-(\d{7,})-(\d{7,})\.npz$")


def _chunk_path(folder: Path, first: int, last: int) -> Path:
    return folder / "chunks" / f"runs-{first:07d}-{last:07d}.npz"


def _finished_chunks(folder: Path) -> list[tuple[int, int, Path]]:
    chunks = folder / "chunks"
    if not chunks.is_dir():
        return []
    out = []
    for entry in sorted(chunks.iterdir()):
        match = _CHUNK_FILE.match(entry.name)
        if match:
            out.append((int(match.group(1)), int(match.group(2)), entry))
    # Sorted by first run (the names are zero-padded): an overlap is with the chunk before.
    for (_, last, before), (first, _, after) in itertools.pairwise(out):
        if first <= last:
            raise CampaignError(
                f"{after} and {before} hold the same runs (from {first}): two commands wrote to "
                f"{folder} at once? Delete one of the two files to go on"
            )
    return out


def _remove_unused(folder: Path, made: bool) -> None:
    # A folder this command made and left with nothing but its lock file.
    if made and [p.name for p in folder.iterdir()] == [".lock"]:
        (folder / ".lock").unlink()
        folder.rmdir()


@contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """Hold ``folder`` for this command alone: a second command on it stops at once, instead
    of simulating the same runs into chunk files of its own."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX: no lock
        yield
        return
    with open(folder / ".lock", "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise CampaignError(
                f"{folder}: another campaign command ({holder}) is running on this folder"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()} on {socket.gethostname()}")
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _plan_chunks(pending: Sequence[int], size: int, slots: int = 1) -> list[list[int]]:
    """Consecutive pending runs, cut into chunks of at most ``size``.

    Toward the end the chunks shrink, to no less than an eighth of ``size``: a chunk takes at
    most a ``2 * slots``-th of the runs not yet planned (guided self-scheduling, Polychronopoulos
    and Kuck, 1987). The workers' last chunks are then short and they finish close together,
    instead of one idling through another's last full chunk (docs/performance.md).
    """
    smallest = max(1, math.ceil(size / 8))
    left = len(pending)
    chunks: list[list[int]] = []
    for _, grp in itertools.groupby(enumerate(pending), key=lambda t: t[1] - t[0]):
        block = [i for _, i in grp]
        k = 0
        while k < len(block):
            take = min(size, max(smallest, math.ceil(left / (2 * max(1, slots)))))
            chunks.append(block[k : k + take])
            k += len(chunks[-1])
            left -= len(chunks[-1])
    return chunks


def default_chunk_size(runs: int, slots: int) -> int:
    """About twenty chunks per worker slot, between 1 and 100 runs each.

    Enough chunks that the last ones finish close together and an interruption loses
    little; few enough that the per-task cost (scheduling, one file each) stays small.
    """
    return max(1, min(100, math.ceil(runs / (20 * max(1, slots)))))


def check_folder(folder: str | Path, campaign: Campaign) -> bool:
    """Check that ``folder`` can hold ``campaign``; True when it already does (a resume).

    Raises
    ------
    CampaignError
        The folder holds another campaign (the message names what differs), or it exists,
        is not empty and holds no campaign, or it cannot be written (or created).
    """
    folder = Path(folder)
    try:
        # Nothing is made here: the folder is, only once the campaign starts.
        check_writable(folder)
    except OSError as exc:
        raise CampaignError(
            f"{folder}: cannot write there ({exc.strerror or exc}); choose another --out"
        ) from None
    manifest = folder / "campaign.json"
    mine = campaign.fingerprint()
    if manifest.is_file():
        try:
            stored = json.loads(manifest.read_text())["fingerprint"]
            if not isinstance(stored, dict):
                raise TypeError
        except (ValueError, KeyError, TypeError):
            raise CampaignError(f"{manifest}: unreadable; not a campaign folder?") from None
        for key in mine:
            if stored.get(key) != mine[key]:
                what = _difference(key, stored.get(key), mine[key])
                raise CampaignError(
                    f"{folder} holds another campaign ({what}); resume it with its own "
                    "spec and --set values, or choose another --out"
                )
        return True
    # A lone lock file is a command's that stopped before its manifest was written.
    if folder.exists() and (
        not folder.is_dir() or any(p.name != ".lock" for p in folder.iterdir())
    ):
        raise CampaignError(f"{folder}: exists and is not a campaign folder; choose another --out")
    return False


def _difference(key: str, there: Any, here: Any) -> str:
    """What differs between a folder's fingerprint entry and this campaign's, for a message:
    the dotted keys of a scenario or of the plant's files."""
    if key == "scenario" and isinstance(there, str):
        old, new = _flatten(tomllib.loads(there)), _flatten(tomllib.loads(here))
    elif key == "files" and isinstance(there, dict):
        old, new = there, here
    elif key == "vary" and isinstance(there, list) and isinstance(here, list):
        for i, (a, b) in enumerate(zip(there, here, strict=False)):
            if a != b and isinstance(a, dict) and isinstance(b, dict):
                fields = sorted(k for k in {*a, *b} if a.get(k) != b.get(k))
                return f"vary[{i}] differs in {', '.join(fields)}: {a} there, {b} here"
        return f"vary differs: {len(there)} parameters there, {len(here)} here"
    else:
        return f"{key} differs"
    keys = [k for k in sorted({*old, *new}) if old.get(k) != new.get(k)]
    if key == "files":
        return f"the file that {', '.join(keys)} names has changed"
    shown = [f"{k} = {old.get(k)!r} there, {new.get(k)!r} here" for k in keys[:3]]
    more = f" and {len(keys) - 3} more" if len(keys) > 3 else ""
    return "scenario differs: " + "; ".join(shown) + more


def _write_manifest(folder: Path, campaign: Campaign, extra: dict[str, Any]) -> None:
    manifest = folder / "campaign.json"
    data = {
        "name": campaign.spec.name,
        "description": campaign.spec.description,
        "runs": campaign.runs,
        "spec": campaign.text,
        "fingerprint": campaign.fingerprint(),
        **extra,
    }
    with atomic_path(manifest) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")


def _parameter_variables(campaign: Campaign, index: Sequence[int]) -> dict[str, Any]:
    values = [campaign.parameters(i) for i in index]
    out: dict[str, Any] = {}
    for p in campaign.spec.vary:
        column = [v[p.key] for v in values]
        if all(isinstance(x, bool) for x in column):
            arr = np.array(column, dtype=bool)
        elif all(isinstance(x, int) and not isinstance(x, bool) for x in column):
            arr = np.array(column, dtype=np.int64)
        elif all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in column):
            arr = np.array(column, dtype=np.float64)
        else:
            arr = np.array(
                [x if isinstance(x, str) else json.dumps(x) for x in column], dtype=object
            )
        out[p.key] = ("run", arr, {"distribution": p.distribution})
    return out


def _with_parameters(ds: xr.Dataset, campaign: Campaign) -> xr.Dataset:
    params = _parameter_variables(campaign, ds["run"].values.tolist())
    return ds.assign(params)


# A chunk file is a plain numpy archive (no pickled objects) of the chunk Dataset's arrays,
# with its dimensions and attributes as JSON: about a millisecond to write or read, where a
# NetCDF file of the same few dozen small variables costs tens of milliseconds each way, time
# the client would take from the workers' cores on a small machine.


def _chunk_record(ds: xr.Dataset) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """A chunk Dataset as a chunk file holds it: plain arrays, and a JSON-ready layout."""
    arrays: dict[str, np.ndarray] = {}
    layout: dict[str, Any] = {"attrs": dict(ds.attrs), "coords": {}, "data_vars": {}}
    for kind, variables in (("coords", ds.coords), ("data_vars", ds.data_vars)):
        for name, var in variables.items():
            values = var.values
            if values.dtype == object:
                values = values.astype(str)
            key = f"a{len(arrays)}"
            arrays[key] = values
            layout[kind][name] = {"key": key, "dims": list(var.dims), "attrs": dict(var.attrs)}
    return arrays, layout


def _chunk_dataset(arrays: Any, layout: dict[str, Any]) -> xr.Dataset:
    """The chunk Dataset of a chunk file's arrays (a mapping by key) and parsed layout."""
    parts = {
        kind: {
            name: (meta["dims"], arrays[meta["key"]], meta["attrs"])
            for name, meta in layout[kind].items()
        }
        for kind in ("coords", "data_vars")
    }
    return xr.Dataset(parts["data_vars"], coords=parts["coords"], attrs=layout["attrs"])


def _as_read(ds: xr.Dataset, path: Path | None = None) -> xr.Dataset:
    """What :func:`_load_chunk` of ``ds``'s chunk file gives; with ``path``, that file is
    written too (whole or not at all)."""
    arrays, layout = _chunk_record(ds)
    text = json.dumps(layout)
    if path is not None:
        with atomic_path(path) as tmp, tmp.open("wb") as fh:
            np.savez(fh, **arrays, layout=np.array(text))
    return _chunk_dataset(arrays, json.loads(text))


def _load_chunk(path: Path) -> xr.Dataset:
    try:
        with np.load(path, allow_pickle=False) as archive:
            return _chunk_dataset(archive, json.loads(str(archive["layout"])))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        # Written whole or not at all, so damaged afterwards (a disk, a copy, a hand).
        raise CampaignError(
            f"{path}: unreadable chunk file ({type(exc).__name__}: {exc}); delete it and run "
            "the command again to redo its runs"
        ) from None


def _combine(parts: list[xr.Dataset], campaign: Campaign) -> xr.Dataset:
    """Chunks (as read from their files) as one campaign Dataset, its runs in order."""
    if not parts:
        return _finalize(xr.Dataset(coords={"run": ("run", np.zeros(0, np.int64))}), campaign)
    ds = xr.concat(parts, dim="run", data_vars="all", join="outer", combine_attrs="drop")
    ds = ds.sel(run=ds["run"] < campaign.runs)
    return _finalize(ds, campaign)


def _finalize(ds: xr.Dataset, campaign: Campaign) -> xr.Dataset:
    ds = ds.sortby("run")
    for name in ds.data_vars:
        # Text comes from a chunk file as fixed-width strings, from a worker as objects.
        if ds[name].dtype == object:
            ds[name] = ds[name].astype(str)
    ds.attrs = {
        "campaign": campaign.spec.name,
        "description": campaign.spec.description,
        "seed": campaign.spec.seed,
        "runs_planned": campaign.runs,
        "runs_done": int(ds.sizes.get("run", 0)),
        "parameters": list(campaign.keys),
        "metrics": list(METRIC_NAMES),
        "scenario": campaign.scenario.to_toml(),
        "spec": campaign.text,
    }
    return ds


def open_campaign(folder: str | Path, campaign: Campaign | None = None) -> xr.Dataset:
    """The finished runs of a campaign folder as one Dataset with a ``run`` dimension.

    Parameters
    ----------
    folder : str or Path
        A campaign's ``--out`` folder.
    campaign : Campaign, optional
        Keep only its runs (``run < campaign.runs``) and take its attributes; default: the
        spec stored in the folder.

    Returns
    -------
    xarray.Dataset
        Per run: the varied parameters (by dotted key), ``status``, ``status_code``,
        ``stop_time``, ``n_steps``, the notes §7 metrics, and the series when the campaign kept
        them.
    """
    folder = Path(folder)
    if campaign is None:
        manifest = folder / "campaign.json"
        if not manifest.is_file():
            raise CampaignError(f"{folder}: not a campaign folder (no campaign.json)")
        stored = json.loads(manifest.read_text())
        campaign = _campaign_from_manifest(stored, folder)
    parts = [_load_chunk(p) for first, _, p in _finished_chunks(folder) if first < campaign.runs]
    return _combine(parts, campaign)


def _campaign_from_manifest(stored: dict[str, Any], folder: Path) -> Campaign:
    data = tomllib.loads(stored["spec"])
    data["runs"] = int(stored.get("runs", data.get("runs", 1)))
    if "set" in data:
        data["set"] = _flatten(data["set"])
    spec = CampaignSpec.model_validate(data)
    scenario = Scenario.model_validate(tomllib.loads(stored["fingerprint"]["scenario"]))
    return Campaign(
        spec=spec,
        scenario=scenario,
        label=str(folder),
        text=stored["spec"],
        _base=scenario.model_dump(mode="python"),
    )


Progress = Callable[[int, int, str], None]


@dataclass
class CampaignRun:
    """What :func:`run_campaign` did, beyond the results.

    Attributes
    ----------
    dataset : xarray.Dataset
        Every finished run (this session's and earlier ones').
    runs_total, runs_skipped, runs_done_now : int
        Planned runs, runs found finished in the folder, runs simulated now.
    failed_chunks : list of str
        Chunks whose task failed (their runs are missing; a rerun retries them).
    compile_s : dict
        Compile time per worker process (``host:pid``) in this session.
    wall_s : float
        Time from start to the last chunk.
    workers : int
        Worker threads of the cluster.
    chunk_size : int
        Largest number of runs per chunk in this session (the last chunks are smaller).
    report : list of str
        What the report wrote in the folder (:func:`eltrack.campaign_report.write_report`);
        empty when it did not run (no folder, runs missing, chunks failed).
    """

    dataset: xr.Dataset
    runs_total: int
    runs_skipped: int
    runs_done_now: int
    failed_chunks: list[str]
    compile_s: dict[str, float]
    wall_s: float
    workers: int
    chunk_size: int
    report: list[str] = field(default_factory=list)


# Settings of the embedded cluster. A chunk is seconds of one compiled call, so distributed's
# defaults for many short Python tasks only cost here: its statistical profiler samples each
# worker's thread 100 times a second, work stealing rebalances every second, the event loops
# check their own latency every 20 ms, the system monitor runs every 500 ms and the nannies
# and workers read the workers' memory every 100 ms (for a limit a chunk's few megabytes never
# near). Idle, a two-worker cluster took 11 % of a core with the defaults, 3.9 % without the
# first four and 1.7 % with the memory read once a second (docs/performance.md).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.scheduler.work-stealing": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.tick.interval": "1s",
    # Each worker runs this module's dask_setup: it lets the command handle Ctrl-C.
    "distributed.worker.preload": ["eltrack.worker_image"],
}


def check_scheduler_address(address: str, timeout: float = 5.0) -> None:
    """Refuse an address distributed cannot parse (scheme, host and port), or one where
    nothing accepts a connection within ``timeout`` seconds: :class:`CampaignError` with the
    reason. distributed's client would retry for its 30 s time-out before saying so."""
    from distributed.comm import registry
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address)
        registry.get_backend(scheme)
        host_port = parse_host_port(location) if scheme in ("tcp", "tls", "ws", "wss") else None
    except ValueError as exc:
        raise CampaignError(f"scheduler {address}: {exc}") from None
    if host_port is not None:
        try:
            conn = socket.create_connection(host_port, timeout=timeout)
        except OSError as exc:
            reason = "no answer" if isinstance(exc, TimeoutError) else exc.strerror or str(exc)
            raise CampaignError(
                f"scheduler {address}: cannot connect ({reason}); is `dask scheduler` running "
                "there?"
            ) from None
        with conn:
            if scheme == "tcp":
                # A scheduler sends its handshake as soon as it accepts. Something else that
                # accepts (the dashboard's HTTP port) sends nothing, and distributed's client
                # then waits on it for ever, whatever its time-out (distributed 2026.11).
                try:
                    spoke = bool(conn.recv(1))
                except OSError:
                    spoke = False
                if not spoke:
                    raise CampaignError(
                        f"scheduler {address}: something accepts connections there but is not "
                        f"a dask scheduler (no handshake within {timeout:g} s); the dashboard's "
                        "port (8787) instead of the scheduler's (8786)?"
                    )


def _sees_folder(client: Any, cluster: Any) -> bool:
    """Whether the workers share this machine's files (the local cluster, or loopback ones)."""
    if cluster is not None:
        return True
    hosts = {urlparse(address).hostname for address in client.scheduler_info()["workers"]}
    return bool(hosts) and hosts <= {"127.0.0.1", "localhost", "::1", socket.gethostname()}


def _local_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


# Outside finalizers: the caller lets go of each finished chunk's future here.
@interrupts_outside_finalizers()
def run_campaign(
    campaign: Campaign,
    out: str | Path | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    chunk_size: int | None = None,
    threads: int | None = None,
    progress: Progress | None = None,
    report: bool = True,
) -> CampaignRun:
    """Run a campaign on Dask, writing each finished chunk to ``out`` as it arrives.

    Parameters
    ----------
    campaign : Campaign
        From :func:`load_campaign`.
    out : str or Path, optional
        The campaign folder. Finished runs found there are skipped (after checking the folder
        holds the same campaign); without it nothing is written and nothing resumes.
    workers : int, optional
        Worker processes of the embedded ``LocalCluster`` (default: one per core).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``) instead of a local cluster.
    client : distributed.Client, optional
        An existing client to use (neither closed nor restarted here).
    chunk_size : int, optional
        Largest number of runs per chunk (default: the spec's, else :func:`default_chunk_size`).
    threads : int, optional
        Numba threads per chunk (default: cores / workers on the local cluster, else 1).
    progress : callable, optional
        ``progress(runs_done, runs_total, phase)``, called as chunks finish.
    report : bool
        With ``out``: write ``runs.csv``, the summaries, the figures and the replayed worst run
        (:mod:`eltrack.campaign_report`) once every run is done.

    Returns
    -------
    CampaignRun
        The results as a Dataset with a ``run`` dimension, and what the session did.
    """
    import dask
    from distributed import Client, LocalCluster, as_completed

    local = client is None and scheduler is None
    start_method = "forkserver" if local and start_forkserver() else "spawn"
    folder = Path(out) if out is not None else None
    done: set[int] = set()
    parts: list[xr.Dataset] = []  # this session's chunks
    earlier: list[tuple[int, int, Path]] = []  # the chunk files found at the start
    # The folder's lock, held from before the cluster starts to the end: a second command on
    # the folder stops at once, before it starts workers of its own.
    lock = ExitStack()
    made_folder = False
    if folder is not None:
        check_folder(folder, campaign)
        made_folder = not folder.exists()
        folder.mkdir(parents=True, exist_ok=True)
        try:
            lock.enter_context(_folder_lock(folder))
            earlier = _finished_chunks(folder)
        except BaseException:
            lock.close()
            _remove_unused(folder, made_folder)
            raise
        for first, last, _ in earlier:
            done.update(range(first, last + 1))
    pending = [i for i in range(campaign.runs) if i not in done]
    skipped = campaign.runs - len(pending)
    # The report's own figures are drawn here, at the end. The first figure of a process
    # pays for matplotlib's import, font cache and fonts (0.4 s): paid now instead, in a
    # thread, while this process would only wait for the workers to start.
    warm_up = None
    if folder is not None and report:
        from .campaign_report import warm_up_figures

        warm_up = threading.Thread(target=warm_up_figures, name="eltrack-warm-up", daemon=True)
        warm_up.start()

    cluster = None
    own_client = client is None
    cores = _local_cores()
    start = time.perf_counter()
    if progress:
        progress(skipped, campaign.runs, "starting workers")
    try:
        if client is None:
            if scheduler is not None:
                check_scheduler_address(scheduler)
                before = dask.config.get("scheduler", None)
                try:
                    client = Client(scheduler, timeout="30s")
                except BaseException as exc:
                    # The client names itself dask's scheduler before it connects and leaves
                    # it so when it fails: every later dask computation in this process would
                    # then ask for a client that does not exist.
                    dask.config.set(scheduler=before)
                    if isinstance(exc, ValueError):  # an address distributed cannot parse
                        raise CampaignError(f"scheduler {scheduler}: {exc}") from None
                    raise
            else:
                n_workers = workers or cores
                config = {
                    **LOCAL_CLUSTER_CONFIG,
                    "distributed.worker.multiprocessing-method": start_method,
                }
                # A Ctrl-C here would leave a half-started cluster no one can close.
                with held_interrupts():
                    with dask.config.set(config):
                        cluster = LocalCluster(
                            n_workers=n_workers,
                            threads_per_worker=1,
                            processes=True,
                            dashboard_address=":0",
                            # Every task's failure reaches the client as its exception, which
                            # the command reports in one line: the worker's own "Compute
                            # Failed" record of it (ERROR) would print it once more.
                            silence_logs=logging.CRITICAL,
                        )
                    client = Client(cluster)
                if threads is None:
                    threads = max(1, cores // n_workers)
        slots = sum(client.nthreads().values()) or 1
        if folder is not None:
            # Only once there is a cluster to run on: a campaign that never started leaves
            # no campaign behind (and no folder, when it made it).
            _write_manifest(folder, campaign, {})
            made_folder = False
        size = chunk_size or campaign.spec.chunk_size or default_chunk_size(len(pending), slots)
        threads = threads or 1
        base = campaign.scenario.model_dump(mode="python")
        futures = {}
        for block in _plan_chunks(pending, size, slots):
            task = ChunkTask(
                scenario=base,
                runs=tuple((i, campaign.overrides(i)) for i in block),
                series_every=campaign.spec.output.series_every,
                threads=threads,
            )
            fut = client.submit(
                run_chunk,
                task,
                pure=False,
                key=f"chunk-{block[0]}-{block[-1]}-{os.getpid()}-{time.monotonic_ns()}",
            )
            futures[fut] = (block[0], block[-1])
        if progress:
            progress(skipped, campaign.runs, "compiling on the workers")
        # Earlier sessions' chunks, read while the workers start on the pending ones: a
        # damaged file stops the command now, not after the simulations.
        parts += [_load_chunk(path) for first, _, path in earlier if first < campaign.runs]
        compile_s: dict[str, float] = {}
        failed: list[str] = []
        done_now = 0
        try:
            for fut in as_completed(futures):
                first, last = futures.pop(fut)
                try:
                    chunk = fut.result()
                except Exception as exc:  # noqa: BLE001 - any task failure is a lost chunk
                    failed.append(f"runs {first}-{last}: {type(exc).__name__}: {exc}")
                    continue
                chunk = _with_parameters(chunk, campaign)
                worker = f"{chunk.attrs['worker_host']}:{chunk.attrs['worker_pid']}"
                if chunk.attrs["compile_s"] > 0:
                    compile_s[worker] = compile_s.get(worker, 0.0) + chunk.attrs["compile_s"]
                # Kept as read back from its file: the campaign's Dataset at the end is then
                # what open_campaign gives, without reading every file again (0.45 s for
                # 1000 runs, while the workers would wait for the report's first task).
                path = None if folder is None else _chunk_path(folder, first, last)
                parts.append(_as_read(chunk, path))
                done_now += last - first + 1
                if progress:
                    progress(skipped + done_now, campaign.runs, "simulating")
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        wall_s = time.perf_counter() - start
        ds = _combine(parts, campaign)
        result = CampaignRun(
            dataset=ds,
            runs_total=campaign.runs,
            runs_skipped=skipped,
            runs_done_now=done_now,
            failed_chunks=failed,
            compile_s=compile_s,
            wall_s=wall_s,
            workers=slots,
            chunk_size=size,
        )
        if folder is not None:
            _write_manifest(
                folder,
                campaign,
                {
                    "last_session": {
                        "workers": slots,
                        "chunk_size": size,
                        "threads_per_chunk": threads,
                        "runs_done": done_now,
                        "runs_skipped": skipped,
                        "wall_s": wall_s,
                        "compile_s": compile_s,
                        "failed_chunks": failed,
                    }
                },
            )
            if report and ds.sizes["run"] == campaign.runs and not failed:
                from .campaign_report import write_report

                if progress:
                    progress(campaign.runs, campaign.runs, "replaying the worst run")
                warm_up.join()
                result.report = write_report(
                    ds, campaign, folder, result, client, _sees_folder(client, cluster)
                )
        return result
    finally:
        # Bounded waits: after an interrupt a worker may still be inside a compiled call, and
        # an unbounded close would keep the command alive after the user asked it to stop.
        try:
            if own_client and client is not None:
                client.close(timeout=10)
        finally:
            # Even when the client's close failed or was interrupted: the workers ignore
            # Ctrl-C, and nothing else would stop them before this process exits.
            if cluster is not None:
                cluster.close(timeout=20)
            if warm_up is not None:
                warm_up.join()
            lock.close()
            if folder is not None:
                _remove_unused(folder, made_folder)

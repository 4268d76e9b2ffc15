"""A campaign spec: the base scenario, the varied parameters, the number of runs and the seed.

A campaign spec (TOML) names a base scenario, the parameters to vary by dotted key, each with a
distribution or a grid (:mod:`eltrack.campaign.distributions`), the number of runs and a master
seed (``docs/campaigns.md``). Run ``i`` draws its values from
``numpy.random.default_rng([seed, i])`` only, so a run's parameters, and therefore its results,
do not depend on how many workers there are, how runs are chunked, or which runs were done
before. :func:`load_campaign` checks the whole spec against the scenario before anything runs.
"""

from __future__ import annotations

import hashlib
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, ValidationError, model_validator

from .. import __version__
from ..metrics import METRIC_NAMES
from ..scenario import Scenario, ScenarioError, load_scenario, parse_toml, read_text
from .distributions import (
    CONTINUOUS,
    DISTRIBUTIONS,
    Choice,
    Grid,
    Integer,
    LogUniform,
    Parameter,
    StrictModel,
    Uniform,
)

__all__ = [
    "FORMAT",
    "INVALID",
    "SCALAR_METRICS",
    "SERIES_VARIABLES",
    "VECTOR_METRICS",
    "Campaign",
    "CampaignError",
    "CampaignSpec",
    "OutputConfig",
    "campaign_from_manifest",
    "flatten",
    "load_campaign",
    "local_files",
]

INVALID = -1
"""Status code of a run whose sampled parameters make no valid scenario."""

# The per-actuator metrics (a column each in runs.csv), the others one number per run.
VECTOR_METRICS = ("max_abs_tau", "max_abs_tau_late", "tv_tau_per_s")
SCALAR_METRICS = tuple(m for m in METRIC_NAMES if m not in VECTOR_METRICS)
SERIES_VARIABLES = ("p", "z1", "tau_actuator")
# The campaign folder's format, part of the fingerprint: a folder of another format is
# another campaign.
FORMAT = 1


class CampaignError(ValueError):
    """A campaign that cannot be run; the message names the spec, the key and the problem."""


class OutputConfig(StrictModel):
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


class CampaignSpec(StrictModel):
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


def flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested TOML table as one level of dotted keys."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, full + "."))
        else:
            out[full] = value
    return out


def _format_error(err: ValidationError, label: str) -> str:
    first = err.errors()[0]
    loc_parts = []
    for part in first["loc"]:
        if isinstance(part, int) and loc_parts and loc_parts[-1] == "vary":
            loc_parts[-1] = f"vary[{part}]"
        elif isinstance(part, str) and part in DISTRIBUTIONS:
            continue
        else:
            loc_parts.append(str(part))
    loc = ".".join(loc_parts)
    if first["type"] == "extra_forbidden":
        what = "unknown key"
    elif first["type"] == "union_tag_invalid":
        what = (
            f"unknown distribution {first['input'].get('distribution')!r} "
            f"(one of {', '.join(DISTRIBUTIONS)})"
        )
    elif first["type"] == "union_tag_not_found":
        what = f"needs a distribution (one of {', '.join(DISTRIBUTIONS)})"
    else:
        what = first["msg"].removeprefix("Value error, ")
        if "input" in first and not isinstance(first["input"], dict):
            what += f" (got {first['input']!r})"
    return f"{label}: {loc}: {what}" if loc else f"{label}: {what}"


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
        return {
            "format": FORMAT,
            "eltrack": __version__,
            "scenario": self.scenario.to_toml(),
            # The content of the files the plant reads: an edited model is another campaign.
            "files": {
                **{
                    key: hashlib.sha256(path.read_bytes()).hexdigest()
                    for key, path in local_files(self.scenario).items()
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


def local_files(scenario: Scenario) -> dict[str, Path]:
    """The plant and reference settings that name a file (a ship or arm parameter set, a URDF
    file, a user's module, a reference's CSV): dotted key -> that file, as its loader would
    find it from here."""
    out = {}
    for section, names in (("plant", ("parameters", "urdf", "module")),
                           ("reference", ("module", "file"))):  # fmt: skip
        for name in names:
            value = getattr(getattr(scenario, section), name, None)
            if isinstance(value, str) and Path(value).expanduser().is_file():
                out[f"{section}.{name}"] = Path(value).expanduser().resolve()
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
    if isinstance(current, int) and not isinstance(current, bool) and isinstance(p, CONTINUOUS):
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
            path = local_files(sc).get(p.key) if isinstance(value, str) else None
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
        data["set"] = flatten(data["set"])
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
        absolute = {k: str(p) for k, p in local_files(scenario).items()}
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


def campaign_from_manifest(stored: dict[str, Any], folder: Path) -> Campaign:
    """The campaign a folder's manifest (``campaign.json``, parsed) describes: its spec and
    the base scenario it ran, as stored."""
    data = tomllib.loads(stored["spec"])
    data["runs"] = int(stored.get("runs", data.get("runs", 1)))
    if "set" in data:
        data["set"] = flatten(data["set"])
    spec = CampaignSpec.model_validate(data)
    scenario = Scenario.model_validate(tomllib.loads(stored["fingerprint"]["scenario"]))
    return Campaign(
        spec=spec,
        scenario=scenario,
        label=str(folder),
        text=stored["spec"],
        _base=scenario.model_dump(mode="python"),
    )

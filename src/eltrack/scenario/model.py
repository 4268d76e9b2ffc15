"""The whole scenario: its sections, the simulation settings, the baselines' tables; building
its plant, reference and controller; validating a scenario's data with errors that name the key.

The ``[controller]`` table and each ``[baselines.<kind>]`` table are validated by the model
of their kind, looked up in the registry of controller kinds
(:mod:`eltrack.controllers.registry`): a kind registered after this module was imported is
known as well as a built-in one.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Annotated, Any

import numpy as np
import tomli_w
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    SerializeAsAny,
    ValidationError,
    field_validator,
    model_validator,
)

from ..controllers.base import Controller
from ..controllers.ranb_config import RanbControllerConfig
from ..controllers.registry import (
    ConfigSection,
    ControllerConfig,
    UnknownKindError,
    controller_kind,
    controller_kinds,
)
from ..plants.base import Plant
from ..reality import check_forward_speed, check_step
from ..references import Reference
from ..sim.record import record_bytes
from ..sim.simulate import MAX_RECORD_BYTES, steps_for
from .errors import ScenarioError, format_error, in_section
from .overrides import apply_overrides, restore_kinds
from .reality import ActuatorsConfig, DigitalConfig, SensorsConfig, realize
from .sections import (
    PLANT_KINDS,
    REFERENCE_KINDS,
    CircleReferenceConfig,
    PlantConfig,
    ReferenceConfig,
    UsvPlantConfig,
)

__all__ = ["BaselinesConfig", "Scenario", "SimulationConfig", "section_kinds", "validate"]

_DEFAULT_CONTROLLER = "ranb"


def _controller_table(value: Any) -> Any:
    """A ``[controller]`` table validated by its kind's model (the registry's)."""
    if isinstance(value, dict):
        kind = value.get("kind", _DEFAULT_CONTROLLER)
        return controller_kind(kind).config.model_validate(value)
    return value


ControllerTable = Annotated[SerializeAsAny[ControllerConfig], BeforeValidator(_controller_table)]
"""A controller table of any registered kind."""


def baseline_kinds() -> list[str]:
    """The kinds ``compare`` runs as baselines, in the registry's order."""
    return [kind.name for kind in controller_kinds() if kind.baseline]


class BaselinesConfig(ConfigSection):
    """Gains of the baselines ``eltrack compare`` runs next to the paper's law: one table per
    registered baseline kind (``baselines.pid``), each of its kind's model."""

    # The tables are the registry's kinds, not fields: held as pydantic's extra values.
    model_config = ConfigDict(extra="allow")

    @model_validator(mode="before")
    @classmethod
    def _tables(cls, data: Any) -> Any:
        if isinstance(data, BaselinesConfig):
            return data
        if not isinstance(data, dict):
            raise ValueError("must be a table of the baselines' tables")
        known = baseline_kinds()
        problems: list[dict[str, Any]] = [
            {"type": "extra_forbidden", "loc": (name,), "input": table}
            for name, table in data.items()
            if name not in known
        ]
        out = {}
        for name in known:
            table = data.get(name, {})
            if isinstance(table, ConfigSection):
                out[name] = table
                continue
            try:
                out[name] = controller_kind(name).config.model_validate(table)
            except ValidationError as err:
                problems += [
                    {"type": e["type"], "loc": (name, *e["loc"]), "input": e["input"],
                     **({"ctx": e["ctx"]} if "ctx" in e else {})}
                    for e in err.errors()
                ]  # fmt: skip
        if problems:
            raise ValidationError.from_exception_data(cls.__name__, problems)
        return out

    def table(self, kind: str) -> ControllerConfig:
        """The table of baseline ``kind``: its defaults for a kind registered after this
        scenario was made."""
        table = (self.model_extra or {}).get(kind)
        return table if table is not None else controller_kind(kind).config()


class SimulationConfig(ConfigSection):
    """Fixed-step RK4 settings (notes §5) and what to record."""

    dt: float = Field(1e-3, gt=0)
    horizon: float = Field(100.0, gt=0)
    # At most int64's largest: the kernels count steps in int64 (a larger value records the
    # first and the last sample only, like any value beyond the run's steps).
    record_every: int = Field(10, ge=1, le=2**63 - 1)
    late_start: float = Field(20.0, ge=0)


class Scenario(ConfigSection):
    """A complete, validated scenario."""

    name: str = "scenario"
    description: str = ""
    plant: PlantConfig = UsvPlantConfig()
    reference: ReferenceConfig = CircleReferenceConfig()
    controller: ControllerTable = RanbControllerConfig()
    simulation: SimulationConfig = SimulationConfig()
    digital: DigitalConfig = DigitalConfig()
    actuators: ActuatorsConfig = ActuatorsConfig()
    sensors: SensorsConfig = SensorsConfig()
    # A factory: a baseline kind registered after this module was imported has its table.
    baselines: BaselinesConfig = Field(default_factory=BaselinesConfig)

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v: str) -> str:
        # The name is the default output folder (out/<name>) and a part of file names.
        if not v.strip() or v in (".", "..") or "/" in v or "\\" in v or "\0" in v:
            raise ValueError("must be a plain name, no path (it names the output folder)")
        return v

    def to_toml(self) -> str:
        """The scenario as TOML text, every value explicit but the baselines' gains it did not
        state (it reloads to an equal scenario, which ``eltrack compare`` treats alike)."""
        data = self.model_dump(mode="python")
        for section in ("digital", "actuators"):
            # TOML has no null: an option left at None (off) is left out.
            data[section] = {k: v for k, v in data[section].items() if v is not None}
        # A baseline gain left unstated is set by the rule of docs/baselines.md from this
        # scenario's own K1 and K2 (and the plant, for the switching gain); written out, the
        # defaults (the ship's gains) would become stated ones and replace the rule's.
        stated = self.baselines.model_dump(mode="python", exclude_unset=True)
        stated = {name: table for name, table in stated.items() if table}
        if stated:
            data["baselines"] = stated
        else:
            del data["baselines"]
        return tomli_w.dumps(data)

    def build(self) -> tuple[Plant, Reference, Controller]:
        """Build plant, reference and controller; errors name the section at fault."""
        # Overflow is reported by the plant's own check, not as numpy's warnings.
        with np.errstate(over="ignore", invalid="ignore"):
            plant = in_section("plant", self.plant.build)
        reference = in_section("reference", self.reference.build, plant, self.simulation.horizon)
        controller = in_section("controller", self.controller.build, plant)
        if reference.n != plant.n:
            raise ScenarioError(
                f"reference: has {reference.n} coordinates, the plant has {plant.n}"
            )
        try:
            check_forward_speed(plant, reference, self.simulation.horizon)
            controller = realize(controller, plant, self.digital, self.actuators, self.sensors)
            check_step(controller, self.simulation.dt)
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
        try:
            # The simulator's own rule (dt and horizon are positive by their fields).
            steps = steps_for(self.simulation.horizon, self.simulation.dt)
        except ValueError as exc:
            raise ScenarioError(f"simulation.{exc}") from None
        needed = record_bytes(
            plant.n,
            plant.actuator_size,
            plant.state_size,
            controller.state_size,
            steps,
            self.simulation.record_every,
        )
        if needed > MAX_RECORD_BYTES:
            raise ScenarioError(
                f"simulation.record_every: the recorded series would need "
                f"{needed / 2**30:.1f} GiB (limit {MAX_RECORD_BYTES / 2**30:.0f} GiB); "
                "record fewer samples or shorten the run"
            )
        return plant, reference, controller

    def with_overrides(self, overrides: dict[str, Any], label: str = "--set") -> Scenario:
        """A new scenario with dotted-key overrides applied (validated again).

        ``label`` names where the keys came from in the error of a malformed one.
        """
        # Only the keys that were set (and every section's kind, the tag of its union): the
        # new scenario states what this one stated plus the overrides, as
        # load_scenario(source, overrides) would (the comparison fills the baseline gains a
        # scenario does not state by its rule).
        data = self.model_dump(mode="python", exclude_unset=True)
        restore_kinds(data, self.model_dump(mode="python"))
        apply_overrides(data, overrides, section_kinds(), label)
        return validate(data, "override")


def section_kinds() -> dict[str, str | None]:
    """Each section of a scenario and the kind of its default (None for one without a kind):
    a table that states no kind is of its default's kind."""
    return {
        name: getattr(field.default, "kind", None)
        for name, field in Scenario.model_fields.items()
        if isinstance(field.default, BaseModel)
    }


_UNIONS = {"plant": PLANT_KINDS, "reference": REFERENCE_KINDS}


def _is_tag(loc: tuple[Any, ...]) -> bool:
    # pydantic names the branch of a tagged union in the location: plant.usv.mass_factor.
    return len(loc) == 2 and loc[1] in _UNIONS.get(loc[0], ())


def _keys_at(data: Any, table: tuple[Any, ...]) -> Iterable[str]:
    """The keys the table at ``table`` (a dotted location, without union tags) accepts."""
    model: Any = Scenario
    node = data
    for part in table:
        node = node.get(part) if isinstance(node, dict) else None
        kind = node.get("kind") if isinstance(node, dict) else None
        if model is Scenario and part in _UNIONS:
            model = _UNIONS[part].get(kind or section_kinds()[part])
        elif model is Scenario and part == "controller" or model is BaselinesConfig:
            try:
                model = controller_kind(kind or (part if model is BaselinesConfig else
                                                 _DEFAULT_CONTROLLER)).config  # fmt: skip
            except UnknownKindError:
                return ()
        else:
            field = model.model_fields.get(part)
            model = getattr(field, "annotation", None)
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return ()
    if model is BaselinesConfig:
        return baseline_kinds()
    return model.model_fields


def validate(data: dict[str, Any], source: str) -> Scenario:
    """``data`` as a :class:`Scenario`; :class:`ScenarioError` naming ``source``, the key at
    fault and, for a misspelt key or kind, the nearest known one."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        message = format_error(err, source, _is_tag, lambda table: _keys_at(data, table))
        raise ScenarioError(message) from None

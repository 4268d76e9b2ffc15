"""The ``[digital]``, ``[actuators]`` and ``[sensors]`` tables: the computer that runs the
law, the actuators that apply its force and the sensors it reads (:mod:`eltrack.reality`).

They are sections of the scenario, not keys of a controller's table: they describe the vessel
or arm and its computer, so ``eltrack compare`` runs every law under the same ones. Absent
(the default), a run is the ideal continuous one, on the same kernel as without them.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from ..controllers.base import Controller
from ..controllers.registry import ConfigSection
from ..plants.base import ACTUATOR_LIMITS, Plant
from ..reality import Actuators, DigitalControl, Sensors, digital_controller

__all__ = ["ActuatorsConfig", "DigitalConfig", "SensorsConfig", "realize"]

PerActuator = float | list[float]
"""One value for every actuator, or one per actuator (in the plant's ``actuators`` order)."""


class DigitalConfig(ConfigSection):
    """The ``[digital]`` table (:class:`eltrack.reality.DigitalControl`)."""

    sample_period: float | None = Field(None, gt=0)
    computation_delay: bool = False

    @property
    def active(self) -> bool:
        """Whether the law runs as a digital controller."""
        return self.sample_period is not None or self.computation_delay

    def options(self) -> DigitalControl:
        """The options as the simulator takes them."""
        return DigitalControl(self.sample_period, self.computation_delay)


class ActuatorsConfig(ConfigSection):
    """The ``[actuators]`` table (:class:`eltrack.reality.Actuators`)."""

    # "plant": the plant's own limits (its data file's actuator_limits).
    saturation: PerActuator | Literal["plant"] | None = None
    rate_limit: PerActuator | None = None
    time_constant: PerActuator | None = None
    anti_windup: Literal["none", "freeze"] = "none"

    def options(self, plant: Plant) -> Actuators:
        """The options as the simulator takes them, for ``plant``."""
        saturation = self.saturation
        if saturation == "plant":
            saturation = plant.metadata.get(ACTUATOR_LIMITS)
            if saturation is None:
                raise ValueError(
                    f'actuators.saturation: "plant", but the {plant.name} plant states no '
                    "actuator limits (give the values)"
                )
        return Actuators(saturation, self.rate_limit, self.time_constant, self.anti_windup)


class SensorsConfig(ConfigSection):
    """The ``[sensors]`` table (:class:`eltrack.reality.Sensors`), per generalized coordinate."""

    position_noise: PerActuator = 0.0
    velocity_noise: PerActuator = 0.0
    position_bias: PerActuator = 0.0
    velocity_bias: PerActuator = 0.0
    position_step: PerActuator = 0.0
    velocity_step: PerActuator = 0.0
    delay: int = Field(0, ge=0)
    velocity: Literal["measured", "estimated"] = "measured"
    filter_bandwidth: float = Field(20.0, gt=0)
    filter_damping: float = Field(0.7071067811865476, gt=0)
    seed: int = Field(0, ge=0, lt=2**53)

    def options(self) -> Sensors:
        """The options as the simulator takes them."""
        return Sensors(**self.model_dump())


def realize(
    controller: Controller,
    plant: Plant,
    digital: DigitalConfig,
    actuators: ActuatorsConfig,
    sensors: SensorsConfig | None = None,
) -> Controller:
    """``controller`` under the scenario's digital, actuator and sensor options; itself when
    none is set (the ideal run, bit for bit)."""
    limits = actuators.options(plant)
    measured = (sensors or SensorsConfig()).options()
    if not (digital.active or limits.active or measured.active):
        return controller
    return digital_controller(controller, plant, digital.options(), limits, measured)

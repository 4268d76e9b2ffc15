"""The options that make a run real: a digital controller, its actuators and its sensors (the
environment, a ship's current and waves, lives with its plant: :mod:`eltrack.plants`).

Each option is off by default; a run without any is the ideal run of the paper, on the same
compiled kernel. :func:`digital_controller` wraps a controller with them; the simulator
(:mod:`eltrack.sim.digital_loop`) then drives the law at its samples through its actuators.
"""

from __future__ import annotations

from .digital import DIGITAL, check_step, digital_controller, digital_options, law_of
from .feasibility import (
    Feasibility,
    FeasibilityWarning,
    check_forward_speed,
    check_reference,
    required_force,
)
from .options import ANTI_WINDUP, VELOCITY, Actuators, DigitalControl, RealityLayout, Sensors

__all__ = [
    "ANTI_WINDUP",
    "Actuators",
    "DIGITAL",
    "DigitalControl",
    "Feasibility",
    "FeasibilityWarning",
    "RealityLayout",
    "Sensors",
    "VELOCITY",
    "check_forward_speed",
    "check_reference",
    "check_step",
    "digital_controller",
    "digital_options",
    "law_of",
    "required_force",
]

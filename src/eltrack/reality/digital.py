"""A controller run as a computer and its actuators run it: sampled, held, limited.

:func:`digital_controller` wraps any :class:`~eltrack.controllers.base.Controller`: the wrapped
controller carries the law's parameters followed by the options (:class:`RealityLayout`), and
the law's state followed by the actuators' (held command, next command, applied force). The
closed loop (:func:`eltrack.sim.closed_loop.build_closed_loop`) recognizes it by its metadata
and drives it with the digital driver (:mod:`eltrack.sim.digital_loop`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ..controllers.base import Controller, StateBlock
from ..plants.base import Plant
from .options import Actuators, DigitalControl, RealityLayout, Sensors

__all__ = ["DIGITAL", "check_step", "digital_controller", "digital_options", "law_of"]

DIGITAL = "digital"
"""The metadata key of a wrapped controller: its options and layout, as plain values."""


def _plain(values: np.ndarray) -> list[float | None]:
    # Results store metadata as JSON and NetCDF attributes: "no limit" is None there.
    return [None if not np.isfinite(v) else float(v) for v in values]


def digital_controller(
    controller: Controller,
    plant: Plant,
    digital: DigitalControl | None = None,
    actuators: Actuators | None = None,
    sensors: Sensors | None = None,
) -> Controller:
    """``controller`` run at samples through ``plant``'s actuators.

    Parameters
    ----------
    controller : Controller
        Any controller (not already wrapped).
    plant : Plant
        The plant it drives: its actuators (names, count) and its ``actuation`` map.
    digital : DigitalControl, optional
        Sample period and computation delay (default: every step, no delay).
    actuators : Actuators, optional
        Saturation, rate limit, lag, anti-windup (default: none).
    sensors : Sensors, optional
        Noise, bias, quantisation, delay of the measurements; the velocity measured or
        estimated (default: the plant's exact state).

    Returns
    -------
    Controller
        The wrapped controller; :func:`eltrack.simulate`, batches and campaigns run it.

    Raises
    ------
    ValueError
        An option out of range, a plant without an ``actuation`` map, or a controller already
        wrapped.
    """
    digital = digital or DigitalControl()
    actuators = actuators or Actuators()
    sensors = sensors or Sensors()
    if DIGITAL in controller.metadata:
        raise ValueError("the controller is already a digital controller")
    if plant.actuation is None:
        raise ValueError(
            f"the {plant.name} plant gives no map from its actuators' forces to generalized "
            "forces (Plant.actuation): the digital controller and actuator options need it"
        )
    if plant.n != controller.n:
        raise ValueError(f"dimension mismatch: plant n={plant.n}, controller n={controller.n}")
    nu, n = plant.actuator_size, plant.n
    u_max, r_max, lag = actuators.arrays(nu)
    measured = sensors.arrays(n)
    estimate = sensors.velocity == "estimated"
    if estimate and digital.sample_period is None:
        raise ValueError(
            'sensors.velocity = "estimated": needs digital.sample_period (the filter is '
            "discretised over the sample)"
        )
    phi, gamma = (
        sensors.filter_matrices(digital.sample_period) if estimate else (np.zeros(4), np.zeros(2))
    )
    layout = RealityLayout(len(controller.params), controller.state_size, nu, n, sensors.delay)
    options = np.concatenate(
        [
            [
                digital.sample_period or 0.0,
                1.0 if digital.computation_delay else 0.0,
                1.0 if actuators.anti_windup == "freeze" else 0.0,
                float(sensors.seed),
                1.0 if estimate else 0.0,
            ],
            u_max,
            r_max,
            lag,
            measured.ravel(),
            phi,
            gamma,
        ]
    )
    if len(options) + layout.law_params != layout.params_size:  # pragma: no cover - layout guard
        raise AssertionError("reality parameter layout")
    # The differentiator starts at rest at the plant's initial position.
    p0, _ = plant.generalized(plant.initial_state)
    extra = np.zeros(layout.state_size - layout.law_state)
    extra[layout.filter - layout.law_state : layout.filter - layout.law_state + n] = p0
    blocks = (
        *controller.state_blocks,
        # Units per actuator component: the result names them from the plant's.
        StateBlock("u_held", (nu,), ("actuator",), "commanded actuator force (held)", None),
        StateBlock("u_next", (nu,), ("actuator",), "actuator force for the next sample", None),
        StateBlock("u_applied", (nu,), ("actuator",), "applied actuator force", None),
        StateBlock(
            "velocity_filter",
            (2, n),
            ("filter_state", "coord"),
            "low-pass differentiator: position, then velocity estimate (coordinate units)",
            None,
        ),
        StateBlock(
            "measurements",
            (sensors.delay + 1, 2, n),
            ("delay_slot", "measured", "coord"),
            "the last measured positions and velocities (ring of delay + 1 samples)",
            None,
        ),
    )
    metadata = {
        **controller.metadata,
        DIGITAL: {
            "sample_period": digital.sample_period,
            "computation_delay": digital.computation_delay,
            "saturation": _plain(u_max),
            "rate_limit": _plain(r_max),
            "time_constant": [float(v) for v in lag],
            "anti_windup": actuators.anti_windup,
            "sensors": {
                "position_noise": measured[0].tolist(),
                "velocity_noise": measured[1].tolist(),
                "position_bias": measured[2].tolist(),
                "velocity_bias": measured[3].tolist(),
                "position_step": measured[4].tolist(),
                "velocity_step": measured[5].tolist(),
                "delay": int(sensors.delay),
                "velocity": sensors.velocity,
                "filter_bandwidth": float(sensors.filter_bandwidth),
                "filter_damping": float(sensors.filter_damping),
                "seed": int(sensors.seed),
            },
            "law_params": layout.law_params,
            "law_state": layout.law_state,
        },
    }
    return replace(
        controller,
        params=np.concatenate([controller.params, options]),
        initial_state=np.concatenate([controller.initial_state, extra]),
        state_blocks=blocks,
        metadata=metadata,
    )


def digital_options(controller: Controller) -> dict[str, Any] | None:
    """The options of a wrapped controller (plain values), or None for a continuous one."""
    return controller.metadata.get(DIGITAL)


def law_of(controller: Controller, nu: int) -> RealityLayout | None:
    """Where a wrapped controller's law and options sit, or None for a continuous one."""
    options = digital_options(controller)
    if options is None:
        return None
    layout = RealityLayout(
        options["law_params"], options["law_state"], nu, len(options["sensors"]["position_noise"]),
        options["sensors"]["delay"],
    )  # fmt: skip
    return layout


def check_step(controller: Controller, dt: float) -> None:
    """Refuse a simulation step a wrapped controller's options cannot run on.

    The sample period must be a multiple of ``dt``; an actuator's lag at least ``dt`` (RK4 on
    ``T du/dt = u_cmd - u`` then moves ``u`` toward the command without passing it at any
    stage, so the applied force stays within the saturation). A continuous controller passes.

    Raises
    ------
    ValueError
        Naming the option and both values.
    """
    options = digital_options(controller)
    if options is None:
        return
    DigitalControl(options["sample_period"], options["computation_delay"]).steps(dt)
    for i, lag in enumerate(options["time_constant"]):
        if 0.0 < lag < dt:
            raise ValueError(
                f"actuators.time_constant[{i}]: {lag} s is shorter than the simulation step "
                f"dt = {dt} s (use 0 for no lag, or a smaller dt)"
            )

"""Can the actuators follow this reference at all? The force exact tracking needs, against the
limits.

Along a reference the true plant needs ``τ_d = D(p_d) p̈_d + V(p_d, ṗ_d) ṗ_d + G(p_d)`` (eq. 1
without the disturbance) to follow it exactly; mapped to the actuators, ``u_d = actuator(x_d,
τ_d)``. No law tracks a reference whose ``u_d`` exceeds a saturation for long: it is not
feasible for that vessel or arm, whatever the gains. The paper's circle (R = 5 m at 1 m/s)
needs about 9.4 N of surge and 8.1 N of sway on CyberShip II, whose thrusters give about 2 N.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..plants.base import Plant
from ..references import Reference

__all__ = [
    "Feasibility",
    "FeasibilityWarning",
    "check_forward_speed",
    "check_reference",
    "required_force",
]


class FeasibilityWarning(UserWarning):
    """A reference needs more force than the actuators have."""


def required_force(plant: Plant, reference: Reference, times: Sequence[float]) -> np.ndarray:
    """The actuator force exact tracking of ``reference`` needs at ``times``.

    Parameters
    ----------
    plant : Plant
        With an EL view (``inertia``, ``coriolis``, ``gravity``) and a ``native`` state map;
        its own (true, perturbed) parameters are used.
    reference : Reference
        The desired trajectory.
    times : sequence of float
        Where to evaluate it.

    Returns
    -------
    ndarray, shape (len(times), nu)
        ``u_d(t)`` in the actuators' coordinates (the ship: body-frame surge, sway, yaw).
    """
    times = np.asarray(times, dtype=float)
    samples = reference.sample(times)
    out = np.empty((len(times), plant.actuator_size))
    n = plant.n
    for i, (p, v, a) in enumerate(samples):
        D, V, G = plant.el_matrices(p, v)
        tau = D.reshape(n, n) @ a + V.reshape(n, n) @ v + G
        plant.actuator(plant.native_state(p, v), tau, plant.params, out[i])
    return out


@dataclass(frozen=True)
class Feasibility:
    """The force a reference needs, against the actuators' limits.

    Attributes
    ----------
    times : ndarray
        The times checked.
    force : ndarray, shape (len(times), nu)
        The force exact tracking needs (:func:`required_force`).
    limit : ndarray, shape (nu,)
        The saturation of each actuator (inf for none).
    actuators, units : tuple of str
        The actuators' names and units.
    """

    times: np.ndarray
    force: np.ndarray
    limit: np.ndarray
    actuators: tuple[str, ...]
    units: tuple[str, ...]

    @property
    def peak(self) -> np.ndarray:
        """The largest ``|u_d|`` of each actuator."""
        return np.abs(self.force).max(axis=0)

    @property
    def feasible(self) -> bool:
        """Whether every actuator's need stays within its limit."""
        return bool(np.all(self.peak <= self.limit))

    def message(self) -> str:
        """What the reference needs, actuator by actuator, and where it is beyond the limits."""
        parts = []
        for i, name in enumerate(self.actuators):
            beyond = np.flatnonzero(np.abs(self.force[:, i]) > self.limit[i])
            text = f"{name} up to {self.peak[i]:.3g} {self.units[i]}"
            if np.isfinite(self.limit[i]):
                text += f" (limit {self.limit[i]:.3g}"
                if len(beyond):
                    text += f", beyond it from t = {self.times[beyond[0]]:.4g} s"
                text += ")"
            parts.append(text)
        verdict = "feasible" if self.feasible else "not feasible for these actuators"
        return f"the reference needs {', '.join(parts)}: {verdict}"


def check_reference(
    plant: Plant,
    reference: Reference,
    saturation: float | Sequence[float] | None,
    horizon: float,
    samples: int = 2001,
) -> Feasibility:
    """The force ``reference`` needs over ``[0, horizon]`` against ``saturation``.

    Parameters
    ----------
    plant, reference
        As :func:`required_force`.
    saturation : float or sequence of float or None
        Each actuator's limit (as ``actuators.saturation``); None for none.
    horizon : float
        The end of the interval checked (s).
    samples : int
        Number of evenly spaced times.
    """
    nu = plant.actuator_size
    limit = np.full(nu, np.inf) if saturation is None else np.broadcast_to(
        np.asarray(saturation, dtype=float), (nu,)
    ).copy()  # fmt: skip
    times = np.linspace(0.0, float(horizon), int(samples))
    return Feasibility(
        times=times,
        force=required_force(plant, reference, times),
        limit=limit,
        actuators=tuple(plant.actuators),
        units=tuple(plant.actuator_units),
    )


def check_forward_speed(
    plant: Plant, reference: Reference, horizon: float, samples: int = 2001
) -> str | None:
    """For a plant whose output needs a moving reference (``plant.min_reference_speed``), the
    reference's speed over ``[0, horizon]``.

    An underactuated vessel steered by its hand position (plants/usv_hand.py) keeps its heading
    stable only while it moves forward (docs/underactuated.md): a reference that never moves
    is refused; one that slows below the speed somewhere is warned of
    (:class:`FeasibilityWarning`), since the plant's guard will likely stop the run there.

    Returns
    -------
    str or None
        The warning's text, or None when the speed stays above the plant's least speed (and
        for a plant without one).

    Raises
    ------
    ValueError
        The reference's speed stays below the plant's least speed over the whole run.
    """
    least = plant.min_reference_speed
    if not least > 0.0:
        return None
    times = np.linspace(0.0, float(horizon), int(samples))
    speed = np.linalg.norm(reference.sample(times)[:, 1, :2], axis=1)
    moving = np.flatnonzero(speed >= least)
    if len(moving) == 0:
        raise ValueError(
            f"reference: its speed stays below {least:g} m/s over the run (at most "
            f"{speed.max():.3g} m/s); the {plant.name} plant's output needs one that moves "
            "forward (its heading is free and stays stable only under way: "
            "docs/underactuated.md)"
        )
    # A start from rest is the vessel's own (it starts at rest too); what follows must move.
    slow = moving[0] + np.flatnonzero(speed[moving[0] :] < least)
    if len(slow) == 0:
        return None
    text = (
        f"the reference slows to {speed[slow].min():.3g} m/s (below {least:g} m/s) from "
        f"t = {times[slow[0]]:.4g} s: the {plant.name} plant's heading needs forward speed, "
        "expect its guard to stop the run there (max_yaw_rate, max_drift_angle; "
        "docs/underactuated.md)"
    )
    warnings.warn(FeasibilityWarning(text), stacklevel=2)
    return text

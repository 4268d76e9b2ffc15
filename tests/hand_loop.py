"""A plant stepped by hand: classical RK4 in numpy on the plant's own equations, under a force
held over the step (what the digital loop does between samples), for the hand-stepped loops of
tests/test_digital.py and tests/test_sensors.py."""

from __future__ import annotations

import numpy as np


def rk4_held(plant, t: float, x: np.ndarray, tau: np.ndarray, h: float) -> np.ndarray:
    """One RK4 step of ``plant.derivative`` from ``(t, x)`` over ``h`` under ``tau``."""
    k1 = plant.derivative(t, x, tau)
    k2 = plant.derivative(t + h / 2, x + h / 2 * k1, tau)
    k3 = plant.derivative(t + h / 2, x + h / 2 * k2, tau)
    k4 = plant.derivative(t + h, x + h * k3, tau)
    return x + h / 6 * (k1 + 2 * (k2 + k3) + k4)

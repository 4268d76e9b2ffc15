"""A plant on its own under eltrack's integrator, for the energy tests of every plant."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit

from eltrack.sim.rk4 import make_rk4_step

# The unforced rate and its RK4 step per plant kernel: each energy test integrates one plant
# at two step sizes, which then share one compilation.
_STEPPERS: dict[Callable, tuple[Callable, Callable]] = {}


def _stepper(plant_rhs: Callable) -> tuple[Callable, Callable]:
    if plant_rhs not in _STEPPERS:

        @njit
        def rhs(t, y, ydot, args):
            plant_rhs(t, y, args[1], args[0], ydot)
            return 0

        _STEPPERS[plant_rhs] = (rhs, make_rk4_step(rhs))
    return _STEPPERS[plant_rhs]


def free_motion(plant, x0, dt: float, steps: int) -> np.ndarray:
    """RK4 with tau = 0 on ``plant`` alone; the native states at every step, ``x0`` first."""
    rhs, step = _stepper(plant.rhs)
    args = (plant.params, np.zeros(plant.n))
    y = np.array(x0, dtype=np.float64)
    work = np.zeros((4, y.shape[0]))
    k1 = np.empty_like(y)
    y_new = np.empty_like(y)
    out = [y.copy()]
    for k in range(steps):
        rhs(k * dt, y, k1, args)
        assert step(k * dt, y, dt, k1, args, work, y_new) == 0
        y[:] = y_new
        out.append(y.copy())
    return np.array(out)

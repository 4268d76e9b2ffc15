"""The controller on its own, one sample at a time, for a user's real control loop.

A real loop measures ``(p, v)`` at each sample, applies a force until the next one, and must
advance the adaptive estimates itself. :class:`ControllerStepper` does that with the same
compiled law as the simulator: at each call it evaluates the reference and the law (16) at
the measured state, returns the generalized force, and advances the estimates (17)-(21) by
one explicit Euler step of length dt with the measurement held, the usual discretization of
an adaptive law running at the sample rate. The law step is the digital closed loop's
(:mod:`eltrack.sim.law_step`, :mod:`eltrack.sim.digital_loop`), so a simulated digital
controller computes what this one does. (The continuous simulation instead integrates the
estimates with the plant by RK4; with the paper's small adaptation gains the two agree
closely, see ``tests/test_realtime.py``.)
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numba import njit

from .._jit import bridge
from .._jit.borrow import borrow
from .._jit.specialize import UNBOUND, cacheable, specialize
from ..controllers.base import Controller, number, positive_number
from ..plants.base import vector
from ..references import Reference
from ..status import MODEL_RAISED, NONFINITE_CONTROL, NONFINITE_STATE, OK, STATUS_MESSAGES
from .law_step import law_step_template

__all__ = ["ControllerStepper", "ControllerStoppedError"]

# Globals of the template, bound by ``specialize``.
NC = UNBOUND
law_step = borrow_fn = UNBOUND


def _step_template(t, dt, p, v, R, C, state, work, rates, ref, tau, out):
    """Evaluate the law at ``(t, p, v)`` and advance the state by ``dt`` (explicit Euler)."""
    state = borrow_fn(state)
    work = borrow_fn(work)
    rates = borrow_fn(rates)
    ref = borrow_fn(ref)
    tau = borrow_fn(tau)
    out = borrow_fn(out)
    status = law_step(t, p, v, R, C, state, work, rates, ref, tau, out)
    if status != 0:
        return status
    # The estimates advance only if every one stays finite: a step that would leave one
    # infinite stops here, as the simulator's does, with the estimates as they were.
    for i in range(NC):
        after = state[i] + dt * rates[i]
        if not np.isfinite(after):
            out[out.shape[0] - 1] = after
            return NONFINITE_STATE
    for i in range(NC):
        state[i] += dt * rates[i]
    return 0


@lru_cache(maxsize=32)
def _compiled_step(
    reference_kernel: Any, controller_kernel: Any, controller_monitor: Any, n: int, nc: int
) -> Any:
    law_space = {
        "reference_kernel": reference_kernel,
        "controller_kernel": controller_kernel,
        "controller_monitor": controller_monitor,
        "N": n,
        "NC": nc,
    }
    space = {
        "law_step": njit(inline="always")(specialize(law_step_template, law_space)),
        "borrow_fn": borrow,
        "NC": nc,
    }
    kernels = (reference_kernel, controller_kernel, controller_monitor)
    # Without the GIL: the caller's other threads (I/O, logging) run during a step.
    return njit(cache=cacheable(kernels), nogil=True)(specialize(_step_template, space))


class ControllerStoppedError(RuntimeError):
    """The law cannot produce a force at this sample (singular Ĉ2, loop gain >= 1, ...)."""


class ControllerStepper:
    """Run a controller sample by sample.

    Parameters
    ----------
    controller : Controller
        Any eltrack controller (its initial state is the starting estimate).
    reference : Reference
        The desired trajectory.
    dt : float
        Sample period in seconds (> 0).

    Examples
    --------
    >>> stepper = ControllerStepper(controller, reference, dt=1e-3)   # doctest: +SKIP
    >>> for k in range(n):                                             # doctest: +SKIP
    ...     tau = stepper.step(k * 1e-3, p_measured, v_measured)
    """

    def __init__(self, controller: Controller, reference: Reference, dt: float) -> None:
        self.dt = dt
        if reference.n != controller.n:
            raise ValueError(
                f"dimension mismatch: reference n={reference.n}, controller n={controller.n}"
            )
        kernels = {
            "the controller's kernel": controller.kernel,
            "the controller's monitor": controller.monitor,
            "the reference's kernel": reference.kernel,
        }
        for what, fn in kernels.items():
            if not hasattr(fn, "py_func"):
                # simulate() runs a plain Python component interpreted; a real-time loop
                # should not, and the compiled step cannot call it.
                raise ValueError(
                    f"ControllerStepper needs compiled kernels: {what} is a plain Python "
                    "function (compile it with numba.njit)"
                )
        self._controller = controller
        self._reference = reference
        n = controller.n
        self._fn = _compiled_step(
            reference.kernel,
            controller.kernel,
            controller.monitor,
            n,
            controller.state_size,
        )
        self._state = np.empty(controller.state_size)
        self._work = np.zeros(max(controller.work_size, 1))
        self._rates = np.zeros(max(controller.state_size, 1))
        self._ref = np.zeros(3 * n)
        self._tau = np.zeros(n)
        self._out = np.zeros(controller.out_size)
        self.reset()

    @property
    def controller(self) -> Controller:
        """The controller (fixed: the compiled step is built for its kernel and sizes)."""
        return self._controller

    @property
    def reference(self) -> Reference:
        """The reference (fixed, as the controller)."""
        return self._reference

    @property
    def dt(self) -> float:
        """Sample period in seconds; may be changed between steps (a positive number)."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        self._dt = positive_number(value, "dt")

    @property
    def state(self) -> np.ndarray:
        """A copy of the controller's state (its estimates: for the paper's law Ĉ1, Ĉ2, Ŵ,
        λ̂_τ, λ̂_d, see ``controller.state_blocks``). Assign to set it (checked, copied in)."""
        return self._state.copy()

    @state.setter
    def state(self, value: np.ndarray) -> None:
        state = vector(value, self._controller.state_size, "state")
        if not np.all(np.isfinite(state)):
            raise ValueError("state is not finite")
        self._state[:] = state

    def reset(self, state: np.ndarray | None = None) -> None:
        """Start again: the estimates back to the controller's initial state (or ``state``),
        the kept work cleared, and the next step may come at any time."""
        self.state = self._controller.initial_state if state is None else state
        self._work[:] = 0.0
        self._out[:] = np.nan  # no step yet: ``errors`` is NaN
        self._last_t = -np.inf

    def step(self, t: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Generalized force for the measured ``(p, v)`` at time ``t``; advances the estimates.

        ``p`` and ``v`` are the controller's generalized coordinates and the result is the
        generalized force in them. For a plant whose actuators work in other coordinates,
        map it with the plant's actuator kernel (for a ship: ``tau_b = J(psi)^T tau``, notes
        §2; :meth:`ControllerStepper.actuator_force` does this for a known plant).

        Raises
        ------
        ValueError
            A measurement of the wrong shape or not finite, or a time that is not finite or
            not later than the previous step's (each step advances the estimates by ``dt``:
            a sample given twice would advance them twice).
        ControllerStoppedError
            The law cannot produce a bounded force here; the estimates are left unchanged.
        """
        n = self.controller.n
        t = number(t, "t")
        if not np.isfinite(t):
            raise ValueError(f"t is not finite: {t}")
        if not t > self._last_t:
            raise ValueError(f"t = {t:g} s is not after the previous step's t = {self._last_t:g} s")
        p = vector(p, n, "p")
        v = vector(v, n, "v")
        for name, arr in (("p", p), ("v", v)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} is not finite: {arr}")
        position = bridge.mark()
        status = self._fn(
            float(t),
            self.dt,
            p,
            v,
            self.reference.params,
            self.controller.params,
            self._state,
            self._work,
            self._rates,
            self._ref,
            self._tau,
            self._out,
        )
        raised = bridge.raised_since(position)
        if raised:
            # A Python model inside the law (computed torque over a numpy model) raised: its
            # NaN stopped the step; the error is the model's.
            exc = raised[0].exception
            what = STATUS_MESSAGES[MODEL_RAISED]
            raise ControllerStoppedError(
                f"t = {t:g} s: {what}: {type(exc).__name__}: {exc}"
            ) from exc
        if status != OK:
            what = STATUS_MESSAGES.get(int(status), f"status {status}")
            # The fault value of the law, or for a force that is not finite the force itself.
            value = self._tau if status == NONFINITE_CONTROL else f"{self._out[-1]:.6g}"
            raise ControllerStoppedError(f"t = {t:g} s: {what} (value {value})")
        self._last_t = t
        return self._tau.copy()

    @staticmethod
    def actuator_force(plant: Any, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The force ``plant``'s actuators apply for generalized force ``tau`` at state ``x``."""
        u = np.empty(plant.actuator_size)
        x = vector(x, plant.state_size, "x")
        plant.actuator(x, vector(tau, plant.n, "tau"), plant.params, u)
        return u

    @property
    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """``(z1, z2)`` of the last step (NaN before the first)."""
        n = self.controller.n
        return self._out[:n].copy(), self._out[n : 2 * n].copy()

"""What a run records and hands back: the layout of its samples and the raw run itself.

The kernel (:mod:`eltrack.sim.closed_loop`) writes samples in this layout, the drivers
(:mod:`eltrack.sim.simulate`, :mod:`eltrack.sim.batch`) hand them back as a :class:`RawRun`,
and :mod:`eltrack.result` turns that into a Dataset; this module is the one place all three
read it from, and it imports none of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controllers.base import MONITORS

__all__ = [
    "AuxLayout",
    "EXTRA_RECORD_ROWS",
    "RawRun",
    "record_bytes",
    "recorded_rows",
    "step_location",
]

N_MONITORS = len(MONITORS)


@dataclass(frozen=True)
class AuxLayout:
    """Offsets of the per-sample outputs ``aux`` the kernel records next to the state.

    ``aux = [tau (n) | u (nu) | p_d, p_d', p_d'' (3n) | z1 (n) | z2 (n) | monitors | fault |
    p (n) | v (n)]``, ``8n + nu + len(MONITORS) + 1`` values. The generalized ``(p, v)`` the
    law saw are kept with it, so a result never evaluates the plant's output again.
    """

    n: int
    nu: int

    @property
    def tau(self) -> slice:
        """Generalized force of the law."""
        return slice(0, self.n)

    @property
    def u(self) -> slice:
        """Force applied by the actuators."""
        return slice(self.n, self.n + self.nu)

    @property
    def ref(self) -> slice:
        """Reference and its two derivatives."""
        o = self.n + self.nu
        return slice(o, o + 3 * self.n)

    @property
    def out(self) -> int:
        """Offset of the controller's ``out`` block (z1, z2, monitors, fault)."""
        return 4 * self.n + self.nu

    @property
    def z1(self) -> slice:
        """Tracking error."""
        return slice(self.out, self.out + self.n)

    @property
    def z2(self) -> slice:
        """The controller's velocity error."""
        return slice(self.out + self.n, self.out + 2 * self.n)

    @property
    def monitors(self) -> slice:
        """Monitors (see ``MONITORS``)."""
        o = self.out + 2 * self.n
        return slice(o, o + N_MONITORS)

    @property
    def fault(self) -> int:
        """Index of the offending value of a stop."""
        return self.out + 2 * self.n + N_MONITORS

    @property
    def out_size(self) -> int:
        """Length of the controller's ``out`` block."""
        return self.fault + 1 - self.out

    @property
    def p(self) -> slice:
        """Generalized position read from the plant state."""
        return slice(self.fault + 1, self.fault + 1 + self.n)

    @property
    def v(self) -> slice:
        """Generalized velocity read from the plant state."""
        return slice(self.fault + 1 + self.n, self.fault + 1 + 2 * self.n)

    @property
    def size(self) -> int:
        """Length of ``aux``."""
        return self.fault + 1 + 2 * self.n


EXTRA_RECORD_ROWS = 2
"""Record rows beyond ``n_steps // record_every``: sample 0 and a spare row, which keeps the
last valid sample of a run when decimation would drop it (a stop, the horizon)."""


def recorded_rows(n_steps: int, record_every: int) -> int:
    """Rows of the record arrays of a run of ``n_steps`` that keeps every ``record_every``-th
    sample."""
    return int(n_steps) // int(record_every) + EXTRA_RECORD_ROWS


def record_bytes(n: int, nu: int, nx: int, nc: int, n_steps: int, record_every: int) -> int:
    """Bytes of the arrays a run records: state ``y`` and ``aux`` rows, float64.

    Parameters
    ----------
    n, nu : int
        Generalized coordinates and actuator components (:class:`AuxLayout`).
    nx, nc : int
        Plant and controller state sizes (``y = [x_plant; controller state]``).
    n_steps, record_every : int
        The horizon in steps and the decimation of the records (:func:`recorded_rows`).
    """
    width = nx + nc + AuxLayout(n, nu).size
    return recorded_rows(n_steps, record_every) * width * np.dtype(np.float64).itemsize


def step_location(k_done: int, dt: float) -> str:
    """Where in the compiled loop a stop after ``k_done`` valid samples arose: "at the initial
    state", "in the first RK4 step (to t = dt s)" or "in the RK4 step to t = ... s"."""
    if k_done == 0:
        return "at the initial state"
    if k_done == 1:
        return f"in the first RK4 step (to t = {dt:.10g} s)"
    return f"in the RK4 step to t = {k_done * dt:.10g} s"


@dataclass
class RawRun:
    """Everything one run produced, before it becomes a Dataset.

    ``y`` and ``aux`` are the valid record rows (:class:`AuxLayout` for ``aux``), ``time``
    their times, ``acc`` the metric accumulators (:mod:`eltrack.sim.accumulators`).
    """

    time: np.ndarray
    y: np.ndarray
    aux: np.ndarray
    acc: np.ndarray
    status: int
    k_done: int
    n_steps: int
    dt: float
    record_every: int
    fault_value: float
    late_start: float
    late_start_requested: float
    sim_wall_s: float
    compile_s: float
    # With MODEL_RAISED: the exception, as its type and message; with NONFINITE_PLANT: the
    # plant's function that gave the value, the time and its output.
    error: str = ""
    interrupted: bool = False  # a Ctrl-C came while the steps ran (status INTERRUPTED if early)

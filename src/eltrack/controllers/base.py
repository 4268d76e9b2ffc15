"""The controller protocol: the kernel's arguments, its outputs and the status it returns.

A controller is a compiled kernel with its own adaptive state, integrated together with the
plant (notes §5):

``status = kernel(t, p, v, ref, state, params, work, tau, state_dot, out)``

- ``ref`` holds ``[p_d, p_d', p_d'']`` (3n values);
- ``tau`` receives the generalized force, ``state_dot`` the rates of the controller state;
- ``out`` receives ``[z1 (n), z2 (n), monitors (len(MONITORS)), fault value]``;
- ``status`` is ``OK`` or a code of :mod:`eltrack.status` naming why the law cannot produce
  a force, in which case ``out[-1]`` holds the offending value (an rcond, a loop gain);
- ``work`` is the kernel's scratch, zeroed at the start of a run and kept between its calls:
  a kernel may keep there values that are a pure function of its inputs, with the inputs
  they belong to (the law keeps the inverse of Ĉ2).

Monitors are quantities the metrics of notes §7 track; a controller without such a quantity
writes NaN. Monitors that depend on the controller state alone may instead come from an
optional second kernel, ``monitor(state, params, out)``, which the simulator calls only at
recorded samples: the three intermediate RK4 stages of a step do not need them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from .._jit import bridge
from ..plants.base import vector

# The status codes a kernel returns, re-exported with the protocol they belong to (each code
# and its message is declared in eltrack.status).
from ..status import (
    INTERRUPTED,
    LOOP_GAIN,
    MODEL_RAISED,
    NONFINITE_CONTROL,
    NONFINITE_STATE,
    OK,
    SINGULAR_C2,
    STATUS_MESSAGES,
)
from .layout import Layout

__all__ = [
    "Controller",
    "no_monitor",
    "gain_matrix",
    "input_scale_matrix",
    "number",
    "positive_number",
    "StateBlock",
    "MONITORS",
    "STATUS_MESSAGES",
    "OK",
    "SINGULAR_C2",
    "LOOP_GAIN",
    "NONFINITE_STATE",
    "NONFINITE_CONTROL",
    "MODEL_RAISED",
    "INTERRUPTED",
]

MONITORS = (
    "C1_hat_norm",
    "C2_hat_norm",
    "W_hat_norm",
    "lambda_tau",
    "lambda_d",
    "adapting",
    "loop_gain",
    "robust_gain",
    "saturated",
)
"""Per-sample quantities a controller reports. ``robust_gain`` is the bracket of Ψ in (16),
``λ̂_τ |τ| + Ŵᵀh(Z) + λ̂_d``, so that ``σ * robust_gain`` is Δ(σ) of eq. (26). ``saturated``
is 1 at a sample whose command is beyond an actuator's limit; the digital closed loop writes
it (:mod:`eltrack.sim.digital_loop`), a law leaves it alone."""


@dataclass(frozen=True)
class StateBlock:
    """A named block of a controller's state, for unpacking into a result."""

    name: str
    shape: tuple[int, ...]
    dims: tuple[str, ...]
    long_name: str
    units: str | None = "1"  # None: no single unit fits the block (its long_name says why)


@njit(cache=True, inline="always")
def no_monitor(state, params, out):
    """The ``monitor`` kernel of a controller whose law writes all its monitors itself."""


@dataclass(frozen=True)
class Controller:
    """A compiled controller.

    Parameters
    ----------
    name : str
        Kind of the controller.
    n : int
        Number of generalized coordinates it controls.
    params : ndarray
        Parameter vector read by the kernel.
    kernel : numba dispatcher
        See the module docstring.
    initial_state : ndarray
        Initial controller state (may be empty).
    work_size : int
        Length of the scratch array the kernel needs.
    monitor : numba dispatcher
        ``monitor(state, params, out)``: the monitors that depend on the state alone (see the
        module docstring); :func:`no_monitor` when the kernel writes every monitor.
    state_blocks : tuple of StateBlock
        Layout of the state, in order.
    metadata : dict
        Plain values stored with results (gains, seed, ...).
    keep : tuple
        Objects the parameters refer to and that must live as long as the controller: a model
        plant whose Python model its kernel calls back (computed torque over a numpy model).
    """

    name: str
    n: int
    params: np.ndarray
    kernel: Any
    initial_state: np.ndarray
    work_size: int
    state_blocks: tuple[StateBlock, ...] = ()
    metadata: dict = field(default_factory=dict)
    monitor: Any = no_monitor
    keep: tuple = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        # As a plant's: float64 and contiguous, as the compiled driver reads it (Plant).
        params = vector(
            self.params, np.size(self.params), f"the {self.name} controller's parameters"
        )
        object.__setattr__(self, "params", params)

    @property
    def state_size(self) -> int:
        """Length of the controller state."""
        return int(self.initial_state.shape[0])

    @property
    def out_size(self) -> int:
        """Length of the ``out`` array the kernel fills."""
        return 2 * self.n + len(MONITORS) + 1

    def unpack_state(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """Split rows of controller states into named blocks, shaped ``(rows, *shape)``."""
        layout = Layout([(blk.name, blk.shape) for blk in self.state_blocks])
        return layout.unpack(np.asarray(states))

    def evaluate(
        self,
        t: float,
        p: np.ndarray,
        v: np.ndarray,
        ref: np.ndarray,
        state: np.ndarray,
    ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate the law once: ``(status, tau, state_dot, out)``."""
        n = self.n
        tau = np.empty(n)
        sdot = np.empty(self.state_size)
        out = np.empty(self.out_size)
        work = np.zeros(max(self.work_size, 1))
        # A Python model's exception (computed torque over a numpy model), raised again.
        with bridge.reraised():
            status = self.kernel(
                float(t),
                np.ascontiguousarray(p, float),
                np.ascontiguousarray(v, float),
                np.ascontiguousarray(ref, float),
                np.ascontiguousarray(state, float),
                self.params,
                work,
                tau,
                sdot,
                out,
            )
        self.monitor(np.ascontiguousarray(state, float), self.params, out)
        return int(status), tau, sdot, out


def number(value: Any, label: str) -> float:
    """``value`` as a float, or a ValueError naming ``label``.

    A bool, a string or an array is refused although each would convert (True to 1.0, "0.5"
    to 0.5): none of them is what a gain or a time is given as, and numpy's own message would
    not name the argument.
    """
    if isinstance(value, (bool, np.bool_, str, bytes)) or np.ndim(value) != 0:
        raise ValueError(f"{label} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be a number, got {value!r}") from None


def positive_number(value: Any, label: str) -> float:
    """:func:`number`, finite and above zero."""
    value = number(value, label)
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(f"{label} must be positive, got {value}")
    return value


def gain_matrix(value: float | np.ndarray, n: int, label: str, spd: bool = True) -> np.ndarray:
    """A gain given as a scalar (times I), a diagonal, or a full matrix, as an n-by-n matrix.

    Parameters
    ----------
    value : float or array
        Scalar, n diagonal entries, or an n-by-n matrix.
    n : int
        Dimension.
    label : str
        Name used in error messages (the scenario key).
    spd : bool
        Require a symmetric positive definite result.

    Raises
    ------
    ValueError
        Wrong shape, not finite, not symmetric or not positive definite; names ``label``.
    """
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        mat = float(arr) * np.eye(n)
    elif arr.ndim == 1:
        if arr.shape[0] != n:
            raise ValueError(f"{label}: expected {n} diagonal entries, got {arr.shape[0]}")
        mat = np.diag(arr)
    elif arr.shape == (n, n):
        mat = arr.copy()
    else:
        raise ValueError(f"{label}: expected a scalar, {n} entries or an {n}x{n} matrix")
    if not np.all(np.isfinite(mat)):
        raise ValueError(f"{label}: must be finite")
    if spd:
        if not np.allclose(mat, mat.T, rtol=1e-12, atol=1e-12):
            raise ValueError(f"{label}: must be symmetric")
        if np.min(np.linalg.eigvalsh(mat)) <= 0.0:
            raise ValueError(f"{label}: must be positive definite")
    return mat


def input_scale_matrix(value: float | np.ndarray, n: int, label: str = "B") -> np.ndarray:
    """A model-free baseline's input scale B (force per commanded acceleration, an inertia
    estimate) as an n-by-n matrix, whose symmetric part must be positive definite.

    Not required to be symmetric (an estimate fitted from data need not be). A B that is zero,
    negative or singular would drive the loop with no force or the wrong sign.

    Raises
    ------
    ValueError
        As :func:`gain_matrix`, or the symmetric part not positive definite; names ``label``.
    """
    mat = gain_matrix(value, n, label, spd=False)
    smallest = float(np.min(np.linalg.eigvalsh(0.5 * (mat + mat.T))))
    if not smallest > 0.0:
        raise ValueError(
            f"{label}: its symmetric part must be positive definite (smallest eigenvalue "
            f"{smallest:.6g}); it maps the commanded acceleration to force, as an inertia does"
        )
    return mat

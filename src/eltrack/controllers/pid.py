"""PID on the generalized coordinates, with optional acceleration feed-forward.

    τ = B (f p_d'' - Kp e - Ki ξ - Kd ė),   ξ' = e,   e = p - p_d,   ė = v - p_d'

B is a constant input scale: by default the inverse of the plant's nominal ``Ĉ2(0)`` (the
nominal inertia for the ship, notes §5), the same prior knowledge the paper's law starts from,
so the gains are accelerations per unit error. ``f`` is 1 with feed-forward, else 0.

Controller state: the integral ξ of the position error (n values).
``out`` layout (see :mod:`eltrack.controllers.base`): z1 = e, z2 = ė (the velocity error of
the reference, not the paper's eq. 14), every monitor NaN: PID has no estimate to report.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from numba import njit
from pydantic import field_validator

from .._jit.linalg import matvec_at
from ..status import OK
from .base import MONITORS, Controller, StateBlock, gain_matrix, input_scale_matrix
from .gain_rules import PAPER_PID, InputScale, input_scale_for, matched_pid_gains
from .registry import ControllerConfig, ControllerKind, Gain, positive_gain

if TYPE_CHECKING:
    from ..plants.base import Plant

__all__ = ["KIND", "PidControllerConfig", "pid_controller", "pid_kernel"]

_N, _FF = range(2)
_HEADER = 2
_DEFAULTS = PAPER_PID


@njit(cache=True, inline="always")
def pid_kernel(t, p, v, ref, cs, params, work, tau, cs_dot, out):
    """One evaluation of the PID law; see :mod:`eltrack.controllers.base` for the protocol."""
    n = int(params[_N])
    nn = n * n
    ff = params[_FF]
    oKp = _HEADER
    oKi = oKp + nn
    oKd = oKi + nn
    oB = oKd + nn
    # work: e (n), ė (n), acceleration command (n), product scratch (n)
    w_e = 0
    w_de = n
    w_a = 2 * n
    w_tmp = 3 * n
    for i in range(n):
        work[w_e + i] = p[i] - ref[i]
        work[w_de + i] = v[i] - ref[n + i]
        work[w_a + i] = ff * ref[2 * n + i]
        out[i] = work[w_e + i]
        out[n + i] = work[w_de + i]
        cs_dot[i] = work[w_e + i]
    matvec_at(params, oKp, work, w_e, work, w_tmp, n)
    for i in range(n):
        work[w_a + i] -= work[w_tmp + i]
    matvec_at(params, oKi, cs, 0, work, w_tmp, n)
    for i in range(n):
        work[w_a + i] -= work[w_tmp + i]
    matvec_at(params, oKd, work, w_de, work, w_tmp, n)
    for i in range(n):
        work[w_a + i] -= work[w_tmp + i]
    matvec_at(params, oB, work, w_a, tau, 0, n)
    for j in range(len(MONITORS)):
        out[2 * n + j] = np.nan
    out[2 * n + len(MONITORS)] = 0.0
    return OK


def pid_controller(
    n: int,
    Kp: float | np.ndarray = _DEFAULTS["Kp"],
    Ki: float | np.ndarray = _DEFAULTS["Ki"],
    Kd: float | np.ndarray = _DEFAULTS["Kd"],
    B: np.ndarray | float = 1.0,
    feedforward: bool = True,
    integral_init: float | np.ndarray = 0.0,
    name: str = "pid",
) -> Controller:
    """Build the PID baseline.

    Parameters
    ----------
    n : int
        Number of generalized coordinates.
    Kp, Ki, Kd : float or array
        Gains (scalar times I, diagonal, or symmetric positive definite matrix), in
        accelerations per unit error. The defaults place the nominal poles at the paper's
        polynomial times ``(s + K1)`` (:func:`~eltrack.controllers.gain_rules.matched_pid_gains`
        at the law's default K1 = 6, K2 = 27: Kp = 361, Ki = 978, Kd = 39).
    B : float or array
        Input scale turning the acceleration command into a force
        (see :func:`~eltrack.controllers.gain_rules.input_scale`).
    feedforward : bool
        Add the reference acceleration ``p_d''`` to the command.
    integral_init : float or array
        Initial integral state ξ(0).
    name : str
        Name recorded in results.
    """
    if n < 1:
        raise ValueError("n must be at least 1")
    Kpm = gain_matrix(Kp, n, "Kp")
    Kdm = gain_matrix(Kd, n, "Kd")
    Kim = gain_matrix(Ki, n, "Ki", spd=False)
    if np.any(np.linalg.eigvals(Kim).real < 0.0):
        raise ValueError("Ki: must have no eigenvalue with negative real part")
    Bm = input_scale_matrix(B, n)
    xi0 = np.asarray(integral_init, dtype=np.float64)
    xi0 = np.full(n, float(xi0)) if xi0.ndim == 0 else xi0.copy()
    if xi0.shape != (n,) or not np.all(np.isfinite(xi0)):
        raise ValueError(f"integral_init: expected a finite scalar or {n} entries")
    header = np.array([n, 1.0 if feedforward else 0.0], dtype=np.float64)
    params = np.concatenate([header, Kpm.ravel(), Kim.ravel(), Kdm.ravel(), Bm.ravel()])
    return Controller(
        name=name,
        n=n,
        params=params,
        kernel=pid_kernel,
        initial_state=xi0,
        work_size=4 * n,
        state_blocks=(
            StateBlock(
                "z1_integral",
                (n,),
                ("coord",),
                "integral of the position error",
                "coordinate unit * s",
            ),
        ),
        metadata={
            "Kp": Kpm.tolist(),
            "Ki": Kim.tolist(),
            "Kd": Kdm.tolist(),
            "B": Bm.tolist(),
            "feedforward": bool(feedforward),
        },
    )


class PidControllerConfig(ControllerConfig):
    """PID on the generalized coordinates, optional feed-forward of p_d'' (controllers/pid.py)."""

    kind: Literal["pid"] = "pid"
    Kp: Gain = PAPER_PID["Kp"]
    Ki: Gain = PAPER_PID["Ki"]
    Kd: Gain = PAPER_PID["Kd"]
    feedforward: bool = True
    input_scale: InputScale = "nominal"

    _check_gains = field_validator("Kp", "Ki", "Kd")(positive_gain)

    def build(self, plant: Plant) -> Controller:
        """The controller this section describes, for ``plant``."""
        return pid_controller(
            plant.n,
            Kp=np.asarray(self.Kp, float),
            Ki=np.asarray(self.Ki, float),
            Kd=np.asarray(self.Kd, float),
            B=input_scale_for(self.input_scale, plant),
            feedforward=self.feedforward,
        )


KIND = ControllerKind(
    PidControllerConfig,
    "PID with acceleration feed-forward",
    gain_rule=matched_pid_gains,
)
"""The ``pid`` kind (registered by :mod:`eltrack.controllers`)."""

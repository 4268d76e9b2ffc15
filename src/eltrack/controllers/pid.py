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

from functools import cache
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numba import njit
from pydantic import field_validator

from .._jit.linalg import matvec_at
from .._jit.specialize import UNBOUND, specialize
from ..status import OK
from .base import MONITORS, Controller, StateBlock, gain_matrix, input_scale_matrix
from .gain_rules import PAPER_PID, InputScale, input_scale_for, matched_pid_gains
from .layout import Layout
from .registry import ControllerConfig, ControllerKind, Gain, positive_gain

if TYPE_CHECKING:
    from ..plants.base import Plant

__all__ = [
    "KIND",
    "PidControllerConfig",
    "params_layout",
    "pid_controller",
    "pid_kernel",
    "state_layout",
    "work_layout",
]

_DEFAULTS = PAPER_PID


def params_layout(n: int) -> Layout:
    """Parameter vector: ``n``, the feed-forward flag ``f``, then Kp, Ki, Kd and B (n x n,
    row-major)."""
    return Layout(
        [("n", ()), ("feedforward", ()), ("Kp", (n, n)), ("Ki", (n, n)), ("Kd", (n, n)),
         ("B", (n, n))]
    )  # fmt: skip


def state_layout(n: int) -> Layout:
    """Controller state: the integral ξ of the position error."""
    return Layout([("z1_integral", (n,))])


def work_layout(n: int) -> Layout:
    """Scratch of one evaluation: e, ė, the acceleration command and a product's result."""
    return Layout([("e", (n,)), ("de", (n,)), ("a", (n,)), ("tmp", (n,))])


# The dimension of a specialized copy of the template and the offsets of its vectors (bound
# by ``specialize`` from the layouts above, :func:`_constants`; placeholders here).
N = P_FEEDFORWARD = P_KP = P_KI = P_KD = P_B = S_Z1_INTEGRAL = UNBOUND
W_E = W_DE = W_A = W_TMP = UNBOUND


def _constants(n: int) -> dict[str, int]:
    """The globals a specialized copy reads: n and every offset of its three vectors."""
    return {
        "N": int(n),
        **params_layout(n).constants("P_"),
        **state_layout(n).constants("S_"),
        **work_layout(n).constants("W_"),
    }


def _pid_template(t, p, v, ref, cs, params, work, tau, cs_dot, out):
    """One evaluation of the PID law; see :mod:`eltrack.controllers.base` for the protocol.
    n and every offset are compile-time constants of each specialized copy."""
    n = N
    ff = params[P_FEEDFORWARD]
    for i in range(n):
        work[W_E + i] = p[i] - ref[i]
        work[W_DE + i] = v[i] - ref[n + i]
        work[W_A + i] = ff * ref[2 * n + i]
        out[i] = work[W_E + i]
        out[n + i] = work[W_DE + i]
        cs_dot[S_Z1_INTEGRAL + i] = work[W_E + i]
    matvec_at(params, P_KP, work, W_E, work, W_TMP, n)
    for i in range(n):
        work[W_A + i] -= work[W_TMP + i]
    matvec_at(params, P_KI, cs, S_Z1_INTEGRAL, work, W_TMP, n)
    for i in range(n):
        work[W_A + i] -= work[W_TMP + i]
    matvec_at(params, P_KD, work, W_DE, work, W_TMP, n)
    for i in range(n):
        work[W_A + i] -= work[W_TMP + i]
    matvec_at(params, P_B, work, W_A, tau, 0, n)
    for j in range(len(MONITORS)):
        out[2 * n + j] = np.nan
    out[2 * n + len(MONITORS)] = 0.0
    return OK


@cache
def pid_kernel(n: int) -> Any:
    """The compiled PID law for n coordinates (cached on disk per n); inlined into the closed
    loop that calls it."""
    return njit(cache=True, inline="always")(specialize(_pid_template, _constants(n)))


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
    params = params_layout(n).pack(
        {"n": n, "feedforward": 1.0 if feedforward else 0.0, "Kp": Kpm, "Ki": Kim, "Kd": Kdm,
         "B": Bm}
    )  # fmt: skip
    # Name, dims and unit of the state's one block; its shape is the layout's.
    described = {
        "z1_integral": (("coord",), "integral of the position error", "coordinate unit * s"),
    }
    return Controller(
        name=name,
        n=n,
        params=params,
        kernel=pid_kernel(n),
        initial_state=state_layout(n).pack({"z1_integral": xi0}),
        work_size=work_layout(n).size,
        state_blocks=tuple(
            StateBlock(block, shape, *described[block])
            for block, shape in state_layout(n).shapes.items()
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

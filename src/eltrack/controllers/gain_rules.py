"""The rule that sets every baseline's default gains from the paper's K1, K2, and the
constant input scale of the model-free baselines.

On the exact model and without disturbance, the paper's law (16) with frozen estimates
(Ĉ1 = C1, Ĉ2 = C2, Ψ = 0) leaves the error dynamics, per coordinate,

    ż1 = -K1 z1 + z2,   ż2 = -z1 - K2 z2,   i.e.   ë + (k1 + k2) ė + (1 + k1 k2) e = 0

with e = z1 (substitute z2 = ė + K1 e). The baselines are compared at the same nominal
closed loop: their linear part reproduces this characteristic polynomial, so a difference in
the results comes from how each law treats what it does not know, not from a stiffer or
softer loop. Where a law adds a state (the PID integral) its extra pole sits at -k1, the rate
the paper's own first backstepping step (13) asks of z1.

Gains here are per coordinate (scalars); a diagonal K1, K2 applies the rule entry by entry.

The model-free baselines (PID, sliding mode) turn an acceleration command into a force with a
constant matrix B, by default ``Ĉ2(0)^-1``: the nominal inertia the paper's law itself starts
from (notes §5), so no baseline knows more about the plant than the law it is compared with.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np

from .base import gain_matrix, input_scale_matrix, positive_number
from .ranb_params import LAW_DEFAULTS

if TYPE_CHECKING:
    from ..plants.base import Plant

__all__ = [
    "InputScale",
    "PAPER_PD",
    "PAPER_PID",
    "PAPER_SLIDING",
    "backstepping_polynomial",
    "input_scale",
    "input_scale_for",
    "matched_pd_gains",
    "matched_pid_gains",
    "matched_sliding_gains",
]


def backstepping_polynomial(k1: float, k2: float) -> tuple[float, float, float]:
    """Coefficients ``(1, k1 + k2, 1 + k1 k2)`` of the paper's nominal error polynomial.

    Parameters
    ----------
    k1, k2 : float
        One diagonal entry of K1 and K2 (eqs. 13 and 16).

    Returns
    -------
    tuple of float
        ``(1, a1, a0)`` with ``s^2 + a1 s + a0`` the characteristic polynomial of
        ``ë + a1 ė + a0 e = 0``.
    """
    k1 = positive_number(k1, "K1")
    k2 = positive_number(k2, "K2")
    return 1.0, k1 + k2, 1.0 + k1 * k2


def matched_pd_gains(k1: float, k2: float) -> dict[str, float]:
    """PD (and computed-torque) gains with the paper's nominal polynomial.

    ``a = p_d'' - Kd ė - Kp e`` gives ``ë + Kd ė + Kp e = 0`` on the exact model, so
    ``Kd = k1 + k2`` and ``Kp = 1 + k1 k2``.
    """
    _, a1, a0 = backstepping_polynomial(k1, k2)
    return {"Kp": a0, "Kd": a1}


def matched_pid_gains(k1: float, k2: float) -> dict[str, float]:
    """PID gains: the paper's polynomial times an integral pole at ``-k1``.

    ``(s^2 + a1 s + a0)(s + k1) = s^3 + Kd s^2 + Kp s + Ki`` with ``Kd = a1 + k1``,
    ``Kp = a0 + a1 k1``, ``Ki = a0 k1``.
    """
    _, a1, a0 = backstepping_polynomial(k1, k2)
    k1 = float(k1)
    return {"Kp": a0 + a1 * k1, "Ki": a0 * k1, "Kd": a1 + k1}


def matched_sliding_gains(k1: float, k2: float) -> dict[str, float]:
    """Sliding-mode gains on the paper's surface ``s = ė + k1 e`` (that is, s = z2).

    With the reaching law ``ṡ = -k2 s - e - η sw(s)`` (see
    :mod:`eltrack.controllers.sliding_mode`) the linear part is exactly the paper's
    ``ż1 = -k1 z1 + z2, ż2 = -z1 - k2 z2``: ``Lambda = k1``, ``K = k2``.
    """
    return {"Lambda": positive_number(k1, "K1"), "K": positive_number(k2, "K2")}


def input_scale(value: str | float | np.ndarray, nominal_inverse_inertia: np.ndarray, n: int,
                label: str = "input_scale") -> np.ndarray:  # fmt: skip
    """The constant input scale B of a model-free baseline.

    Parameters
    ----------
    value : "nominal", float or array
        ``"nominal"``: ``B = Ĉ2(0)^-1``, the inverse of the plant's nominal inverse inertia
        (notes §5); a scalar or diagonal or matrix otherwise.
    nominal_inverse_inertia : ndarray, shape (n, n)
        The plant's ``nominal_inverse_inertia``.
    n : int
        Number of generalized coordinates.
    label : str
        Name used in error messages.
    """
    if isinstance(value, str):
        if value != "nominal":
            raise ValueError(f"{label}: expected 'nominal', a scalar or a matrix, got {value!r}")
        C2 = np.asarray(nominal_inverse_inertia, dtype=np.float64)
        if C2.shape != (n, n):
            raise ValueError(f"{label}: the plant's nominal inverse inertia is not {n}x{n}")
        return np.linalg.inv(C2)
    return gain_matrix(value, n, label, spd=False)


InputScale = Literal["nominal"] | float | list[float] | list[list[float]]
"""A baseline table's ``input_scale``: see :func:`input_scale`."""


def input_scale_for(value: str | float | list, plant: Plant) -> np.ndarray:
    """A baseline table's ``input_scale`` as its B for ``plant``: :func:`input_scale`, with
    the checks of :func:`~eltrack.controllers.base.input_scale_matrix` under the table's key
    (the builders' argument is named B)."""
    n = plant.n
    return input_scale_matrix(
        input_scale(value, plant.nominal_inverse_inertia, n), n, "input_scale"
    )


# The baselines' default gains: the rule at the paper's K1, K2 (the law's defaults).
PAPER_PID = matched_pid_gains(LAW_DEFAULTS.K1, LAW_DEFAULTS.K2)
PAPER_PD = matched_pd_gains(LAW_DEFAULTS.K1, LAW_DEFAULTS.K2)
PAPER_SLIDING = matched_sliding_gains(LAW_DEFAULTS.K1, LAW_DEFAULTS.K2)

"""Model-free sliding mode on the paper's backstepping surface, sign or boundary layer.

    s = ė + Λ e                                         (the paper's z2 of eq. 14 for Λ = K1)
    τ = B (p_d'' - Λ ė - K s - e - η ⊙ sw(s))
    sw(s)_i = sign(s_i)             ("sign": the chattering case, Utkin 1993, ref. [15])
    sw(s)_i = sat(s_i / φ_i)        ("saturation": a boundary layer of width φ_i,
                                     Slotine and Li 1991, Applied Nonlinear Control §7.2)

With ``p̈ = B^-1 τ + w`` (w lumps everything B does not know, as W_d does in eq. 6) the surface
obeys ``ṡ = -K s - e - η ⊙ sw(s) + w``. The cross term ``-e`` is the backstepping step that
makes the linear part identical to the paper's ż1 = -K1 z1 + z2, ż2 = -z1 - K2 z2, so with
``Λ = K1, K = K2`` (:func:`~eltrack.controllers.gain_rules.matched_sliding_gains`) the only
difference from the paper's law is the robust term: a fixed switching gain η in place of the
adaptive Ψ. The law is model-free in the same sense as the paper's: B is the constant
``Ĉ2(0)^-1`` by default (:func:`~eltrack.controllers.gain_rules.input_scale`).

Inside the boundary layer |s_i| <= φ_i the switching term is the linear gain η_i / φ_i; once s
stays in the layer, ``|e_i|`` settles within ``φ_i / Λ_i`` (Slotine and Li, §7.2). The default
switching gain follows the rule of :func:`switching_gain_rule`.

No controller state. ``out``: z1 = e, z2 = s, every monitor NaN.
"""

from __future__ import annotations

from functools import cache
from typing import Any, Literal

import numpy as np
from numba import njit
from pydantic import field_validator

from .._jit.linalg import matvec_at
from .._jit.specialize import UNBOUND, specialize
from ..plants.base import Plant
from ..references import Reference
from ..status import OK
from .base import MONITORS, Controller, gain_matrix, input_scale_matrix
from .gain_rules import (
    PAPER_SLIDING,
    InputScale,
    input_scale,
    input_scale_for,
    matched_sliding_gains,
)
from .layout import Layout
from .registry import ControllerConfig, ControllerKind, Gain, Variant, positive_gain

__all__ = [
    "KIND",
    "SWITCHING",
    "SlidingModeControllerConfig",
    "params_layout",
    "reference_perturbation",
    "sliding_mode_controller",
    "sliding_mode_kernel",
    "switching_gain_rule",
    "work_layout",
]

SWITCHING = ("sign", "saturation")
"""The switching functions, in the order of their code in the parameter vector."""

_DEFAULTS = PAPER_SLIDING
_N_MON = len(MONITORS)


def params_layout(n: int) -> Layout:
    """Parameter vector: ``n``, the switching function's index in :data:`SWITCHING`, Λ, K
    and B (n x n, row-major), then η and φ (n each)."""
    return Layout(
        [("n", ()), ("switching", ()), ("Lambda", (n, n)), ("K", (n, n)), ("B", (n, n)),
         ("eta", (n,)), ("phi", (n,))]
    )  # fmt: skip


def work_layout(n: int) -> Layout:
    """Scratch of one evaluation: e, ė, the acceleration command and a product's result."""
    return Layout([("e", (n,)), ("de", (n,)), ("a", (n,)), ("tmp", (n,))])


# The dimension of a specialized copy of the template and the offsets of its vectors (bound
# by ``specialize`` from the layouts above, :func:`_constants`; placeholders here).
N = P_SWITCHING = P_LAMBDA = P_K = P_B = P_ETA = P_PHI = UNBOUND
W_E = W_DE = W_A = W_TMP = UNBOUND


def _constants(n: int) -> dict[str, int]:
    """The globals a specialized copy reads: n and every offset of its two vectors."""
    return {"N": int(n), **params_layout(n).constants("P_"), **work_layout(n).constants("W_")}


def _sliding_mode_template(t, p, v, ref, cs, params, work, tau, cs_dot, out):
    """One evaluation of the sliding-mode law; see :mod:`eltrack.controllers.base`. n and
    every offset are compile-time constants of each specialized copy."""
    n = N
    saturate = params[P_SWITCHING] != 0.0
    for i in range(n):
        work[W_E + i] = p[i] - ref[i]
        work[W_DE + i] = v[i] - ref[n + i]
    # s = ė + Λ e, written straight into out as z2.
    matvec_at(params, P_LAMBDA, work, W_E, work, W_TMP, n)
    for i in range(n):
        out[i] = work[W_E + i]
        out[n + i] = work[W_DE + i] + work[W_TMP + i]
    matvec_at(params, P_LAMBDA, work, W_DE, work, W_A, n)
    matvec_at(params, P_K, out, n, work, W_TMP, n)
    for i in range(n):
        s = out[n + i]
        if saturate:
            r = s / params[P_PHI + i]
            sw = 1.0 if r > 1.0 else (-1.0 if r < -1.0 else r)
        else:
            sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        work[W_A + i] = (
            ref[2 * n + i]
            - work[W_A + i]
            - work[W_TMP + i]
            - work[W_E + i]
            - params[P_ETA + i] * sw
        )
    matvec_at(params, P_B, work, W_A, tau, 0, n)
    for j in range(_N_MON):
        out[2 * n + j] = np.nan
    out[2 * n + _N_MON] = 0.0
    return OK


@cache
def sliding_mode_kernel(n: int) -> Any:
    """The compiled sliding-mode law for n coordinates (cached on disk per n); inlined into
    the closed loop that calls it."""
    return njit(cache=True, inline="always")(specialize(_sliding_mode_template, _constants(n)))


def _per_coordinate(value: float | np.ndarray, n: int, label: str, positive: bool) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    arr = np.full(n, float(arr)) if arr.ndim == 0 else arr.copy()
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{label}: expected a finite scalar or {n} entries")
    if positive and np.any(arr <= 0.0):
        raise ValueError(f"{label}: every entry must be positive")
    if not positive and np.any(arr < 0.0):
        raise ValueError(f"{label}: every entry must be non-negative")
    return arr


def sliding_mode_controller(
    n: int,
    switching_gain: float | np.ndarray,
    boundary_layer: float | np.ndarray | None = None,
    switching: str = "saturation",
    Lambda: float | np.ndarray = _DEFAULTS["Lambda"],
    K: float | np.ndarray = _DEFAULTS["K"],
    B: float | np.ndarray = 1.0,
    name: str | None = None,
) -> Controller:
    """Build the sliding-mode baseline.

    Parameters
    ----------
    n : int
        Number of generalized coordinates.
    switching_gain : float or array
        η >= 0 per coordinate (an acceleration); see :func:`switching_gain_rule`.
    boundary_layer : float or array, optional
        φ > 0 per coordinate; required for ``"saturation"``, ignored for ``"sign"``.
        Default: ``η / Λ`` (the diagonal of Λ), the balance condition of Slotine and Li.
    switching : {"sign", "saturation"}
        The switching function.
    Lambda, K : float or array
        Surface slope and reaching gain (positive definite). Defaults: K1 = 6, K2 = 27.
    B : float or array
        Input scale (see :func:`~eltrack.controllers.gain_rules.input_scale`).
    name : str, optional
        Name recorded in results; default ``sliding_mode_sign`` or ``sliding_mode_sat``.
    """
    if n < 1:
        raise ValueError("n must be at least 1")
    if switching not in SWITCHING:
        raise ValueError(f"switching: expected one of {', '.join(SWITCHING)}, got {switching!r}")
    Lm = gain_matrix(Lambda, n, "Lambda")
    Km = gain_matrix(K, n, "K")
    Bm = input_scale_matrix(B, n)
    eta = _per_coordinate(switching_gain, n, "switching_gain", positive=False)
    if boundary_layer is None:
        phi = np.maximum(eta, 1e-300) / np.diag(Lm)
    else:
        phi = _per_coordinate(boundary_layer, n, "boundary_layer", positive=True)
    params = params_layout(n).pack(
        {"n": n, "switching": float(SWITCHING.index(switching)), "Lambda": Lm, "K": Km, "B": Bm,
         "eta": eta, "phi": phi}
    )  # fmt: skip
    if name is None:
        name = "sliding_mode_sign" if switching == "sign" else "sliding_mode_sat"
    return Controller(
        name=name,
        n=n,
        params=params,
        kernel=sliding_mode_kernel(n),
        initial_state=np.zeros(0),
        work_size=work_layout(n).size,
        metadata={
            "Lambda": Lm.tolist(),
            "K": Km.tolist(),
            "B": Bm.tolist(),
            "switching": switching,
            "switching_gain": eta.tolist(),
            "boundary_layer": phi.tolist() if switching == "saturation" else None,
        },
    )


def reference_perturbation(model: Plant, reference: Reference, B: np.ndarray,
                           times: np.ndarray) -> np.ndarray:  # fmt: skip
    """The acceleration a model-free law must reject along the reference, per a model.

    With ``τ = B a`` on ``D p̈ + V v + G = τ`` the acceleration is ``p̈ = a + w`` with
    ``w = (D^-1 B - I) a - D^-1 (V v + G)``. On the reference (``e = 0``, ``a = p_d''``,
    ``v = p_d'``) that is

        w(t) = (D^-1 B - I) p_d'' - D^-1 (V(p_d, p_d') p_d' + G(p_d)).

    Parameters
    ----------
    model : Plant
        A plant with an EL view (the designer's nominal model for the default rule).
    reference : Reference
        The trajectory.
    B : ndarray, shape (n, n)
        The law's input scale.
    times : ndarray
        Sample times.

    Returns
    -------
    ndarray, shape (len(times), n)
    """
    n = model.n
    B = np.asarray(B, dtype=np.float64)
    out = np.empty((len(times), n))
    for k, (pd, vd, ad) in enumerate(reference.sample(np.asarray(times, float))):
        D, V, G = model.el_matrices(pd, vd)
        out[k] = (np.linalg.solve(D, B) - np.eye(n)) @ ad - np.linalg.solve(D, V @ vd + G)
    return out


def switching_gain_rule(
    model: Plant,
    reference: Reference,
    B: np.ndarray,
    horizon: float,
    Lambda: float | np.ndarray,
    margin: float = 1.5,
    samples: int = 2001,
) -> tuple[np.ndarray, np.ndarray]:
    """The default switching gain and boundary layer: ``η = margin * max_t |w_i(t)|``.

    The sliding condition needs ``η_i > |w_i|`` (Slotine and Li, §7.1). The designer knows
    only the nominal model, so ``w`` is :func:`reference_perturbation` of the nominal model
    along the reference over the horizon, and the margin (50 % by default) stands for what the
    nominal model leaves out: the model error and the disturbance. The boundary layer follows
    the balance condition ``φ_i = η_i / Λ_i``.

    Parameters
    ----------
    model : Plant
        The designer's model (``plant.nominal``).
    reference : Reference
        The trajectory.
    B : ndarray
        The law's input scale.
    horizon : float
        Time span over which the maximum is taken.
    Lambda : float or array
        The surface slope (its diagonal sets φ).
    margin : float
        Factor over the nominal perturbation.
    samples : int
        Number of sample times in ``[0, horizon]``.

    Returns
    -------
    eta, phi : ndarray
        Per-coordinate switching gain and boundary-layer width.
    """
    times = np.linspace(0.0, float(horizon), int(samples))
    w = reference_perturbation(model, reference, B, times)
    eta = margin * np.max(np.abs(w), axis=0)
    lam = np.diag(gain_matrix(Lambda, model.n, "Lambda"))
    return eta, eta / lam


class SlidingModeControllerConfig(ControllerConfig):
    """Model-free sliding mode on s = z2 (controllers/sliding_mode.py).

    ``switching_gain`` defaults to the rule of :func:`switching_gain_rule` on the paper's
    scenario (three entries: a plant of another size states its own);
    ``boundary_layer = "balance"`` means φ = η / Λ.
    """

    kind: Literal["sliding_mode"] = "sliding_mode"
    switching: Literal["sign", "saturation"] = "saturation"
    Lambda: Gain = PAPER_SLIDING["Lambda"]
    K: Gain = PAPER_SLIDING["K"]
    switching_gain: float | list[float] = [0.47, 0.46, 0.47]
    boundary_layer: Literal["balance"] | float | list[float] = "balance"
    input_scale: InputScale = "nominal"

    _check_gains = field_validator("Lambda", "K")(positive_gain)

    def build(self, plant: Plant) -> Controller:
        """The controller this section describes, for ``plant``."""
        return sliding_mode_controller(
            plant.n,
            switching_gain=np.asarray(self.switching_gain, float),
            boundary_layer=(
                None if self.boundary_layer == "balance" else np.asarray(self.boundary_layer)
            ),
            switching=self.switching,
            Lambda=np.asarray(self.Lambda, float),
            K=np.asarray(self.K, float),
            B=input_scale_for(self.input_scale, plant),
        )


def matched_switching_gain(
    table: SlidingModeControllerConfig, plant: Plant, reference: Reference, horizon: float
) -> dict[str, Any]:
    """The switching gain of :func:`switching_gain_rule` for the plant's nominal model along
    the reference (none without a nominal EL view).

    Raises
    ------
    ValueError
        The nominal model raised, or gave a value that is not finite, along the reference.
    """
    model = plant.nominal
    if model is None or model.inertia is None:
        return {}
    B = input_scale(table.input_scale, plant.nominal_inverse_inertia, plant.n)
    try:
        eta, _ = switching_gain_rule(model, reference, B, horizon, np.asarray(table.Lambda, float))
    except Exception as exc:  # noqa: BLE001 - a user's model may raise anything
        raise ValueError(
            f"switching_gain: its rule evaluates the nominal model along the reference, which "
            f"raised {type(exc).__name__}: {exc}"
        ) from None
    if not np.all(np.isfinite(eta)):
        raise ValueError(
            "switching_gain: its rule evaluates the nominal model along the reference, which "
            "gave a value that is not finite"
        )
    return {"switching_gain": eta.tolist()}


KIND = ControllerKind(
    SlidingModeControllerConfig,
    "sliding mode",
    variants=(
        Variant(
            "sliding_mode_sat",
            "sliding mode, boundary layer",
            lambda table: table.model_copy(update={"switching": "saturation"}),
        ),
        Variant(
            "sliding_mode_sign",
            "sliding mode, sign switching",
            lambda table: table.model_copy(update={"switching": "sign"}),
        ),
    ),
    gain_rule=matched_sliding_gains,
    plant_rule=matched_switching_gain,
    plant_rule_keys=("switching_gain",),
)
"""The ``sliding_mode`` kind (registered by :mod:`eltrack.controllers`)."""

"""Computed torque with the plant's nominal Euler-Lagrange model (Craig 2009, ref. [14]).

    τ = D0(p) (p_d'' - Kd ė - Kp e) + V0(p, v) v + G0(p),   e = p - p_d,   ė = v - p_d'

D0, V0, G0 are the plant's *nominal* EL view (``plant.nominal.inertia/coriolis/gravity`` with
``plant.nominal.params``): the "needs an accurate model" case of the paper's introduction. On
the exact model and without disturbance the error obeys ``ë + Kd ė + Kp e = 0`` exactly.

The model's kernels are composed into the controller kernel by specializing a module-level
template whose globals name them (numba compiles a jitted function it reaches through a
global as a constant, and caches the composition on disk; see :mod:`eltrack._jit.specialize`).
The model's parameter vector is carried at the end of the controller's parameters, so one
compiled kernel serves every parameter set of the same plant kind (nominal, exact, perturbed).

No controller state. ``out``: z1 = e, z2 = ė, every monitor NaN.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Literal

import numpy as np
from numba import njit
from pydantic import field_validator

from .._jit.specialize import UNBOUND, cacheable, specialize
from ..plants.base import ModelUnavailableError, Plant
from ..status import OK
from .base import MONITORS, Controller, gain_matrix
from .gain_rules import PAPER_PD, matched_pd_gains
from .layout import Layout
from .registry import ControllerConfig, ControllerKind, Gain, positive_gain

__all__ = [
    "KIND",
    "ComputedTorqueControllerConfig",
    "computed_torque_controller",
    "computed_torque_kernel",
    "params_layout",
    "work_layout",
]

_DEFAULTS = PAPER_PD
_N_MON = len(MONITORS)


def params_layout(n: int, model_size: int) -> Layout:
    """Parameter vector: ``n``, Kp and Kd (n x n, row-major), then the model's parameter
    vector (``model_size`` entries, which the kernel reads to the end)."""
    return Layout([("n", ()), ("Kp", (n, n)), ("Kd", (n, n)), ("model", (model_size,))])


def work_layout(n: int) -> Layout:
    """Scratch of one evaluation: the model's D and V (n x n) and G, the acceleration
    command."""
    return Layout([("D", (n, n)), ("V", (n, n)), ("G", (n,)), ("a", (n,))])


# Globals of the kernel template below, bound per model and n by ``specialize``: numba reads
# them as compile-time constants, and the specialized copy is cacheable on disk when the
# model's kernels are (see :mod:`eltrack._jit.specialize`).
model_inertia = model_coriolis = model_gravity = UNBOUND
N = P_KP = P_KD = P_MODEL = W_D = W_V = W_G = W_A = UNBOUND


def _constants(n: int) -> dict[str, int]:
    """The globals a specialized copy reads: n and the offsets of its two vectors. The model
    block's offset does not depend on its size, so one copy serves every parameter set."""
    params = params_layout(n, 0).constants("P_")
    del params["P_SIZE"]  # the model's own size is the parameter set's, not the kernel's
    return {"N": int(n), **params, **work_layout(n).constants("W_")}


def _computed_torque_template(t, p, v, ref, cs, params, work, tau, cs_dot, out):
    n = N
    nn = n * n
    model = params[P_MODEL:]
    Dm = work[W_D : W_D + nn]
    Vm = work[W_V : W_V + nn]
    G = work[W_G : W_G + n]
    model_inertia(p, model, Dm)
    model_coriolis(p, v, model, Vm)
    model_gravity(p, model, G)
    for i in range(n):
        out[i] = p[i] - ref[i]
        out[n + i] = v[i] - ref[n + i]
    for i in range(n):
        acc = ref[2 * n + i]
        for j in range(n):
            acc -= params[P_KP + i * n + j] * out[j] + params[P_KD + i * n + j] * out[n + j]
        work[W_A + i] = acc
    for i in range(n):
        f = G[i]
        for j in range(n):
            f += Dm[i * n + j] * work[W_A + j] + Vm[i * n + j] * v[j]
        tau[i] = f
    for j in range(_N_MON):
        out[2 * n + j] = np.nan
    out[2 * n + _N_MON] = 0.0
    return OK


@lru_cache(maxsize=32)
def computed_torque_kernel(inertia: Any, coriolis: Any, gravity: Any, n: int) -> Any:
    """The computed-torque kernel for one EL view of n coordinates (cached: one compilation
    per plant kind).

    Parameters
    ----------
    inertia, coriolis, gravity
        The EL view kernels ``inertia(p, params, D)``, ``coriolis(p, v, params, V)``,
        ``gravity(p, params, G)`` (see :mod:`eltrack.plants.base`).
    n : int
        Number of generalized coordinates of the view.

    Returns
    -------
    callable
        A kernel following :mod:`eltrack.controllers.base`: a numba dispatcher when the three
        view kernels are (cached on disk when they are module-level functions), else a plain
        Python function (a user's numpy plant runs interpreted).
    """
    views = (inertia, coriolis, gravity)
    compiled = all(hasattr(k, "py_func") for k in views)
    space = {
        "model_inertia": inertia,
        "model_coriolis": coriolis,
        "model_gravity": gravity,
        **_constants(n),
    }
    kernel = specialize(_computed_torque_template, space)
    return njit(cache=cacheable(views), inline="always")(kernel) if compiled else kernel


def computed_torque_controller(
    plant: Plant,
    Kp: float | np.ndarray = _DEFAULTS["Kp"],
    Kd: float | np.ndarray = _DEFAULTS["Kd"],
    model: Plant | None = None,
    name: str = "computed_torque",
) -> Controller:
    """Build the computed-torque baseline for ``plant``.

    Parameters
    ----------
    plant : Plant
        The plant to control; its ``nominal`` view is the model unless ``model`` is given.
    Kp, Kd : float or array
        Positive definite gains of ``ë + Kd ė + Kp e = 0``. Defaults: the paper's nominal
        polynomial (:func:`~eltrack.controllers.gain_rules.matched_pd_gains` at the law's
        default K1 = 6, K2 = 27: Kp = 163, Kd = 33).
    model : Plant, optional
        The plant whose EL view the law uses (default ``plant.nominal``); pass the true
        plant to give the law the exact model.
    name : str
        Name recorded in results.
    """
    model = plant.nominal if model is None else model
    if model is None:
        raise ModelUnavailableError(
            f"plant {plant.name!r} has no nominal model for computed torque"
        )
    if model.inertia is None or model.coriolis is None or model.gravity is None:
        raise ModelUnavailableError(
            f"plant {model.name!r} has no Euler-Lagrange view for computed torque"
        )
    if model.n != plant.n:
        raise ValueError(f"model has {model.n} coordinates, the plant has {plant.n}")
    n = plant.n
    Kpm = gain_matrix(Kp, n, "Kp")
    Kdm = gain_matrix(Kd, n, "Kd")
    model_params = np.asarray(model.params, float)
    params = params_layout(n, model_params.size).pack(
        {"n": n, "Kp": Kpm, "Kd": Kdm, "model": model_params}
    )
    return Controller(
        name=name,
        n=n,
        params=params,
        kernel=computed_torque_kernel(model.inertia, model.coriolis, model.gravity, n),
        initial_state=np.zeros(0),
        work_size=work_layout(n).size,
        metadata={
            "Kp": Kpm.tolist(),
            "Kd": Kdm.tolist(),
            "model": model.name,
            "model_metadata": dict(model.metadata),
        },
        # The parameters hold the model's: a Python model stays registered with its plant.
        keep=(model,),
    )


class ComputedTorqueControllerConfig(ControllerConfig):
    """Computed torque with the plant's nominal EL model (controllers/computed_torque.py)."""

    kind: Literal["computed_torque"] = "computed_torque"
    Kp: Gain = PAPER_PD["Kp"]
    Kd: Gain = PAPER_PD["Kd"]

    _check_gains = field_validator("Kp", "Kd")(positive_gain)

    def build(self, plant: Plant) -> Controller:
        """The controller this section describes, for ``plant`` (its nominal model)."""
        return computed_torque_controller(
            plant, Kp=np.asarray(self.Kp, float), Kd=np.asarray(self.Kd, float)
        )


KIND = ControllerKind(
    ComputedTorqueControllerConfig,
    "computed torque, nominal model",
    gain_rule=matched_pd_gains,
)
"""The ``computed_torque`` kind (registered by :mod:`eltrack.controllers`)."""

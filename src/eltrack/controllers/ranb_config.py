"""The paper's law as a scenario's ``[controller]`` table, and its rows in ``eltrack compare``.

Defaults come from :data:`~eltrack.controllers.ranb_params.LAW_DEFAULTS`. The comparison runs
the law as the scenario sets it, three ablations of it (every rate off; Ŵ ≡ 0; Ψ ≡ 0), the
guarded variant (:data:`GUARDS`) and the "adaptive backstepping" of the paper's introduction
(the law without the network: by construction ``ranb_no_network``, listed under its own name
because the paper names it as an alternative).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from ..nn.rbf import RBFNetwork
from ..plants.base import Plant
from .base import Controller
from .ranb import ranb_controller
from .ranb_params import LAW_DEFAULTS as D
from .registry import ConfigSection, ControllerConfig, ControllerKind, Gain, Variant, positive_gain

__all__ = ["GUARDS", "KIND", "RBFConfig", "RanbControllerConfig"]


class RBFConfig(ConfigSection):
    """Network of eq. (10): centers uniform in a box (notes §5), one width for every node."""

    # The upper bound keeps a typo from allocating a network that cannot fit in memory.
    nodes: int = Field(D.nodes, ge=1, le=100_000)
    position_box: list[float] = list(D.position_box)
    velocity_box: list[float] = list(D.velocity_box)
    width: float = Field(D.width, gt=0)
    seed: int = Field(D.seed, ge=0)

    @field_validator("position_box", "velocity_box")
    @classmethod
    def _interval(cls, v: list[float]) -> list[float]:
        if len(v) != 2 or not v[0] <= v[1]:
            raise ValueError("needs [lower, upper] with lower <= upper")
        return v

    def build(self, n: int) -> RBFNetwork:
        """The network for ``n`` generalized coordinates (input ``Z = [p; v]``)."""
        lower = [self.position_box[0]] * n + [self.velocity_box[0]] * n
        upper = [self.position_box[1]] * n + [self.velocity_box[1]] * n
        return RBFNetwork.uniform_box(self.nodes, lower, upper, self.width, self.seed)


class RanbControllerConfig(ControllerConfig):
    """The paper's law (16) with adaptive laws (17)-(21); defaults from Section 4 / notes §5."""

    kind: Literal["ranb"] = "ranb"
    K1: Gain = D.K1
    K2: Gain = D.K2
    sigma: float = Field(D.sigma, gt=0)
    Gamma_W: float | list[float] = D.Gamma_W
    Gamma_C1: Gain = D.Gamma_C1
    Gamma_C2: Gain = D.Gamma_C2
    gamma_tau: float = Field(D.gamma_tau, gt=0)
    gamma_d: float = Field(D.gamma_d, gt=0)
    C1_hat_init: Literal["zero"] | list[list[float]] = "zero"
    C2_hat_init: Literal["nominal"] | list[list[float]] = "nominal"
    W_hat_init: float = D.W_hat_init
    lambda_tau_init: float = Field(D.lambda_tau_init, ge=0)
    lambda_d_init: float = Field(D.lambda_d_init, ge=0)
    use_network: bool = True
    adapt: bool = True
    use_psi: bool = True
    # 0: the paper's law. In (0, 1): the guarded variant, |f| <= loop_guard (notes §5).
    loop_guard: float = Field(D.loop_guard, ge=0.0, lt=1.0)
    # 0: the paper's law. σ_L > 0: Ioannou's σ-modification (leakage) on every estimate
    # (notes §4), not the paper's "sigma" (the dead-zone width above).
    leakage: float = Field(D.leakage, ge=0.0)
    # 0: the paper's law. In (0, 1): the projection of (18) that keeps Ĉ2 invertible,
    # |Ĉ2(0)^-1 (Ĉ2 - Ĉ2(0))|_F <= c2_bound (notes §5).
    c2_bound: float = Field(D.c2_bound, ge=0.0, lt=1.0)
    rbf: RBFConfig = RBFConfig()

    _check_gains = field_validator("K1", "K2", "Gamma_W", "Gamma_C1", "Gamma_C2")(positive_gain)

    def build(self, plant: Plant) -> Controller:
        """The controller this section describes, for ``plant``."""
        n = plant.n
        C1 = None if self.C1_hat_init == "zero" else np.asarray(self.C1_hat_init, float)
        C2 = (
            plant.nominal_inverse_inertia
            if self.C2_hat_init == "nominal"
            else np.asarray(self.C2_hat_init, float)
        )
        return ranb_controller(
            n,
            self.rbf.build(n),
            K1=np.asarray(self.K1, float),
            K2=np.asarray(self.K2, float),
            sigma=self.sigma,
            Gamma_W=np.asarray(self.Gamma_W, float),
            Gamma_C1=np.asarray(self.Gamma_C1, float),
            Gamma_C2=np.asarray(self.Gamma_C2, float),
            gamma_tau=self.gamma_tau,
            gamma_d=self.gamma_d,
            C1_hat_init=C1,
            C2_hat_init=C2,
            W_hat_init=self.W_hat_init,
            lambda_tau_init=self.lambda_tau_init,
            lambda_d_init=self.lambda_d_init,
            use_network=self.use_network,
            adapt=self.adapt,
            use_psi=self.use_psi,
            loop_guard=self.loop_guard,
            leakage=self.leakage,
            c2_bound=self.c2_bound,
        )


# The guards' values in ``ranb_guarded`` where the scenario leaves them off: g = 0.9 keeps the
# loop's bounded root (|f| <= 0.9) while leaving λ̂_τ most of its range; ρ = 0.9 keeps Ĉ2⁻¹
# within 1/(1 - ρ) = 10 times Ĉ2(0)⁻¹ and holds the ship's true earth-frame C2 = J M⁻¹ Jᵀ
# inside the projection's inner set at every heading for a true inertia from 0.95 to 1.75
# times M0 (docs/design.md), the paper's 20 % error and the 50 % scenario's included.
# Chosen once from what each guard must allow, not tuned on any scenario.
GUARDS = {"loop_guard": 0.9, "c2_bound": 0.9}


def _guarded(law: RanbControllerConfig) -> RanbControllerConfig:
    return law.model_copy(update={key: getattr(law, key) or value for key, value in GUARDS.items()})


KIND = ControllerKind(
    RanbControllerConfig,
    "the paper's law (16)-(21)",
    baseline=False,
    variants=(
        Variant("ranb", "the paper's law (16)-(21)"),
        Variant(
            "ranb_no_adapt",
            "ablation: every adaptive rate off",
            lambda law: law.model_copy(update={"adapt": False}),
        ),
        Variant(
            "ranb_no_network",
            "ablation: no network, Ŵ ≡ 0",
            lambda law: law.model_copy(update={"use_network": False}),
        ),
        Variant(
            "ranb_no_psi",
            "ablation: no robust term, Ψ ≡ 0",
            lambda law: law.model_copy(update={"use_psi": False}),
        ),
        Variant(
            "ranb_guarded",
            "the law with both guards of notes §5: |f| <= 0.9, |Ĉ2(0)⁻¹(Ĉ2 − Ĉ2(0))|_F <= 0.9",
            _guarded,
        ),
        Variant(
            "adaptive_backstepping",
            "adaptive backstepping: the law without the network",
            lambda law: law.model_copy(update={"use_network": False}),
        ),
    ),
)
"""The ``ranb`` kind (registered by :mod:`eltrack.controllers`)."""

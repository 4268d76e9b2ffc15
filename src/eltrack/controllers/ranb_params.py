"""The paper's law's numbers: one table of its defaults, and the layout of its vectors.

:data:`LAW_DEFAULTS` is the one place the defaults of Section 4 and notes §5 are written; the
builder :func:`eltrack.controllers.ranb.ranb_controller`, the scenario table
:class:`eltrack.controllers.ranb_config.RanbControllerConfig` and the baselines' matched gains
(:mod:`eltrack.controllers.gain_rules`) read them from here.

:func:`params_layout`, :func:`state_layout` and :func:`work_layout` give the law's parameter
vector, controller state and scratch for n coordinates and q nodes: the builder packs with
them, the compiled law reads their offsets as constants, results unpack the state by them.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..nn.rbf import padded_nodes
from .layout import Layout

__all__ = ["HEADER", "LAW_DEFAULTS", "LawDefaults", "params_layout", "state_layout", "work_layout"]


@dataclass(frozen=True)
class LawDefaults:
    """Defaults of the law (16)-(21): the paper's Section 4 values, notes §5 where it is
    silent (the network's box, width and seed), and the variants off."""

    K1: float = 6.0
    K2: float = 27.0
    sigma: float = 0.35
    Gamma_W: float = 7.0
    Gamma_C1: float = 1e-4
    Gamma_C2: float = 1e-4
    gamma_tau: float = 1e-3
    gamma_d: float = 1e-3
    W_hat_init: float = 0.0
    lambda_tau_init: float = 0.0
    lambda_d_init: float = 0.0
    nodes: int = 50
    position_box: tuple[float, float] = (-10.0, 10.0)
    velocity_box: tuple[float, float] = (-2.0, 2.0)
    width: float = 3.0
    seed: int = 0
    loop_guard: float = 0.0
    leakage: float = 0.0
    c2_bound: float = 0.0
    rcond_min: float = 1e-12


LAW_DEFAULTS = LawDefaults()
"""The law's defaults (one table; see :class:`LawDefaults`)."""

HEADER = (
    "n",
    "q",
    "sigma",
    "gamma_tau",
    "gamma_d",
    "use_network",
    "adapt",
    "use_psi",
    "rcond_min",
    "loop_guard",
    "leakage",
    "c2_bound",
)
"""The scalars at the head of the parameter vector, in order (the same for every n and q)."""


def state_layout(n: int, q: int) -> Layout:
    """Controller state ``[Ĉ1 (n x n, row-major), Ĉ2 (n x n), Ŵ (q), λ̂_τ, λ̂_d]``."""
    return Layout(
        [("C1_hat", (n, n)), ("C2_hat", (n, n)), ("W_hat", (q,)), ("lambda_tau", ()),
         ("lambda_d", ())]
    )  # fmt: skip


def params_layout(n: int, q: int) -> Layout:
    """Parameter vector: the :data:`HEADER` scalars, the gains of (13) and (16)-(21), the
    network packed as :meth:`eltrack.nn.rbf.RBFNetwork.packed` lays it out, the initial state
    (which the leakage pulls toward) and ``Ĉ2(0)^-1`` (the metric of the projection of Ĉ2)."""
    qp = padded_nodes(q)
    return Layout(
        [(name, ()) for name in HEADER]
        + [
            ("K1", (n, n)),
            ("K2", (n, n)),
            ("Gamma_C1", (n, n)),
            ("Gamma_C2", (n, n)),
            ("Gamma_W", (q,)),
            ("centers", (2 * n, qp)),
            ("inverse_square_widths", (qp,)),
            ("initial_state", (state_layout(n, q).size,)),
            ("C2_init_inverse", (n, n)),
        ]
    )


def work_layout(n: int, q: int) -> Layout:
    """Scratch of one evaluation: six n-vectors, the inverse of Ĉ2 with its LU scratch, the
    entries of Ĉ2 it belongs to and its rcond, the features h(Z) (padded, as
    :func:`eltrack.nn.rbf.rbf_features` writes them), and two n x n blocks of the projection."""
    return Layout(
        [
            ("tmp", (n,)),
            ("tmp2", (n,)),
            ("rhs", (n,)),
            ("a", (n,)),
            ("b", (n,)),
            ("f", (n,)),
            ("inverse", (n, n)),
            ("lu", (n, n)),
            ("key", (n, n)),
            ("rcond", ()),
            ("features", (padded_nodes(q),)),
            ("deviation", (n, n)),
            ("gradient", (n, n)),
        ]
    )

"""The paper's robust adaptive neural-network backstepping law (Section 3, eqs. 8-21).

Errors (8), (13), (14); the control law and robust term (16) with the algebraic loop in Ψ
solved exactly (notes §3); the adaptive laws (17)-(21) with their dead-zone |z2| <= σ
(notes §4: what the paper calls sigma-modification). Ioannou's σ-modification, the leakage
-σ_L Γ (θ̂ - θ̂(0)) on every estimate, is a separate option (``leakage``, off by default).

Controller state: ``[Ĉ1 (n*n, row-major), Ĉ2 (n*n), Ŵ (q), λ̂_τ, λ̂_d]``; this and the
parameter vector and scratch are laid out by :mod:`eltrack.controllers.ranb_params`.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
from numba import njit

from .._jit.linalg import dot_at, invert, invert_at, matvec_at, norm2_at
from .._jit.specialize import UNBOUND, specialize
from ..nn.rbf import RBFNetwork, padded_nodes, rbf_features
from ..status import LOOP_GAIN, OK, SINGULAR_C2
from .base import MONITORS, Controller, StateBlock, gain_matrix, number, positive_number
from .ranb_params import LAW_DEFAULTS, params_layout, state_layout, work_layout

__all__ = ["loop_root", "ranb_controller", "ranb_kernel", "ranb_monitor", "solve_loop"]

N_MONITORS = len(MONITORS)

# Tolerance ε of the smooth projection of Ĉ2 (``c2_bound``): it starts acting at
# ρ / sqrt(1 + ε) = 0.95 ρ and holds the estimate at ρ.
_C2_EPS = 0.1


@njit(cache=True, inline="always")
def loop_root(ee: float, ef: float, ff: float) -> tuple[float, float]:
    """Notes §3: the non-negative root s of ``s = |e + f s|`` from ``|e|^2, e.f, |f|^2``.

    ``(1 - |f|^2) s^2 - 2 (e.f) s - |e|^2 = 0`` has exactly one non-negative root for
    ``|f| < 1``. The two algebraically equal forms of that root are chosen by the sign of
    ``e.f`` so that neither subtracts nearly equal numbers. Returns ``(s, |f|)`` with
    ``s = -1`` when ``|f| >= 1`` (no bounded force exists).
    """
    fn = np.sqrt(ff)
    # Tested on |f|^2 so the branch does not wait for the square root (same condition).
    if ff >= 1.0:
        return -1.0, fn
    one_m = 1.0 - ff
    root = np.sqrt(ef * ef + one_m * ee)
    s = (ef + root) / one_m if ef >= 0.0 else ee / (root - ef)
    return s, fn


def solve_loop(e: np.ndarray, f: np.ndarray) -> tuple[float, float]:
    """Solve ``s = |e + f s|`` for vectors e, f (notes §3); see :func:`loop_root`."""
    e = np.asarray(e, float)
    f = np.asarray(f, float)
    return loop_root(float(e @ e), float(e @ f), float(f @ f))


@njit(cache=True, inline="always")
def _relative_deviation(params, oa, oc20, cs, oc2, n, work, od):
    """``Δ = Ĉ2(0)^-1 (Ĉ2 - Ĉ2(0))`` into ``work[od:od+n*n]`` (row-major); returns |Δ|_F^2.

    ``params[oa:]`` holds Ĉ2(0)^-1 and ``params[oc20:]`` Ĉ2(0), ``cs[oc2:]`` the estimate:
    what ``c2_bound`` bounds.
    """
    dd = 0.0
    for i in range(n):
        for j in range(n):
            d = 0.0
            for k in range(n):
                d += params[oa + i * n + k] * (cs[oc2 + k * n + j] - params[oc20 + k * n + j])
            work[od + i * n + j] = d
            dd += d * d
    return dd


# Dimensions of a specialized copy of the template and the offsets of its vectors (bound by
# ``specialize`` from ranb_params' layouts, :func:`_constants`; placeholders here).
N = Q = UNBOUND
P_N = P_Q = P_SIGMA = P_GAMMA_TAU = P_GAMMA_D = P_USE_NETWORK = P_ADAPT = P_USE_PSI = UNBOUND
P_RCOND_MIN = P_LOOP_GUARD = P_LEAKAGE = P_C2_BOUND = UNBOUND
P_K1 = P_K2 = P_GAMMA_C1 = P_GAMMA_C2 = P_GAMMA_W = P_CENTERS = P_INVERSE_SQUARE_WIDTHS = UNBOUND
P_INITIAL_STATE = P_C2_INIT_INVERSE = UNBOUND
S_C1_HAT = S_C2_HAT = S_W_HAT = S_LAMBDA_TAU = S_LAMBDA_D = S_SIZE = UNBOUND
W_TMP = W_TMP2 = W_RHS = W_A = W_B = W_F = W_INVERSE = W_LU = W_KEY = W_RCOND = UNBOUND
W_FEATURES = W_DEVIATION = W_GRADIENT = UNBOUND


def _constants(n: int, q: int) -> dict[str, int]:
    """The globals a specialized copy reads: n, q and every offset of its three vectors."""
    return {
        "N": int(n),
        "Q": int(q),
        **params_layout(n, q).constants("P_"),
        **state_layout(n, q).constants("S_"),
        **work_layout(n, q).constants("W_"),
    }


def _ranb_template(t, p, v, ref, cs, params, work, tau, cs_dot, out):
    """One evaluation of the law (16) and the adaptive rates (17)-(21).

    See :mod:`eltrack.controllers.base` for the argument protocol. Every sub-vector is
    addressed by offset (see :mod:`eltrack._jit.linalg` for why no slices). The dimensions n and
    q are compile-time constants of each specialized copy, so the small loops unroll.
    """
    n = N
    q = Q
    nn = n * n
    sigma = params[P_SIGMA]
    use_net = params[P_USE_NETWORK] != 0.0
    adapt = params[P_ADAPT] != 0.0
    use_psi = params[P_USE_PSI] != 0.0
    # Offsets into params (ranb_params.params_layout).
    oK1 = P_K1
    oK2 = P_K2
    oGC1 = P_GAMMA_C1
    oGC2 = P_GAMMA_C2
    oGW = P_GAMMA_W
    qp = padded_nodes(q)  # row length of the packed network (nn/rbf.py)
    oCen = P_CENTERS
    oW2 = P_INVERSE_SQUARE_WIDTHS
    oInit = P_INITIAL_STATE  # the initial estimates, which the leakage pulls toward
    oC20 = P_INITIAL_STATE + S_C2_HAT  # Ĉ2(0)
    oA = P_C2_INIT_INVERSE  # Ĉ2(0)^-1, the metric of the projection of Ĉ2
    # Offsets into the controller state (ranb_params.state_layout).
    oC1 = S_C1_HAT
    oC2 = S_C2_HAT
    oW = S_W_HAT
    lam_tau = cs[S_LAMBDA_TAU]
    lam_d = cs[S_LAMBDA_D]
    # Offsets into out: z1, z2, monitors, fault.
    oz1 = 0
    oz2 = n
    om = 2 * n
    ofault = 2 * n + N_MONITORS
    # Offsets into work (ranb_params.work_layout).
    w_tmp = W_TMP
    w_tmp2 = W_TMP2
    w_rhs = W_RHS
    w_a = W_A
    w_b = W_B
    w_f = W_F
    w_inv = W_INVERSE
    w_lu = W_LU
    w_key = W_KEY
    w_rc = W_RCOND
    w_h = W_FEATURES  # rbf_features writes padded_nodes(q) entries
    w_d = W_DEVIATION  # the projection of Ĉ2: Δ, then Γ G
    w_g = W_GRADIENT  # its gradient G

    # (8), (13), (14): z1 = p - p_d, alpha = -K1 z1 + p_d', z2 = v - alpha.
    for i in range(n):
        out[oz1 + i] = p[i] - ref[i]
    matvec_at(params, oK1, out, oz1, work, w_tmp, n)
    for i in range(n):
        out[oz2 + i] = v[i] + work[w_tmp + i] - ref[n + i]
    nz2 = norm2_at(out, oz2, n)

    # (16): Ω = -K1 z2 + K1 K1 z1 + p_d'' (notes §4: K1 K1, not K1^T K1), then
    # rhs = -z1 + Ω + Ĉ1 v - K2 z2.
    matvec_at(params, oK1, work, w_tmp, work, w_tmp2, n)
    matvec_at(params, oK1, out, oz2, work, w_tmp, n)
    matvec_at(cs, oC1, v, 0, work, w_a, n)
    matvec_at(params, oK2, out, oz2, work, w_b, n)
    for i in range(n):
        omega = -work[w_tmp + i] + work[w_tmp2 + i] + ref[2 * n + i]
        work[w_rhs + i] = -out[oz1 + i] + omega + work[w_a + i] - work[w_b + i]

    # Ĉ2 changes only while the law adapts: in the dead-zone every stage sees the same
    # estimate, so its inverse and rcond are kept in work with the entries they belong to
    # (a key of zeros in fresh work belongs to the singular Ĉ2 = 0, rcond 0: also right).
    same = True
    for i in range(nn):
        same &= work[w_key + i] == cs[oC2 + i]
    rho = params[P_C2_BOUND]
    if same:
        rcond = work[w_rc]
    else:
        # With c2_bound the law inverts Ĉ2(0) (I + Δ) with Δ = Ĉ2(0)^-1 (Ĉ2 - Ĉ2(0)) clipped
        # radially to |Δ|_F <= ρ. The projection of the rate (after the rates, below) holds
        # |Δ|_F <= ρ in continuous time only; a fixed step can overshoot where the rates are
        # large (a start far off the reference), and the law's inverse must exist at every
        # evaluation whatever the integrator. A function of Ĉ2 alone: the cache holds.
        clip = 1.0
        if rho > 0.0:
            dd = _relative_deviation(params, oA, oC20, cs, oC2, n, work, w_d)
            if dd > rho * rho:
                clip = rho / np.sqrt(dd)
        for i in range(nn):
            c2 = cs[oC2 + i]
            work[w_d + i] = c2 if clip == 1.0 else params[oC20 + i] + clip * (c2 - params[oC20 + i])
        rcond = invert_at(work, w_d, n, work, w_inv, work, w_lu)
        for i in range(nn):
            work[w_key + i] = cs[oC2 + i]
        work[w_rc] = rcond
    if not rcond > params[P_RCOND_MIN]:
        out[ofault] = rcond
        return SINGULAR_C2

    # Notes §3: tau = a + b (λ̂_τ |tau| + c), a = Ĉ2^-1 rhs, b = -Ĉ2^-1 z2 / (|z2| + σ),
    # c = Ŵᵀh(Z) + λ̂_d (notes §4: h(Z), not h(v)).
    matvec_at(work, w_inv, work, w_rhs, work, w_a, n)
    matvec_at(work, w_inv, out, oz2, work, w_b, n)
    scale = -1.0 / (nz2 + sigma)
    for i in range(n):
        work[w_b + i] *= scale
    c = lam_d
    if use_net:
        rbf_features(p, n, v, n, params, oCen, oW2, qp, work, w_h)
        c += dot_at(cs, oW, work, w_h, q)
    loop_gain = 0.0
    lam_used = lam_tau
    if use_psi:
        # Optional guard (off by default, notes §5): the force uses min(λ̂_τ, g/|b|), so that
        # |f| <= g < 1 and the loop of notes §3 always has its bounded root. λ̂_τ itself still
        # adapts by (20); only its use in Ψ is projected.
        guard = params[P_LOOP_GUARD]
        if guard > 0.0:
            nb = norm2_at(work, w_b, n)
            if lam_tau * nb > guard:
                lam_used = guard / nb
        ee = 0.0
        ef = 0.0
        ff = 0.0
        for i in range(n):
            e_i = work[w_a + i] + work[w_b + i] * c
            f_i = lam_used * work[w_b + i]
            work[w_a + i] = e_i
            work[w_f + i] = f_i
            ee += e_i * e_i
            ef += e_i * f_i
            ff += f_i * f_i
        s, loop_gain = loop_root(ee, ef, ff)
        if s < 0.0:
            out[ofault] = loop_gain
            return LOOP_GAIN
        for i in range(n):
            tau[i] = work[w_a + i] + work[w_f + i] * s
    else:
        for i in range(n):
            tau[i] = work[w_a + i]
    ntau = norm2_at(tau, 0, n)

    # Monitors 0-4 depend on the state alone: ranb_monitor writes them, at samples only.
    out[om + 6] = loop_gain
    out[om + 7] = lam_used * ntau + c  # the bracket of Ψ; σ times it is Δ(σ) of (26)
    out[ofault] = 0.0

    # (17)-(21): every rate vanishes inside the dead-zone |z2| <= σ (notes §4).
    active = adapt and nz2 > sigma
    out[om + 5] = 1.0 if active else 0.0
    leak = params[P_LEAKAGE] if adapt else 0.0
    if not active:
        # A compile-time count: stored inline, where a runtime one becomes a call to memset.
        for i in range(S_SIZE):
            cs_dot[i] = 0.0
        if leak == 0.0:
            return OK
    else:
        matvec_at(params, oGC1, out, oz2, work, w_tmp, n)
        matvec_at(params, oGC2, out, oz2, work, w_tmp2, n)
        for i in range(n):
            for j in range(n):
                cs_dot[oC1 + i * n + j] = -work[w_tmp + i] * v[j]  # (17)
                cs_dot[oC2 + i * n + j] = work[w_tmp2 + i] * tau[j]  # (18)
        for k in range(q):
            cs_dot[oW + k] = params[oGW + k] * work[w_h + k] * nz2 if use_net else 0.0  # (19)
        cs_dot[S_LAMBDA_TAU] = params[P_GAMMA_TAU] * nz2 * ntau  # (20)
        cs_dot[S_LAMBDA_D] = params[P_GAMMA_D] * nz2  # (21)
    if leak > 0.0:
        # Notes §4: Ioannou's σ-modification, -σ_L Γ (θ̂ - θ̂(0)) on each estimate with its own
        # rate Γ, inside the dead-zone too. Toward the initial estimate rather than zero: Ĉ2
        # pulled toward 0 would make the law (16) singular.
        for i in range(n):
            for j in range(n):
                d1 = 0.0
                d2 = 0.0
                for k in range(n):
                    d1 += params[oGC1 + i * n + k] * (
                        cs[oC1 + k * n + j] - params[oInit + S_C1_HAT + k * n + j]
                    )
                    d2 += params[oGC2 + i * n + k] * (
                        cs[oC2 + k * n + j] - params[oInit + S_C2_HAT + k * n + j]
                    )
                cs_dot[oC1 + i * n + j] -= leak * d1
                cs_dot[oC2 + i * n + j] -= leak * d2
        for k in range(q):
            cs_dot[oW + k] -= leak * params[oGW + k] * (cs[oW + k] - params[oInit + S_W_HAT + k])
        cs_dot[S_LAMBDA_TAU] -= (
            leak * params[P_GAMMA_TAU] * (lam_tau - params[oInit + S_LAMBDA_TAU])
        )
        cs_dot[S_LAMBDA_D] -= leak * params[P_GAMMA_D] * (lam_d - params[oInit + S_LAMBDA_D])
    if rho > 0.0:
        # Optional (notes §5): the smooth projection of Lavretsky and Wise (Robust and Adaptive
        # Control, 2013, §11.4), with Γ_C2 as its metric, keeps Δ = Ĉ2(0)^-1 (Ĉ2 - Ĉ2(0)) in
        # |Δ|_F <= ρ < 1, so that Ĉ2 = Ĉ2(0) (I + Δ) stays invertible. The convex
        # f = ((1 + ε)|Δ|_F^2 - ρ^2) / (ε ρ^2) has the gradient G = A^T Δ (A = Ĉ2(0)^-1, up to
        # a positive factor); where f > 0 and the rate Y points out (<G, Y> > 0),
        # Y -> Y - f <G, Y> / <G, Γ G> Γ G, so that df/dt is (1 - f) <G, Y> times a positive
        # factor: f never grows past 1 (|Δ|_F = ρ).
        dd = _relative_deviation(params, oA, oC20, cs, oC2, n, work, w_d)
        fproj = ((1.0 + _C2_EPS) * dd - rho * rho) / (_C2_EPS * rho * rho)
        if fproj > 0.0:
            gy = 0.0
            for i in range(n):
                for j in range(n):
                    g = 0.0
                    for k in range(n):
                        g += params[oA + k * n + i] * work[w_d + k * n + j]
                    work[w_g + i * n + j] = g
                    gy += g * cs_dot[oC2 + i * n + j]
            if gy > 0.0:
                gg = 0.0
                for i in range(n):
                    for j in range(n):
                        h = 0.0
                        for k in range(n):
                            h += params[oGC2 + i * n + k] * work[w_g + k * n + j]
                        work[w_d + i * n + j] = h  # Γ G, over Δ (not read again)
                        gg += work[w_g + i * n + j] * h
                scale = fproj * gy / gg
                for i in range(nn):
                    cs_dot[oC2 + i] -= scale * work[w_d + i]
    return OK


def _ranb_monitor_template(cs, params, out):
    """Monitors 0-4 (see ``MONITORS``): the norms of Ĉ1, Ĉ2, Ŵ and the two robust gains."""
    n = N
    q = Q
    nn = n * n
    om = 2 * n
    out[om + 0] = norm2_at(cs, S_C1_HAT, nn)
    out[om + 1] = norm2_at(cs, S_C2_HAT, nn)
    out[om + 2] = norm2_at(cs, S_W_HAT, q)
    out[om + 3] = cs[S_LAMBDA_TAU]
    out[om + 4] = cs[S_LAMBDA_D]


@cache
def ranb_kernel(n: int, q: int) -> Any:
    """The compiled law for n coordinates and q nodes (cached on disk per (n, q)); inlined
    into the closed loop that calls it."""
    template = specialize(_ranb_template, _constants(n, q))
    return njit(cache=True, inline="always")(template)


@cache
def ranb_monitor(n: int, q: int) -> Any:
    """The compiled monitor kernel of the law for n coordinates and q nodes."""
    return njit(cache=True)(specialize(_ranb_monitor_template, _constants(n, q)))


def ranb_controller(
    n: int,
    network: RBFNetwork,
    K1: float | np.ndarray = LAW_DEFAULTS.K1,
    K2: float | np.ndarray = LAW_DEFAULTS.K2,
    sigma: float = LAW_DEFAULTS.sigma,
    Gamma_W: float | np.ndarray = LAW_DEFAULTS.Gamma_W,
    Gamma_C1: float | np.ndarray = LAW_DEFAULTS.Gamma_C1,
    Gamma_C2: float | np.ndarray = LAW_DEFAULTS.Gamma_C2,
    gamma_tau: float = LAW_DEFAULTS.gamma_tau,
    gamma_d: float = LAW_DEFAULTS.gamma_d,
    C1_hat_init: np.ndarray | None = None,
    C2_hat_init: np.ndarray | None = None,
    W_hat_init: float | np.ndarray = LAW_DEFAULTS.W_hat_init,
    lambda_tau_init: float = LAW_DEFAULTS.lambda_tau_init,
    lambda_d_init: float = LAW_DEFAULTS.lambda_d_init,
    use_network: bool = True,
    adapt: bool = True,
    use_psi: bool = True,
    loop_guard: float = LAW_DEFAULTS.loop_guard,
    leakage: float = LAW_DEFAULTS.leakage,
    c2_bound: float = LAW_DEFAULTS.c2_bound,
    rcond_min: float = LAW_DEFAULTS.rcond_min,
    name: str = "ranb",
) -> Controller:
    """Build the paper's law with its gains (defaults: :data:`~.ranb_params.LAW_DEFAULTS`).

    Parameters
    ----------
    n : int
        Number of generalized coordinates.
    network : RBFNetwork
        The network of Ŵᵀh(Z); its input size must be 2n (``Z = [p; v]``).
    K1, K2 : float or array
        Positive definite gains of (13) and (16): scalar (times I), diagonal, or matrix.
    sigma : float
        σ > 0: the dead-zone width of (17)-(21) and the smoothing of Ψ in (16).
    Gamma_W : float or array
        Positive learning rate of (19): scalar or one entry per node (diagonal).
    Gamma_C1, Gamma_C2 : float or array
        Positive definite learning rates of (17) and (18).
    gamma_tau, gamma_d : float
        Positive scalar adaptation gains of (20) and (21).
    C1_hat_init, C2_hat_init : ndarray, optional
        Initial estimates; ``Ĉ1(0) = 0`` and ``Ĉ2(0) = I`` when omitted (the caller passes the
        plant's nominal inverse inertia for the paper's run, notes §5).
    W_hat_init, lambda_tau_init, lambda_d_init : float or array
        Initial weights and robust gains.
    use_network, adapt, use_psi : bool
        Switches for ablations: drop Ŵᵀh, freeze every estimate, or drop Ψ altogether.
    loop_guard : float
        0 (the paper's law) or a bound g in (0, 1): Ψ then uses ``min(λ̂_τ, g / |b|)`` in place
        of λ̂_τ, so the loop gain |f| of notes §3 never exceeds g. A named variant of the
        law, never the default.
    leakage : float
        0 (the paper's law) or σ_L > 0: Ioannou's σ-modification added to every adaptive law,
        ``-σ_L Γ (θ̂ - θ̂(0))`` with the estimate's own rate Γ (Γ_C1, Γ_C2, Γ_W, γ_τ, γ_d),
        inside the dead-zone too (notes §4). It bounds the estimates without a persistently
        exciting reference, at the price of a bias toward the initial estimates.
    c2_bound : float
        0 (the paper's law) or a bound ρ in (0, 1): a smooth projection of (18) keeps
        ``|Ĉ2(0)^-1 (Ĉ2 - Ĉ2(0))|_F <= ρ``, so Ĉ2 stays invertible (its smallest singular
        value relative to Ĉ2(0)'s at least 1 - ρ) and the law (16) defined. The true C2 must
        lie within ``ρ / sqrt(1.1)`` of that measure for the paper's stability argument to
        carry over (docs/design.md). A named variant of the law (notes §5), never the default.
    rcond_min : float
        Ĉ2 counts as singular when its reciprocal condition number falls to this value.
    name : str
        Name recorded in results (ablations carry their own).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    sigma = positive_number(sigma, "sigma")
    gamma_tau = positive_number(gamma_tau, "gamma_tau")
    gamma_d = positive_number(gamma_d, "gamma_d")
    loop_guard, leakage = number(loop_guard, "loop_guard"), number(leakage, "leakage")
    c2_bound = number(c2_bound, "c2_bound")
    lambda_tau_init = number(lambda_tau_init, "lambda_tau_init")
    lambda_d_init = number(lambda_d_init, "lambda_d_init")
    rcond_min = number(rcond_min, "rcond_min")
    if not (np.isfinite(rcond_min) and 0.0 <= rcond_min < 1.0):
        raise ValueError(f"rcond_min must be in [0, 1), got {rcond_min}")
    if network.input_size != 2 * n:
        raise ValueError(f"RBF input size {network.input_size} != 2n = {2 * n} (Z = [p; v])")
    if not (np.isfinite(loop_guard) and 0.0 <= loop_guard < 1.0):
        raise ValueError(f"loop_guard must be 0 (off) or in (0, 1), got {loop_guard}")
    if not (np.isfinite(leakage) and leakage >= 0.0):
        raise ValueError(f"leakage must be 0 (off) or positive, got {leakage}")
    if not (np.isfinite(c2_bound) and 0.0 <= c2_bound < 1.0):
        raise ValueError(f"c2_bound must be 0 (off) or in (0, 1), got {c2_bound}")
    q = network.nodes
    K1m = gain_matrix(K1, n, "K1")
    K2m = gain_matrix(K2, n, "K2")
    GC1 = gain_matrix(Gamma_C1, n, "Gamma_C1")
    GC2 = gain_matrix(Gamma_C2, n, "Gamma_C2")
    GW = np.asarray(Gamma_W, dtype=np.float64)
    GW = np.full(q, float(GW)) if GW.ndim == 0 else GW.copy()
    if GW.shape != (q,) or not np.all(np.isfinite(GW)) or np.any(GW <= 0.0):
        raise ValueError(f"Gamma_W must be a positive scalar or {q} positive entries")
    C1_0 = np.zeros((n, n)) if C1_hat_init is None else np.asarray(C1_hat_init, float)
    C2_0 = np.eye(n) if C2_hat_init is None else np.asarray(C2_hat_init, float)
    for label, mat in (("C1_hat_init", C1_0), ("C2_hat_init", C2_0)):
        if mat.shape != (n, n):
            raise ValueError(f"{label}: expected an {n}x{n} matrix, got shape {mat.shape}")
        if not np.all(np.isfinite(mat)):
            raise ValueError(f"{label}: must be finite")
    inv = np.empty(n * n)
    if invert(np.ascontiguousarray(C2_0).ravel(), n, inv, np.empty(n * n)) <= rcond_min:
        try:
            with np.errstate(all="ignore"):
                conditioned = np.linalg.cond(C2_0, 1) < 1.0 / max(rcond_min, 1e-300)
        except np.linalg.LinAlgError:
            conditioned = False
        if conditioned:
            # Well conditioned, but the law's own inverse (cofactors for n = 3) overflowed.
            raise ValueError(
                "C2_hat_init: its entries are too large for the law's float64 inverse "
                f"(largest |entry| {np.abs(C2_0).max():.3g})"
            )
        raise ValueError("C2_hat_init is singular: the law (16) needs Ĉ2(0) invertible")
    W0 = np.asarray(W_hat_init, dtype=np.float64)
    W0 = np.full(q, float(W0)) if W0.ndim == 0 else W0.copy()
    if W0.shape != (q,) or not np.all(np.isfinite(W0)):
        raise ValueError(f"W_hat_init must be a finite scalar or {q} entries")
    for label, value in (("lambda_tau_init", lambda_tau_init), ("lambda_d_init", lambda_d_init)):
        # Estimates of bounds (the loop's gain, the disturbance's size), which the rates (20)
        # and (21) only raise: below zero they would turn the robust term against its use.
        if not (np.isfinite(value) and value >= 0.0):
            raise ValueError(f"{label} must be finite and at least 0, got {value}")

    layout = params_layout(n, q)
    state0 = state_layout(n, q).pack(
        {"C1_hat": C1_0, "C2_hat": C2_0, "W_hat": W0, "lambda_tau": lambda_tau_init,
         "lambda_d": lambda_d_init}
    )  # fmt: skip
    packed_network = network.packed()
    header = {
        "n": n,
        "q": q,
        "sigma": sigma,
        "gamma_tau": gamma_tau,
        "gamma_d": gamma_d,
        "use_network": float(use_network),
        "adapt": float(adapt),
        "use_psi": float(use_psi),
        "rcond_min": rcond_min,
        "loop_guard": loop_guard,
        "leakage": leakage,
        "c2_bound": c2_bound,
    }
    params = layout.pack(
        {
            **header,
            "K1": K1m,
            "K2": K2m,
            "Gamma_C1": GC1,
            "Gamma_C2": GC2,
            "Gamma_W": GW,
            # RBFNetwork.packed: the centers' rows, then the row of 1/g^2.
            "centers": packed_network[: -padded_nodes(q)],
            "inverse_square_widths": packed_network[-padded_nodes(q) :],
            "initial_state": state0,
            "C2_init_inverse": inv,  # row-major: the projection's metric
        }
    )
    # Names, dims and units of the state's blocks; their order and shapes are the layout's.
    described = {
        "C1_hat": (("row", "col"), "estimate of C1 (eq. 17)", "1/s"),
        # Ĉ2 estimates the inverse inertia: entry (i, j) is in units of p_i/s^2 per unit of
        # tau_j (1/kg, 1/(kg m^2) or mixed for the ship), so no one unit fits the block.
        "C2_hat": (
            ("row", "col"),
            "estimate of C2 (eq. 18), the inverse inertia: p_i/s^2 per unit of tau_j",
            None,
        ),
        "W_hat": (("node",), "RBF weight estimate (eq. 19)", "1"),
        "lambda_tau": ((), "robust input gain estimate (eq. 20)", "1"),
        "lambda_d": ((), "robust disturbance gain estimate (eq. 21)", "1"),
    }
    blocks = tuple(
        StateBlock(name, shape, *described[name])
        for name, shape in state_layout(n, q).shapes.items()
    )
    return Controller(
        name=name,
        n=n,
        params=params,
        kernel=ranb_kernel(n, q),
        monitor=ranb_monitor(n, q),
        initial_state=state0,
        work_size=work_layout(n, q).size,
        state_blocks=blocks,
        metadata={
            "K1": K1m.tolist(),
            "K2": K2m.tolist(),
            "sigma": sigma,
            "nodes": q,
            "use_network": use_network,
            "adapt": adapt,
            "use_psi": use_psi,
            "loop_guard": loop_guard,
            "leakage": leakage,
            "c2_bound": c2_bound,
        },
    )

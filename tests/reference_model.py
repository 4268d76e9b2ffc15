"""An independent, plain-numpy statement of the plant and the paper's law, for cross-checks.

Written from the equations (paper eqs. 8-21, notes §1-§3) without sharing code with the
compiled kernels: matrices are formed explicitly, the algebraic loop of Ψ is solved by a
bracketing root finder instead of the closed form, and the RBF uses ``numpy.exp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

M0 = np.array([[25.8, 0.0, 0.0], [0.0, 33.8, 1.0948], [0.0, 1.0948, 2.76]])


def rotation(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def coriolis(nu: np.ndarray, M: np.ndarray) -> np.ndarray:
    u, v, r = nu
    m11, m22, m23 = M[0, 0], M[1, 1], M[1, 2]
    return np.array(
        [
            [0.0, 0.0, -m22 * v - m23 * r],
            [0.0, 0.0, m11 * u],
            [m22 * v + m23 * r, -m11 * u, 0.0],
        ]
    )


def damping(nu: np.ndarray) -> np.ndarray:
    u, v, r = np.abs(nu[0]), np.abs(nu[1]), np.abs(nu[2])
    uu = nu[0]
    return np.array(
        [
            [0.72253 + 1.32742 * u + 5.86643 * uu**2, 0.0, 0.0],
            [0.0, 0.88965 + 36.47287 * v + 0.805 * r, 7.25 + 0.845 * v + 3.45 * r],
            [0.0, -0.0313 - 3.95645 * v - 0.13 * r, 1.9 - 0.08 * v + 0.75 * r],
        ]
    )


def disturbance(t: float) -> np.ndarray:
    return np.array([0.5 * np.sin(t), -0.1 * np.cos(t), 0.1])


@dataclass
class Ship:
    factor_m: float = 1.2
    factor_c: float = 1.2
    factor_d: float = 1.2
    with_disturbance: bool = True

    def rhs(self, t: float, x: np.ndarray, tau_e: np.ndarray) -> np.ndarray:
        """Eq. (29) with tau_b = J^T tau_e (notes §2)."""
        eta, nu = x[:3], x[3:]
        J = rotation(eta[2])
        M = self.factor_m * M0
        C = self.factor_c * coriolis(nu, M0)
        D = self.factor_d * damping(nu)
        d = disturbance(t) if self.with_disturbance else np.zeros(3)
        nudot = np.linalg.solve(M, J.T @ tau_e + d - C @ nu - D @ nu)
        return np.concatenate([J @ nu, nudot])


def circle(t: float, R: float = 5.0, w: float = 0.2, psi0: float = np.pi / 2):
    c, s = np.cos(w * t), np.sin(w * t)
    pd = np.array([R * c, R * s, w * t + psi0])
    pd1 = np.array([-R * w * s, R * w * c, w])
    pd2 = np.array([-R * w * w * c, -R * w * w * s, 0.0])
    return pd, pd1, pd2


@dataclass
class Law:
    K1: np.ndarray
    K2: np.ndarray
    sigma: float
    centers: np.ndarray  # (q, 2n)
    width: float
    Gamma_W: float
    Gamma_C1: float
    Gamma_C2: float
    gamma_tau: float
    gamma_d: float
    loop: str = "brentq"  # or "quadratic": the textbook root of notes §3's quadratic

    def h(self, Z: np.ndarray) -> np.ndarray:
        """Eq. (10)."""
        return np.exp(-np.sum((Z - self.centers) ** 2, axis=1) / self.width**2)

    def evaluate(self, p, v, ref, C1, C2, W, lam_tau, lam_d):
        """Eqs. (8), (13), (14), (16) and the rates (17)-(21)."""
        pd, pd1, pd2 = ref
        K1, K2, sigma = self.K1, self.K2, self.sigma
        z1 = p - pd
        alpha = -K1 @ z1 + pd1
        z2 = v - alpha
        Omega = -K1 @ z2 + K1 @ K1 @ z1 + pd2
        h = self.h(np.concatenate([p, v]))
        n2 = np.linalg.norm(z2)
        base = -z1 + Omega + C1 @ v - K2 @ z2

        def tau_of(s):
            Psi = -z2 / (n2 + sigma) * (lam_tau * s + W @ h + lam_d)
            return np.linalg.solve(C2, base + Psi)

        if self.loop == "quadratic":
            e = tau_of(0.0)
            f = tau_of(1.0) - e
            a2, b1, c0 = 1.0 - f @ f, -2.0 * (e @ f), -(e @ e)
            s = (-b1 + np.sqrt(b1 * b1 - 4 * a2 * c0)) / (2 * a2)
        else:
            # s = |tau(s)|: bracket the root of g(s) = |tau(s)| - s and solve numerically.
            g = lambda s: np.linalg.norm(tau_of(s)) - s  # noqa: E731
            hi = 1.0
            while g(hi) > 0:
                hi *= 2.0
            s = brentq(g, 0.0, hi, xtol=1e-14, rtol=4 * np.finfo(float).eps, maxiter=500)
        tau = tau_of(s)
        Psi = -z2 / (n2 + sigma) * (lam_tau * np.linalg.norm(tau) + W @ h + lam_d)
        if n2 > sigma:
            rates = (
                -self.Gamma_C1 * np.outer(z2, v),
                self.Gamma_C2 * np.outer(z2, tau),
                self.Gamma_W * h * n2,
                self.gamma_tau * n2 * np.linalg.norm(tau),
                self.gamma_d * n2,
            )
        else:
            rates = (np.zeros((3, 3)), np.zeros((3, 3)), np.zeros_like(W), 0.0, 0.0)
        return tau, rates, z1, z2, Psi, Omega, h


def paper_law(centers: np.ndarray, sigma: float = 0.35, loop: str = "brentq") -> Law:
    """The law with the gains of Section 4 and notes §5 (width 3 for every node)."""
    return Law(
        K1=6.0 * np.eye(3),
        K2=27.0 * np.eye(3),
        sigma=sigma,
        centers=centers,
        width=3.0,
        Gamma_W=7.0,
        Gamma_C1=1e-4,
        Gamma_C2=1e-4,
        gamma_tau=1e-3,
        gamma_d=1e-3,
        loop=loop,
    )


def closed_loop_rhs(ship: Ship, law: Law, q: int):
    """Right-hand side of plant + law in the state layout of the compiled kernel."""

    def f(t, y):
        x = y[:6]
        C1 = y[6:15].reshape(3, 3)
        C2 = y[15:24].reshape(3, 3)
        W = y[24 : 24 + q]
        lam_tau, lam_d = y[24 + q], y[25 + q]
        J = rotation(x[2])
        p, v = x[:3], J @ x[3:]
        tau, rates, *_ = law.evaluate(p, v, circle(t), C1, C2, W, lam_tau, lam_d)
        dC1, dC2, dW, dlt, dld = rates
        return np.concatenate([ship.rhs(t, x, tau), dC1.ravel(), dC2.ravel(), dW, [dlt, dld]])

    return f

"""Wave loads on a surface vessel from a JONSWAP sea state (docs/equations.md E5-E10).

Long-crested waves of significant height ``H_s``, peak period ``T_p`` and heading ``beta_w``
(the direction they travel towards, earth frame, like ``psi``), realised as a sum of ``N``
harmonic components in deep water (eq. E6): component ``i`` has frequency ``w_i`` (one per
equal band of ``[0.5, 4] w_p``, placed at a seeded random point of its band so the sum does
not repeat), wave number ``k_i = w_i^2 / g``, amplitude ``a_i`` with ``a_i^2 / 2`` the
spectrum's integral over the band, and a seeded random phase. The phase of a component at
the ship is taken at its earth-frame position, so a moving ship meets the waves at its
encounter frequency.

Loads, in the body frame (a box hull of the ship's length, beam and displacement):

- first order (eq. E8): the Froude-Krylov force of each component, the incident wave's
  pressure integrated over the box (Faltinsen 1990, Ch. 3), diffraction and radiation left out;
- second order (eq. E9-E10): the slowly varying drift force along the wave direction by
  Newman's (1974) approximation with ``T_ij = sqrt(T_ii T_jj)``, which makes it the squared
  envelope of one sum; the mean drift coefficient ``T_ii`` is that of a vertical wall of the
  box's draft reflecting the part of the energy flux above its keel (Wiegel 1960).

Everything random is drawn before the run from a seeded ``numpy.random.Generator`` and
packed with the plant's parameters: the loads are a fixed function of ``(t, eta)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .._jit.trig import sincos

__all__ = ["GRAVITY", "Hull", "Waves", "jonswap", "wave_block", "wave_elevation", "wave_load"]

GRAVITY = 9.81
"""Acceleration of gravity (m/s^2)."""

# Block layout: [N, beta_w, L, B, T, rho g, then per component (w, k, a, phase, Z, c)]
_HEAD = 6
_PER = 6
_BAND = (0.5, 4.0)  # the realised band, in units of the peak frequency


@dataclass(frozen=True)
class Hull:
    """The box a hull is taken as for the wave loads: length, beam, draft (m), water density."""

    length: float
    beam: float
    draft: float
    density: float = 1000.0


@dataclass(frozen=True)
class Waves:
    """A long-crested JONSWAP sea state at model scale (docs/equations.md E5-E10).

    Parameters
    ----------
    hs : float
        Significant wave height (m, >= 0; 0 means no waves).
    tp : float
        Peak period (s, > 0).
    heading : float
        Direction the waves travel towards (rad, earth frame, like ``psi``).
    gamma : float
        JONSWAP peak enhancement factor (1 is Pierson-Moskowitz; DNV's range is 1 to 7).
    components : int
        Number of harmonic components ``N``.
    seed : int
        Seed of the ``numpy.random.Generator`` that draws frequencies and phases.
    drift : bool
        Whether the slowly varying second-order drift force is applied.
    """

    hs: float = 0.0
    tp: float = 1.0
    heading: float = 0.0
    gamma: float = 3.3
    components: int = 100
    seed: int = 0
    drift: bool = True

    def __post_init__(self) -> None:
        for key in ("hs", "tp", "heading", "gamma"):
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"waves.{key}: must be a finite number, got {value!r}")
        if self.hs < 0.0:
            raise ValueError(f"waves.hs: must be non-negative, got {self.hs!r}")
        if not self.tp > 0.0:
            raise ValueError(f"waves.tp: must be positive, got {self.tp!r}")
        if not 1.0 <= self.gamma <= 7.0:
            raise ValueError(f"waves.gamma: must be within [1, 7], got {self.gamma!r}")
        for key in ("components", "seed"):
            value = getattr(self, key)
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"waves.{key}: must be an integer, got {value!r}")
        if self.components < 1:
            raise ValueError(f"waves.components: must be at least 1, got {self.components}")
        if self.seed < 0:
            raise ValueError(f"waves.seed: must be non-negative, got {self.seed}")

    @property
    def peak_frequency(self) -> float:
        """``w_p = 2 pi / T_p`` (rad/s)."""
        return 2.0 * math.pi / self.tp

    def spectrum(self, omega: np.ndarray) -> np.ndarray:
        """The JONSWAP spectrum ``S(w)`` (m^2 s/rad) of this sea state (eq. E5)."""
        return jonswap(omega, self.hs, self.tp, self.gamma)

    def realisation(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(w_i, a_i, phase_i)`` of the ``N`` components (eq. E6), drawn from the seed."""
        n = self.components
        lo, hi = (f * self.peak_frequency for f in _BAND)
        width = (hi - lo) / n
        rng = np.random.default_rng(self.seed)
        phase = rng.uniform(0.0, 2.0 * np.pi, n)
        edges = lo + width * np.arange(n + 1)
        omega = edges[:-1] + width * rng.uniform(0.0, 1.0, n)
        # Each amplitude carries its band's energy (composite Simpson, 8 panels a band), not
        # S(w_i) dw: the realisation's variance is then the band's integral of S whatever
        # the random placement of w_i in its band (eq. E6).
        nodes = edges[:-1, None] + (width / 8.0) * np.arange(9)[None, :]
        simpson = np.array([1, 4, 2, 4, 2, 4, 2, 4, 1]) * (width / 24.0)
        energy = self.spectrum(nodes) @ simpson
        return omega, np.sqrt(2.0 * energy), phase


def jonswap(omega: np.ndarray, hs: float, tp: float, gamma: float = 3.3) -> np.ndarray:
    """JONSWAP spectrum ``S(w)`` (eq. E5; DNV-RP-C205, Section 3.5.5).

    ``S = A_g 5/16 H_s^2 w_p^4 w^-5 exp(-5/4 (w_p/w)^4) gamma^r`` with
    ``r = exp(-(w - w_p)^2 / (2 s^2 w_p^2))``, ``s = 0.07`` below the peak, ``0.09`` above,
    and DNV's normalisation ``A_g = 1 - 0.287 ln(gamma)`` (the area is then ``H_s^2/16``
    within about 1 %).
    """
    w = np.asarray(omega, float)
    wp = 2.0 * math.pi / tp
    sigma = np.where(w <= wp, 0.07, 0.09)
    r = np.exp(-((w - wp) ** 2) / (2.0 * sigma**2 * wp**2))
    pm = 5.0 / 16.0 * hs**2 * wp**4 * w**-5.0 * np.exp(-1.25 * (wp / w) ** 4)
    return (1.0 - 0.287 * math.log(gamma)) * pm * gamma**r


def wave_block(waves: Waves | None, hull: Hull | None) -> np.ndarray:
    """The waves' parameter block (layout in the module); ``None`` or ``hs = 0``: no waves."""
    if waves is None or waves.hs == 0.0:
        return np.zeros(_HEAD)
    if hull is None:
        raise ValueError("waves: the ship's parameter set has no [hull] table (length, beam)")
    omega, amplitude, phase = waves.realisation()
    k = omega**2 / GRAVITY
    rho_g = hull.density * GRAVITY
    # Depth integral of the pressure's decay e^{-k z} over the draft (eq. E8).
    depth = -np.expm1(-k * hull.draft) / k
    # Newman's T_ii of eq. E10 per unit length of wall, times a_i^2, under a square root.
    drift = amplitude * np.sqrt(0.5 * rho_g * -np.expm1(-2.0 * k * hull.draft))
    if not waves.drift:
        drift = np.zeros_like(drift)
    head = [waves.components, waves.heading, hull.length, hull.beam, hull.draft, rho_g]
    per = np.stack([omega, k, amplitude, phase, depth, drift], axis=1)
    return np.concatenate([np.array(head, float), per.ravel()])


@njit(cache=True, inline="always")
def _sinc(u):
    """``sin(u)/u``, 1 at 0."""
    if u == 0.0:
        return 1.0
    return math.sin(u) / u


@njit(cache=True, inline="always")
def _first_moment(q, length, s_half, c_half):
    """``int x e^{-iqx} dx / i`` over ``[-L/2, L/2]``: ``(L q cos(qL/2) - 2 sin(qL/2)) / q^2``.

    Taylor series near ``q = 0``, where the closed form cancels.
    """
    u = 0.5 * q * length
    if abs(u) < 1e-3:
        return length * length * (-u / 6.0 + u * u * u / 60.0)
    return (length * q * c_half - 2.0 * s_half) / (q * q)


@njit(cache=True)
def wave_load(t, x, y, psi, params, o):
    """Body-frame wave load ``(X, Y, N)`` at ``t`` on a ship at ``(x, y, psi)`` (eq. E7-E10).

    The block at ``params[o:]``; a block with no components gives zero.
    """
    n = int(params[o])
    if n == 0:
        return 0.0, 0.0, 0.0
    beta = params[o + 1]
    length = params[o + 2]
    beam = params[o + 3]
    rho_g = params[o + 5]
    sb, cb = sincos(beta)
    s, c = sincos(beta - psi)  # direction of travel relative to the bow
    along = x * cb + y * sb
    fx = 0.0
    fy = 0.0
    fn = 0.0
    env_c = 0.0
    env_s = 0.0
    for i in range(n):
        j = o + _HEAD + _PER * i
        w = params[j]
        k = params[j + 1]
        st, ct = sincos(w * t - k * along + params[j + 3])
        pressure = rho_g * params[j + 2] * params[j + 4]
        sl, cl = sincos(0.5 * k * length * c)
        sw, cw = sincos(0.5 * k * beam * s)
        # Froude-Krylov force on the box, eq. E8.
        fx -= 2.0 * pressure * beam * _sinc(0.5 * k * beam * s) * sl * st
        fy -= 2.0 * pressure * length * _sinc(0.5 * k * length * c) * sw * st
        jx = _first_moment(k * c, length, sl, cl)
        jy = _first_moment(k * s, beam, sw, cw)
        fn -= 2.0 * pressure * (jx * sw - jy * sl) * ct
        env_c += params[j + 5] * ct
        env_s += params[j + 5] * st
    # Slowly varying drift along the waves' direction, eq. E9.
    drift = (beam * abs(c) + length * abs(s)) * (env_c * env_c + env_s * env_s)
    return fx + drift * c, fy + drift * s, fn


@njit(cache=True)
def wave_elevation(t, x, y, params, o):
    """Wave elevation ``zeta(t)`` at the earth-frame point ``(x, y)`` (eq. E6)."""
    n = int(params[o])
    sb, cb = sincos(params[o + 1])
    along = x * cb + y * sb
    zeta = 0.0
    for i in range(n):
        j = o + _HEAD + _PER * i
        zeta += params[j + 2] * math.cos(params[j] * t - params[j + 1] * along + params[j + 3])
    return zeta

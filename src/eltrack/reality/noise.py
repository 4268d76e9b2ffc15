"""Measurement noise that depends only on (seed, sample, coordinate): counter-based draws.

A run's noise must repeat bit for bit whatever batch, chunk, worker or stretch of steps it is
computed in, with no generator state to carry between kernel calls. Each draw hashes its
counter with SplitMix64's finalizer (G. Steele, D. Lea and C. Flood, "Fast splittable
pseudorandom number generators", OOPSLA 2014; the mixing constants of S. Vigna's public
reference implementation) to 53-bit uniforms, and two uniforms to a standard normal by the
Box-Muller transform. ``tests/test_sensors.py`` checks the draws against the normal
distribution (Kolmogorov-Smirnov) and their independence across counters.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["gaussian", "uniform"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_STREAM = np.uint64(0xD1B54A32D192ED03)
_SAMPLE = np.uint64(0xA24BAED4963EE407)


@njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def uniform(seed, sample, stream):
    """A uniform draw in (0, 1) for the integer counters ``(seed, sample, stream)``."""
    z = _mix(np.uint64(seed) * _GOLDEN + np.uint64(sample) * _SAMPLE + np.uint64(stream) * _STREAM)
    z = _mix(z + _GOLDEN)
    # The top 53 bits, centred in their interval: never 0 or 1 (the logarithm below).
    return ((z >> _S11) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def gaussian(seed, sample, stream):
    """A standard normal draw for ``(seed, sample, stream)`` (Box-Muller, one of the pair)."""
    u1 = uniform(seed, sample, 2 * stream)
    u2 = uniform(seed, sample, 2 * stream + 1)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)

"""Sine and cosine for the compiled kernels, inlined where they are used.

The closed loop of the ship takes three sine-cosine pairs per right-hand side (the heading's
rotation, the disturbance, the reference). As calls into the C library each is a barrier: the
x86-64 calling convention saves no vector register across a call, so every value live in the
right-hand side around it is spilled to the stack and read back. Inlined, the pair is about
thirty operations the compiler schedules with the rest: about 10 % of the paper run's RK4 step
(docs/performance.md).

Method: Cody and Waite's reduction ``r = x - k π/2``, ``k`` the nearest integer to ``2x/π``,
with π/2 split in three doubles ``hi + lo + lo2``. The first product is subtracted exactly (for
``k != 0``, ``x`` and ``k hi`` are both multiples of 2^-53 and their difference is below 1, so it
fits a double), the other two by fused multiply-adds. On ``|r| <= π/4`` the odd and even
minimax polynomials of fdlibm's ``__kernel_sin`` and ``__kernel_cos`` (Sun Microsystems,
1993; degree 13 and 14), the rounding of ``1 - r^2/2`` recovered as fdlibm does, then the
quadrant ``k mod 4`` swaps and negates. For float64 ``|x| < 2^30``: within 1.52 units in the
last place of the exact value in the hardest cases found (the reduced argument is one double,
without fdlibm's tail: where ``r`` lies just above a power of two and its sine just below, the
rounding of ``r`` alone is one unit of the result), and within 2 units of ``numpy.sin`` and
``numpy.cos``, themselves up to 2 units off near multiples of π/2 (tests/test_trig.py checks
both, the first against long double). Beyond 2^30, and for NaN and infinities, the C
library's functions (an exact reduction).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .linalg import fma

__all__ = ["sincos"]

# The reduction below serves |x| < 2^30; the C library's beyond.
_REDUCED_BELOW = 1073741824.0
_TWO_OVER_PI = 0.6366197723675814
# π/2 = _PIO2_HI + _PIO2_LO + _PIO2_LO2 + O(1e-49).
_PIO2_HI = 1.5707963267948966
_PIO2_LO = 6.123233995736766e-17
_PIO2_LO2 = -1.4973849048591698e-33
# fdlibm's __kernel_sin: sin r = r + r^3 (S1 + S2 r^2 + ... + S6 r^10).
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
# fdlibm's __kernel_cos: cos r = 1 - r^2/2 + r^4 (C1 + C2 r^2 + ... + C6 r^10).
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@njit(cache=True, inline="always")
def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)`` for compiled code (see the module docstring for the method)."""
    if not abs(x) < _REDUCED_BELOW:
        # Far arguments (and NaN, infinities) go to the C library's exact reduction; this
        # branch is never taken on the kernels' angles, and sits off their straight path.
        return np.sin(x), np.cos(x)
    k = np.floor(fma(x, _TWO_OVER_PI, 0.5))
    r = fma(-k, _PIO2_LO2, fma(-k, _PIO2_LO, fma(-k, _PIO2_HI, x)))
    z = r * r
    ps = fma(fma(fma(fma(fma(_S6, z, _S5), z, _S4), z, _S3), z, _S2), z, _S1)
    pc = fma(fma(fma(fma(fma(_C6, z, _C5), z, _C4), z, _C3), z, _C2), z, _C1)
    # sin x = x where r^2 underflows (then k = 0: no double lies that near a nonzero multiple
    # of π/2); x, not r, for the sign of sin(-0) = -0, which adding the reduction's zeros loses.
    s = fma(r * z, ps, r) if z > 0.0 else x
    # 1 - z/2 rounds by up to half a unit: its error is recovered exactly, as fdlibm does.
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * z * pc)
    q = np.int64(k) & 3
    if q & 1:
        s, c = c, -s
    if q & 2:
        s, c = -s, -c
    return s, c

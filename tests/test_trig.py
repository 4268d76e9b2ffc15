"""The kernels' inlined sine and cosine against numpy's (the C library's)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from eltrack._jit.trig import sincos


# Not cached: numba would check only this file, not trig.py, for a stale copy.
@njit
def _pairs(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = sincos(x[i])


def _ulps(got, want):
    # In units of the last place of the larger of the two binades at a binade's edge.
    return np.abs(got - want) / np.spacing(np.maximum(np.abs(want), np.abs(got)))


@pytest.mark.parametrize("bound", [1.0, 10.0, 1e3, 1e5, 2.0**30])
def test_sincos_is_within_two_units_in_the_last_place_of_numpys(bound):
    rng = np.random.default_rng(int(bound) % 1000)
    x = rng.uniform(-bound, bound, 1_000_000)
    # Arguments at and next to multiples of pi/2, where the reduction cancels most.
    k = rng.integers(-int(bound / 1.6), int(bound / 1.6) + 1, 20_000)
    x = np.concatenate([x, np.nextafter(k * (np.pi / 2), np.inf), k * (np.pi / 2)])
    s, c = np.empty_like(x), np.empty_like(x)
    _pairs(x, s, c)
    assert _ulps(s, np.sin(x)).max() <= 2.0
    assert _ulps(c, np.cos(x)).max() <= 2.0
    # The identity holds to round-off, and the signs of the quadrants are right.
    assert np.abs(s * s + c * c - 1.0).max() <= 2.3e-16


@pytest.mark.skipif(np.finfo(np.longdouble).nmant < 63, reason="long double is double here")
def test_sincos_hard_cases_against_long_double():
    # The hardest cases known: reduced arguments just above 2^-3 and 2^-4 whose sine
    # lies just below (the rounding of r alone is a unit of the result there), and arguments
    # next to multiples of pi/2 where numpy's own result is 2 units off.
    x = np.array([26.578443202781138, 89.59789969059378, 982311731.7796886,
                  115689413.36222704, 45.553093477052])  # fmt: skip
    s, c = np.empty_like(x), np.empty_like(x)
    _pairs(x, s, c)
    wide = x.astype(np.longdouble)
    for got, exact in ((s, np.sin(wide)), (c, np.cos(wide))):
        unit = np.spacing(np.abs(exact.astype(np.float64))).astype(np.longdouble)
        assert (np.abs(got.astype(np.longdouble) - exact) / unit).max() <= 1.55  # 1.518 found


def test_sincos_of_special_and_far_arguments_is_the_c_librarys():
    x = np.array([0.0, -0.0, 5e-324, 1e-300, 2.0**30, -3e9, 1e300, np.inf, -np.inf, np.nan])
    s, c = np.empty_like(x), np.empty_like(x)
    _pairs(x, s, c)
    with np.errstate(invalid="ignore"):
        # The C library's own functions, not numpy's (which may use its own SIMD kernels).
        np.testing.assert_array_equal(s, [math.sin(v) if np.isfinite(v) else np.nan for v in x])
        np.testing.assert_array_equal(c, [math.cos(v) if np.isfinite(v) else np.nan for v in x])
    assert np.signbit(s[1])  # sin(-0) = -0

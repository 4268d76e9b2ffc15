"""Where a stage's vector stops being finite: the one test every driver makes of a force, a
plant rate and a new state before it goes on."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["first_nonfinite", "no_guard"]


@njit(inline="always")
def first_nonfinite(a, n):
    """Index of the first of ``a[:n]`` that is not finite, or -1.

    A branch-free test first (it vectorizes); the entry is looked up only when there is one.
    """
    bad = False
    for i in range(n):
        bad |= not np.isfinite(a[i])
    if bad:
        for i in range(n):
            if not np.isfinite(a[i]):
                return i
    return -1


@njit(cache=True, inline="always")
def no_guard(x, params):
    """The guard of a plant that declares none: every state is inside its domain."""
    return False, 0.0

"""The per-step metric accumulators (notes §7), folded in by the kernel at every sample.

The metrics see every step even when the recorded series is decimated; :mod:`eltrack.metrics`
decodes the array.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..controllers.base import MONITORS

__all__ = [
    "ACC_HEADER",
    "ACC_N_SATURATED",
    "accumulate",
    "accumulator_size",
    "monitor_offset",
    "new_accumulators",
    "z1sq_offset",
]

N_MONITORS = len(MONITORS)

# Accumulator layout (notes §7): a header of ACC_HEADER scalars (these indices), then per
# actuator component max |u| over the run, max |u| late, total variation late, previous u,
# then each monitor's maximum and final value, then per coordinate the late sum of z1_i².
# The per-coordinate block is last so that the offsets before it do not depend on n (an
# array of an eltrack without it is the same array cut there). metrics.py decodes it.
(
    ACC_SUM_Z1SQ_LATE,
    ACC_N_LATE,
    ACC_MAX_Z1_LATE,
    ACC_MAX_Z1_ALL,
    ACC_N_ALL,
    ACC_N_ADAPT,
    ACC_HAS_PREV,
    ACC_N_SATURATED,
) = range(8)
ACC_HEADER = 8
_ADAPTING = MONITORS.index("adapting")
_SATURATED = MONITORS.index("saturated")


@njit(cache=True)
def monitor_offset(nu: int) -> int:
    """Offset of the monitors' maxima (their final values follow) for ``nu`` actuators."""
    return ACC_HEADER + 4 * nu


@njit(cache=True)
def z1sq_offset(nu: int) -> int:
    """Offset of the per-coordinate late sums of z1_i² for ``nu`` actuators."""
    return monitor_offset(nu) + 2 * N_MONITORS


def accumulator_size(nu: int, n: int) -> int:
    """Length of the accumulator array for ``nu`` actuator components and ``n`` coordinates."""
    return z1sq_offset(nu) + n


def new_accumulators(nu: int, n: int) -> np.ndarray:
    """Fresh accumulators: sums and counts at 0, monitor maxima at -inf, finals NaN."""
    acc = np.zeros(accumulator_size(nu, n))
    o = monitor_offset(nu)
    acc[o : o + N_MONITORS] = -np.inf
    acc[o + N_MONITORS : o + 2 * N_MONITORS] = np.nan
    return acc


@njit(cache=True)
def accumulate(acc, t, aux, n, nu, o_u, o_z1, o_mon, t_late):
    """Fold one sample into the metric accumulators (notes §7).

    ``o_u``, ``o_z1``, ``o_mon`` are the offsets of the actuator force, z1 and the monitors in
    ``aux`` (:class:`AuxLayout`).
    """
    late = t >= t_late
    oz = z1sq_offset(nu)
    z1sq = 0.0
    for i in range(n):
        sq = aux[o_z1 + i] * aux[o_z1 + i]
        z1sq += sq
        if late:
            # Each coordinate's share of rms_z1's sum, over the same samples: the RMS per
            # unit (metrics.UNIT_GROUPS) whatever the recorded series keeps.
            acc[oz + i] += sq
    z1n = np.sqrt(z1sq)
    acc[ACC_N_ALL] += 1.0
    if z1n > acc[ACC_MAX_Z1_ALL]:
        acc[ACC_MAX_Z1_ALL] = z1n
    if aux[o_mon + _ADAPTING] > 0.5:
        acc[ACC_N_ADAPT] += 1.0
    if aux[o_mon + _SATURATED] > 0.5:
        acc[ACC_N_SATURATED] += 1.0
    base = ACC_HEADER
    if late:
        acc[ACC_SUM_Z1SQ_LATE] += z1sq
        acc[ACC_N_LATE] += 1.0
        if z1n > acc[ACC_MAX_Z1_LATE]:
            acc[ACC_MAX_Z1_LATE] = z1n
    for i in range(nu):
        au = abs(aux[o_u + i])
        if au > acc[base + i]:
            acc[base + i] = au
        if late:
            if au > acc[base + nu + i]:
                acc[base + nu + i] = au
            if acc[ACC_HAS_PREV] > 0.5:
                acc[base + 2 * nu + i] += abs(aux[o_u + i] - acc[base + 3 * nu + i])
            acc[base + 3 * nu + i] = aux[o_u + i]
    if late:
        acc[ACC_HAS_PREV] = 1.0
    om = monitor_offset(nu)
    for j in range(N_MONITORS):
        val = aux[o_mon + j]
        if val > acc[om + j]:
            acc[om + j] = val
        acc[om + N_MONITORS + j] = val

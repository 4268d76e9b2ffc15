"""The metrics of a run (defined in docs/metrics.md), from the accumulators the kernel fills.

The kernel folds every sample (not only the recorded ones) into a small accumulator array
(:func:`eltrack.sim.accumulators.accumulate`); this module turns those sums into the named
metrics, so a decimated series never biases the chattering index or the RMS.

``rms_z1`` is the paper's ‖z1‖, a norm over every coordinate whatever its unit (metres and
radians for a ship). Beside it come the RMS of each unit's components (``rms_z1_position`` in
m, ``rms_z1_heading`` in rad), from the kernel's per-coordinate sums as well.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from .atomic import atomic_path
from .controllers.base import MONITORS
from .internal_dynamics import has_internal_dynamics, internal_metrics
from .result import component_units
from .sim.accumulators import (
    ACC_HAS_PREV,
    ACC_HEADER,
    ACC_MAX_Z1_ALL,
    ACC_MAX_Z1_LATE,
    ACC_N_ADAPT,
    ACC_N_ALL,
    ACC_N_LATE,
    ACC_N_SATURATED,
    ACC_SUM_Z1SQ_LATE,
    accumulator_size,
    monitor_offset,
    z1sq_offset,
)

__all__ = [
    "METRIC_NAMES",
    "UNIT_GROUPS",
    "compute_metrics",
    "metric_names",
    "metrics_from_accumulators",
    "rms_z1_by_unit",
    "unit_groups",
    "with_per_unit",
    "run_metrics",
    "write_json",
]

METRIC_NAMES = (
    "rms_z1",
    "max_z1",
    "max_z1_all",
    "max_abs_tau",
    "max_abs_tau_late",
    "tv_tau_per_s",
    "C1_hat_norm_final",
    "C1_hat_norm_max",
    "C2_hat_norm_final",
    "C2_hat_norm_max",
    "W_hat_norm_final",
    "W_hat_norm_max",
    "lambda_tau_final",
    "lambda_tau_max",
    "lambda_d_final",
    "lambda_d_max",
    "adapting_fraction",
    "saturated_fraction",
    "loop_gain_max",
)
"""The metrics of every run, from the kernel's accumulators (a batch's and a campaign's too);
:func:`metric_names` adds the per-unit RMS of z1, whose names depend on the plant."""

UNIT_GROUPS = {"m": "position", "rad": "heading"}
"""The name of the per-unit RMS of z1 by the unit of its components: ``rms_z1_position``
over the coordinates in metres (a ship's x, y), ``rms_z1_heading`` over those in radians (a
ship's heading; every joint angle of an arm). A coordinate of another unit ``u`` gives
``rms_z1_<u>``."""


def _finite_or_none(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _group_name(unit: str) -> str:
    if unit in UNIT_GROUPS:
        return UNIT_GROUPS[unit]
    return re.sub(r"\W+", "_", unit).strip("_") or "unitless"


def unit_groups(units: Sequence[str]) -> dict[str, list[int]]:
    """The per-unit RMS metrics of a plant and the coordinates each one sums.

    Parameters
    ----------
    units : sequence of str
        The unit of each coordinate (``Plant.coordinate_units``), in order.

    Returns
    -------
    dict
        ``rms_z1_<group>`` (:data:`UNIT_GROUPS`) to the indices of its coordinates, in the
        order the units first appear.
    """
    out: dict[str, list[int]] = {}
    for i, unit in enumerate(units):
        out.setdefault(f"rms_z1_{_group_name(str(unit))}", []).append(i)
    return out


def metric_names(units: Sequence[str] | None = None) -> tuple[str, ...]:
    """:data:`METRIC_NAMES` with, after ``rms_z1``, the per-unit RMS of a plant whose
    coordinates have these units (none without ``units``)."""
    return with_per_unit(tuple(unit_groups(units)) if units is not None else ())


def with_per_unit(per_unit: Sequence[str]) -> tuple[str, ...]:
    """:data:`METRIC_NAMES` with the given per-unit RMS names (``rms_z1_<group>``) after
    ``rms_z1``."""
    at = METRIC_NAMES.index("rms_z1") + 1
    return (*METRIC_NAMES[:at], *per_unit, *METRIC_NAMES[at:])


def metrics_from_accumulators(
    acc: np.ndarray,
    nu: int,
    late_start: float,
    end_time: float,
    dt: float,
    requested_late_start: float | None = None,
    units: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Named metrics (docs/metrics.md) from a kernel accumulator array.

    Parameters
    ----------
    acc : ndarray
        The accumulators of one run.
    nu : int
        Number of actuator components.
    late_start : float
        Start of the steady-state window.
    end_time : float
        Time of the last valid sample.
    dt : float
        Step size (the window of the total variation spans its samples).
    requested_late_start : float, optional
        The window start the scenario asked for; when the run was too short for it, the
        window is the last half of the run and the metrics say so.
    units : sequence of str, optional
        The unit of each coordinate (``Plant.coordinate_units``): with it, the per-unit RMS
        of z1 (:func:`unit_groups`) follow ``rms_z1``.

    Returns
    -------
    dict
        Scalars as floats, per-component metrics as lists, ``None`` where a quantity does not
        exist (a controller without that estimate, or an empty window).

    Raises
    ------
    ValueError
        ``units`` given and ``acc`` without the per-coordinate sums they need (an array of an
        eltrack that did not accumulate them, or of another plant).
    """
    acc = np.asarray(acc, dtype=np.float64)
    n_late = acc[ACC_N_LATE]
    n_all = acc[ACC_N_ALL]
    base = ACC_HEADER
    om = monitor_offset(nu)
    mon_max = acc[om : om + len(MONITORS)]
    mon_final = acc[om + len(MONITORS) : om + 2 * len(MONITORS)]
    window = max(end_time - late_start, 0.0)
    has_late = n_late > 0
    out: dict[str, Any] = {
        "rms_z1": _finite_or_none(np.sqrt(acc[ACC_SUM_Z1SQ_LATE] / n_late)) if has_late else None,
    }
    if units is not None:
        if acc.size != accumulator_size(nu, len(units)):
            raise ValueError(
                f"accumulators of {acc.size} entries, not the {accumulator_size(nu, len(units))} "
                f"of {nu} actuators and {len(units)} coordinates with their late sums of "
                "z1_i² (an array of an eltrack without them has no per-unit RMS)"
            )
        sums = acc[z1sq_offset(nu) :]
        for key, columns in unit_groups(units).items():
            # The same mean over the window's samples as rms_z1, of this unit's share.
            out[key] = _finite_or_none(np.sqrt(sums[columns].sum() / n_late)) if has_late else None
    out |= {
        "max_z1": _finite_or_none(acc[ACC_MAX_Z1_LATE]) if has_late else None,
        "max_z1_all": _finite_or_none(acc[ACC_MAX_Z1_ALL]) if n_all > 0 else None,
        # No sample (a run stopped at its initial state): no force, not a force of 0.
        "max_abs_tau": [_finite_or_none(x) for x in acc[base : base + nu]] if n_all > 0 else None,
        "max_abs_tau_late": (
            [_finite_or_none(x) for x in acc[base + nu : base + 2 * nu]] if has_late else None
        ),
        "tv_tau_per_s": (
            [_finite_or_none(x / window) for x in acc[base + 2 * nu : base + 3 * nu]]
            if has_late and acc[ACC_HAS_PREV] > 0 and window > 0
            else None
        ),
    }

    def seen(x: float) -> float | None:
        # A monitor of a run with no sample is its accumulator's start, not a value.
        return _finite_or_none(x) if n_all > 0 else None

    for j, name in enumerate(MONITORS):
        if name in ("adapting", "saturated"):
            continue
        key = {"loop_gain": "loop_gain_max"}.get(name)
        if key is not None:
            out[key] = seen(mon_max[j])
            continue
        out[f"{name}_final"] = seen(mon_final[j])
        out[f"{name}_max"] = seen(mon_max[j])
    # A controller without adaptation reports its "adapting" monitor as NaN: no fraction (null),
    # rather than the 0 the count of its NaN > 0.5 samples would give.
    adapts = np.isfinite(mon_final[MONITORS.index("adapting")])
    out["adapting_fraction"] = float(acc[ACC_N_ADAPT] / n_all) if n_all > 0 and adapts else None
    # Only a digital controller with actuator limits marks samples saturated: 0 otherwise.
    out["saturated_fraction"] = float(acc[ACC_N_SATURATED] / n_all) if n_all > 0 else None
    rule = (
        f"[{late_start:g} s, T]"
        if requested_late_start is None or requested_late_start == late_start
        else f"last half of the run (T <= {requested_late_start:g} s)"
    )
    if end_time < late_start:
        # A run that stopped before the window opened: say so, rather than show an interval
        # whose end comes before its start.
        rule += f"; empty: the run stopped at {end_time:g} s, before the window"
    out["window"] = {
        "start": float(late_start),
        "end": float(max(end_time, late_start)),
        "rule": rule,
        "samples": int(n_late),
        "dt": float(dt),
    }
    return {k: out[k] for k in (*metric_names(units), "window")}


def run_metrics(run: Any, units: Sequence[str] | None = None) -> dict[str, Any]:
    """Metrics of one run of a batch (:class:`eltrack.sim.batch.BatchRun`), from its
    accumulators, with the same names and rules as :func:`compute_metrics`.

    ``units``, the plant's ``coordinate_units``, adds the per-unit RMS of z1 after
    ``rms_z1``, as a single run's metrics have them.
    """
    return metrics_from_accumulators(
        run.acc, run.nu, run.late_start, run.stop_time, run.dt, run.late_start_requested, units
    )


def z1_units(ds: xr.Dataset) -> list[str] | None:
    """The unit of each coordinate of a result (its ``z1``'s), ``None`` without ``z1``."""
    if "z1" not in ds or "coord" not in ds.sizes:
        return None
    return component_units(ds["z1"], ds.sizes["coord"])


def rms_z1_by_unit(ds: xr.Dataset) -> dict[str, float | None]:
    """The RMS of z1 over the steady-state window, per unit of its components, from the
    recorded series.

    ``rms_z1_<group>`` (:data:`UNIT_GROUPS`) is ``sqrt(mean_k sum_i z1_i(t_k)^2)`` over the
    coordinates ``i`` in that unit and the recorded samples ``t_k`` of the window, in that
    unit: a decimated series gives the RMS of its samples. :func:`compute_metrics` takes
    these metrics from the kernel's sums over every step instead, and from here only for a
    result file of an eltrack that did not accumulate them. ``None`` with no sample in the
    window.
    """
    units = z1_units(ds)
    if units is None:
        return {}
    time = ds["time"].values
    window = (time >= float(ds.attrs["late_start"])) & (time <= float(ds.attrs["stop_time"]))
    z1 = np.asarray(ds["z1"].values)[window]
    out: dict[str, float | None] = {}
    for key, columns in unit_groups(units).items():
        if not window.any():
            out[key] = None
            continue
        out[key] = _finite_or_none(np.sqrt(np.mean(np.sum(z1[:, columns] ** 2, axis=1))))
    return out


def compute_metrics(ds: xr.Dataset) -> dict[str, Any]:
    """Metrics of a result Dataset, plus ``status``, ``n_steps`` and ``sim_wall_s``.

    The metrics are those of the whole run, from sums the kernel accumulates over every RK4
    step (docs/metrics.md; the stored samples may be decimated), which the Dataset carries
    in its attributes: they are not recomputed from the Dataset's variables, so a Dataset
    whose variables were changed still gives its run's metrics. The per-unit RMS of z1
    (:func:`metric_names`) follow ``rms_z1``, grouped by the units of ``z1``'s components;
    a result file of an eltrack whose accumulators had no per-coordinate sums gets them
    from its recorded ``z1`` (:func:`rms_z1_by_unit`). A vessel steered by a point of it gets
    the numbers of its free heading and sway from its recorded samples
    (:func:`eltrack.internal_dynamics.internal_metrics`).

    Raises
    ------
    ValueError
        The Dataset was cut in time (it no longer spans its run): its metrics would not be
        those of what it holds.
    """
    attrs = ds.attrs
    if "time" in ds.coords and ds.sizes.get("time", 0):
        first, last = float(ds["time"].values[0]), float(ds["time"].values[-1])
        stop, dt = float(attrs["stop_time"]), float(attrs["dt"])
        # A run's last sample is its last step; the tolerance of one record stride also
        # accepts a result file whose last sample is the last regular one (files of eltrack
        # versions that did not record the final step), up to that stride before the end.
        lag = int(attrs.get("record_every", 1)) * dt
        if abs(first) > 0.5 * dt or not stop - lag - 0.5 * dt <= last <= stop + 0.5 * dt:
            raise ValueError(
                f"compute_metrics: the Dataset holds t = {first:g} .. {last:g} s of a run of "
                f"0 .. {stop:g} s; its metrics are the whole run's (summed over every step "
                "as it ran), so compute them on the whole result"
            )
    acc = np.atleast_1d(np.asarray(attrs["accumulators"], dtype=np.float64))
    nu = int(attrs["n_actuators"])
    units = z1_units(ds)
    # A file of an eltrack without the per-coordinate sums: its array ends before them.
    summed = units is not None and acc.size == accumulator_size(nu, len(units))
    metrics = metrics_from_accumulators(
        acc,
        nu,
        float(attrs["late_start"]),
        float(attrs["stop_time"]),
        float(attrs["dt"]),
        float(attrs.get("late_start_requested", attrs["late_start"])),
        units if summed else None,
    )
    if units is not None and not summed:
        # After rms_z1, which they split by unit.
        at = list(metrics).index("rms_z1") + 1
        items = list(metrics.items())
        metrics = dict([*items[:at], *rms_z1_by_unit(ds).items(), *items[at:]])
    if has_internal_dynamics(ds) and ds.sizes.get("time", 0):
        # The one group read from the recorded samples: the kernel keeps no sums of them.
        metrics.update(internal_metrics(ds))
    metrics["status"] = str(attrs["status"])
    metrics["n_steps"] = int(attrs["n_steps"])
    metrics["sim_wall_s"] = float(attrs["sim_wall_s"])
    metrics["controller"] = str(attrs["controller"])
    return metrics


def write_json(data: dict[str, Any], path: str | Path) -> Path:
    """Write JSON whole or not at all (temporary file, then rename)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")
    return path

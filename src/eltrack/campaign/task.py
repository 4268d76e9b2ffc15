"""What a campaign's workers run: a chunk of runs through the batched kernel, a run replayed.

The kernel is compiled once per worker process: numba keeps it in the process, and later
chunks reuse it. Everything here receives plain data (a scenario as a dict, a chunk's runs and
their overrides) and returns a Dataset, so that it runs on any Dask worker.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

import numpy as np
import xarray as xr

from ..experiment import run_scenario
from ..metrics import metric_names, run_metrics
from ..report import write_run
from ..result import make_dataset, status_text
from ..scenario import Scenario, ScenarioError
from ..sim.batch import simulate_batch
from ..sim.closed_loop import build_closed_loop
from .plan import ChunkTask
from .spec import INVALID, SCALAR_METRICS, SERIES_VARIABLES, VECTOR_METRICS

__all__ = ["replay_run", "run_chunk", "write_replay_figure"]


def _metric_arrays(
    metrics: list[dict[str, Any] | None], nu: int, scalars: tuple[str, ...] = SCALAR_METRICS
) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name in scalars:
        out[name] = np.array(
            [np.nan if m is None or m[name] is None else float(m[name]) for m in metrics]
        )
    for name in VECTOR_METRICS:
        rows = []
        for m in metrics:
            value = None if m is None else m[name]
            rows.append(
                np.full(nu, np.nan)
                if value is None
                else np.array([np.nan if x is None else float(x) for x in value])
            )
        out[name] = np.array(rows).reshape(len(metrics), nu)
    return out


def run_chunk(task: ChunkTask) -> xr.Dataset:
    """Simulate one chunk of runs and return its results (the function a worker runs).

    Each run's scenario is built from the base and its overrides; a run whose values make no
    valid scenario gets status code :data:`INVALID` and its message. The valid runs go through
    :func:`eltrack.sim.batch.simulate_batch`, one kernel call per group of runs that share
    simulation settings and array shapes.

    Returns
    -------
    xarray.Dataset
        Dimension ``run`` (and ``actuator``, ``sample``, ``coord`` as needed): ``status``,
        ``status_code``, ``stop_time``, ``late_start``, ``n_steps``, the metrics; timings in
        ``attrs``.
    """
    start = time.perf_counter()
    base = Scenario.model_validate(task.scenario)
    base_plant = base.build()[0]
    actuators = list(base_plant.actuators)
    coords_names = list(base_plant.coordinates)
    nu = len(actuators)
    n = len(coords_names)
    units = base_plant.coordinate_units
    # With the per-unit RMS of z1 of this plant (metrics.metric_names).
    scalars = tuple(m for m in metric_names(units) if m not in VECTOR_METRICS)
    index = [i for i, _ in task.runs]
    count = len(index)
    status = [""] * count
    code = np.zeros(count, dtype=np.int64)
    stop_time = np.zeros(count)
    late_start = np.full(count, np.nan)
    n_steps = np.zeros(count, dtype=np.int64)
    metrics: list[dict[str, Any] | None] = [None] * count
    series: list[xr.Dataset | None] = [None] * count
    groups: dict[tuple[float, float, float], list[tuple[int, Any]]] = {}
    for j, (_, overrides) in enumerate(task.runs):
        try:
            sc = base.with_overrides(overrides)
            comps = sc.build()
            if list(comps[0].actuators) != actuators:
                raise ScenarioError("the plant's actuators differ from the base scenario's")
        except (ScenarioError, ValueError, FileNotFoundError) as exc:
            status[j] = f"invalid: {exc}"
            code[j] = INVALID
            continue
        sim = sc.simulation
        groups.setdefault((sim.dt, sim.horizon, sim.late_start), []).append((j, comps))
    build_s = time.perf_counter() - start
    compile_s = kernel_s = 0.0
    calls = 0
    for (dt, horizon, late), members in groups.items():
        # A run whose Python model raises is a row of its own (MODEL_RAISED, its metrics up
        # to there): simulate_batch then runs that group one run at a time.
        outcomes, timing = simulate_batch(
            [c for _, c in members], dt, horizon, task.series_every, late, task.threads
        )
        compile_s += timing.compile_s
        kernel_s += timing.wall_s
        calls += timing.groups
        for (j, comps), res in zip(members, outcomes, strict=True):
            code[j] = res.status
            stop_time[j] = res.stop_time
            late_start[j] = res.late_start
            n_steps[j] = max(res.k_done - 1, 0)
            status[j] = status_text(
                res.status, res.stop_time, res.fault_value, res.error, res.k_done, res.dt
            )
            metrics[j] = run_metrics(res, units)
            if task.series_every:
                loop = build_closed_loop(*comps)
                ds = make_dataset(res.raw(), *comps, loop.layout)
                series[j] = ds[list(SERIES_VARIABLES)]
    data: dict[str, Any] = {
        "status": ("run", np.array(status, dtype=object)),
        "status_code": ("run", code),
        "stop_time": ("run", stop_time, {"units": "s"}),
        "late_start": (
            "run",
            late_start,
            {"units": "s", "long_name": "start of the late metric window (notes §7)"},
        ),
        "n_steps": ("run", n_steps),
    }
    for name, arr in _metric_arrays(metrics, nu, scalars).items():
        data[name] = (("run", "actuator") if arr.ndim == 2 else ("run",), arr)
    coords: dict[str, Any] = {
        "run": ("run", np.array(index, dtype=np.int64)),
        "actuator": ("actuator", actuators),
    }
    if task.series_every:
        length = max((s.sizes["time"] for s in series if s is not None), default=0)
        time_arr = np.full((count, length), np.nan)
        arrays = {
            "p": np.full((count, length, n), np.nan),
            "z1": np.full((count, length, n), np.nan),
            "tau_actuator": np.full((count, length, nu), np.nan),
        }
        for j, s in enumerate(series):
            if s is None:
                continue
            k = s.sizes["time"]
            time_arr[j, :k] = s["time"].values
            for name, arr in arrays.items():
                arr[j, :k] = s[name].values
        data["time"] = (("run", "sample"), time_arr, {"units": "s"})
        data["p"] = (("run", "sample", "coord"), arrays["p"])
        data["z1"] = (("run", "sample", "coord"), arrays["z1"])
        data["tau_actuator"] = (("run", "sample", "actuator"), arrays["tau_actuator"])
        coords["sample"] = ("sample", np.arange(length))
        coords["coord"] = ("coord", coords_names)
    attrs = {
        "worker_pid": os.getpid(),
        "worker_host": os.uname().nodename,
        "build_s": build_s,
        "compile_s": compile_s,
        "kernel_s": kernel_s,
        "kernel_calls": calls,
        "threads": task.threads,
        "chunk_s": time.perf_counter() - start,
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def replay_run(scenario: dict[str, Any], run: int | None = None) -> xr.Dataset:
    """Simulate one run with its full series (the scenario's own ``record_every``).

    ``run``, the run's index in its campaign, goes to the result's ``campaign_run``
    attribute.
    """
    ds = run_scenario(Scenario.model_validate(scenario))
    if run is not None:
        ds.attrs["campaign_run"] = run
    return ds


# matplotlib does not draw from two threads of a process at once (a worker with many threads).
_DRAWING = threading.Lock()


def write_replay_figure(ds: xr.Dataset, folder: str, name: str) -> None:
    """Draw one of :data:`eltrack.plots.PAPER_FIGURES` of a replayed run into ``folder``.

    ``ds`` may be the run thinned for figures (:func:`eltrack.plots.thin`): a figure task
    then receives a tenth of the full series.
    """
    with _DRAWING:
        write_run(ds, folder, figures=[name], data=False)

"""The single-run driver: build the closed loop, run it over a horizon, hand back a raw run.

:func:`run` is the one path (:func:`run_loop` when the loop is built already); the samples come
back as a :class:`~eltrack.sim.record.RawRun`, which :func:`eltrack.result.make_dataset` turns
into a Dataset (:func:`eltrack.simulate` does both).
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable

import numpy as np

from .._jit import bridge
from ..controllers.base import Controller
from ..interrupts import stop_requests
from ..plants.base import Plant
from ..reality.digital import check_step
from ..references import Reference
from ..status import (
    INTERNAL_DYNAMICS,
    INTERRUPTED,
    MODEL_RAISED,
    NONFINITE_PLANT,
    NONFINITE_STATE,
    OK,
)
from .accumulators import new_accumulators
from .closed_loop import ClosedLoop, build_closed_loop, compile_driver
from .record import RawRun, record_bytes, recorded_rows, step_location

__all__ = [
    "MAX_RECORD_BYTES",
    "late_window_start",
    "plant_stop",
    "run",
    "run_loop",
    "steps_for",
]


MAX_RECORD_BYTES = 8 * 2**30
"""Largest recording (:func:`~eltrack.sim.record.record_bytes`) a run may make: refused up
front rather than failed inside numpy's allocator."""


MAX_STEPS = 1e12
"""Most RK4 steps a run may take (horizon / dt)."""

MAX_STRETCH = 100_000
"""Most steps :func:`run_loop` runs in one compiled call (about 0.1 s of the paper's loop)."""


def steps_for(horizon: float, dt: float) -> int:
    """Number of steps ``horizon / dt``; both positive, the ratio a whole number of at most
    :data:`MAX_STEPS`."""
    if not (np.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be positive, got {dt}")
    if not (np.isfinite(horizon) and horizon > 0.0):
        raise ValueError(f"horizon must be positive, got {horizon}")
    ratio = horizon / dt
    # Step indices are int64 in the kernels, and a float's integer part is exact up to 2^53:
    # far beyond any run (10^12 steps are days at a microsecond each).
    if not ratio <= MAX_STEPS:
        raise ValueError(
            f"horizon: {horizon} s at dt = {dt} s is {ratio:.3g} steps; at most {MAX_STEPS:.0e}"
        )
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"horizon: {horizon} is not a positive multiple of dt = {dt}")
    return int(n)


def late_window_start(horizon: float, late_start: float = 20.0) -> float:
    """Start of the steady-state window of notes §7: ``late_start`` (20 s), or the last half
    of the run when ``T <= late_start`` (at T = 20 s exactly, [20 s, T] would be one sample)."""
    return late_start if horizon > late_start else 0.5 * horizon


def plant_stop(
    plant: Plant, status: int, fault: float, stage: np.ndarray | None
) -> tuple[int, str]:
    """Status and text of a stop the plant explains; other stops pass through, no text.

    ``NONFINITE_PLANT``: ``stage`` is ``[t, x_plant]`` of the RK4 stage the kernel kept. The
    plant names the function that gave the value (evaluated once, here, not in the loop), or,
    when none does (a rate that overflowed on a diverging state), the stop is the state's:
    ``NONFINITE_STATE``, worded from its fault value. ``INTERNAL_DYNAMICS``: the plant's guard
    message for the value it measured (``fault``).
    """
    if status == NONFINITE_PLANT and stage is not None:
        text = plant.explain_nonfinite(float(stage[0]), np.array(stage[1:]))
        return (NONFINITE_STATE, "") if text is None else (NONFINITE_PLANT, text)
    if status == INTERNAL_DYNAMICS:
        return status, plant.guard_message(fault)
    return status, ""


def run_loop(
    loop: ClosedLoop,
    plant: Plant,
    reference: Reference,
    controller: Controller,
    dt: float,
    n_steps: int,
    record_every: int = 1,
    late_start: float = 20.0,
    progress: Callable[[float], None] | None = None,
    chunks: int = 50,
) -> RawRun:
    """Run one closed loop from the components' initial states and return the raw samples."""
    if record_every < 1:
        raise ValueError("record_every must be at least 1")
    ny = loop.ny
    y = np.concatenate([plant.initial_state, controller.initial_state]).astype(np.float64)
    if not np.all(np.isfinite(y)):
        raise ValueError("initial state or initial estimates are not finite")
    # One row more than the regular records: a stopped run keeps its last valid sample.
    n_rec = recorded_rows(n_steps, record_every)
    needed = record_bytes(plant.n, plant.actuator_size, loop.nx, loop.nc, n_steps, record_every)
    if needed > MAX_RECORD_BYTES:
        raise ValueError(
            f"simulation.record_every: the recorded series would need {needed / 2**30:.1f} GiB "
            f"(limit {MAX_RECORD_BYTES / 2**30:.0f} GiB); record fewer samples or shorten the run"
        )
    rec_y = np.full((n_rec, ny), np.nan)
    rec_aux = np.full((n_rec, loop.layout.size), np.nan)
    acc = new_accumulators(plant.actuator_size, loop.layout.n)
    scratch = np.zeros(loop.scratch_size)
    aux = np.zeros(loop.layout.size)
    work = np.zeros((7, ny))
    args = (plant.params, reference.params, controller.params, scratch, aux)
    t_late = late_window_start(n_steps * dt, late_start)

    compile_start = _time.perf_counter()
    compile_driver(loop, y, n_steps, dt, record_every, t_late, args, work, rec_y, rec_aux, acc)
    compile_s = _time.perf_counter() - compile_start

    total = n_steps + 1
    # Fiftieths for the progress bar, but never more than MAX_STRETCH steps: a Ctrl-C is seen
    # only between stretches (Python runs no handler inside a compiled call), and a long run's
    # fiftieth would be seconds.
    chunk = max(1, min(total // max(1, chunks), MAX_STRETCH))
    k = 0
    status = OK
    wall = 0.0
    error = ""
    # From here (not during the compile above, which a Ctrl-C may cut short) a Ctrl-C stops
    # the run at the end of the current stretch, with every step before it.
    with stop_requests() as stop_requested:
        while k < total:
            k_stop = min(total, k + chunk)
            # What the run was at the start of this stretch: kept if a plant's Python code
            # raises inside it (the compiled loop unwinds mid-step, so the stretch is lost),
            # with the record row that holds the last stretch's final sample (a regular
            # record of the lost stretch may land there).
            y_start, acc_start = y.copy(), acc.copy()
            spare = (k - 1) // record_every + 1
            kept = rec_y[spare].copy(), rec_aux[spare].copy()
            start = _time.perf_counter()
            position = bridge.mark()
            try:
                status, k_next = loop.advance(
                    y, k, k_stop, n_steps, dt, record_every, t_late, args, work, rec_y,
                    rec_aux, acc,
                )  # fmt: skip
            except Exception as exc:  # noqa: BLE001 - a user's model may raise anything
                wall += _time.perf_counter() - start
                y[:], acc[:] = y_start, acc_start
                rec_y[spare], rec_aux[spare] = kept
                # The status says when: the raise came in the stretch, not at the last sample
                # kept (the model's state at the raise is not known).
                status = MODEL_RAISED
                error = (
                    f"between t = {max(k - 1, 0) * dt:.10g} s and {(k_stop - 1) * dt:.10g} s "
                    f"(the run is kept up to the first): {type(exc).__name__}: {exc}"
                )
                break
            wall += _time.perf_counter() - start
            k = k_next
            raised = bridge.raised_since(position)
            if raised:
                # A Python model raised: its call gave NaN, which stopped the run at that step
                # (the samples before it are kept); the status names the exception instead.
                status = MODEL_RAISED
                exc = raised[0].exception
                error = f"{step_location(k, dt)}: {type(exc).__name__}: {exc}"
                break
            if progress is not None:
                progress(k / total)
            if status != OK:
                break
            if stop_requested() and k < total:
                status = INTERRUPTED
                break
    # Read after the handler is restored: a Ctrl-C in between is counted, not lost.
    interrupted = stop_requested()
    outside_kernel = (OK, MODEL_RAISED, INTERRUPTED)
    n_valid = 0 if k == 0 else (k - 1) // record_every + 1
    times = np.arange(n_valid) * record_every * dt
    last = k - 1
    # Every way a run ends leaves its last valid sample in the spare row when decimation
    # skipped it: a stop in the kernel, the horizon, the end of the stretch before a Ctrl-C
    # or before the stretch in which a model raised.
    if k > 0 and last % record_every != 0:
        n_valid += 1
        times = np.append(times, last * dt)
    fault = float(aux[loop.layout.fault]) if status not in outside_kernel else 0.0
    if status in (NONFINITE_PLANT, INTERNAL_DYNAMICS):
        stage = scratch[loop.stage : loop.stage + 1 + loop.nx]
        status, error = plant_stop(plant, status, fault, stage)
    return RawRun(
        time=times,
        y=rec_y[:n_valid],
        aux=rec_aux[:n_valid],
        acc=acc,
        status=int(status),
        k_done=int(k),
        n_steps=int(n_steps),
        dt=float(dt),
        record_every=int(record_every),
        fault_value=fault,
        late_start=float(t_late),
        late_start_requested=float(late_start),
        sim_wall_s=wall,
        compile_s=compile_s,
        error=error,
        interrupted=interrupted,
    )


def run(
    plant: Plant,
    reference: Reference,
    controller: Controller,
    dt: float = 1e-3,
    horizon: float = 100.0,
    record_every: int = 1,
    late_start: float = 20.0,
    progress: Callable[[float], None] | None = None,
    compiled: bool | None = None,
) -> RawRun:
    """Build the closed loop of the components and run it from their initial states.

    Parameters are those of :func:`eltrack.simulate`, which turns the raw run into a Dataset.

    Returns
    -------
    RawRun
        The recorded samples; ``interrupted`` is set when a Ctrl-C stopped the steps.
    """
    n_steps = steps_for(horizon, dt)
    check_step(controller, dt)
    loop = build_closed_loop(plant, reference, controller, compiled)
    return run_loop(
        loop, plant, reference, controller, dt, n_steps, record_every, late_start, progress
    )

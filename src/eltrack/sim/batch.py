"""Many closed loops at once, grouped into as few compiled batch calls as possible.

:func:`simulate_batch` groups the runs it is given by structure (the same kernels and array
shapes) and makes one call of the batch kernel (:mod:`eltrack.sim.batch_kernel`) per group.
A group in which a Python model raised, which the kernel cannot attribute to one run, runs
again one by one through the single-run driver (:func:`eltrack.sim.simulate.run_loop`), so
that run alone stops with the model's exception; the others are the same bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .._jit import bridge
from ..controllers.base import Controller
from ..plants.base import Plant
from ..reality.digital import check_step
from ..references import Reference
from ..status import INTERNAL_DYNAMICS, NONFINITE_PLANT
from .batch_kernel import BatchRun, BatchTimings, run_batch
from .closed_loop import ClosedLoop, build_closed_loop
from .simulate import late_window_start, plant_stop, run_loop, steps_for

__all__ = ["BatchRun", "BatchTimings", "run_batch", "simulate_batch"]


def _structure_key(loop: ClosedLoop, plant: Plant, reference: Reference, ctrl: Controller):
    return (
        id(loop),
        plant.params.shape,
        reference.params.shape,
        ctrl.params.shape,
        plant.actuator_size,
    )


def _one_by_one(
    loop: ClosedLoop,
    comps: Sequence[tuple[Plant, Reference, Controller]],
    dt: float,
    n_steps: int,
    record_every: int,
    late_start: float,
) -> tuple[list[BatchRun], BatchTimings]:
    out = []
    compile_s = wall_s = 0.0
    for plant, reference, controller in comps:
        # No series asked for: the first and the last valid sample only, as the batch keeps.
        every = record_every or n_steps + 1
        raw = run_loop(loop, plant, reference, controller, dt, n_steps, every, late_start)
        if raw.interrupted:
            # As simulate: a Ctrl-C stops the caller, not just this run.
            raise KeyboardInterrupt
        compile_s += raw.compile_s
        wall_s += raw.sim_wall_s
        start = np.concatenate([plant.initial_state, controller.initial_state])
        out.append(
            BatchRun(
                status=raw.status,
                k_done=raw.k_done,
                fault_value=raw.fault_value,
                acc=raw.acc,
                y_final=raw.y[-1].copy() if len(raw.y) else start,
                n_steps=n_steps,
                dt=float(dt),
                late_start=raw.late_start,
                nu=plant.actuator_size,
                record_every=record_every,
                rec_y=raw.y if record_every else None,
                rec_aux=raw.aux if record_every else None,
                error=raw.error,
            )
        )
    return out, BatchTimings(compile_s=compile_s, wall_s=wall_s, groups=1, threads=1)


def simulate_batch(
    runs: Sequence[tuple[Plant, Reference, Controller]],
    dt: float = 1e-3,
    horizon: float = 100.0,
    record_every: int = 0,
    late_start: float = 20.0,
    threads: int | None = None,
    compiled: bool | None = None,
) -> tuple[list[BatchRun], BatchTimings]:
    """Simulate many closed loops, grouped into as few compiled batch calls as possible.

    Runs whose components share kernels and array shapes go into one call; the others (a
    different number of RBF nodes, another plant) form groups of their own, each one call.
    Every run computes what :func:`eltrack.simulate` computes for it, bit for bit.

    Parameters
    ----------
    runs : sequence of (Plant, Reference, Controller)
        The components of each run.
    dt, horizon, late_start : float
        As in :func:`eltrack.simulate`, common to every run.
    record_every : int
        0 (default) keeps only the metric accumulators; k > 0 also records every k-th sample
        (:meth:`BatchRun.raw`).
    threads : int, optional
        Threads per call (default: the cores, :func:`~eltrack.sim.batch_kernel.run_batch`);
        the runs' results do not depend on it.
    compiled : bool, optional
        Force compiled or interpreted execution (default: compiled when possible).

    Returns
    -------
    runs : list of BatchRun
        In the order given.
    timings : BatchTimings
        Summed over the groups.
    """
    n_steps = steps_for(horizon, dt)
    t_late = late_window_start(n_steps * dt, late_start)
    groups: dict[Any, list[int]] = {}
    loops = []
    for i, entry in enumerate(runs):
        if not (isinstance(entry, (tuple, list)) and len(entry) == 3):
            raise ValueError(
                f"runs[{i}]: expected a (plant, reference, controller) triple, got {entry!r}"
            )
        plant, reference, controller = entry
        check_step(controller, dt)
        loop = build_closed_loop(plant, reference, controller, compiled)
        loops.append(loop)
        groups.setdefault(_structure_key(loop, plant, reference, controller), []).append(i)
    results: list[BatchRun | None] = [None] * len(runs)
    compile_s = wall_s = 0.0
    used_threads = 1
    for members in groups.values():
        loop = loops[members[0]]
        comps = [runs[i] for i in members]
        position = bridge.mark()
        try:
            out, timing = run_batch(
                loop,
                [p.params for p, _, _ in comps],
                [r.params for _, r, _ in comps],
                [c.params for _, _, c in comps],
                [np.concatenate([p.initial_state, c.initial_state]) for p, _, c in comps],
                comps[0][0].actuator_size,
                dt,
                n_steps,
                t_late,
                record_every,
                threads,
            )
            # A Python model that raised (or one in another thread's call at the same time)
            # stopped its run, but the journal cannot say which run it was.
            unattributed = bool(bridge.raised_since(position, this_thread=False))
        except Exception:  # noqa: BLE001 - a compiled user model raised in one of the runs
            # The exception ends the slice of runs it was raised in.
            unattributed = True
        if unattributed:
            # Each runs alone, so that the one whose model raised is a run of its own
            # (MODEL_RAISED, when and the exception in `error`) and the others are kept, bit
            # for bit the same.
            out, timing = _one_by_one(loop, comps, dt, n_steps, record_every, late_start)
        for i, res in zip(members, out, strict=True):
            res.late_start_requested = float(late_start)
            explained = res.status == INTERNAL_DYNAMICS or res.fault_stage is not None
            if res.status in (NONFINITE_PLANT, INTERNAL_DYNAMICS) and explained:
                # As a single run words it (run_loop), from the stage the kernel kept.
                res.status, res.error = plant_stop(
                    runs[i][0], res.status, res.fault_value, res.fault_stage
                )
            results[i] = res
        compile_s += timing.compile_s
        wall_s += timing.wall_s
        used_threads = timing.threads
    timings = BatchTimings(compile_s, wall_s, len(groups), used_threads)
    return [r for r in results if r is not None], timings

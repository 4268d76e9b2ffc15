"""The batch kernel: many closed-loop runs in one compiled call (architecture: "a batch
over runs"), and :func:`run_batch`, the call over one group of runs that stack.

The batch kernel is a loop over runs whose body is the recording driver
``advance`` of :func:`eltrack.sim.closed_loop.build_closed_loop`: the same right-hand side, the
same RK4 step, the same per-step accumulators as a single run. A run in a batch therefore
computes exactly what :func:`eltrack.simulate` computes for it, bit for bit; only
the storage differs. Each run reads its own row of the stacked parameter arrays (plant ``P``,
reference ``R``, controller ``C``) and of the initial states. Its scratch, ``aux`` and RK4
work arrays are allocated once, at the start of its loop iteration; ``advance`` allocates
nothing per step and takes its reference-count-free views once per run
(:mod:`eltrack._jit.borrow`).

Threads share the runs out in slices, each slice one call of the same compiled kernel without
the GIL (:func:`run_batch`): a threaded batch is the serial batch, bit for bit, and a process
compiles one batch kernel per composition, not a second one for numba's threading layer.

What is recorded is the caller's choice: the metric accumulators always (they are folded in at
every step, whatever the decimation), the state and ``aux`` rows of every ``record_every``-th
sample only when asked for.

Runs can share one kernel call only when their arrays have the same shapes and their
components the same kernels (a different number of RBF nodes changes the controller's
parameter and state lengths; another plant changes the right-hand side). :func:`simulate_batch`
(:mod:`eltrack.sim.batch`) groups the runs it is given by that structure and makes one call
per group; :func:`run_batch`, the low-level call, rejects arrays that do not stack.
"""

from __future__ import annotations

import threading
import time as _time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numba
import numpy as np
from numba import njit
from numba.core.caching import NullCache

from .._jit.compile_lock import compiling
from .._jit.specialize import UNBOUND, specialize
from ..status import NONFINITE_PLANT, OK
from .accumulators import accumulator_size, new_accumulators
from .closed_loop import ClosedLoop, compile_driver
from .record import RawRun, recorded_rows

__all__ = ["BatchRun", "BatchTimings", "batch_kernel", "run_batch"]

# The buffers the driver ``advance`` writes, sized as :func:`eltrack.sim.simulate.run_loop`
# sizes them: four RK4 stages, k1, y_new and y_prev in ``work``; the records of
# :func:`eltrack.sim.record.recorded_rows`.
WORK_ROWS = 7


# Globals of the batch template, bound per closed loop by ``specialize`` (as the closed
# loop's own drivers are).
NY = SCRATCH = STAGE = AUX = FAULT = advance = UNBOUND


def _batch_template(
    P, R, C, Y0, n_steps, dt, record_every, t_late, rec_y, rec_aux, acc, out_i, out_f
):
    """Every run of the batch through the closed loop's driver ``advance``."""
    for r in range(P.shape[0]):
        y = Y0[r].copy()
        scratch = np.zeros(SCRATCH)
        aux = np.zeros(AUX)
        work = np.zeros((WORK_ROWS, NY))
        args = (P[r], R[r], C[r], scratch, aux)
        # A typed zero, not the literal: the driver's signature is then a single run's, so
        # the batch reuses its compiled (or disk-cached) driver instead of a second one.
        status, k_next = advance(
            y,
            np.int64(0),
            n_steps + 1,
            n_steps,
            dt,
            record_every,
            t_late,
            args,
            work,
            rec_y[r],
            rec_aux[r],
            acc[r],
        )
        out_i[r, 0] = status
        out_i[r, 1] = k_next
        out_f[r, 0] = aux[FAULT] if status != 0 else 0.0
        for i in range(NY):
            out_f[r, 1 + i] = y[i]
        # The time and plant state of a stage whose plant rate was not finite (closed_loop).
        for i in range(SCRATCH - STAGE):
            out_f[r, 1 + NY + i] = scratch[STAGE + i]


def _disk_cached(dispatcher: Any) -> bool:
    # The closed loop caches a composition on disk only when every component kernel is an
    # importable module-level function (eltrack._jit.specialize); the batch over it may be
    # cached exactly then, since its name's digest then pins every kernel under it.
    cache = getattr(dispatcher, "_cache", None)
    return cache is not None and not isinstance(cache, NullCache)


@lru_cache(maxsize=64)
def batch_kernel(loop: ClosedLoop) -> Callable:
    """The compiled batch kernel of a closed loop (built once per process and loop).

    Parameters
    ----------
    loop : ClosedLoop
        From :func:`eltrack.sim.closed_loop.build_closed_loop`.

    Returns
    -------
    callable
        ``kernel(P, R, C, Y0, n_steps, dt, record_every, t_late, rec_y, rec_aux, acc, out_i,
        out_f)``: ``P``, ``R``, ``C``, ``Y0`` one row per run; ``rec_y`` ``(runs, n_rec, ny)``
        and ``rec_aux`` ``(runs, n_rec, aux)`` receive every ``record_every``-th sample; ``acc``
        ``(runs, n_acc)`` the accumulators, initialized by the caller; ``out_i`` ``(runs, 2)``
        the status and the number of valid samples; ``out_f`` ``(runs, 1 + ny + 1 + nx)`` the
        fault value, the last valid state, and for a stop ``NONFINITE_PLANT`` the time and
        plant state of the stage at which the plant's rate was not finite.

    Notes
    -----
    Like the closed loop's drivers, the kernel is a copy of a module-level template
    specialized on the loop (:mod:`eltrack._jit.specialize`), so numba caches it on disk when
    the loop itself is cached: a new process, a Dask worker, loads it instead of compiling.
    """
    fn = specialize(
        _batch_template,
        {
            "advance": loop.advance,
            "NY": loop.ny,
            "SCRATCH": loop.scratch_size,
            "STAGE": loop.stage,
            "AUX": loop.layout.size,
            "FAULT": loop.layout.fault,
        },
    )
    if not loop.compiled:
        return fn
    # Without the GIL: the threads of run_batch run their slices side by side, a Dask
    # worker's event loop answers the scheduler and sends finished chunks while the next one
    # runs (with it, a chunk's result waited for the end of the next), and chunks in the
    # threads of one worker run side by side. A Python model's callback (eltrack._jit.bridge)
    # takes the GIL for itself.
    return njit(cache=_disk_cached(loop.advance), nogil=True)(fn)


@dataclass(frozen=True)
class BatchTimings:
    """Where the time of a batch call went.

    Attributes
    ----------
    compile_s : float
        Time spent compiling kernels in this call (0 when they were compiled before, in this
        process).
    wall_s : float
        Time spent in the kernel calls themselves.
    groups : int
        Number of kernel calls (groups of runs that share array shapes).
    threads : int
        Threads used by each call.
    """

    compile_s: float
    wall_s: float
    groups: int
    threads: int


@dataclass
class BatchRun:
    """The outcome of one run of a batch.

    Attributes
    ----------
    status : int
        Status code (:mod:`eltrack.controllers.base`); ``OK`` when the horizon was reached.
    k_done : int
        Number of valid samples.
    fault_value : float
        The offending value when the run stopped early, else 0.
    acc : ndarray
        The run's metric accumulators.
    y_final : ndarray
        The last valid closed-loop state.
    n_steps, dt, late_start : int, float, float
        The horizon in steps, the step and the start of the late window.
    nu : int
        Number of actuator components.
    record_every : int
        Decimation of the recorded samples; 0 when none were recorded.
    rec_y, rec_aux : ndarray or None
        Recorded state and ``aux`` rows (valid up to :attr:`n_recorded`).
    late_start_requested : float or None
        The window start the scenario asked for (the metrics name the rule they used).
    error : str
        For a run whose Python model raised (status ``MODEL_RAISED``): when, and the
        exception, as :func:`eltrack.sim.simulate.run_loop` words it; for a plant rate that
        was not finite (``NONFINITE_PLANT``), the function that gave it
        (:meth:`eltrack.plants.base.Plant.explain_nonfinite`, filled by
        :func:`eltrack.sim.batch.simulate_batch`).
    fault_stage : ndarray or None
        With ``NONFINITE_PLANT``: ``[t, x_plant]`` of the stage at which the rate was not
        finite.
    """

    status: int
    k_done: int
    fault_value: float
    acc: np.ndarray
    y_final: np.ndarray
    n_steps: int
    dt: float
    late_start: float
    nu: int
    record_every: int
    rec_y: np.ndarray | None = None
    rec_aux: np.ndarray | None = None
    late_start_requested: float | None = None
    error: str = ""
    fault_stage: np.ndarray | None = None

    @property
    def stop_time(self) -> float:
        """Time of the last valid sample (as in :func:`eltrack.result.make_dataset`)."""
        if self.status != OK:
            return max((self.k_done - 1) * self.dt, 0.0)
        return self.n_steps * self.dt

    def _recorded_times(self) -> np.ndarray:
        # As run_loop: the regular samples, then the last valid one of a stopped run, or the
        # horizon's, when decimation skipped it.
        if not self.record_every or self.k_done == 0:
            return np.zeros(0)
        n = (self.k_done - 1) // self.record_every + 1
        times = np.arange(n) * self.record_every * self.dt
        last = self.k_done - 1
        if last % self.record_every != 0:
            times = np.append(times, last * self.dt)
        return times

    @property
    def n_recorded(self) -> int:
        """Number of valid recorded samples."""
        return len(self._recorded_times())

    def raw(self) -> RawRun:
        """The recorded samples as a :class:`~eltrack.sim.record.RawRun`.

        Feed it to :func:`eltrack.result.make_dataset` with the run's components for a result
        Dataset. Only for batches that recorded series.
        """
        if self.rec_y is None or self.rec_aux is None:
            raise ValueError("this batch recorded no series (record_every = 0)")
        times = self._recorded_times()
        n = len(times)
        return RawRun(
            time=times,
            y=self.rec_y[:n],
            aux=self.rec_aux[:n],
            acc=self.acc,
            status=self.status,
            k_done=self.k_done,
            n_steps=self.n_steps,
            dt=self.dt,
            record_every=self.record_every,
            fault_value=self.fault_value,
            late_start=self.late_start,
            late_start_requested=(
                self.late_start if self.late_start_requested is None else self.late_start_requested
            ),
            sim_wall_s=0.0,
            compile_s=0.0,
            error=self.error,
        )


UNFINISHED = -2
"""Status of a run the batch kernel did not finish (its model raised in a kernel thread)."""


def _stack(rows: Sequence[np.ndarray], label: str) -> np.ndarray:
    lengths = {len(r) for r in rows}
    if len(lengths) > 1:
        raise ValueError(
            f"{label}: runs of one batch need equal lengths, got {sorted(lengths)} "
            "(group runs by structure, as simulate_batch does)"
        )
    return np.ascontiguousarray(np.stack([np.asarray(r, np.float64) for r in rows]))


def _resolve_threads(threads: int | None, compiled: bool) -> int:
    if not compiled:
        return 1
    available = numba.config.NUMBA_NUM_THREADS
    if threads is None:
        return available
    if threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads}")
    return min(int(threads), available)


def _run_in_threads(run_slice: Callable[[int, int], None], runs: int, threads: int) -> None:
    # Guided scheduling: each free thread takes half its share of the runs left, so slices
    # shrink to one run at the end. Runs stop early at different times and a thread on a
    # shared machine may get less of its core; fixed equal shares would leave the others idle
    # at the end, one run per call would pay a call per run on short horizons.
    lock = threading.Lock()
    cursor = [0]

    def worker() -> None:
        while True:
            with lock:
                a = cursor[0]
                if a >= runs:
                    return
                b = min(runs, a + max(1, (runs - a) // (2 * threads)))
                cursor[0] = b
            try:
                run_slice(a, b)
            except BaseException:
                with lock:
                    cursor[0] = runs
                raise

    with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="eltrack-batch") as pool:
        futures = [pool.submit(worker) for _ in range(threads)]
    for future in futures:
        # A compiled user model's exception ends its thread's slice; the caller
        # (simulate_batch) reruns the group one run at a time.
        future.result()


def run_batch(
    loop: ClosedLoop,
    plant_params: Sequence[np.ndarray] | np.ndarray,
    reference_params: Sequence[np.ndarray] | np.ndarray,
    controller_params: Sequence[np.ndarray] | np.ndarray,
    initial_states: Sequence[np.ndarray] | np.ndarray,
    nu: int,
    dt: float,
    n_steps: int,
    t_late: float,
    record_every: int = 0,
    threads: int | None = None,
) -> tuple[list[BatchRun], BatchTimings]:
    """Run one group of runs that share a closed-loop structure in one kernel call.

    Parameters
    ----------
    loop : ClosedLoop
        The composed kernels every run uses.
    plant_params, reference_params, controller_params : sequence of ndarray or 2-D ndarray
        One parameter vector per run; each kind of equal length across runs.
    initial_states : sequence of ndarray or 2-D ndarray
        ``y(0) = [x_plant(0); controller state(0)]`` per run.
    nu : int
        Number of actuator components (sizes the accumulators).
    dt : float
        Step size.
    n_steps : int
        Horizon in steps.
    t_late : float
        Start of the late metric window (:func:`~eltrack.sim.simulate.late_window_start`).
    record_every : int
        Record every k-th sample of the state and ``aux``; 0 records nothing but the
        accumulators.
    threads : int, optional
        Threads for the call (default: ``numba.config.NUMBA_NUM_THREADS``, the cores unless
        the environment variable of that name says otherwise); each runs slices of the runs
        through the one compiled kernel, so the result does not depend on the count.

    Returns
    -------
    runs : list of BatchRun
        One per input row, in order.
    timings : BatchTimings
        Compile and kernel time.
    """
    P = _stack(plant_params, "plant parameters")
    R = _stack(reference_params, "reference parameters")
    C = _stack(controller_params, "controller parameters")
    Y0 = _stack(initial_states, "initial states")
    runs = P.shape[0]
    if not (R.shape[0] == C.shape[0] == Y0.shape[0] == runs):
        raise ValueError("every parameter array needs one row per run")
    if Y0.shape[1] != loop.ny:
        raise ValueError(f"initial states have {Y0.shape[1]} entries, the loop needs {loop.ny}")
    if record_every < 0:
        raise ValueError("record_every must be 0 (no series) or positive")
    if not np.all(np.isfinite(Y0)):
        raise ValueError("initial state or initial estimates are not finite")
    threads = min(_resolve_threads(threads, loop.compiled), max(runs, 1))
    kernel = batch_kernel(loop)
    # Without series the driver still writes sample 0 (and the last valid one of a stopped
    # run); a stride beyond the horizon keeps that to two rows.
    stride = record_every if record_every else n_steps + 1
    n_rec = recorded_rows(n_steps, stride)
    rec_y = np.full((runs, n_rec, loop.ny), np.nan)
    rec_aux = np.full((runs, n_rec, loop.layout.size), np.nan)
    acc = np.tile(new_accumulators(nu, loop.layout.n), (runs, 1))
    if acc.shape[1] != accumulator_size(nu, loop.layout.n):  # pragma: no cover - layout guard
        raise AssertionError("accumulator layout")
    # A run the kernel did not finish keeps this status: an exception raised in a kernel
    # thread (a compiled user model's) ends that run's iteration, and numba may not report it
    # at all (seen, with an earlier route for Python models: status 0, no sample, no error).
    out_i = np.full((runs, 2), UNFINISHED, dtype=np.int64)
    out_f = np.zeros((runs, 1 + loop.ny + loop.scratch_size - loop.stage))
    steps = np.int64(n_steps)
    stride64 = np.int64(stride)

    def run_slice(a: int, b: int) -> None:
        # Row slices of C-contiguous arrays are C-contiguous: every slice has the argument
        # types of the first call, and an empty one compiles the kernel without a step.
        kernel(
            P[a:b],
            R[a:b],
            C[a:b],
            Y0[a:b],
            steps,
            float(dt),
            stride64,
            float(t_late),
            rec_y[a:b],
            rec_aux[a:b],
            acc[a:b],
            out_i[a:b],
            out_f[a:b],
        )

    compile_s = 0.0
    if loop.compiled and not kernel.signatures:
        start = _time.perf_counter()
        # The closed loop's driver first, as a single run has it ready (or loads it from
        # the disk cache), then the kernel around it. Compiled inside the kernel's own
        # compile instead, the driver took 55-75 s rather than 20-25 s from an empty
        # cache on Python 3.11 (compile_driver says why).
        compile_driver(
            loop,
            np.zeros(loop.ny),
            steps,
            float(dt),
            stride64,
            float(t_late),
            (
                np.zeros(P.shape[1]),
                np.zeros(R.shape[1]),
                np.zeros(C.shape[1]),
                np.zeros(loop.scratch_size),
                np.zeros(loop.layout.size),
            ),
            np.zeros((WORK_ROWS, loop.ny)),
            np.empty((1, loop.ny)),
            np.empty((1, loop.layout.size)),
            new_accumulators(nu, loop.layout.n),
        )
        with compiling(kernel):
            run_slice(0, 0)
        compile_s = _time.perf_counter() - start
    start = _time.perf_counter()
    if threads <= 1:
        run_slice(0, runs)
    else:
        _run_in_threads(run_slice, runs, threads)
    wall_s = _time.perf_counter() - start

    if np.any(out_i[:, 0] == UNFINISHED):
        raise RuntimeError(
            f"{int(np.sum(out_i[:, 0] == UNFINISHED))} run(s) of the batch did not finish"
        )
    out = []
    for r in range(runs):
        out.append(
            BatchRun(
                status=int(out_i[r, 0]),
                k_done=int(out_i[r, 1]),
                fault_value=float(out_f[r, 0]),
                acc=acc[r].copy(),
                y_final=out_f[r, 1 : 1 + loop.ny].copy(),
                fault_stage=(
                    out_f[r, 1 + loop.ny :].copy() if out_i[r, 0] == NONFINITE_PLANT else None
                ),
                n_steps=int(n_steps),
                dt=float(dt),
                late_start=float(t_late),
                nu=int(nu),
                record_every=int(record_every),
                rec_y=rec_y[r] if record_every else None,
                rec_aux=rec_aux[r] if record_every else None,
            )
        )
    return out, BatchTimings(compile_s=compile_s, wall_s=wall_s, groups=1, threads=threads)

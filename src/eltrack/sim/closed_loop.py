"""The closed-loop kernel: plant + reference + controller composed into one compiled RHS.

The factory captures the components' kernels in closures, which numba compiles as constants
(architecture: "written once, compiled"). The same right-hand side drives

- :func:`advance`-style single runs that record every ``record_every``-th sample,
- batches of runs (one per parameter set) in :mod:`eltrack.sim.batch`.

A user's own loop (:class:`eltrack.sim.stepper.ControllerStepper`) calls the same compiled
reference and controller kernels, without the plant, through its own small driver.

The full state integrated by RK4 is ``y = [x_plant; controller state]`` (notes §5). What a
sample records is laid out by :class:`eltrack.sim.record.AuxLayout`; the per-step metric
accumulators (:mod:`eltrack.sim.accumulators`) are updated inside the kernel at every sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numba import njit, types

from .._jit import bridge
from .._jit.borrow import borrow
from .._jit.compile_lock import compiling
from .._jit.specialize import UNBOUND, cacheable, reaches_only, specialize
from .._jit.stack import stack_array
from ..controllers.base import Controller
from ..plants.base import Plant
from ..reality.digital import law_of
from ..references import Reference
from ..status import INTERNAL_DYNAMICS, NONFINITE_CONTROL, NONFINITE_PLANT, NONFINITE_STATE, OK
from .accumulators import accumulate
from .digital_loop import build_digital_driver
from .faults import first_nonfinite, no_guard
from .record import AuxLayout
from .rk4 import make_rk4_step, rk4_step_template

__all__ = ["ClosedLoop", "build_closed_loop", "compile_driver"]


@dataclass(frozen=True)
class ClosedLoop:
    """Compiled closed loop of one plant, reference and controller structure.

    Attributes
    ----------
    rhs : callable
        ``rhs(t, y, ydot, args) -> int`` with ``args = (P, R, C, scratch, aux)``.
    step : callable
        The RK4 step over ``rhs``.
    advance : callable
        The recording driver (see :func:`build_closed_loop`).
    layout : AuxLayout
        Layout of ``aux``.
    nx, nc, scratch_size : int
        Plant and controller state sizes, scratch length.
    stage : int
        Offset in the scratch of the time and plant state ``(t, x)`` of the stage at which
        the plant's rate was not finite (status ``NONFINITE_PLANT``).
    compiled : bool
        Whether the kernels are numba-compiled.
    """

    rhs: Any
    step: Any
    advance: Any
    layout: AuxLayout
    nx: int
    nc: int
    scratch_size: int
    stage: int
    compiled: bool

    @property
    def ny(self) -> int:
        """Length of the integrated state ``y = [x_plant; controller state]``."""
        return self.nx + self.nc


def _python_version(fn: Any) -> Any:
    return getattr(fn, "py_func", fn)


def _identity(a: Any) -> Any:
    return a


def _is_compiled(fn: Any) -> bool:
    return hasattr(fn, "py_func")


def _eltrack_own(fn: Any) -> bool:
    """A compiled module-level function of eltrack's own.

    A function made at run time (``<locals>`` in its name, such as a computed-torque model's
    view kernels bound into a built-in template) may call a user's code, and so do the kernels
    that call a Python model back (:mod:`eltrack._jit.bridge`): neither counts.
    """
    py = getattr(fn, "py_func", None)
    if py is None or bridge.is_caller(fn):
        return False
    module = getattr(py, "__module__", "") or ""
    return module.startswith("eltrack.") and "<locals>" not in py.__qualname__


def _inlined_builtin(fn: Any) -> bool:
    """A kernel of eltrack's own, inlined at numba's IR level, that calls only eltrack's code."""
    options = getattr(fn, "targetoptions", {})
    return options.get("inline") == "always" and reaches_only(fn, _eltrack_own)


def build_closed_loop(
    plant: Plant, reference: Reference, controller: Controller, compiled: bool | None = None
) -> ClosedLoop:
    """Compose the kernels of a plant, a reference and a controller.

    Parameters
    ----------
    plant, reference, controller
        The components; their dimensions must agree.
    compiled : bool, optional
        Compile the composition with numba. Defaults to True when every component kernel is
        a numba dispatcher, else False (a plain-Python plant runs interpreted).
    """
    if not (plant.n == reference.n == controller.n):
        raise ValueError(
            f"dimension mismatch: plant n={plant.n}, reference n={reference.n}, "
            f"controller n={controller.n}"
        )
    kernels = (
        plant.rhs,
        plant.output,
        plant.actuator,
        reference.kernel,
        controller.kernel,
        controller.monitor,
        no_guard if plant.guard is None else plant.guard,
    )
    digital = law_of(controller, plant.actuator_size)
    if digital is not None:
        kernels = (*kernels, plant.actuation)
    if compiled is None:
        compiled = all(_is_compiled(k) for k in kernels)
    return _build(
        kernels,
        plant.n,
        plant.actuator_size,
        plant.state_size,
        controller.state_size,
        controller.work_size,
        bool(compiled),
        digital,
    )


def compile_driver(
    loop: ClosedLoop,
    y: np.ndarray,
    n_steps: int,
    dt: float,
    record_every: int,
    t_late: float,
    args: tuple[np.ndarray, ...],
    work: np.ndarray,
    rec_y: np.ndarray,
    rec_aux: np.ndarray,
    acc: np.ndarray,
) -> None:
    """Have the loop's driver ready for these arguments' types: compiled, or loaded from
    numba's disk cache. Runs no sample and writes nothing.

    The right-hand side is compiled first, from this frame, then the driver over it. Compiled
    from inside the driver's compile, at the depth of the interpreter's frame stack that
    reaches, the same function took 20-22 s instead of 13-14 s from an empty cache (and 55-66 s
    under a batch kernel's compile): numba inlines by deep-copying IR, and CPython 3.11 maps
    and unmaps a frame-stack chunk each time that recursion crosses a chunk's end (CPython
    issue 142183; docs/performance.md, "the batch kernel's compile").
    """
    if not loop.compiled:
        return
    with compiling(loop.advance):
        if not loop.rhs.signatures:
            # The types the driver's RK4 stages pass, whatever the caller's arrays are
            # (read-only, say): the driver hands on borrowed views (eltrack._jit.borrow),
            # writable C-contiguous float64 arrays of the same dimensions.
            def view(a: np.ndarray) -> types.Array:
                return types.Array(types.float64, np.ndim(a), "C")

            loop.rhs.compile(
                (types.float64, view(y), view(y), types.Tuple(tuple(view(a) for a in args)))
            )
        loop.advance(y, 0, 0, n_steps, dt, record_every, t_late, args, work, rec_y, rec_aux, acc)


# Globals of the driver templates below, bound per composition by ``specialize``.
N = NU = NX = NY = O_REF = O_OUT = OUT_SIZE = O_P = O_U = O_Z1 = O_MON = FAULT = O_STAGE = UNBOUND
plant_rhs = plant_output = plant_actuator = reference_kernel = controller_kernel = UNBOUND
controller_monitor = plant_guard = UNBOUND
rhs = sample = step = keep_last = borrow_fn = accumulate_fn = plant_state = stack_x = UNBOUND
nonfinite_at = UNBOUND


def _plant_state_copy_template(y):
    """The plant state as a copy on the stack.

    The compiler then knows that no store into the other arrays changes it, so what two
    kernels compute from the same state is computed once (the ship's sine and cosine of the
    heading, in its output and in its dynamics).
    """
    x = stack_x()
    for i in range(NX):
        x[i] = y[i]
    return x


def _plant_state_view_template(y):
    """The plant state as a view (a call into a user's plant must not see stack memory)."""
    return y[0:NX]


def _rhs_template(t, y, ydot, args):
    """Closed-loop right-hand side ``y' = f(t, y)`` with ``args = (P, R, C, scratch, aux)``."""
    P, R, C, scratch, aux = args
    x = plant_state(y)
    cs = y[NX:NY]
    p = aux[O_P : O_P + N]
    v = aux[O_P + N : O_P + 2 * N]
    ref = aux[O_REF : O_REF + 3 * N]
    tau = aux[0:N]
    plant_output(x, P, p, v)
    reference_kernel(t, R, ref)
    status = controller_kernel(
        t, p, v, ref, cs, C, scratch, tau, ydot[NX:NY], aux[O_OUT : O_OUT + OUT_SIZE]
    )
    if status != 0:
        return status
    # A force that is not finite stops the run at the stage that made it: fed on, it shows up
    # as another fault (through the rate of eq. (18), an infinite Ĉ2 that the next stage's
    # inverse calls singular).
    i = nonfinite_at(tau, N)
    if i >= 0:
        aux[FAULT] = tau[i]
        return NONFINITE_CONTROL
    plant_rhs(t, x, tau, P, ydot[0:NX])
    # At a finite state and force, a plant rate that is not finite is the plant's: one of its
    # functions gave it (stopped here, it is not fed on to show up as the next stage's force).
    # The stage's time and plant state go to the scratch's tail, for the stop's message
    # (Plant.explain_nonfinite).
    i = nonfinite_at(ydot, NX)
    if i >= 0:
        aux[FAULT] = ydot[i]
        scratch[O_STAGE] = t
        for i in range(NX):
            scratch[O_STAGE + 1 + i] = x[i]
        return NONFINITE_PLANT
    return 0


def _sample_template(t, y, ydot, args):
    """:func:`_rhs_template` at a recorded sample, with the actuator force and the
    controller's state monitors in ``aux``, and the plant's guard on its state.

    Only samples record them, so the intermediate RK4 stages skip both (for the ship, one
    rotation fewer per stage; for the law, the norms of its estimates).
    """
    status = rhs(t, y, ydot, args)
    if status == 0:
        aux = args[4]
        outside, value = plant_guard(y[0:NX], args[0])
        if outside:
            aux[FAULT] = value
            return INTERNAL_DYNAMICS
        plant_actuator(y[0:NX], aux[0:N], args[0], aux[N : N + NU])
        controller_monitor(y[NX:NY], args[2], aux[O_OUT : O_OUT + OUT_SIZE])
    return status


@njit(inline="always")
def record(rec_y, rec_aux, j, y, aux):
    """Row j of the records: element loops, as numba's slice assignment copies scalar."""
    for i in range(y.shape[0]):
        rec_y[j, i] = y[i]
    for i in range(aux.shape[0]):
        rec_aux[j, i] = aux[i]


def _keep_last_template(k, dt, y, args, work, rec_y, rec_aux, record_every):
    """Re-record the last valid sample of a stopped run when decimation skipped it.

    It is evaluated again (it succeeded before, so it succeeds again with the same outputs).
    """
    if k % record_every != 0:
        sample(k * dt, y, work[4], args)
        record(rec_y, rec_aux, k // record_every + 1, y, args[4])


def _advance_template(
    y, k_start, k_stop, n_steps, dt, record_every, t_late, args, work, rec_y, rec_aux, acc
):
    """Samples ``k_start <= k < k_stop`` (and the steps between them).

    Returns ``(status, k_next)``: samples ``0 .. k_next-1`` are valid and ``y`` holds the
    last valid state. On a stop, and at the horizon, the last valid sample is also written to
    the record row after the last regular one when decimation would otherwise drop it, so a
    run keeps its final moments.
    """
    y = borrow_fn(y)
    work = borrow_fn(work)
    rec_y = borrow_fn(rec_y)
    rec_aux = borrow_fn(rec_aux)
    acc = borrow_fn(acc)
    args = (
        borrow_fn(args[0]),
        borrow_fn(args[1]),
        borrow_fn(args[2]),
        borrow_fn(args[3]),
        borrow_fn(args[4]),
    )
    aux = args[4]
    k1 = work[4]
    y_new = work[5]
    y_prev = work[6]
    for k in range(k_start, k_stop):
        t = k * dt
        # A force that is not finite is a stop of the right-hand side, at every stage.
        status = sample(t, y, k1, args)
        if status != 0:
            fault = aux[FAULT]
            if k > 0:
                for i in range(NY):
                    y[i] = y_prev[i]
                keep_last(k - 1, dt, y, args, work, rec_y, rec_aux, record_every)
            aux[FAULT] = fault
            return status, k
        accumulate_fn(acc, t, aux, N, NU, O_U, O_Z1, O_MON, t_late)
        if k % record_every == 0:
            record(rec_y, rec_aux, k // record_every, y, aux)
        if k >= n_steps:
            # The horizon's own sample, in the spare row when decimation skips it (a horizon
            # that is no multiple of record_every steps), as a stopped run keeps its last.
            if k % record_every != 0:
                record(rec_y, rec_aux, k // record_every + 1, y, aux)
            return OK, k + 1
        status = step(t, y, dt, k1, args, work, y_new)
        if status == 0:
            i = nonfinite_at(y_new, NY)
            if i >= 0:
                status = NONFINITE_STATE
                aux[FAULT] = y_new[i]
        if status != 0:
            fault = aux[FAULT]
            keep_last(k, dt, y, args, work, rec_y, rec_aux, record_every)
            aux[FAULT] = fault
            return status, k + 1
        # Element loops, not slice assignment: numba's broadcasting copy runs scalar.
        for i in range(NY):
            y_prev[i] = y[i]
            y[i] = y_new[i]
    # The stretch's last sample in the spare row too, when decimation skipped it: a run that
    # stops between stretches (a Ctrl-C, a model that raises in the next one) keeps its last
    # moment like any other stop. Evaluated again from the state kept for it; the next
    # stretch starts by evaluating its own sample, so nothing after changes.
    last = k_stop - 1
    if last >= k_start and last % record_every != 0:
        sample(last * dt, y_prev, k1, args)
        record(rec_y, rec_aux, last // record_every + 1, y_prev, aux)
    return OK, k_stop


_KERNEL_NAMES = (
    "plant_rhs",
    "plant_output",
    "plant_actuator",
    "reference_kernel",
    "controller_kernel",
    "controller_monitor",
    "plant_guard",
)

# The kernels the right-hand side calls (the actuator and the monitor run at samples only).
_RHS_KERNELS = ("plant_rhs", "plant_output", "reference_kernel", "controller_kernel")


def _build_digital(kernels, layout, reality, nx, nc, work_size, compiled):
    names = (*_KERNEL_NAMES, "plant_actuation")
    if not compiled:
        kernels = tuple(_python_version(k) for k in kernels)
    space = dict(zip(names, kernels, strict=True))
    rhs_fn, step_fn, advance_fn, scratch_size, stage = build_digital_driver(
        space, layout, reality, nx, nc, work_size, record if compiled else record.py_func, compiled
    )
    return ClosedLoop(rhs_fn, step_fn, advance_fn, layout, nx, nc, scratch_size, stage, compiled)


@lru_cache(maxsize=64)
def _build(kernels, n, nu, nx, nc, work_size, compiled, reality=None):
    layout = AuxLayout(n, nu)
    if reality is not None:
        return _build_digital(kernels, layout, reality, nx, nc, work_size, compiled)
    # The controller's work, then the time and plant state of a stage whose plant rate was
    # not finite (written only then).
    stage = max(work_size, 1)
    scratch_size = stage + 1 + nx
    if not compiled:
        kernels = tuple(_python_version(k) for k in kernels)
    space: dict[str, Any] = dict(zip(_KERNEL_NAMES, kernels, strict=True))
    space.update(
        N=n,
        NU=nu,
        NX=nx,
        NY=nx + nc,
        O_REF=layout.ref.start,
        O_OUT=layout.out,
        OUT_SIZE=layout.out_size,
        O_P=layout.p.start,
        O_U=layout.u.start,
        O_Z1=layout.z1.start,
        O_MON=layout.monitors.start,
        FAULT=layout.fault,
        O_STAGE=stage,
        borrow_fn=borrow if compiled else _identity,
        accumulate_fn=accumulate if compiled else accumulate.py_func,
        nonfinite_at=first_nonfinite if compiled else first_nonfinite.py_func,
    )
    if compiled:
        cache = cacheable(kernels)
        # All components eltrack's own, inlined, and calling only eltrack's compiled code (none
        # of which allocates): the right-hand side is built without numba's runtime (no
        # reference-count calls on its arrays at all) and reads the plant state from a stack
        # copy. Wherever a user's code can be reached (a plant, or a model inside a built-in
        # controller), both stay: it may allocate.
        own = all(_inlined_builtin(space[name]) for name in _RHS_KERNELS)
        space["stack_x"] = stack_array(nx)
        state_template = _plant_state_copy_template if own else _plant_state_view_template
        space["plant_state"] = njit(inline="always")(specialize(state_template, space))
        # Components declared inline="always" (the built-in ones) are inlined into the
        # right-hand side at numba's IR level: their array arguments then need no reference
        # counting at the call. No fast-math flag anywhere (the network's multiply-adds are
        # fused explicitly): with FMA contraction left to the compiler, a batch that inlines
        # this code could round differently from a single run.
        rhs_fn = njit(cache=cache, _nrt=not own)(specialize(_rhs_template, space))
        space["rhs"] = rhs_fn
        # A call, not inlined: the driver samples at three places (each step, the re-recorded
        # last sample, a stretch's end), and three inlined copies of the actuator and the
        # monitors cost a second or more of every composition's compile (PID's loop 7.4 s
        # instead of 6.3 s, the paper's 14.0 s instead of 12.7 s, from an empty cache), for no
        # measurable speed (one call per step beside the four of the right-hand side).
        space["sample"] = njit(cache=cache, _nrt=not own)(specialize(_sample_template, space))
        # The step and the re-recording are inlined into the driver at the numba IR level, so
        # they are compiled once, inside it, rather than as separate libraries.
        space["step"] = njit(inline="always")(specialize(rk4_step_template, space))
        space["keep_last"] = njit(inline="always")(specialize(_keep_last_template, space))
        # Without the GIL, like the batch kernel (eltrack.sim.batch): other Python threads run
        # while a run simulates.
        advance_fn = njit(cache=cache, nogil=True)(specialize(_advance_template, space))
        step_fn = make_rk4_step(rhs_fn)
    else:
        space["plant_state"] = specialize(_plant_state_view_template, space)
        rhs_fn = specialize(_rhs_template, space)
        space["rhs"] = rhs_fn
        space["sample"] = specialize(_sample_template, space)
        step_fn = make_rk4_step(rhs_fn, compiled=False)
        space["step"] = step_fn
        space["keep_last"] = specialize(_keep_last_template, space)
        advance_fn = specialize(_advance_template, space)
    return ClosedLoop(rhs_fn, step_fn, advance_fn, layout, nx, nc, scratch_size, stage, compiled)

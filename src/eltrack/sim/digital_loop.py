"""The closed loop of a digital controller: the law at its samples, a hold, actuators.

A controller wrapped by :func:`eltrack.reality.digital_controller` is driven here instead of
by the continuous right-hand side of :mod:`eltrack.sim.closed_loop`. Per simulation step k
(t = k dt), with M = Ts / dt steps per sample (docs/equations.md, "The digital controller"):

1. at a sample (k mod M = 0) the law is evaluated at the plant's output, as
   :class:`~eltrack.ControllerStepper` evaluates it (the same law-step kernel,
   :mod:`eltrack.sim.law_step`): reference, law (16), monitors; its command mapped to the
   actuators' coordinates, ``u_cmd = actuator(x, tau)``; the estimates advanced by one Euler
   step of Ts (held instead at a saturated sample under ``anti_windup = "freeze"``). The hold
   takes ``u_cmd``, or with a computation delay the previous sample's command, ``u_cmd`` waiting
   for the next sample;
2. an actuator without lag applies the held command, saturated, moved by at most
   ``r_max dt`` from its last value (a rate limit);
3. the sample is recorded: the true tracking error ``p - p_d`` (the law's own z2 and monitors
   are those of its last sample), the law's generalized force, the applied actuator force;
4. one RK4 step integrates the plant under the applied force mapped back to generalized
   coordinates (``actuation(x, u)``, at each stage), and an actuator with lag T,
   ``T du/dt = sat(u_held) - u`` with ``|du/dt| <= r_max``; the law's states and the hold are
   constant between samples.

The driver has the signature of the continuous one, so single runs, batches and campaigns run
it unchanged. The options are read from the controller's parameters at run time
(:class:`eltrack.reality.RealityLayout`): one compiled kernel serves every sample period and
limit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from .._jit.borrow import borrow
from .._jit.specialize import UNBOUND, cacheable, specialize
from ..controllers.base import MONITORS
from ..reality.noise import gaussian
from ..reality.options import RealityLayout
from ..status import INTERNAL_DYNAMICS, NONFINITE_PLANT, NONFINITE_STATE, OK
from .accumulators import accumulate
from .faults import first_nonfinite
from .law_step import law_step_template
from .record import AuxLayout
from .rk4 import make_rk4_step, rk4_step_template

__all__ = ["DigitalScratch", "build_digital_driver"]

SATURATED = MONITORS.index("saturated")

# Globals of the templates below, bound per composition by ``specialize``.
N = NU = NX = NY = NC = LQ = UNBOUND
O_REF = O_OUT = OUT_SIZE = O_P = O_U = O_Z1 = O_MON = FAULT = UNBOUND
O_STAGE = O_GEN = O_LAW = UNBOUND
Q_TS = Q_DELAY = Q_FREEZE = Q_SEED = Q_ESTIMATE = Q_UMAX = Q_RMAX = Q_LAG = UNBOUND
Q_SENSORS = Q_PHI = Q_GAMMA = SLOTS = UNBOUND
Y_HELD = Y_NEXT = Y_APPLIED = Y_FILTER = Y_RING = UNBOUND
plant_rhs = plant_output = plant_actuator = plant_actuation = reference_kernel = UNBOUND
law_step = rhs = step = record_fn = borrow_fn = accumulate_fn = UNBOUND
sample_step = sample_record = measure = nonfinite_at = plant_guard = UNBOUND


class DigitalScratch:
    """Offsets in the digital loop's scratch array, after the law's own work.

    ``[law work (stage) | t, x of a failed plant stage (1 + nx) | generalized applied force (n)
    | the law step's buffers: p, v (2n), ref (3n), tau (n), rates (nc), out, u_cmd (nu)]``.
    """

    def __init__(self, work_size: int, n: int, nx: int, nc: int, nu: int, out_size: int):
        self.stage = max(work_size, 1)
        self.gen = self.stage + 1 + nx
        self.law = self.gen + n
        self.size = self.law + 6 * n + max(nc, 1) + out_size + nu


def _digital_rhs_template(t, y, ydot, args):
    """The plant under the applied force, and the actuators' lag (step 4)."""
    P, R, C, scratch, aux = args
    x = y[0:NX]
    tau = scratch[O_GEN : O_GEN + N]
    plant_actuation(x, y[Y_APPLIED : Y_APPLIED + NU], P, tau)
    plant_rhs(t, x, tau, P, ydot[0:NX])
    i = nonfinite_at(ydot, NX)
    if i >= 0:
        aux[FAULT] = ydot[i]
        scratch[O_STAGE] = t
        for i in range(NX):
            scratch[O_STAGE + 1 + i] = x[i]
        return NONFINITE_PLANT
    for i in range(NX, NY):
        ydot[i] = 0.0
    for i in range(NU):
        lag = C[Q_LAG + i]
        if lag > 0.0:
            u_max = C[Q_UMAX + i]
            target = min(max(y[Y_HELD + i], -u_max), u_max)
            rate = (target - y[Y_APPLIED + i]) / lag
            r_max = C[Q_RMAX + i]
            ydot[Y_APPLIED + i] = min(max(rate, -r_max), r_max)
    return 0


def _measure_template(j, p, v, y, C):
    """What the law sees at sample j, in place of the plant's ``(p, v)`` (docs/equations.md,
    (R8)-(R10)): noise, bias, quantisation; the ring of the last samples for a delay; the
    low-pass differentiator's velocity estimate."""
    seed = np.int64(C[Q_SEED])
    for i in range(N):
        pm = p[i] + C[Q_SENSORS + 2 * N + i]
        std = C[Q_SENSORS + i]
        if std > 0.0:
            pm += std * gaussian(seed, j, i)
        step_p = C[Q_SENSORS + 4 * N + i]
        if step_p > 0.0:
            pm = np.round(pm / step_p) * step_p
        vm = v[i] + C[Q_SENSORS + 3 * N + i]
        std = C[Q_SENSORS + N + i]
        if std > 0.0:
            vm += std * gaussian(seed, j, N + i)
        step_v = C[Q_SENSORS + 5 * N + i]
        if step_v > 0.0:
            vm = np.round(vm / step_v) * step_v
        slot = Y_RING + 2 * N * (j % SLOTS)
        y[slot + i] = pm
        y[slot + N + i] = vm
    # The delayed sample (the first one until there are enough).
    late = j - (SLOTS - 1)
    read = Y_RING + 2 * N * (late % SLOTS if late >= 0 else 0)
    for i in range(N):
        p[i] = y[read + i]
        v[i] = y[read + N + i]
    if C[Q_ESTIMATE] > 0.5:
        # The estimate before this sample's position, then the exact ZOH update (R10).
        for i in range(N):
            x1 = y[Y_FILTER + i]
            x2 = y[Y_FILTER + N + i]
            v[i] = x2
            y[Y_FILTER + i] = C[Q_PHI] * x1 + C[Q_PHI + 1] * x2 + C[Q_GAMMA] * p[i]
            y[Y_FILTER + N + i] = C[Q_PHI + 2] * x1 + C[Q_PHI + 3] * x2 + C[Q_GAMMA + 1] * p[i]


def _sample_step_template(k, M, t, dt, y, args):
    """Steps 1-2 at step k: the law at a sample, then the actuators without lag.

    Returns the law step's status; on a stop ``y`` and ``aux`` are as they were.
    """
    P, R, C, scratch, aux = args
    if k % M == 0:
        o = O_LAW
        p = scratch[o : o + N]
        v = scratch[o + N : o + 2 * N]
        o += 2 * N
        ref = scratch[o : o + 3 * N]
        tau = scratch[o + 3 * N : o + 4 * N]
        rates = scratch[o + 4 * N : o + 4 * N + NC]
        out = scratch[o + 4 * N + NC : o + 4 * N + NC + OUT_SIZE]
        u_cmd = scratch[o + 4 * N + NC + OUT_SIZE : o + 4 * N + NC + OUT_SIZE + NU]
        x = y[0:NX]
        plant_output(x, P, p, v)
        measure(k // M, p, v, y, C)
        cs = y[NX : NX + NC]
        law = C[0:LQ]
        status = law_step(t, p, v, R, law, cs, scratch, rates, ref, tau, out)
        if status != 0:
            aux[FAULT] = out[OUT_SIZE - 1]
            return status
        plant_actuator(x, tau, P, u_cmd)
        saturated = False
        for i in range(NU):
            saturated |= abs(u_cmd[i]) > C[Q_UMAX + i]
        ts = M * dt
        if not (saturated and C[Q_FREEZE] > 0.5):
            # The estimates advance only if every one stays finite (as the stepper's).
            for i in range(NC):
                if not np.isfinite(cs[i] + ts * rates[i]):
                    aux[FAULT] = cs[i] + ts * rates[i]
                    return NONFINITE_STATE
            for i in range(NC):
                cs[i] += ts * rates[i]
        for i in range(NU):
            if C[Q_DELAY] > 0.5:
                y[Y_HELD + i] = y[Y_NEXT + i]
                y[Y_NEXT + i] = u_cmd[i]
            else:
                y[Y_HELD + i] = u_cmd[i]
        for i in range(N):
            aux[i] = tau[i]
        for i in range(OUT_SIZE):
            aux[O_OUT + i] = out[i]
        aux[O_MON + SATURATED] = 1.0 if saturated else 0.0
    for i in range(NU):
        u_max = C[Q_UMAX + i]
        if C[Q_LAG + i] == 0.0:
            target = min(max(y[Y_HELD + i], -u_max), u_max)
            move = C[Q_RMAX + i] * dt
            last = y[Y_APPLIED + i]
            # The target itself when within reach: last + (target - last) may round past it.
            if target - last > move:
                y[Y_APPLIED + i] = last + move
            elif target - last < -move:
                y[Y_APPLIED + i] = last - move
            else:
                y[Y_APPLIED + i] = target
        else:
            # The lag's RK4 step approaches the saturated target without passing it but for
            # the rounding of its last bits: the limit holds exactly.
            y[Y_APPLIED + i] = min(max(y[Y_APPLIED + i], -u_max), u_max)
    return 0


def _sample_record_template(t, y, k1, args):
    """Step 3: the plant's rate at the sample, and what the sample records in ``aux``."""
    P, R, C, scratch, aux = args
    status = rhs(t, y, k1, args)
    if status != 0:
        return status
    x = y[0:NX]
    outside, value = plant_guard(x, P)
    if outside:
        aux[FAULT] = value
        return INTERNAL_DYNAMICS
    p = aux[O_P : O_P + N]
    v = aux[O_P + N : O_P + 2 * N]
    plant_output(x, P, p, v)
    ref = aux[O_REF : O_REF + 3 * N]
    reference_kernel(t, R, ref)
    for i in range(N):
        aux[O_Z1 + i] = p[i] - ref[i]
    for i in range(NU):
        aux[O_U + i] = y[Y_APPLIED + i]
    return 0


def _digital_advance_template(
    y, k_start, k_stop, n_steps, dt, record_every, t_late, args, work, rec_y, rec_aux, acc
):
    """Samples ``k_start <= k < k_stop`` of the digital loop; as the continuous driver's
    ``advance`` (:mod:`eltrack.sim.closed_loop`), whose contract it keeps."""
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
    C = args[2]
    aux = args[4]
    ts = C[Q_TS]
    M = 1 if ts <= 0.0 else max(1, int(np.round(ts / dt)))
    k1 = work[4]
    y_new = work[5]
    y_prev = work[6]
    for k in range(k_start, k_stop):
        t = k * dt
        status = sample_step(k, M, t, dt, y, args)
        if status == 0:
            status = sample_record(t, y, k1, args)
        if status != 0:
            # Sample k is not valid; aux still holds sample k-1's record (the law step and
            # the plant's stages write into the scratch only).
            fault = aux[FAULT]
            if k > 0:
                for i in range(NY):
                    y[i] = y_prev[i]
                if (k - 1) % record_every != 0:
                    record_fn(rec_y, rec_aux, (k - 1) // record_every + 1, y, aux)
            aux[FAULT] = fault
            return status, k
        accumulate_fn(acc, t, aux, N, NU, O_U, O_Z1, O_MON, t_late)
        if k % record_every == 0:
            record_fn(rec_y, rec_aux, k // record_every, y, aux)
        if k >= n_steps:
            if k % record_every != 0:
                record_fn(rec_y, rec_aux, k // record_every + 1, y, aux)
            return OK, k + 1
        status = step(t, y, dt, k1, args, work, y_new)
        if status == 0:
            i = nonfinite_at(y_new, NY)
            if i >= 0:
                status = NONFINITE_STATE
                aux[FAULT] = y_new[i]
        if status != 0:
            if k % record_every != 0:
                record_fn(rec_y, rec_aux, k // record_every + 1, y, aux)
            return status, k + 1
        for i in range(NY):
            y_prev[i] = y[i]
            y[i] = y_new[i]
    # The stretch's last sample in the spare row when decimation skipped it; aux holds it.
    last = k_stop - 1
    if last >= k_start and last % record_every != 0:
        record_fn(rec_y, rec_aux, last // record_every + 1, y_prev, aux)
    return OK, k_stop


def build_digital_driver(
    kernels: dict[str, Any],
    layout: AuxLayout,
    reality: RealityLayout,
    nx: int,
    nc_total: int,
    work_size: int,
    record: Any,
    compiled: bool,
) -> tuple[Any, Any, Any, int, int]:
    """Compose the digital loop's driver.

    Parameters
    ----------
    kernels : dict
        The plant's ``plant_rhs``, ``plant_output``, ``plant_actuator``, ``plant_actuation``,
        the ``reference_kernel``, the ``controller_kernel`` and ``controller_monitor``.
    layout : AuxLayout
        What a sample records.
    reality : RealityLayout
        Where the options and the actuators' states are.
    nx, nc_total, work_size : int
        Plant state size, the wrapped controller's state size, the law's work size.
    record : callable
        The record-row writer of the continuous loop.
    compiled : bool
        Compile with numba.

    Returns
    -------
    rhs, step, advance, scratch_size, stage
        As :class:`eltrack.sim.closed_loop.ClosedLoop` holds them.
    """
    n, nu = layout.n, layout.nu
    scratch = DigitalScratch(work_size, n, nx, reality.law_state, nu, layout.out_size)
    space: dict[str, Any] = dict(kernels)
    space.update(
        N=n,
        NU=nu,
        NX=nx,
        NY=nx + nc_total,
        NC=reality.law_state,
        LQ=reality.law_params,
        O_REF=layout.ref.start,
        O_OUT=layout.out,
        OUT_SIZE=layout.out_size,
        O_P=layout.p.start,
        O_U=layout.u.start,
        O_Z1=layout.z1.start,
        O_MON=layout.monitors.start,
        FAULT=layout.fault,
        O_STAGE=scratch.stage,
        O_GEN=scratch.gen,
        O_LAW=scratch.law,
        Q_TS=reality.q + RealityLayout.TS,
        Q_DELAY=reality.q + RealityLayout.DELAY,
        Q_FREEZE=reality.q + RealityLayout.FREEZE,
        Q_SEED=reality.q + RealityLayout.SEED,
        Q_ESTIMATE=reality.q + RealityLayout.ESTIMATE,
        Q_SENSORS=reality.sensors,
        Q_PHI=reality.phi,
        Q_GAMMA=reality.gamma,
        SLOTS=reality.delay + 1,
        Y_FILTER=nx + reality.filter,
        Y_RING=nx + reality.ring,
        Q_UMAX=reality.u_max,
        Q_RMAX=reality.r_max,
        Q_LAG=reality.lag,
        Y_HELD=nx + reality.held,
        Y_NEXT=nx + reality.next,
        Y_APPLIED=nx + reality.applied,
        record_fn=record,
    )
    law_space = {
        "reference_kernel": kernels["reference_kernel"],
        "controller_kernel": kernels["controller_kernel"],
        "controller_monitor": kernels["controller_monitor"],
        "N": n,
        "NC": reality.law_state,
    }
    if compiled:
        cache = cacheable(tuple(kernels.values()))
        space["borrow_fn"] = borrow
        space["accumulate_fn"] = accumulate
        space["nonfinite_at"] = first_nonfinite
        space["law_step"] = njit(inline="always")(specialize(law_step_template, law_space))
        space["gaussian"] = gaussian
        space["measure"] = njit(inline="always")(specialize(_measure_template, space))
        rhs_fn = njit(cache=cache)(specialize(_digital_rhs_template, space))
        space["rhs"] = rhs_fn
        space["sample_step"] = njit(inline="always")(specialize(_sample_step_template, space))
        space["sample_record"] = njit(inline="always")(specialize(_sample_record_template, space))
        space["step"] = njit(inline="always")(specialize(rk4_step_template, space))
        advance = njit(cache=cache, nogil=True)(specialize(_digital_advance_template, space))
        step_fn = make_rk4_step(rhs_fn)
    else:
        space["borrow_fn"] = lambda a: a
        space["accumulate_fn"] = accumulate.py_func
        space["nonfinite_at"] = first_nonfinite.py_func
        space["law_step"] = specialize(law_step_template, law_space)
        space["gaussian"] = gaussian.py_func
        space["measure"] = specialize(_measure_template, space)
        rhs_fn = specialize(_digital_rhs_template, space)
        space["rhs"] = rhs_fn
        space["sample_step"] = specialize(_sample_step_template, space)
        space["sample_record"] = specialize(_sample_record_template, space)
        step_fn = make_rk4_step(rhs_fn, compiled=False)
        space["step"] = step_fn
        advance = specialize(_digital_advance_template, space)
    return rhs_fn, step_fn, advance, scratch.size, scratch.stage

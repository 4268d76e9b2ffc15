"""The law at one sample, as a digital controller evaluates it: reference, law (16), monitors.

The one kernel of a sampled law, shared by :class:`eltrack.sim.stepper.ControllerStepper` (a
user's loop) and the digital closed loop (:mod:`eltrack.sim.digital_loop`); each advances the
estimates from the ``rates`` it returns by one explicit Euler step of the sample period.
"""

from __future__ import annotations

import numpy as np

from .._jit.specialize import UNBOUND
from ..status import NONFINITE_CONTROL

__all__ = ["law_step_template"]

# Globals of the template, bound by ``specialize``.
N = NC = UNBOUND
reference_kernel = controller_kernel = controller_monitor = UNBOUND


def law_step_template(t, p, v, R, C, state, work, rates, ref, tau, out):
    """Evaluate the law at ``(t, p, v)``: ``tau``, the estimates' ``rates`` and ``out``.

    Returns the law's status, or ``NONFINITE_CONTROL`` (the offending entry in the last slot
    of ``out``) for a force that is not finite. ``state`` is not changed.
    """
    reference_kernel(t, R, ref)
    status = controller_kernel(t, p, v, ref, state, C, work, tau, rates, out)
    if status != 0:
        return status
    controller_monitor(state, C, out)
    for i in range(N):
        if not np.isfinite(tau[i]):
            out[out.shape[0] - 1] = tau[i]
            return NONFINITE_CONTROL
    return 0

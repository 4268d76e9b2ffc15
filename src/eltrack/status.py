"""Every status code a run ends with, and its message: declared here once.

The compiled kernels return these codes (a controller's law, the closed loop's checks on the
force, the plant's rate and the state), the simulator sets the others outside them (a model
that raised, a Ctrl-C), and results word them with :data:`STATUS_MESSAGES`. Plants,
controllers, the simulator and results import them from here; the module imports nothing of
eltrack's, so every layer can.
"""

from __future__ import annotations

__all__ = [
    "INTERNAL_DYNAMICS",
    "INTERRUPTED",
    "LOOP_GAIN",
    "MODEL_RAISED",
    "NONFINITE_CONTROL",
    "NONFINITE_PLANT",
    "NONFINITE_STATE",
    "OK",
    "SINGULAR_C2",
    "STATUS_MESSAGES",
    "STOPS_IN_THE_LOOP",
]

OK = 0
"""The run reached its horizon."""

SINGULAR_C2 = 1
"""The law's estimate Ĉ2 is too close to singular to invert (its rcond below ``rcond_min``)."""

LOOP_GAIN = 2
"""The law's loop gain ``|f| >= 1``: the quadratic D3 for the robust term has no root."""

NONFINITE_STATE = 3
"""A state (the plant's or the controller's) is not finite after a step."""

NONFINITE_CONTROL = 4
"""The controller's force is not finite."""

MODEL_RAISED = 5
"""Set outside the kernels: a plant's Python code raised. A Python model
(:mod:`eltrack._jit.bridge`) stops the run at the step in which it did; a compiled user
model's exception unwinds the kernel, and the run keeps what came before that stretch of
steps (:func:`eltrack.sim.simulate`)."""

INTERRUPTED = 6
"""Set outside the kernels too: a Ctrl-C stopped the run between two stretches of steps."""

NONFINITE_PLANT = 7
"""One of the plant's functions gave a value that is not finite at a finite state and force:
the closed loop stops where the plant's rate is not finite, and
:meth:`eltrack.plants.base.Plant.explain_nonfinite` names the function (else the stop is
:data:`NONFINITE_STATE`)."""

INTERNAL_DYNAMICS = 8
"""The plant's guard found its state outside the domain its model or its output holds in (an
underactuated vessel's hand point moving against its heading: the internal dynamics the
output leaves free turned away, docs/underactuated.md); the plant's ``guard_text`` says
what was measured."""

STATUS_MESSAGES = {
    OK: "ok",
    SINGULAR_C2: "C2_hat singular",
    LOOP_GAIN: "loop gain |f| >= 1",
    NONFINITE_STATE: "state not finite",
    NONFINITE_CONTROL: "control not finite",
    MODEL_RAISED: "a model raised",
    INTERRUPTED: "interrupted",
    NONFINITE_PLANT: "plant not finite",
    INTERNAL_DYNAMICS: "internal dynamics out of bounds",
}
"""Each code's message, as results and errors word it."""

STOPS_IN_THE_LOOP = (
    SINGULAR_C2,
    LOOP_GAIN,
    NONFINITE_STATE,
    NONFINITE_CONTROL,
    NONFINITE_PLANT,
    INTERNAL_DYNAMICS,
)
"""The status codes the compiled loop sets: each arises at a sample or in an RK4 step."""

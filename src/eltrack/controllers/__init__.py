"""Tracking controllers: the paper's law and the alternatives it is compared against.

Each kind is declared in its own file (a :class:`~.registry.ControllerKind`) and registered
here, one line each; the order is the comparison's.
"""

from . import computed_torque, pid, ranb_config, sliding_mode
from .registry import register

register(ranb_config.KIND)
register(pid.KIND)
register(computed_torque.KIND)
register(sliding_mode.KIND)

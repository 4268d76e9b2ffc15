"""Desired trajectories p_d(t) with analytic first and second derivatives.

:class:`Reference` (:mod:`.base`) is what the simulator needs from one; :mod:`.builtin` holds
the circle, the sinusoid and the figure eight.
"""

from .base import Reference
from .builtin import circle_reference, figure_eight_reference, sinusoid_reference

__all__ = ["Reference", "circle_reference", "figure_eight_reference", "sinusoid_reference"]

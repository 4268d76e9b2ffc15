"""Desired trajectories p_d(t) with analytic first and second derivatives.

:class:`Reference` (:mod:`.base`) is what the simulator needs from one; :mod:`.builtin` holds
the circle, the sinusoid and the figure eight; :mod:`.line_turn` a line, then a turn;
:mod:`.user` a user's Python function; :mod:`.spline` piecewise polynomials through samples,
which :mod:`.table` reads from CSV.
"""

from .base import Reference
from .builtin import circle_reference, figure_eight_reference, sinusoid_reference
from .line_turn import line_turn_reference
from .spline import SmoothnessWarning, spline_reference, waypoint_reference
from .table import csv_reference
from .user import check_derivatives, load_python_reference, python_reference

__all__ = [
    "Reference",
    "SmoothnessWarning",
    "check_derivatives",
    "circle_reference",
    "csv_reference",
    "figure_eight_reference",
    "line_turn_reference",
    "load_python_reference",
    "python_reference",
    "sinusoid_reference",
    "spline_reference",
    "waypoint_reference",
]

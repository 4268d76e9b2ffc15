"""References read from a CSV file: a time series or a list of waypoints (:mod:`.spline`).

The file has a header row naming its columns; a time column (``t`` unless told otherwise)
and one column per coordinate. Blank lines and lines starting with ``#`` are skipped. Every
cell must be a finite number and the times must increase; an error names the file, the line
and the column.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..plants.base import searched
from .base import Reference
from .spline import spline_reference, waypoint_reference

__all__ = ["csv_reference", "read_samples"]

MODES = ("series", "waypoints")


def read_samples(
    path: str | Path, time_column: str = "t", columns: list[str] | None = None
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The times and positions of a CSV file.

    Parameters
    ----------
    path : str or Path
        The file.
    time_column : str
        The header of the time column (s).
    columns : list of str, optional
        The headers of the coordinates' columns, in the coordinates' order; every column but
        the time's, in the file's order, when omitted.

    Returns
    -------
    times : ndarray, shape (m,)
    positions : ndarray, shape (m, n)
    names : list of str
        The coordinates' columns.

    Raises
    ------
    ValueError
        A missing file or column, a cell that is not a finite number, a row of another
        length, times that do not increase, fewer than two rows.
    """
    file = Path(path).expanduser()
    if not file.is_file():
        raise ValueError(f"file: not found: {searched(str(path))}")
    with file.open(newline="", encoding="utf-8") as fh:
        rows = [
            (number, row)
            for number, row in enumerate(csv.reader(fh), start=1)
            if row and any(cell.strip() for cell in row) and not row[0].lstrip().startswith("#")
        ]
    if not rows:
        raise ValueError(f"file: {file} has no header row")
    _, header = rows[0]
    header = [cell.strip() for cell in header]
    if time_column not in header:
        raise ValueError(
            f"time_column: {file} has no column {time_column!r} (its columns: {', '.join(header)})"
        )
    names = list(columns) if columns else [h for h in header if h != time_column]
    if not names:
        raise ValueError(f"columns: {file} has no column besides the time column {time_column!r}")
    for name in names:
        if name not in header:
            raise ValueError(
                f"columns: {file} has no column {name!r} (its columns: {', '.join(header)})"
            )
    wanted = [header.index(time_column)] + [header.index(name) for name in names]
    labels = [time_column, *names]
    values = np.empty((len(rows) - 1, len(wanted)))
    for k, (number, row) in enumerate(rows[1:]):
        if len(row) != len(header):
            raise ValueError(
                f"file: {file}, line {number}: has {len(row)} cells, the header {len(header)}"
            )
        for col, (index, label) in enumerate(zip(wanted, labels, strict=True)):
            cell = row[index].strip()
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(
                    f"file: {file}, line {number}, column {label!r}: {cell!r} is not a number"
                ) from None
            if not np.isfinite(value):
                raise ValueError(
                    f"file: {file}, line {number}, column {label!r}: {cell!r} is not finite"
                )
            values[k, col] = value
    if values.shape[0] < 2:
        raise ValueError(f"file: {file} has {values.shape[0]} data rows, at least 2 needed")
    times = values[:, 0]
    steps = np.diff(times)
    if not np.all(steps > 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise ValueError(
            f"file: {file}, line {rows[k + 2][0]}: time {times[k + 1]:.6g} s is not after "
            f"the line before's {times[k]:.6g} s (the times must increase)"
        )
    return times, values[:, 1:], names


def csv_reference(
    path: str | Path,
    time_column: str = "t",
    columns: list[str] | None = None,
    mode: str = "series",
    ends: str = "rest",
) -> Reference:
    """A reference from the samples of a CSV file.

    Parameters
    ----------
    path : str or Path
        The file (see :func:`read_samples` for its form).
    time_column, columns
        As :func:`read_samples`.
    mode : {"series", "waypoints"}
        ``"series"``: the quintic spline through every sample
        (:func:`~eltrack.references.spline.spline_reference`). ``"waypoints"``: at rest at
        each row, a minimum-jerk quintic between consecutive rows
        (:func:`~eltrack.references.spline.waypoint_reference`).
    ends : {"rest", "natural"}
        The series' end conditions (``"rest"`` only for waypoints).

    Warns
    -----
    SmoothnessWarning
        When ``p_d``, ``p_d'`` or ``p_d''`` jumps (a natural spline that still moves at its
        last sample, whose hold then stops it at once).
    """
    if mode not in MODES:
        raise ValueError(f"mode: {mode!r} is not one of {', '.join(MODES)}")
    times, positions, _ = read_samples(path, time_column, columns)
    name = f"csv:{Path(path).name}"
    if mode == "waypoints":
        if ends != "rest":
            raise ValueError('ends: waypoints are always reached at rest (ends = "rest")')
        return waypoint_reference(times, positions, name=name)
    return spline_reference(times, positions, ends=ends, name=name)

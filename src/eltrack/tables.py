"""Metric tables of several runs: one row per run, as CSV, Markdown or a rich table.

Used by :mod:`eltrack.studies.compare` (one row per controller) and
:mod:`eltrack.studies.sweep` (one row per parameter value). A per-component metric
(``max_abs_tau`` and the like, docs/metrics.md) becomes one CSV column per component,
``<metric>_<component>``; Markdown and the terminal show it as one cell ``a / b / c`` so the
tables stay readable.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.table import Table

from .atomic import atomic_path
from .result import short_status

__all__ = [
    "flatten_row",
    "format_value",
    "rich_table",
    "to_csv",
    "to_markdown",
    "write_text",
]


def format_value(value: Any, digits: int = 4) -> str:
    """A cell: ``-`` for a missing value, ``digits`` significant digits, lists joined by ``/``."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return " / ".join(format_value(v, digits) for v in value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-" if math.isnan(value) else str(value)
        return f"{value:.{digits}g}"
    return str(value)


def flatten_row(row: dict[str, Any], components: Sequence[str]) -> dict[str, Any]:
    """Expand every list value of ``row`` into ``<key>_<component>`` entries (for CSV)."""
    flat: dict[str, Any] = {}
    for key, value in row.items():
        if isinstance(value, (list, tuple)):
            if len(value) == len(components):
                for comp, v in zip(components, value, strict=True):
                    flat[f"{key}_{comp}"] = v
            else:
                for i, v in enumerate(value):
                    flat[f"{key}_{i}"] = v
        else:
            flat[key] = value
    return flat


def to_csv(rows: Sequence[dict[str, Any]], columns: Sequence[str],
           components: Sequence[str]) -> str:  # fmt: skip
    """CSV text: ``columns`` in order, list-valued ones expanded per component.

    A missing value is an empty cell; floats keep their full precision (``repr``).
    """
    header: list[str] = []
    for col in columns:
        sample = next((r[col] for r in rows if isinstance(r.get(col), (list, tuple))), None)
        if sample is not None:
            header += list(flatten_row({col: sample}, components))
        else:
            header.append(col)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        flat = flatten_row({c: row.get(c) for c in columns}, components)
        writer.writerow(["" if flat.get(h) is None else _csv_cell(flat.get(h)) for h in header])
    return buf.getvalue()


def _csv_cell(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def to_markdown(rows: Sequence[dict[str, Any]], columns: Sequence[str], digits: int = 4) -> str:
    """A GitHub-flavoured Markdown table; numeric columns right-aligned."""

    def cell(value: Any) -> str:
        return format_value(value, digits).replace("|", "\\|")

    numeric = [
        all(isinstance(r.get(c), (int, float, list, tuple, type(None))) for r in rows)
        and not all(r.get(c) is None for r in rows)
        for c in columns
    ]
    lines = [
        "| " + " | ".join(columns) + " |",
        "|" + "|".join("---:" if num else "---" for num in numeric) + "|",
    ]
    for row in rows:
        lines.append("| " + " | ".join(cell(row.get(c)) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def rich_table(rows: Sequence[dict[str, Any]], columns: Sequence[str], title: str,
               digits: int = 4) -> Table:  # fmt: skip
    """The same table for the terminal: the first column whole, the others folded onto more
    lines where the terminal is narrow (header included), so that no number is cut."""
    table = Table(title=title, show_header=True, header_style="bold")
    cells = [
        [short_status(format_value(row.get(c), digits)) if c == "status"
         else format_value(row.get(c), digits)
         for c in columns]
        for row in rows
    ]  # fmt: skip
    for i, col in enumerate(columns):
        if i == 0:
            # The rows' names stay whole on a narrow terminal (the other columns wrap): cut,
            # "ranb_no_adapt" and "ranb_no_psi" would both read "ranb_n…".
            width = max([len(col), *(len(c[0]) for c in cells)])
            table.add_column(col, justify="left", no_wrap=True, min_width=width)
        else:
            # Where the terminal is narrow, a header folds onto more lines and a cell wraps
            # at its spaces (a status; "a / b / c" of a per-component metric); a word wider
            # than its column folds too, never cut: "0.002…" reads as another number.
            table.add_column(col, justify="left" if col == "status" else "right", overflow="fold")
    for row in cells:
        table.add_row(*row)
    return table


def write_text(path: str | Path, text: str) -> Path:
    """Write a text file whole or not at all."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path

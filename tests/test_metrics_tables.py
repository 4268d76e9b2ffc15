"""Terminal tables of metrics: folded, never cut, and the compare table's chattering index."""

from __future__ import annotations

import io

from rich.console import Console

from eltrack.scenario import load_scenario
from eltrack.studies.comparison import Comparison, ControllerRun
from eltrack.tables import format_value, rich_table

COLUMNS = ["controller", "rms_z1", "max_z1", "max_z1_all", "tv_tau_per_s", "adapting_fraction",
           "status"]  # fmt: skip
ROWS = [
    {"controller": "ranb", "rms_z1": 0.002496237, "max_z1": 0.003054054, "max_z1_all": 0.0179123,
     "tv_tau_per_s": [0.3180123, 0.06544321, 0.001215432], "adapting_fraction": 0.00026,
     "status": "ok"},
    {"controller": "sliding_mode", "rms_z1": 0.0010987, "max_z1": 0.0013456, "max_z1_all": 0.4,
     "tv_tau_per_s": [1234.567, 987.6543, 45.67891], "adapting_fraction": None, "status": "ok"},
]  # fmt: skip


def _rendered(table, width: int) -> str:
    out = io.StringIO()
    Console(file=out, width=width, color_system=None).print(table)
    return out.getvalue()


def _cells(text: str, column: int) -> list[str]:
    # One column's text, its folded lines joined, from the rows between the header rule and
    # the bottom rule.
    lines = [line for line in text.splitlines() if line.count("│") >= 2]
    return ["".join(line.split("│")[column + 1].split()) for line in lines]


def _whole(text: str) -> bool:
    # Every line of the table ends in its right border: nothing cropped at the edge.
    return all(line.rstrip()[-1] in "┓┃┩│┘" for line in text.splitlines()[1:] if line.strip())


def test_a_narrow_terminal_folds_the_numbers_and_the_headers_instead_of_cutting_them():
    for width in (40, 60):
        narrow = _rendered(rich_table(ROWS, COLUMNS, "comparison", digits=4), width)
        assert "…" not in narrow and _whole(narrow)
    text = _rendered(rich_table(ROWS, COLUMNS, "comparison", digits=4), 80)
    assert "…" not in text and _whole(text)
    # Every value whole, read down its column (the rows' lines in order).
    column = "".join(_cells(text, COLUMNS.index("tv_tau_per_s")))
    for row in ROWS:
        assert format_value(row["tv_tau_per_s"], 4).replace(" ", "") in column
    header = "".join(line.split("┃")[COLUMNS.index("adapting_fraction") + 1].strip()
                     for line in text.splitlines() if line.count("┃") >= 2)  # fmt: skip
    assert header == "adapting_fraction"
    # The first column, the rows' names, is never folded.
    assert "sliding_mode" in text


def test_the_compare_table_shows_the_chattering_index_on_a_narrow_terminal():
    scenario = load_scenario("paper_usv")
    comparison = Comparison(scenario, [ControllerRun(r["controller"], r) for r in ROWS])
    for width in (80, 200):
        table = comparison.table(width)
        headers = [str(c.header) for c in table.columns]
        assert headers.index("tv_tau_per_s") == headers.index("max_z1_all") + 1
        text = _rendered(table, width)
        assert "…" not in text and _whole(text)
        column = "".join(_cells(text, headers.index("tv_tau_per_s")))
        # Sliding mode's chattering, in the table's 3 digits.
        assert format_value(ROWS[1]["tv_tau_per_s"], 3).replace(" ", "") in column
    assert "max_abs_tau_late" not in [str(c.header) for c in comparison.table(80).columns]

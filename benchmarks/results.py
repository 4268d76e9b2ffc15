"""Regenerate the tables of docs/results.md: every controller on every built-in scenario, and
the sweeps the reading relies on (σ against the bound of eq. 27, the start-up offset).

    .venv/bin/python benchmarks/results.py            # or: make results

Each table is written between ``<!-- results:NAME -->`` and ``<!-- /results:NAME -->`` in
docs/results.md, so the prose around them stays as written; the full outputs (CSV, JSON,
figures) go to ``out/results/``. Prints the wall time of each part.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path

from eltrack.scenario import ScenarioError, builtin_scenarios, load_scenario
from eltrack.studies.compare import compare
from eltrack.studies.sweep import sweep
from eltrack.tables import write_text

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "results.md"

SIGMAS = [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 1.0]
# Start-up offsets along x from the paper's eta(0) = [5, 0, pi/2] (p_d(0) = [5, 0, pi/2]).
OFFSETS = [0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5]


def _timed(label: str, fn: Callable[[], str]) -> str:
    start = time.perf_counter()
    text = fn()
    print(f"{label:<40s} {time.perf_counter() - start:7.1f} s", flush=True)
    return text


def _comparison(name: str, out: Path) -> str:
    try:
        sc = load_scenario(name)
        result = compare(sc)
    except ScenarioError as exc:
        return f"Scenario `{name}` could not be built here: {exc}\n"
    result.write(out / name)
    return result.to_markdown()


def _sweep(name: str, key: str, values: list, out: Path, folder: str) -> str:
    result = sweep(load_scenario(name), key, values)
    result.write(out / folder)
    return result.to_markdown()


def _replace(doc: str, tag: str, body: str) -> str:
    pattern = re.compile(
        rf"(<!-- results:{re.escape(tag)} -->\n).*?(<!-- /results:{re.escape(tag)} -->)", re.S
    )
    if not pattern.search(doc):
        return doc.rstrip("\n") + f"\n\n<!-- results:{tag} -->\n{body}<!-- /results:{tag} -->\n"
    return pattern.sub(lambda m: m.group(1) + body + m.group(2), doc)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "results")
    parser.add_argument("--doc", type=Path, default=DOC)
    parser.add_argument("--scenarios", help="comma-separated subset (default: every built-in)")
    args = parser.parse_args(argv)
    names = args.scenarios.split(",") if args.scenarios else list(builtin_scenarios())
    doc = args.doc.read_text() if args.doc.exists() else "# Results\n"
    total = time.perf_counter()
    for name in names:
        body = _timed(f"compare {name}", lambda name=name: _comparison(name, args.out))
        doc = _replace(doc, f"compare-{name}", body)
    if not args.scenarios:
        positions = [[5.0 + dx, 0.0, 1.5707963267948966] for dx in OFFSETS]
        sweeps = (
            ("paper_usv", "controller.sigma", SIGMAS, "sigma"),
            ("usv_low_gain", "controller.sigma", SIGMAS, "sigma"),
            ("paper_usv", "plant.initial_position", positions, "offset"),
        )
        for name, key, values, label in sweeps:
            tag = f"sweep-{label}-{name}"
            body = _timed(
                f"sweep {name} {label}",
                lambda n=name, k=key, v=values, t=tag: _sweep(n, k, v, args.out, t),
            )
            doc = _replace(doc, tag, body)
    write_text(args.doc, doc)
    print(f"{'total':<40s} {time.perf_counter() - total:7.1f} s; wrote {args.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What the campaign tests share: a small spec, a two-worker cluster, the command."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
ELTRACK = [sys.executable, "-m", "eltrack.cli"]

SPEC = """
name = "test"
scenario = "paper_usv"
runs = {runs}
seed = 7
chunk_size = 4

[set]
"simulation.horizon" = {horizon}

[[vary]]
key = "plant.mass_factor"
distribution = "uniform"
low = 0.8
high = 1.2

[[vary]]
key = "controller.rbf.seed"
distribution = "integer"
low = 0
high = 1000
{extra}
"""


def write_spec(folder: Path, runs: int = 12, horizon: float = 1.0, extra: str = "") -> Path:
    """A spec of ``runs`` runs of the paper's case over ``horizon`` s in ``folder``."""
    path = folder / "spec.toml"
    path.write_text(SPEC.format(runs=runs, horizon=horizon, extra=extra))
    return path


def chunk_files(out: Path) -> list[str]:
    """The names of a campaign folder's chunk files."""
    folder = out / "chunks"
    return sorted(p.name for p in folder.glob("runs-*.npz")) if folder.is_dir() else []


def two_workers() -> Iterator[distributed.Client]:
    """A client of two worker processes of one thread each (a test module's fixture)."""
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40
    )
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()

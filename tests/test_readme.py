"""The README's Python examples run as written and do what it says."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib
import numpy as np

import eltrack

README = Path(__file__).resolve().parents[1] / "README.md"


class _Samples:
    """``while running:`` for the README's own-loop example: true for n samples."""

    def __init__(self, n: int) -> None:
        self.left = n

    def __bool__(self) -> bool:
        self.left -= 1
        return self.left >= 0


def test_the_python_examples_run_as_written(tmp_path, monkeypatch):
    matplotlib.use("Agg")
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 4
    monkeypatch.chdir(tmp_path)
    ns: dict = {}

    # 1 and 2: a scenario, then the components by hand; both track inside the paper's 5 mm.
    for block in blocks[:2]:
        exec(compile(block, str(README), "exec"), ns)  # noqa: S102 - the README's own code
        assert ns["ds"].attrs["status"] == "ok"
        assert eltrack.compute_metrics(ns["ds"])["rms_z1"] < 5e-3
    assert (tmp_path / "out" / "mine" / "fig1_trajectory.png").is_file()
    controller, reference, ship = ns["controller"], ns["reference"], ns["plant"]

    # 3: a user's plant from three numpy functions.
    exec(compile(blocks[2], str(README), "exec"), ns)  # noqa: S102
    assert ns["plant"].n == 2

    # 4: the own-loop sketch, closed around the ship of example 2 (one explicit Euler step
    # of its equations per sample, the force held), with the clock, the measurement and the
    # actuator supplied; the ship follows the circle as in the simulation.
    x = ship.initial_state.copy()
    forces = []

    def measure():
        ns["t"] += 1e-3
        return ship.generalized(x)

    def apply(tau):
        forces.append(tau)
        x[:] += 1e-3 * ship.derivative(ns["t"], x, tau)

    ns.update(controller=controller, reference=reference, t=-1e-3, running=_Samples(5000))
    ns.update(measure=measure, apply=apply)
    exec(compile(blocks[3], str(README), "exec"), ns)  # noqa: S102
    assert len(forces) == 5000 and np.all(np.isfinite(forces))
    p, _ = ship.generalized(x)
    assert np.linalg.norm(p[:2] - ns["ds"].p.sel(time=5.0, method="nearest").values[:2]) < 0.05

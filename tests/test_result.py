"""result.py: the Dataset from a raw run, without the simulator's drivers."""

from __future__ import annotations

import subprocess
import sys

from eltrack.result import short_status, status_text


def test_the_result_module_imports_none_of_the_simulator_s_drivers():
    # Only a fresh interpreter shows what importing the module brings: the record layout and
    # RawRun (eltrack.sim.record), never the drivers that hand a RawRun over.
    code = "import sys, eltrack.result; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = set(out.stdout.split())
    assert "eltrack.sim.record" in loaded
    drivers = {"eltrack.sim.simulate", "eltrack.sim.closed_loop", "eltrack.sim.batch",
               "eltrack.sim.batch_kernel", "eltrack.sim.stepper"}  # fmt: skip
    assert not drivers & loaded


def test_a_plant_stop_names_the_function_and_a_table_keeps_its_name():
    from eltrack.status import NONFINITE_PLANT

    error = "gravity G(p) returned [nan, 0.0] at t = 0.7505 s (p = [0.55, 0.9], v = [0.1, 0.2])"
    text = status_text(NONFINITE_PLANT, 0.75, float("nan"), error, 751, 1e-3)
    assert text == f"stopped at t = 0.75 s: plant not finite: {error}"
    assert short_status(text) == "stopped at t = 0.75 s: plant not finite: gravity G(p)"
    definite = "inertia D(p) is not positive definite at t = 0.25 s (p = [1.5, 0.0], ...)"
    assert short_status(status_text(NONFINITE_PLANT, 0.2, float("nan"), definite)) == (
        "stopped at t = 0.2 s: plant not finite: inertia D(p)"
    )

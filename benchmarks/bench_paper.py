"""Speed of the paper scenario: compiled closed loop vs a plain numpy per-step loop.

Times the full paper run (100 s at dt = 1 ms, 100 000 RK4 steps) after compilation and, in
the same process, a plain numpy implementation of the same closed loop (tests/
reference_model.py: explicit matrices, ``numpy.linalg.solve``, the loop of Ψ by the quadratic
formula) stepped with RK4 in a Python loop over a short horizon. Prints a table, then one JSON
line: ``us_per_step``, ``baseline_us_per_step``, ``ratio``, ``compile_s``; beside them the
same run without the network's term and through the digital loop (``digital.sample_period =
dt``, every other option off).

Usage: ``python benchmarks/bench_paper.py [--baseline-steps N] [--repeats R]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from reference_model import Ship, closed_loop_rhs, paper_law  # noqa: E402

from eltrack import load_scenario  # noqa: E402
from eltrack.sim.closed_loop import build_closed_loop  # noqa: E402
from eltrack.sim.simulate import run_loop  # noqa: E402


def numpy_baseline(network, controller, steps: int, dt: float = 1e-3) -> float:
    law = paper_law(network.centers, loop="quadratic")
    f = closed_loop_rhs(Ship(), law, network.nodes)
    y = np.concatenate([[5.0, 0.0, np.pi / 2, 0.0, 0.0, 0.0], controller.initial_state])
    start = time.perf_counter()
    for k in range(steps):
        t = k * dt
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return (time.perf_counter() - start) / steps * 1e6


def best_us_per_step(scenario, repeats: int) -> tuple[float, float]:
    """Best wall time per RK4 step of a scenario's run, and the first call's compile/load."""
    plant, reference, controller = scenario.build()
    dt = scenario.simulation.dt
    n_steps = round(scenario.simulation.horizon / dt)
    loop = build_closed_loop(plant, reference, controller)
    walls, compile_s = [], None
    for _ in range(repeats):
        raw = run_loop(loop, plant, reference, controller, dt, n_steps, record_every=10)
        compile_s = raw.compile_s if compile_s is None else compile_s
        walls.append(raw.sim_wall_s)
    return min(walls) / n_steps * 1e6, compile_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-steps", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    scenario = load_scenario("paper_usv")
    us, compile_s = best_us_per_step(scenario, args.repeats)
    # The same run without the network's term: how much of the step the 50-node RBF costs.
    us_net_off, _ = best_us_per_step(
        scenario.with_overrides({"controller.use_network": False}), args.repeats
    )
    # The digital loop at Ts = dt with no limit, no sensor: the cost of the options' driver
    # itself against the continuous loop (off, a run is the continuous loop: the line above).
    us_digital, _ = best_us_per_step(
        scenario.with_overrides({"digital.sample_period": scenario.simulation.dt}), args.repeats
    )
    _, _, controller = scenario.build()
    network = scenario.controller.rbf.build(3)
    base = numpy_baseline(network, controller, args.baseline_steps, scenario.simulation.dt)
    print(
        f"compiled closed loop : {us:8.3f} us per RK4 step (100000 steps, best of "
        f"{args.repeats}; first-call compile/load {compile_s:.2f} s)"
    )
    print(f"  without the network: {us_net_off:8.3f} us per RK4 step (RBF {us - us_net_off:.3f})")
    print(
        f"digital loop, Ts = dt: {us_digital:8.3f} us per RK4 step ({us_digital / us:.2f} x the "
        "continuous loop; the law once per step, not per stage)"
    )
    print(f"plain numpy loop     : {base:8.1f} us per RK4 step ({args.baseline_steps} steps)")
    print(f"ratio                : {base / us:8.0f} x")
    print(
        json.dumps(
            {
                "us_per_step": round(us, 4),
                "us_per_step_without_network": round(us_net_off, 4),
                "us_per_step_digital": round(us_digital, 4),
                "baseline_us_per_step": round(base, 2),
                "ratio": round(base / us, 1),
                "compile_s": round(compile_s, 3),
            }
        )
    )


if __name__ == "__main__":
    main()

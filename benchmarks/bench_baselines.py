"""Speed of every controller of ``eltrack compare`` on the paper's scenario, against the law.

Times the full paper run (100 s at dt = 1 ms, 100 000 RK4 steps) of each controller after
compilation (best of ``--repeats``), in one process, and prints microseconds per step and the
ratio to the paper's law (``ranb``) measured in the same run; then one JSON line.

Usage: ``python benchmarks/bench_baselines.py [--repeats R] [--controllers a,b]``
"""

from __future__ import annotations

import argparse
import json
import time

from eltrack import load_scenario
from eltrack.sim.closed_loop import build_closed_loop
from eltrack.sim.simulate import run_loop
from eltrack.studies.compare import comparison_scenario, matched_baselines, parse_controller_names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--controllers", default=None)
    args = parser.parse_args()

    scenario = load_scenario("paper_usv")
    names = parse_controller_names(args.controllers)
    if "ranb" not in names:
        names.insert(0, "ranb")
    baselines, _ = matched_baselines(scenario)
    dt = scenario.simulation.dt
    n_steps = round(scenario.simulation.horizon / dt)
    rows = {}
    for name in names:
        plant, reference, controller = comparison_scenario(scenario, name, baselines).build()
        start = time.perf_counter()
        loop = build_closed_loop(plant, reference, controller)
        run_loop(loop, plant, reference, controller, dt, 10)
        compile_s = time.perf_counter() - start
        best = float("inf")
        for _ in range(args.repeats):
            raw = run_loop(loop, plant, reference, controller, dt, n_steps, record_every=10)
            best = min(best, raw.sim_wall_s)
        rows[name] = {"us_per_step": best / n_steps * 1e6, "compile_s": compile_s}
    ref = rows["ranb"]["us_per_step"]
    print(f"{'controller':<24s}{'us/step':>10s}{'vs ranb':>10s}{'compile s':>11s}")
    for name, row in rows.items():
        row["ratio_to_ranb"] = row["us_per_step"] / ref
        print(f"{name:<24s}{row['us_per_step']:10.2f}{row['ratio_to_ranb']:10.2f}"
              f"{row['compile_s']:11.2f}")  # fmt: skip
    print(json.dumps({"steps": n_steps, "controllers": rows}))


if __name__ == "__main__":
    main()

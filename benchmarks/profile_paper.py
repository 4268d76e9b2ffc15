"""Where the paper run's time goes, per compiled function, with ``perf``.

numba's compiled code has no symbols, so ``perf report`` shows bare addresses. This script
compiles the paper scenario's closed loop, writes ``/tmp/perf-<pid>.map`` (the perf map
format: start, size, name of each compiled function) and then runs the simulation
repeatedly, so that perf attributes its samples. Run it under perf with the software clock
(virtual machines often have no hardware counters):

    perf record -e cpu-clock -F 10000 -o perf.data python benchmarks/profile_paper.py
    perf report -i perf.data --sort symbol

A fresh numba cache directory (``NUMBA_CACHE_DIR=$(mktemp -d)``) makes numba compile in the
process, which the map needs (code loaded from the cache carries no function table).

Usage: ``python benchmarks/profile_paper.py [--runs N]``
"""

from __future__ import annotations

import argparse
import os
import re

from eltrack import load_scenario
from eltrack.sim.closed_loop import build_closed_loop
from eltrack.sim.simulate import run_loop


def write_perf_map(library) -> int:
    """Write the perf map of a numba code library; returns the number of functions."""
    entries = []
    for fn in library._final_module.functions:
        if fn.is_declaration:
            continue
        address = library.get_pointer_to_function(fn.name)
        if address:
            entries.append((address, fn.name))
    entries.sort()
    with open(f"/tmp/perf-{os.getpid()}.map", "w") as fh:
        for i, (address, name) in enumerate(entries):
            size = entries[i + 1][0] - address if i + 1 < len(entries) else 4096
            short = re.sub(r"B\d+v\d+B.*|_3c.*", "", name)
            fh.write(f"{address:x} {min(size, 1 << 16):x} {short}\n")
    return len(entries)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args()
    scenario = load_scenario("paper_usv")
    plant, reference, controller = scenario.build()
    loop = build_closed_loop(plant, reference, controller)
    dt = scenario.simulation.dt
    n_steps = round(scenario.simulation.horizon / dt)
    run_loop(loop, plant, reference, controller, dt, 10)
    library = next(iter(loop.advance.overloads.values())).library
    try:
        count = write_perf_map(library)
    except AttributeError:
        raise SystemExit(
            "the closed loop was loaded from numba's cache: set NUMBA_CACHE_DIR to an empty "
            "directory so that it compiles in this process"
        ) from None
    print(f"perf map: {count} compiled functions in /tmp/perf-{os.getpid()}.map")
    best = float("inf")
    for _ in range(args.runs):
        raw = run_loop(loop, plant, reference, controller, dt, n_steps, record_every=10)
        best = min(best, raw.sim_wall_s)
    print(f"best of {args.runs}: {best / n_steps * 1e6:.3f} us per RK4 step")


if __name__ == "__main__":
    main()

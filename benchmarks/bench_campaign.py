"""Speed of campaigns: the batch kernel, the single-run kernel, and Dask end to end.

In one run, on the runs of ``examples/campaign_paper.toml`` (the paper scenario under random
model error, 100 s at dt = 1 ms unless ``--horizon`` says otherwise):

1. the single-run kernel: one run through ``run_loop`` after compilation, µs per RK4 step;
2. the kernel's compile cost: with an empty numba cache (a fresh process, a fresh cache
   directory) and with the cache warm, the time to have the batch kernel ready;
3. the batch kernel on one thread (a few runs), then called directly in this process on every
   run of the campaign, one thread per core: µs per run-step per core (wall time x
   cores / run-steps);
4. ``eltrack campaign`` on the same runs, as a command, timed from start to exit (cluster
   start, workers, chunk files, runs.csv, summaries, figures, worst-run replay), and its ratio
   to the direct batch call;
5. the direct batch call again. The machine's speed drifts by several per cent within
   minutes, so the campaign is compared with the mean of the direct calls made just before
   and just after it (both are printed, and the ratio to each). With ``--repeats R``, R
   campaigns alternate with R + 1 direct calls, and the JSON figures are the medians (every
   repeat is printed, and listed in the JSON).

The last line is one JSON object: ``batch_us_per_run_step_per_core``, ``single_us_per_step``,
``campaign_1000_s`` (measured when ``--runs 1000``, else scaled from the measured run rate and
marked ``campaign_1000_estimated``), ``dask_overhead`` (campaign time / mean direct batch time - 1),
and the other figures printed above it.

Usage: ``python benchmarks/bench_campaign.py [--runs N] [--horizon T] [--workers W] [--repeats R]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "campaign_paper.toml"

COMPILE_PROBE = """
import json, time
start = time.perf_counter()
from eltrack.campaign import load_campaign
from eltrack.sim.batch import simulate_batch
campaign = load_campaign({spec!r}, 1, {{"simulation.horizon": 0.01}})
components = [campaign.scenario_for(0).build()]
ready = time.perf_counter()
_, timings = simulate_batch(components, 1e-3, 0.01, threads=1)
print(json.dumps({{"import_s": ready - start, "compile_s": timings.compile_s}}))
"""


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def compile_cost(cache_dir: str | None) -> dict[str, float]:
    """Time to get the batch kernel ready in a fresh process (empty cache when given one)."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run(
        [sys.executable, "-c", COMPILE_PROBE.format(spec=str(SPEC))],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_command(args: argparse.Namespace) -> tuple[float, dict]:
    """``eltrack campaign`` as a user runs it, in a fresh folder: its wall time and session."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "campaign"
        cmd = [sys.executable, "-m", "eltrack.cli", "campaign", str(SPEC), "--out", str(out)]
        cmd += ["--runs", str(args.runs), "--set", f"simulation.horizon={args.horizon}"]
        if args.workers:
            cmd += ["--workers", str(args.workers)]
        start = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        return wall, json.loads((out / "campaign.json").read_text())["last_session"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=1000, help="runs of the campaign")
    parser.add_argument("--horizon", type=float, default=100.0, help="seconds per run")
    parser.add_argument("--workers", type=int, default=None, help="local Dask workers")
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="campaigns, each between two direct calls; the JSON figures are their medians",
    )
    args = parser.parse_args()

    from eltrack.campaign import load_campaign
    from eltrack.sim.batch import simulate_batch
    from eltrack.sim.closed_loop import build_closed_loop
    from eltrack.sim.simulate import run_loop, steps_for

    cores = _cores()
    overrides = {"simulation.horizon": args.horizon}
    campaign = load_campaign(SPEC, args.runs, overrides)
    sim = campaign.scenario.simulation
    n_steps = steps_for(sim.horizon, sim.dt)
    print(f"{args.runs} runs of {SPEC.name}, {n_steps} steps each, {cores} cores")

    # 1. The single-run kernel (compiled or loaded first, then timed).
    plant, reference, controller = campaign.scenario_for(0).build()
    loop = build_closed_loop(plant, reference, controller)
    run_loop(loop, plant, reference, controller, sim.dt, 10, sim.record_every)
    raw = run_loop(loop, plant, reference, controller, sim.dt, n_steps, sim.record_every)
    single_us = raw.sim_wall_s / n_steps * 1e6
    print(f"single-run kernel      {single_us:8.3f} us per step")

    # 2. Compile cost of the batch kernel in a fresh process (first, so that the direct calls
    # below come right before and right after the campaign).
    with tempfile.TemporaryDirectory() as cache:
        cold = compile_cost(cache)
    warm = compile_cost(None)
    print(
        f"kernel ready           {cold['compile_s']:8.2f} s cold (empty numba cache), "
        f"{warm['compile_s']:.3f} s warm (loaded from the cache); import "
        f"{warm['import_s']:.2f} s"
    )

    # 3. The batch kernel, one thread, on a few runs; then directly on every run: build them
    # all, one call, threads on every core.
    subset = [campaign.scenario_for(i).build() for i in range(min(args.runs, 4 * cores))]
    simulate_batch(subset[:1], sim.dt, 10 * sim.dt, threads=1)
    _, serial = simulate_batch(subset, sim.dt, sim.horizon, threads=1)
    serial_us = serial.wall_s / (len(subset) * n_steps) * 1e6
    print(f"batch kernel, 1 thread {serial_us:8.3f} us per run-step ({len(subset)} runs)")
    simulate_batch(subset[:1], sim.dt, 10 * sim.dt, threads=cores)

    def direct_call() -> tuple[float, float, object]:
        start = time.perf_counter()
        components = [campaign.scenario_for(i).build() for i in range(args.runs)]
        build_s = time.perf_counter() - start
        _, timings = simulate_batch(components, sim.dt, sim.horizon, threads=cores)
        return time.perf_counter() - start, build_s, timings

    direct_before, build_s, timings = direct_call()
    run_steps = args.runs * n_steps
    batch_us = timings.wall_s * cores / run_steps * 1e6
    print(
        f"batch kernel           {batch_us:8.3f} us per run-step per core "
        f"({timings.wall_s:.1f} s on {cores} threads, building the runs {build_s:.1f} s)"
    )

    # 4. The campaign command, end to end, and 5. the direct call again after it; with
    # --repeats R, R campaigns between R + 1 direct calls, each campaign compared with the
    # mean of the two calls around it.
    campaigns: list[float] = []
    chunk_walls: list[float] = []
    directs = [direct_before]
    overheads: list[float] = []
    for _ in range(args.repeats):
        campaign_s, session = run_command(args)
        chunks_s = session["wall_s"]
        direct_after = direct_call()[0]
        direct_s = 0.5 * (directs[-1] + direct_after)
        overhead = campaign_s / direct_s - 1.0
        print(
            f"eltrack campaign       {campaign_s:8.1f} s end to end ({args.runs / campaign_s:.3g} "
            f"runs/s; last chunk after {chunks_s:.1f} s, then the report) on "
            f"{session['workers']} workers, chunks of {session['chunk_size']}"
        )
        print(
            f"direct batch call      {directs[-1]:8.1f} s before, {direct_after:.1f} s after "
            f"({100 * (campaign_s / directs[-1] - 1):+.1f} %, "
            f"{100 * (campaign_s / direct_after - 1):+.1f} %)"
        )
        print(
            f"  mean                 {direct_s:8.1f} s  ->  Dask overhead {100 * overhead:+.1f} %"
        )
        campaigns.append(campaign_s)
        chunk_walls.append(chunks_s)
        directs.append(direct_after)
        overheads.append(overhead)
    campaign_s = statistics.median(campaigns)
    chunks_s = statistics.median(chunk_walls)
    overhead = statistics.median(overheads)
    direct_s = statistics.median(directs)
    if args.repeats > 1:
        print(
            f"median of {args.repeats}        {campaign_s:8.1f} s, Dask overhead "
            f"{100 * overhead:+.1f} % (best {min(campaigns):.1f} s, {100 * min(overheads):+.1f} %)"
        )
    if args.runs == 1000:
        campaign_1000 = campaign_s
        estimated = False
    else:
        # The simulation part scales with the runs; the rest (start, report) does not.
        campaign_1000 = campaign_s + (1000 - args.runs) * chunks_s / args.runs
        estimated = True
        print(f"1000 runs, estimated   {campaign_1000:8.1f} s")
    print(
        json.dumps(
            {
                "batch_us_per_run_step_per_core": round(batch_us, 4),
                "single_us_per_step": round(single_us, 4),
                "campaign_1000_s": round(campaign_1000, 2),
                "dask_overhead": round(overhead, 4),
                "campaign_1000_estimated": estimated,
                "runs": args.runs,
                "horizon_s": args.horizon,
                "cores": cores,
                "campaign_s": round(campaign_s, 2),
                "direct_batch_s": round(direct_s, 2),
                "direct_batch_before_s": round(directs[0], 2),
                "direct_batch_after_s": round(directs[-1], 2),
                "repeats": args.repeats,
                "campaigns_s": [round(c, 2) for c in campaigns],
                "direct_batches_s": [round(d, 2) for d in directs],
                "dask_overheads": [round(o, 4) for o in overheads],
                "batch_serial_us_per_run_step": round(serial_us, 4),
                "compile_cold_s": round(cold["compile_s"], 2),
                "compile_warm_s": round(warm["compile_s"], 4),
            }
        )
    )


if __name__ == "__main__":
    main()

"""Each effect of a real run alone and all together, for every controller: the tables of
docs/results.md, "Will it work on the vessel?".

Run: ``python examples/reality_effects.py [--horizon 200] [--controllers ranb,pid,...]``.
Every row is ``eltrack compare paper_usv`` on the circle at 0.3 m/s (paper_usv_real's) with
the ``--set`` values its label names: the ideal run, each effect alone, then all of them
(paper_usv_real with noisy sensors, a current and waves).
"""

from __future__ import annotations

import argparse
import warnings

from eltrack import load_scenario
from eltrack.reality import FeasibilityWarning
from eltrack.studies.compare import compare

# paper_usv on paper_usv_real's circle (0.3 m/s) and window: the ideal run of each controller.
BASE = {"reference.angular_rate": 0.06, "simulation.late_start": 100.0}
DIGITAL = {"digital.sample_period": 0.02}
LIMITS = {"actuators.saturation": "plant"}
SENSORS = {
    "sensors.position_noise": [0.005, 0.005, 0.005],
    "sensors.velocity_noise": [0.01, 0.01, 0.005],
    "sensors.seed": 1,
}
SEA = {
    "plant.current.speed": 0.05,
    "plant.current.direction": 0.8,
    "plant.waves.hs": 0.01,
    "plant.waves.tp": 1.0,
    "plant.waves.heading": 2.0,
}
EFFECTS = {
    "ideal (every option off)": {},
    "50 Hz computer": DIGITAL,
    "50 Hz, one sample late": {**DIGITAL, "digital.computation_delay": True},
    "thrust limits, no anti-windup": LIMITS,
    "thrust limits, freeze": {**LIMITS, "actuators.anti_windup": "freeze"},
    "noisy position and velocity, 50 Hz": {**DIGITAL, **SENSORS},
    "velocity estimated from noisy positions, 50 Hz": {
        **DIGITAL,
        "sensors.position_noise": SENSORS["sensors.position_noise"],
        "sensors.velocity": "estimated",
        "sensors.seed": 1,
    },
    "velocity estimated, 100 Hz, filter at 60 rad/s": {
        "digital.sample_period": 0.01,
        "sensors.position_noise": SENSORS["sensors.position_noise"],
        "sensors.velocity": "estimated",
        "sensors.filter_bandwidth": 60.0,
        "sensors.seed": 1,
    },
    "current and waves": SEA,
    "all together": {**DIGITAL, **LIMITS, "actuators.anti_windup": "freeze", **SENSORS, **SEA},
}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--horizon", type=float, default=200.0)
    parser.add_argument("--only", help="run only the effects whose label contains this text")
    parser.add_argument(
        "--controllers", default="ranb,adaptive_backstepping,pid,computed_torque,sliding_mode_sat"
    )
    args = parser.parse_args()
    print(
        "| effect | controller | RMS z1 position (m) | RMS z1 heading (rad) | "
        "max surge, sway, yaw | saturated | status |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for label, values in EFFECTS.items():
        if args.only and args.only not in label:
            continue
        overrides = {**BASE, **values, "simulation.horizon": args.horizon}
        scenario = load_scenario("paper_usv", overrides)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FeasibilityWarning)
            result = compare(scenario, args.controllers)
        for run in result.runs:
            m = run.metrics

            def num(key: str, m: dict = m) -> str:
                value = m.get(key)
                return "–" if value is None else f"{value:.3g}"

            force = m.get("max_abs_tau")
            force_text = "–" if force is None else ", ".join(f"{f:.3g}" for f in force)
            print(
                f"| {label} | {run.name} | {num('rms_z1_position')} | {num('rms_z1_heading')} "
                f"| {force_text} | {num('saturated_fraction')} | {run.status} |"
            )


if __name__ == "__main__":
    main()

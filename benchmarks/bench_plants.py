"""Cost of a plant's form: built-in arm vs compiled user plant vs numpy plant (called back).

The same two-link arm (plants/data/arm2.toml, with the arm2 scenario's disturbance) runs under
the arm2 scenario's controller and reference in every form:

- ``builtin``: plants/arm2.py, hand-written kernels (the baseline);
- ``user_compiled``: the arm's D, V, G written below as plain functions and ``numba.njit``-ed,
  composed into the plant kernels (plants/el.py);
- ``user_inplace``: the same, in the form that writes into an ``out`` argument (no array is
  allocated per evaluation);
- ``user_numpy``: the same functions uncompiled, called back from the compiled loop
  (plants/bridge.py);
- ``urdf_arm2``: the shipped two-link URDF through Pinocchio (called back), when installed;
- ``urdf_panda``: the 7-joint Panda of the urdf_panda scenario, when installed (its own
  controller and reference; a different problem size, listed for scale).

Prints a table (us per RK4 step after compilation, best of R runs; ratio to ``builtin``) and
checks that the forms of the arm give the same trajectory. Then one JSON line.

Usage: ``python benchmarks/bench_plants.py [--horizon T] [--repeats R]``
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
from numba import njit

from eltrack import arm2_plant, el_plant, load_scenario, simulate
from eltrack.plants.arm2 import load_arm_parameters

ARM = load_arm_parameters("arm2")
A1, A2, A3, A4, G1, G2C, G2S = ARM.lumped()


def inertia(p):
    c2 = math.cos(p[1])
    s2 = math.sin(p[1])
    d12 = A2 + A3 * c2 + A4 * s2
    return np.array([[A1 + 2.0 * (A3 * c2 + A4 * s2), d12], [d12, A2]])


def coriolis(p, v):
    h = A3 * math.sin(p[1]) - A4 * math.cos(p[1])
    return np.array([[-h * v[1], -h * (v[0] + v[1])], [h * v[0], 0.0]])


def gravity(p):
    gl = G2C * math.cos(p[0] + p[1]) + G2S * math.sin(p[0] + p[1])
    return np.array([G1 * math.cos(p[0]) + gl, gl])


inertia_jit = njit(inertia)
coriolis_jit = njit(coriolis)
gravity_jit = njit(gravity)


# The same model in the in-place form: each function writes into its last argument.
@njit
def inertia_into(p, D):
    c2 = math.cos(p[1])
    s2 = math.sin(p[1])
    d12 = A2 + A3 * c2 + A4 * s2
    D[0, 0] = A1 + 2.0 * (A3 * c2 + A4 * s2)
    D[0, 1] = d12
    D[1, 0] = d12
    D[1, 1] = A2


@njit
def coriolis_into(p, v, V):
    h = A3 * math.sin(p[1]) - A4 * math.cos(p[1])
    V[0, 0] = -h * v[1]
    V[0, 1] = -h * (v[0] + v[1])
    V[1, 0] = h * v[0]
    V[1, 1] = 0.0


@njit
def gravity_into(p, G):
    gl = G2C * math.cos(p[0] + p[1]) + G2S * math.sin(p[0] + p[1])
    G[0] = G1 * math.cos(p[0]) + gl
    G[1] = gl


def _time(plant, reference, controller, horizon, repeats):
    walls, compile_s, ds = [], None, None
    for _ in range(repeats):
        ds = simulate(plant, reference, controller, dt=1e-3, horizon=horizon, record_every=10)
        assert ds.attrs["status"] == "ok", ds.attrs["status"]
        compile_s = ds.attrs["compile_s"] if compile_s is None else compile_s
        walls.append(ds.attrs["sim_wall_s"])
    return min(walls) / ds.attrs["n_steps"] * 1e6, compile_s, ds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    scenario = load_scenario("arm2")
    _, reference, _ = scenario.build()
    d = scenario.plant.disturbance
    disturbance = {
        "disturbance_offset": d.offset,
        "disturbance_sin": d.sin_amplitude,
        "disturbance_cos": d.cos_amplitude,
        "disturbance_frequency": d.frequency,
    }
    p0 = scenario.plant.initial_position
    plants = {
        "builtin": arm2_plant(initial_position=tuple(p0), **disturbance),
        "user_compiled": el_plant(inertia_jit, coriolis_jit, gravity_jit, p0, **disturbance),
        "user_inplace": el_plant(inertia_into, coriolis_into, gravity_into, p0, **disturbance),
        "user_numpy": el_plant(inertia, coriolis, gravity, p0, **disturbance),
    }
    try:
        from eltrack import urdf_plant

        plants["urdf_arm2"] = urdf_plant("arm2", p0, gravity=(0.0, 0.0, -ARM.g), **disturbance)
    except ValueError as exc:
        print(f"(skipping the URDF plants: {exc})")
    rows, runs = {}, {}
    for name, plant in plants.items():
        controller = scenario.controller.build(plant)
        rows[name] = _time(plant, reference, controller, args.horizon, args.repeats)[:2]
        runs[name] = _time(plant, reference, controller, args.horizon, 1)[2]
    if "urdf_arm2" in plants:
        panda = load_scenario("urdf_panda")
        short = panda.with_overrides({"simulation.horizon": min(args.horizon, 2.0)})
        plant, ref, ctrl = short.build()
        rows["urdf_panda"] = _time(plant, ref, ctrl, short.simulation.horizon, args.repeats)[:2]
    base = rows["builtin"][0]
    print(f"{'plant':>14} {'us/step':>9} {'ratio':>7} {'compile s':>10}")
    for name, (us, compile_s) in rows.items():
        print(f"{name:>14} {us:9.2f} {us / base:7.2f} {compile_s:10.2f}")
    # By position, not by label: the URDF names its joints joint1, joint2, the arm q1, q2.
    gap = max(float(np.abs(runs[k].p.values - runs["builtin"].p.values).max()) for k in runs)
    print(f"largest trajectory difference between the forms of the arm: {gap:.1e} rad")
    print(json.dumps({name: {"us_per_step": round(us, 3), "ratio": round(us / base, 2)}
                      for name, (us, _) in rows.items()} | {"max_difference": gap}))  # fmt: skip


if __name__ == "__main__":
    main()

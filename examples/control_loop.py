"""The paper's law in a control loop of your own, sample by sample: what the README sketches.

A real loop measures the state at each sample, asks the controller for a force, and holds
that force until the next sample while the vessel moves. Here the "vessel" is eltrack's own
CyberShip II model, moved between samples by RK4 with the force held; in a real loop it is
the hardware, and ``measure`` and ``apply`` talk to it. The measurement is the generalized
position and velocity the law works in (earth frame for the ship, notes §2), optionally with
noise, and the force the actuators receive is the body-frame one (``actuator_force``).

Run from the repository root::

    python examples/control_loop.py                 # 20 s of the paper's circle at 1 ms
    python examples/control_loop.py --noise 0.001   # with 1 mm / 1 mm/s measurement noise
"""

from __future__ import annotations

import argparse

import numpy as np

import eltrack


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=20.0, help="seconds to run")
    parser.add_argument("--dt", type=float, default=1e-3, help="sample period, s")
    parser.add_argument("--noise", type=float, default=0.0, help="measurement noise (std)")
    args = parser.parse_args()

    plant, reference, controller = eltrack.load_scenario("paper_usv").build()
    stepper = eltrack.ControllerStepper(controller, reference, dt=args.dt)
    rng = np.random.default_rng(0)
    dt = args.dt
    x = plant.initial_state.copy()  # the vessel's own state, which the loop never sees
    errors = []
    for k in range(round(args.horizon / dt)):
        t = k * dt
        # measure(): generalized position and velocity, with sensor noise.
        p, v = plant.generalized(x)
        p = p + args.noise * rng.standard_normal(p.shape)
        v = v + args.noise * rng.standard_normal(v.shape)
        tau = stepper.step(t, p, v)  # the law (16); the estimates advance by one sample
        # apply(): the body-frame forces the thrusters must produce, held for one sample.
        thrust = eltrack.ControllerStepper.actuator_force(plant, x, tau)
        # The vessel moves for dt under the held force (RK4; the hardware, in a real loop).
        k1 = plant.derivative(t, x, tau)
        k2 = plant.derivative(t + dt / 2, x + dt / 2 * k1, tau)
        k3 = plant.derivative(t + dt / 2, x + dt / 2 * k2, tau)
        k4 = plant.derivative(t + dt, x + dt * k3, tau)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        errors.append(np.linalg.norm(stepper.errors[0]))
    late = np.asarray(errors[len(errors) // 2 :])
    print(f"{len(errors)} samples of {dt * 1e3:g} ms; last thrust {np.round(thrust, 3)} N, N, N m")
    print(f"tracking error |z1|: RMS over the second half {np.sqrt(np.mean(late**2)):.3e} m")
    print(f"estimates: lambda_tau {stepper.state[-2]:.4g}, lambda_d {stepper.state[-1]:.4g}")


if __name__ == "__main__":
    main()

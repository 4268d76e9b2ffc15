"""A user-written Euler-Lagrange plant under the paper's law: a polar (RP) arm with gravity.

A hub turns a slider in a vertical plane (angle ``theta`` from the horizontal, rad) and the
slider extends it (radius ``r``, m), carrying a mass ``m`` at radius r; the hub has inertia
``I``. With ``p = (theta, r)`` the model of eq. (1) is::

    D(p)    = [[I + m r^2, 0], [0, m]]
    V(p, v) = [[m r r', m r theta'], [-m r theta', 0]]       (D' - 2V is skew-symmetric)
    G(p)    = [m g r cos(theta), m g sin(theta)]

The three functions below are plain numpy code. ``numba.njit`` turns the same code into
compiled functions, and eltrack runs either form: the compiled one inside the compiled closed
loop, the numpy one called back from it (slower, same numbers to round-off).

Run from the repository root::

    python examples/user_plant.py              # both forms, their difference and timing
    eltrack run examples/user_plant.toml       # the same plant from a scenario file
"""

from __future__ import annotations

import time

import numba
import numpy as np

import eltrack
from eltrack import RBFNetwork, el_plant, ranb_controller, simulate, sinusoid_reference

MASS = 2.0  # kg, slider and payload
HUB_INERTIA = 0.5  # kg m^2
GRAVITY = 9.81  # m/s^2


def inertia(p: np.ndarray) -> np.ndarray:
    """D(p) of the polar arm."""
    r = p[1]
    return np.array([[HUB_INERTIA + MASS * r * r, 0.0], [0.0, MASS]])


def coriolis(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """V(p, v): the Christoffel form, so that the force is V v."""
    r = p[1]
    return np.array([[MASS * r * v[1], MASS * r * v[0]], [-MASS * r * v[0], 0.0]])


def gravity(p: np.ndarray) -> np.ndarray:
    """G(p) = dP/dp with P = m g r sin(theta)."""
    return np.array([MASS * GRAVITY * p[1] * np.cos(p[0]), MASS * GRAVITY * np.sin(p[0])])


def disturbance(t: float) -> np.ndarray:
    """A bounded disturbance d(t) of eq. (1), in N m and N."""
    return np.array([0.2 * np.sin(t), 0.1 + 0.1 * np.cos(2.0 * t)])


# The same functions compiled: numba reads the module constants as compile-time constants.
inertia_jit = numba.njit(inertia)
coriolis_jit = numba.njit(coriolis)
gravity_jit = numba.njit(gravity)
disturbance_jit = numba.njit(disturbance)

REFERENCE = dict(offset=[0.3, 0.8], amplitude=[0.5, 0.2], angular_frequency=[0.7, 1.1])


def make_plant(compiled: bool = True) -> eltrack.Plant:
    """The true plant: 20 % more inertia, 10 % less gravity than the model, plus d(t)."""
    functions = (
        (inertia_jit, coriolis_jit, gravity_jit, disturbance_jit)
        if compiled
        else (inertia, coriolis, gravity, disturbance)
    )
    D, V, G, d = functions
    return el_plant(
        D,
        V,
        G,
        initial_position=[0.3, 0.8],  # at rest on the reference's start
        disturbance=d,
        mass_factor=1.2,
        coriolis_factor=1.2,
        gravity_factor=0.9,
        name="polar_arm",
        coordinates=("theta", "r"),
        coordinate_units=("rad", "m"),
        actuator_units=("N m", "N"),
    )


def run(compiled: bool = True, horizon: float = 20.0):
    """Simulate the paper's law on the polar arm; returns the result Dataset."""
    plant = make_plant(compiled)
    reference = sinusoid_reference(**REFERENCE)
    # Centers over the region the reference visits (theta in [-0.2, 0.8], r in [0.6, 1.0]),
    # each node as wide as that region (see the arm2 scenario for the reasoning).
    network = RBFNetwork.uniform_box(50, [-0.5, -0.5, -1.0, -1.0], [1.5, 1.5, 1.0, 1.0], 2.0, 0)
    controller = ranb_controller(
        2,
        network,
        K1=10.0,
        K2=40.0,
        sigma=0.05,
        Gamma_W=10.0,
        C2_hat_init=plant.nominal_inverse_inertia,
    )
    return simulate(plant, reference, controller, dt=1e-3, horizon=horizon, late_start=10.0)


def main() -> None:
    """Run both forms, report tracking, their difference and the cost of each."""
    results = {}
    for compiled in (True, False):
        start = time.perf_counter()
        ds = run(compiled)
        total = time.perf_counter() - start
        results[compiled] = ds
        z1 = np.linalg.norm(ds.z1.values, axis=1)
        late = ds.time.values >= 10.0
        label = "compiled" if compiled else "numpy (called back)"
        print(
            f"{label:>16}: {ds.attrs['status']}, max |z1| over [10 s, 20 s] = "
            f"{z1[late].max():.2e}, {ds.attrs['sim_wall_s'] / ds.attrs['n_steps'] * 1e6:.1f} "
            f"us/step (compile {ds.attrs['compile_s']:.1f} s, total {total:.1f} s)"
        )
    gap = float(np.abs(results[True].p - results[False].p).max())
    print(f"largest difference between the two trajectories: {gap:.1e}")


if __name__ == "__main__":
    main()

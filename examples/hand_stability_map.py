"""Where the internal dynamics of CyberShip II's hand point are stable: the tables and the
figure of docs/underactuated.md, "Internal dynamics".

Run: ``python examples/hand_stability_map.py [--figure docs/figures/hand_stability.png]``.
Prints (1) the smallest stable hand-point offset eps at each speed on a straight line and on
the paper's circle (radius 5 m), for the nominal ship, the paper's 1.2x plant and the worst
corner of +-20 % model error; (2) the steady turn on that circle (what a run records) with the
yaw-rate step it survives; (3) one eps on that circle at every corner of the model error; (4)
what the zero dynamics do below the straight line's boundary.
With ``--figure``, draws the largest real part of the linearisation over (U, eps).
"""

from __future__ import annotations

import argparse
import itertools
import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from eltrack.plants.hand_escape import yaw_escape_epsilon, yaw_rate_margin
from eltrack.plants.hand_stability import (
    circle_zero_dynamics,
    pivot_point,
    smallest_stable_epsilon,
    stability_map,
    straight_line_zero_dynamics,
    zero_dynamics,
)
from eltrack.plants.usv import ShipCoefficients, load_ship_coefficients

SPEEDS = (0.1, 0.2, 0.3, 0.5, 1.0)  # m/s; 1 m/s on radius 5 m is the paper's 0.2 rad/s
RADIUS = 5.0  # m, the paper's circle
NOMINAL, PAPER = (1.0, 1.0, 1.0), (1.2, 1.2, 1.2)
CORNERS = tuple(itertools.product((0.8, 1.2), repeat=3))  # (f_M, f_C, f_D) at +-20 %


def _eps(value: float, pivot: float) -> str:
    if math.isinf(value):
        return "none"
    return "any > ε_p" if value == pivot else f"{value:.3f}"


def boundary_table(coeffs: ShipCoefficients) -> None:
    """Table 1: the smallest stable eps (m) per reference and plant (rows) and speed."""
    pivot = pivot_point(coeffs)
    print(f"pivot point ε_p = m23/m22 = {pivot:.4f} m; escape bound ε_k = "
          f"{yaw_escape_epsilon(coeffs):.3f} m (H29)\n")  # fmt: skip
    print("| reference | plant (f_M, f_C, f_D) | "
          + " | ".join(f"U = {s:g} m/s" for s in SPEEDS) + " |")  # fmt: skip
    print("| --- | --- |" + " --- |" * len(SPEEDS))
    consistent = [f for f in CORNERS if f[0] == f[1]]  # Coriolis from the same masses
    for radius in (None, RADIUS):
        name = "straight line" if radius is None else f"circle, R = {radius:g} m"
        table = {(f, s): smallest_stable_epsilon(coeffs, s, radius, f)
                 for f in (NOMINAL, PAPER, *CORNERS) for s in SPEEDS}  # fmt: skip
        rows = [("nominal (1, 1, 1)", [table[NOMINAL, s] for s in SPEEDS]),
                ("paper's (1.2, 1.2, 1.2)", [table[PAPER, s] for s in SPEEDS])]  # fmt: skip
        for label, corners in (("±20 %", CORNERS), ("±20 %, f_C = f_M", consistent)):
            worst = [max(corners, key=lambda f, s=s: table[f, s]) for s in SPEEDS]
            which = ", ".join(sorted({str(f) for f in worst}))
            rows.append((f"worst corner of {label}: {which}",
                         [table[f, s] for f, s in zip(worst, SPEEDS, strict=True)]))  # fmt: skip
        for label, values in rows:
            print(f"| {name} | {label} | " + " | ".join(_eps(v, pivot) for v in values) + " |")


def steady_turn_table(coeffs: ShipCoefficients) -> None:
    """Table 2: the steady turn on the paper's circle, and the yaw-rate step it survives."""
    print("\n| U (m/s) | ε (m) | heading from tangent (deg) | sway v (m/s) | "
          "largest real part (1/s) | yaw-rate margin (rad/s) |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- |")
    for speed in (1.0, 0.3, 0.1):
        for eps in (0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 1.5):
            z = circle_zero_dynamics(coeffs, speed, RADIUS, eps)
            margin = yaw_rate_margin(coeffs, speed, eps, RADIUS, tolerance=1e-2)
            margin_text = "unstable" if margin == 0.0 else (
                "≥ 5" if margin == 5.0 else f"{margin:.2f}")  # fmt: skip
            print(f"| {speed:g} | {eps:g} | {math.degrees(z.heading_offset):.1f} | "
                  f"{z.sway_speed:.3f} | {z.max_real_part:.3f} | {margin_text} |")  # fmt: skip


def corner_table(coeffs: ShipCoefficients, speed: float = 1.0, eps: float = 0.5) -> None:
    """Table 4: one eps on the paper's circle at every corner of +-20 % model error."""
    along = brentq(lambda e: circle_zero_dynamics(coeffs, speed, RADIUS, e).heading_offset,
                   1.0, 4.0)  # fmt: skip
    print(f"\nnominal ship at {speed:g} m/s on R = {RADIUS:g} m: heading along the tangent at "
          f"ε = {along:.2f} m")  # fmt: skip
    print(f"\n| (f_M, f_C, f_D) at ε = {eps:g} m, U = {speed:g} m/s, R = {RADIUS:g} m | "
          "heading from tangent (deg) | largest real part (1/s) | "
          "yaw-rate margin (rad/s) |")  # fmt: skip
    print("| --- | --- | --- | --- |")
    for factors in CORNERS:
        z = circle_zero_dynamics(coeffs, speed, RADIUS, eps, factors)
        margin = yaw_rate_margin(coeffs, speed, eps, RADIUS, factors, tolerance=1e-2)
        margin_text = "unstable" if margin == 0.0 else (
            "≥ 5" if margin == 5.0 else f"{margin:.2f}")  # fmt: skip
        print(f"| {factors} | {math.degrees(z.heading_offset):.1f} | {z.max_real_part:.3f} | "
              f"{margin_text} |")  # fmt: skip


def below_boundary_table(coeffs: ShipCoefficients, speed: float = 0.3) -> None:
    """Table 3: the nonlinear zero dynamics on the line below its boundary, after 4000 s."""
    print("\n| U (m/s) | ε (m) | eigenvalues (1/s) | after 4000 s from ψ = 0.01 rad |")
    print("| --- | --- | --- | --- |")

    def escaped(_t: float, y: np.ndarray) -> float:
        return abs(y[1]) - 100.0

    escaped.terminal = True
    for eps in (0.2, 0.5, 1.0, 2.0, 4.0):
        f = zero_dynamics(coeffs, speed, eps)
        lam = straight_line_zero_dynamics(coeffs, speed, eps).eigenvalues
        sol = solve_ivp(f, (0.0, 4000.0), [0.01, 0.0], method="DOP853", rtol=1e-9,
                        atol=1e-12, events=escaped, dense_output=True)  # fmt: skip
        if sol.status == 1:
            what = f"yaw rate escapes (|r| = 100 rad/s at t = {sol.t[-1]:.0f} s)"
        else:
            psi, r = sol.sol(np.linspace(3000.0, 4000.0, 4001))
            if np.ptp(psi) > 2.0 * np.pi:
                what = f"spins at r ≈ {np.mean(r):.2f} rad/s"
            else:
                what = f"heading oscillates ±{np.max(np.abs(psi)):.3f} rad"
        text = ", ".join(f"{x.real:.4f}{x.imag:+.4f}j" for x in lam)
        print(f"| {speed:g} | {eps:g} | {text} | {what} |")


def figure(coeffs: ShipCoefficients, path: str) -> None:
    """The largest real part over (U, eps) on the line and on the paper's circle."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    speeds = np.linspace(-0.49, 1.49, 100)
    epsilons = np.geomspace(0.005, 10.0, 140)
    pivot, escape = pivot_point(coeffs), yaw_escape_epsilon(coeffs)
    cmap = matplotlib.colormaps["RdBu_r"].copy()
    cmap.set_bad("0.75")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True, layout="constrained")
    for ax, radius in zip(axes, (None, RADIUS), strict=True):
        values = stability_map(coeffs, speeds, epsilons, radius=radius).T
        mesh = ax.pcolormesh(speeds, epsilons, np.clip(values, -0.2, 0.2), cmap=cmap,
                             norm=TwoSlopeNorm(0.0, -0.2, 0.2), shading="nearest")  # fmt: skip
        ax.contour(speeds, epsilons, values, levels=[0.0], colors="k", linewidths=1.5)
        ax.axhline(pivot, color="k", ls="--", lw=0.8)
        ax.axhline(escape, color="k", ls=":", lw=1.0)
        ax.text(-0.47, pivot * 1.1, "pivot point ε_p (H24)", fontsize=8)
        ax.text(-0.47, escape * 1.1, "escape bound ε_k (H29)", fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("hand-point speed U (m/s)")
        title = "straight line (H27, H28)" if radius is None else (
            f"circle of radius {radius:g} m (H25, H26)")  # fmt: skip
        ax.set_title(title, fontsize=10)
        if radius is not None:
            ax.axvline(1.0, color="k", lw=0.6)
            ax.text(1.03, 0.006, "the paper's 0.2 rad/s", fontsize=8, rotation=90)
    axes[0].set_ylabel("hand-point offset ε (m)")
    fig.colorbar(mesh, ax=axes, label="largest real part of the zero dynamics (1/s), clipped")
    fig.suptitle("CyberShip II, nominal (the same for the paper's 1.2× plant). Blue: stable; "
                 "black line: the stable boundary; grey: no steady turn, or within 1 mm of "
                 "ε_p", fontsize=10)  # fmt: skip
    fig.savefig(path, dpi=130)
    print(f"\nwrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--figure", help="write the stability map to this PNG file")
    parser.add_argument("--parameters", default="cybership2", help="ship parameter set")
    args = parser.parse_args()
    coeffs = load_ship_coefficients(args.parameters)
    boundary_table(coeffs)
    steady_turn_table(coeffs)
    corner_table(coeffs)
    below_boundary_table(coeffs)
    if args.figure:
        figure(coeffs, args.figure)


if __name__ == "__main__":
    main()

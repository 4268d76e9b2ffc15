"""The paper's Figs. 1-7 and the tracking-error plot of a result, as PNG and SVG.

Each ``plot_*`` function takes a result Dataset and returns ``(figure, axes)`` for the user to
adjust; :func:`save_paper_figures` draws those the result has into a folder. Every axis
states its unit; a norm over components of several units names the units it mixes.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from ..internal_dynamics import has_internal_dynamics
from ..result import component_units
from .base import (
    label,
    legend_outside,
    remove_figure,
    save_figure,
    stop_note,
    subplots,
    thin,
    units_text,
)
from .vessel import draw_hulls, plot_internal_dynamics

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "PAPER_FIGURES",
    "estimate_units",
    "figures_for",
    "plot_C_hat",
    "plot_control",
    "plot_internal_dynamics",
    "plot_lambda",
    "plot_positions",
    "plot_tracking_error",
    "plot_trajectory",
    "plot_velocities",
    "plot_weight_norm",
    "save_paper_figures",
]

# The unit of Ĉ2[i, j], coordinate i's acceleration per unit of force j (Ĉ2 estimates the
# inverse inertia, eq. 18; N = kg m/s^2 and rad is 1), for the SI units eltrack's plants use.
_INVERSE_INERTIA_UNITS = {
    ("m", "N"): "1/kg",
    ("m", "N m"): "1/(kg m)",
    ("rad", "N"): "1/(kg m)",
    ("rad", "N m"): "1/(kg m^2)",
}


def _sigma(ds: xr.Dataset) -> float | None:
    text = ds.attrs.get("scenario")
    if not text:
        return None
    return tomllib.loads(str(text)).get("controller", {}).get("sigma")


def _coordinate_units(ds: xr.Dataset, n: int) -> list[str]:
    return component_units(ds.p, n) if "p" in ds else [""] * n


def _force_units(ds: xr.Dataset, n: int) -> list[str]:
    # The generalized force conjugate to each coordinate (N along a length, N m about an
    # angle), as the result states it for `tau`.
    return component_units(ds.tau, n) if "tau" in ds else [""] * n


def estimate_units(ds: xr.Dataset) -> dict[str, str]:
    """The units of the paper law's estimates in ``ds``, as its figures label them.

    ``Ĉ1`` is in 1/s (it multiplies a velocity into an acceleration, eq. 16);
    ``Ĉ2[i,j]`` is coordinate i's acceleration per unit of force j (the inverse inertia,
    eq. 18), keyed ``"C2_hat[i,j]"`` (from 1); ``λ̂_d`` and ``‖Ŵ‖`` are accelerations and
    ``λ̂_τ`` an acceleration per unit of force (their terms of Ψ's bracket, eq. 16, add to the
    accelerations of the law). Over coordinates of several units an acceleration is a mixed
    one, and the text names the units it mixes (``"m/s^2, rad/s^2"`` for a ship). Empty
    strings where the result does not state the coordinates' units.
    """
    n = ds.sizes.get("coord", ds["C2_hat"].shape[1] if "C2_hat" in ds else 0)
    coord = _coordinate_units(ds, n)
    force = _force_units(ds, n)
    accel = units_text([f"{u}/s^2" for u in coord if u])
    forces = units_text(force)
    per = f"{accel} per {forces}" if "," not in accel + forces else f"({accel}) per ({forces})"
    out = {
        "C1_hat": str(ds["C1_hat"].attrs.get("units", "1/s")) if "C1_hat" in ds else "1/s",
        "lambda_d": accel,
        "W_hat_norm": accel,
        "lambda_tau": per if accel and forces else "",
    }
    for i in range(n):
        for j in range(n):
            unit = _INVERSE_INERTIA_UNITS.get((coord[i], force[j]))
            if unit is None:
                unit = f"{coord[i]}/s^2 per {force[j]}" if coord[i] and force[j] else ""
            out[f"C2_hat[{i + 1},{j + 1}]"] = unit
    return out


def plot_trajectory(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 1: the path in the plane of the first two coordinates, with the reference.

    For a ship that is the x-y plane, with the hull drawn at intervals; for an arm, the first
    two joint angles; for a plant with one coordinate, the plane of that coordinate and its
    rate (a phase portrait).
    """
    fig, ax = subplots(figsize=(5.5, 5.0), constrained_layout=True)
    c0 = str(ds.coord.values[0])
    units = component_units(ds.p, ds.sizes["coord"])
    if ds.sizes["coord"] >= 2:
        c1 = str(ds.coord.values[1])
        x, y = ds.p.sel(coord=c0), ds.p.sel(coord=c1)
        xd, yd = ds.p_d.sel(coord=c0), ds.p_d.sel(coord=c1)
        labels = (label(c0, units[0]), label(c1, units[1]))
    else:
        x, y = ds.p.sel(coord=c0), ds.v.sel(coord=c0)
        xd, yd = ds.p_d.sel(coord=c0), ds.p_d_dot.sel(coord=c0)
        rate = component_units(ds.v, 1)[0]
        labels = (label(c0, units[0]), label(f"d{c0}/dt", rate))
    ax.plot(xd, yd, "--", color="0.3", lw=1.5, label="reference")
    if "eta" in ds and units[:2] == ["m", "m"]:
        # A vessel: its hull at intervals, so the heading shows (for a law on its hand
        # position the heading is nowhere else in the figure).
        draw_hulls(ax, ds)
    ax.plot(x, y, color="C0", lw=1.2, label="actual")
    ax.plot(x[0], y[0], "o", color="C3", label="start")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    if ds.sizes["coord"] >= 2 and units[0] == units[1]:
        # Equal scales where the two axes share a unit (a ship's x-y plane, two joint angles).
        ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best")
    ax.set_title("Trajectory tracking")
    return fig, np.array([ax])


def _rows(ds: xr.Dataset, actual: str, desired: str | None, title: str, rate: bool = False):
    coords = [str(c) for c in ds.coord.values]
    units = component_units(ds[actual], len(coords))
    fig, axes = subplots(
        len(coords), 1, figsize=(7, 1.9 * len(coords) + 0.6), sharex=True, constrained_layout=True
    )
    axes = np.atleast_1d(axes)
    for ax, c, u in zip(axes, coords, units, strict=False):
        if desired is not None:
            ax.plot(ds.time, ds[desired].sel(coord=c), "--", color="0.3", label="reference")
        ax.plot(ds.time, ds[actual].sel(coord=c), color="C0", lw=1.0, label="actual")
        ax.set_ylabel(label(f"d{c}/dt" if rate else c, u))
    legend_outside(axes[0])
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return fig, axes


def _hand_velocities(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    coords = [str(c) for c in ds.coord.values]
    comps = [str(c) for c in ds.nu_component.values]
    rows = max(len(coords), len(comps))
    fig, axes = subplots(
        rows, 2, figsize=(10, 1.9 * rows + 0.6), sharex=True, constrained_layout=True
    )
    v_units = component_units(ds.v, len(coords))
    nu_units = component_units(ds.nu, len(comps))
    for i in range(rows):
        ax = axes[i, 0]
        if i < len(coords):
            c = coords[i]
            ax.plot(ds.time, ds.p_d_dot.sel(coord=c), "--", color="0.3", label="reference")
            ax.plot(ds.time, ds.v.sel(coord=c), color="C0", lw=1.0, label="actual")
            ax.set_ylabel(label(f"d{c}/dt", v_units[i]))
            if i == len(coords) - 1:
                # The column's last axis: the one below it is off.
                ax.tick_params(labelbottom=True)
                ax.set_xlabel("time [s]")
        else:
            ax.set_axis_off()
        if i < len(comps):
            axes[i, 1].plot(ds.time, ds.nu.isel(nu_component=i), color="C1", lw=1.0)
            axes[i, 1].set_ylabel(label(comps[i], nu_units[i]))
    axes[0, 0].set_title("Earth-frame velocity (controller coordinates)")
    axes[0, 1].set_title("Body-frame velocity (free)")
    legend_outside(axes[0, 0])
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    return fig, axes


def plot_positions(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 2: each generalized coordinate and its reference."""
    return _rows(ds, "p", "p_d", "Position responses")


def plot_velocities(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 3: generalized velocities and the reference rate; the ship's body velocities too."""
    if "nu" not in ds:
        return _rows(ds, "v", "p_d_dot", "Velocity responses", rate=True)
    if ds.sizes["coord"] != 3:
        # A vessel steered by a point of it: no body-frame velocity is commanded.
        return _hand_velocities(ds)
    comps = [str(c) for c in ds.nu_component.values]
    coords = [str(c) for c in ds.coord.values]
    fig, axes = subplots(
        len(coords), 2, figsize=(10, 1.9 * len(coords) + 0.6), sharex=True, constrained_layout=True
    )
    # The body-frame velocity the reference asks for: nu_d = J(psi_d)^T p_d'.
    psi_d = ds.p_d.isel(coord=2).values
    pdd = ds.p_d_dot.values
    nu_d = np.stack(
        [
            np.cos(psi_d) * pdd[:, 0] + np.sin(psi_d) * pdd[:, 1],
            -np.sin(psi_d) * pdd[:, 0] + np.cos(psi_d) * pdd[:, 1],
            pdd[:, 2],
        ],
        axis=1,
    )
    v_units = component_units(ds.v, len(coords))
    nu_units = component_units(ds.nu, len(comps))
    for i, c in enumerate(coords):
        ax = axes[i, 0]
        ax.plot(ds.time, ds.p_d_dot.sel(coord=c), "--", color="0.3", label="reference")
        ax.plot(ds.time, ds.v.sel(coord=c), color="C0", lw=1.0, label="actual (earth frame)")
        ax.set_ylabel(label(f"d{c}/dt", v_units[i]))
        ax = axes[i, 1]
        ax.plot(ds.time, nu_d[:, i], "--", color="0.3", label="reference")
        ax.plot(
            ds.time, ds.nu.isel(nu_component=i), color="C1", lw=1.0, label="actual (body frame)"
        )
        ax.set_ylabel(label(comps[i], nu_units[i]))
    axes[0, 0].set_title("Earth-frame velocity (controller coordinates)")
    axes[0, 1].set_title("Body-frame velocity")
    # One legend for both columns, their two colours: beside the right one.
    handles = [*axes[0, 0].get_lines(), axes[0, 1].get_lines()[1]]
    axes[0, 1].legend(
        handles, [h.get_label() for h in handles], loc="upper left", bbox_to_anchor=(1.01, 1.0),
        borderaxespad=0.0, fontsize=8,
    )  # fmt: skip
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    return fig, axes


def _steady_window(ds: xr.Dataset) -> np.ndarray:
    # The metrics' steady-state window where the result states it, else the last half.
    t = ds.time.values
    start = float(ds.attrs.get("late_start", 0.5 * (t[0] + t[-1]) if t.size else 0.0))
    return t >= start


def _symlog_pad(value: float, band: float) -> float:
    # A margin that looks alike on both parts of a symmetric log axis: a tenth of the band
    # inside it, a third of a decade beyond.
    if abs(value) <= band:
        return value + np.copysign(0.1 * band, value)
    return value * 10.0**0.3


def plot_control(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 4: the applied actuator forces (body frame for a ship).

    Left, the whole run; right, the metrics' steady-state window on a linear axis of its own.
    A force whose peak is more than ten times the decade above its steady level (the median
    magnitude in the window) is drawn at left on a symmetric log axis, linear up to that
    decade (shaded): the paper run's 1123 N at t = 0 hides nothing of the forces of a few
    newtons after it. Returns the axes as an array of one row per actuator, two columns.
    """
    names = [str(a) for a in ds.actuator.values]
    units = component_units(ds.tau_actuator, len(names))
    fig, axes = subplots(
        len(names), 2, figsize=(11, 1.9 * len(names) + 0.6), sharex="col", squeeze=False,
        constrained_layout=True,
    )  # fmt: skip
    window = _steady_window(ds)
    time = ds.time.values
    logged = False
    for row, a, u in zip(axes, names, units, strict=False):
        force = ds.tau_actuator.sel(actuator=a).values
        row[0].plot(time, force, color="C2", lw=1.0)
        row[1].plot(time[window], force[window], color="C2", lw=1.0)
        for ax in row:
            ax.set_ylabel(label(a, u))
        steady = np.abs(force[window][np.isfinite(force[window])])
        finite = np.abs(force[np.isfinite(force)])
        if steady.size and finite.size:
            band = 10.0 ** np.ceil(np.log10(max(float(np.median(steady)), 1e-3)))
            if float(finite.max()) > 10.0 * band:
                row[0].set_yscale("symlog", linthresh=band)
                row[0].axhspan(-band, band, color="0.93", zorder=0)
                # The axis spans the force, not the empty side of the band around 0.
                low, high = float(np.nanmin(force)), float(np.nanmax(force))
                row[0].set_ylim(_symlog_pad(low, band), _symlog_pad(high, band))
                logged = True
    what = " (shaded: linear band; beyond it, symmetric log)" if logged else ""
    axes[0, 0].set_title(f"Control inputs, whole run{what}", fontsize=9)
    start = float(time[window][0]) if window.any() else float(time[-1])
    axes[0, 1].set_title(f"steady-state window (t >= {start:g} s)", fontsize=9)
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    return fig, axes


def plot_C_hat(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 5: the estimates Ĉ1 and Ĉ2, one small axis per entry, each with its unit.

    Up to three coordinates (the paper's ship) every entry: the left n x n block is Ĉ1, the
    right one Ĉ2, so an entry is read at its place in the matrix. Beyond, the diagonals
    (the data files have every entry). Returns the axes as an array of n rows.
    """
    n = ds["C1_hat"].shape[1]
    units = estimate_units(ds)
    full = n <= 3
    cols = 2 * n if full else 2
    fig, axes = subplots(
        n, cols, figsize=(2.3 * cols + 0.6, 1.6 * n + 0.9), sharex=True, squeeze=False,
        constrained_layout=True,
    )  # fmt: skip
    for block, (name, symbol) in enumerate((("C1_hat", "Ĉ1"), ("C2_hat", "Ĉ2"))):
        arr = ds[name].values
        color = f"C{block}"
        for i in range(n):
            for j in range(n) if full else (i,):
                ax = axes[i, block * n + j if full else block]
                ax.plot(ds.time, arr[:, i, j], color=color, lw=1.0,
                        label=f"{symbol}[{i + 1},{j + 1}]")  # fmt: skip
                unit = units["C1_hat"] if block == 0 else units[f"C2_hat[{i + 1},{j + 1}]"]
                ax.set_ylabel(label(f"{symbol}[{i + 1},{j + 1}]", unit), fontsize=8)
                ax.tick_params(labelsize=7)
                ax.yaxis.get_offset_text().set_fontsize(7)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=8)
    what = "every entry (left Ĉ1, right Ĉ2)" if full else "diagonal entries (left Ĉ1, right Ĉ2)"
    fig.suptitle(f"Adaptive parameters: {what}", fontsize=10)
    return fig, axes


def plot_lambda(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 6: the robust gains λ̂_τ and λ̂_d (eqs. 20, 21), in their units."""
    units = estimate_units(ds)
    fig, axes = subplots(2, 1, figsize=(7, 4.5), sharex=True, constrained_layout=True)
    axes[0].plot(ds.time, ds.lambda_tau, color="C4")
    axes[0].set_ylabel(label("λ̂_τ", units["lambda_tau"]))
    axes[1].plot(ds.time, ds.lambda_d, color="C5")
    axes[1].set_ylabel(label("λ̂_d", units["lambda_d"]))
    axes[0].set_title("Robust adaptive gains")
    axes[-1].set_xlabel("time [s]")
    return fig, axes


def plot_weight_norm(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 7: the norm of the network weight estimate ‖Ŵ‖ (eq. 19), in its unit."""
    fig, ax = subplots(figsize=(7, 3.0), constrained_layout=True)
    ax.plot(ds.time, np.linalg.norm(ds.W_hat.values, axis=1), color="C6")
    ax.set_ylabel(label("‖Ŵ‖", estimate_units(ds)["W_hat_norm"]))
    ax.set_xlabel("time [s]")
    ax.set_title("Neural-network weight norm")
    return fig, np.array([ax])


def plot_tracking_error(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 8: ‖z1‖ and ‖z2‖ on a log scale, with the dead-zone width σ marked.

    Each is the Euclidean norm over every coordinate: for a ship it adds metres and
    radians (‖z1‖) and their rates (‖z2‖), as the paper's law does; the axis names the
    units it mixes (docs/metrics.md gives the per-unit figures).
    """
    fig, ax = subplots(figsize=(7, 3.5), constrained_layout=True)
    floor = 1e-12
    n = ds.sizes["coord"]
    unit = {z: units_text(component_units(ds[z], n)) for z in ("z1", "z2")}
    norms = [np.linalg.norm(ds[z].values, axis=1) for z in ("z1", "z2")]
    for z, norm in zip(("z1", "z2"), norms, strict=True):
        ax.semilogy(ds.time, np.maximum(norm, floor), label=label(f"‖{z}‖", unit[z]))
    sigma = _sigma(ds)
    if sigma is not None:
        # The dead zone of the adaptive laws is on ‖z2‖: σ is in z2's units.
        ax.axhline(sigma, color="k", ls=":", label=label(f"σ = {sigma:g}", unit["z2"]))
    # The scale of what the errors do: z1(0) = 0 on the reference would put the floor in
    # and leave the errors a few decades at the top.
    shown = np.concatenate(norms)
    shown = shown[np.isfinite(shown) & (shown > floor)]
    if shown.size:
        top = max(float(shown.max()), sigma or 0.0)
        ax.set_ylim(0.3 * float(shown.min()), 3.0 * top)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(label("error norm", " | ".join(u for u in unit.values() if u)))
    legend_outside(ax)
    mixed = any("," in u for u in unit.values())
    ax.set_title("Tracking errors" + (" (norms over components of mixed units)" if mixed else ""))
    return fig, np.array([ax])


PAPER_FIGURES: dict[str, tuple[Callable, tuple[Any, ...]]] = {
    "fig1_trajectory": (plot_trajectory, ()),
    "fig2_position": (plot_positions, ()),
    "fig3_velocity": (plot_velocities, ()),
    "fig4_control_inputs": (plot_control, ()),
    "fig5_C_hat": (plot_C_hat, ("C1_hat", "C2_hat")),
    "fig6_lambda": (plot_lambda, ("lambda_tau", "lambda_d")),
    "fig7_weight_norm": (plot_weight_norm, ("W_hat",)),
    "fig8_tracking_error": (plot_tracking_error, ()),
    "fig9_internal_dynamics": (plot_internal_dynamics, (has_internal_dynamics,)),
}
"""Each figure's drawing function and the variables it needs, by file name."""


def figures_for(ds: xr.Dataset) -> list[str]:
    """The names of the figures of :data:`PAPER_FIGURES` that ``ds`` can have: those whose
    variables it holds (a baseline has no Ĉ, Ŵ, λ̂) and whose tests it passes (the internal
    dynamics of a vessel steered by a point of it), when it has two samples at least."""
    # Two samples at least: a run that stopped at t = 0 has a point, not a curve.
    if ds.sizes.get("time", 0) < 2:
        return []
    return [
        name
        for name, (_, needs) in PAPER_FIGURES.items()
        # A need is a variable's name or a test of the result.
        if all(v(ds) if callable(v) else v in ds for v in needs)
    ]


def save_paper_figures(
    ds: xr.Dataset, folder: str | Path, names: Sequence[str] | None = None
) -> list[Path]:
    """All figures whose variables the result has (a baseline has no Ĉ, Ŵ, λ̂).

    Drawn from :func:`~eltrack.plots.thin` of the result: at most 10 001 samples per curve.
    ``names`` restricts them to those of :data:`PAPER_FIGURES` named. A figure the result
    cannot have is removed from ``folder`` if an earlier run left it there.
    """
    if isinstance(names, str):
        names = (names,)
    unknown = sorted(set(names or ()) - set(PAPER_FIGURES))
    if unknown:
        raise ValueError(f"no such figure: {', '.join(unknown)} (see PAPER_FIGURES)")
    ds = thin(ds)
    written = []
    drawable = figures_for(ds)
    for name, (fn, _) in PAPER_FIGURES.items():
        if names is not None and name not in names:
            continue
        if name in drawable:
            fig, _ = fn(ds)
            note = stop_note(ds)
            if note is not None:
                # A run that stopped early is said on each of its figures, which end there.
                fig.suptitle(note, color="C3", fontsize=9)
            written += save_figure(fig, folder, name)
        else:
            # A figure this result cannot have (a baseline has no Ĉ; a run stopped at t = 0
            # has no series).
            remove_figure(folder, name)
    return written

"""Figures of a result: the paper's Figs. 1-7 and the tracking-error plot, as PNG and SVG.

Each ``plot_*`` function takes a result Dataset and returns ``(figure, axes)`` for the user to
adjust; :func:`save_figure` writes a figure in both formats, whole or not at all.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from .atomic import atomic_path
from .result import component_units

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "PAPER_FIGURES",
    "subplots",
    "thin",
    "plot_trajectory",
    "plot_positions",
    "plot_velocities",
    "plot_control",
    "plot_C_hat",
    "plot_lambda",
    "plot_weight_norm",
    "plot_tracking_error",
    "remove_figure",
    "save_figure",
    "save_paper_figures",
    "stop_note",
]


def subplots(
    nrows: int = 1,
    ncols: int = 1,
    figsize: tuple[float, float] = (7.0, 4.0),
    constrained_layout: bool = True,
    **kwargs: Any,
) -> tuple[Figure, Any]:
    """A figure and its axes, made without pyplot.

    eltrack never touches pyplot's global state or the user's backend: its figures are plain
    ``Figure`` objects that save themselves (PNG through Agg, SVG through the SVG backend).
    """
    # Imported here, not with the module: a process that only simulates (a campaign worker,
    # the batch API) then never loads matplotlib (0.4 s).
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained" if constrained_layout else None)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def _sigma(ds: xr.Dataset) -> float | None:
    text = ds.attrs.get("scenario")
    if not text:
        return None
    return tomllib.loads(str(text)).get("controller", {}).get("sigma")


def plot_trajectory(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 1: the path in the plane of the first two coordinates, with the reference.

    For a ship that is the x-y plane; for an arm, the first two joint angles; for a plant
    with one coordinate, the plane of that coordinate and its rate (a phase portrait).
    """
    fig, ax = subplots(figsize=(5.5, 5.0), constrained_layout=True)
    c0 = str(ds.coord.values[0])
    units = component_units(ds.p, ds.sizes["coord"])
    if ds.sizes["coord"] >= 2:
        c1 = str(ds.coord.values[1])
        x, y = ds.p.sel(coord=c0), ds.p.sel(coord=c1)
        xd, yd = ds.p_d.sel(coord=c0), ds.p_d.sel(coord=c1)
        labels = (f"{c0} [{units[0]}]", f"{c1} [{units[1]}]")
    else:
        x, y = ds.p.sel(coord=c0), ds.v.sel(coord=c0)
        xd, yd = ds.p_d.sel(coord=c0), ds.p_d_dot.sel(coord=c0)
        rate = component_units(ds.v, 1)[0]
        labels = (f"{c0} [{units[0]}]", f"d{c0}/dt [{rate}]")
    ax.plot(xd, yd, "--", color="0.3", lw=1.5, label="reference")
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


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def _legend_outside(ax: Any, **kwargs: Any) -> None:
    # Beside the axes, not on them: a legend inside covers some curve on some plant.
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kwargs)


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
        ax.set_ylabel(_label(f"d{c}/dt" if rate else c, u))
    _legend_outside(axes[0])
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return fig, axes


def plot_positions(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 2: each generalized coordinate and its reference."""
    return _rows(ds, "p", "p_d", "Position responses")


def plot_velocities(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 3: generalized velocities and the reference rate; the ship's body velocities too."""
    if "nu" not in ds:
        return _rows(ds, "v", "p_d_dot", "Velocity responses", rate=True)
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
        ax.set_ylabel(_label(f"d{c}/dt", v_units[i]))
        ax = axes[i, 1]
        ax.plot(ds.time, nu_d[:, i], "--", color="0.3", label="reference")
        ax.plot(
            ds.time, ds.nu.isel(nu_component=i), color="C1", lw=1.0, label="actual (body frame)"
        )
        ax.set_ylabel(_label(comps[i], nu_units[i]))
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


def plot_control(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 4: the applied actuator forces (body frame for a ship)."""
    names = [str(a) for a in ds.actuator.values]
    units = component_units(ds.tau_actuator, len(names))
    fig, axes = subplots(
        len(names), 1, figsize=(7, 1.9 * len(names) + 0.6), sharex=True, constrained_layout=True
    )
    axes = np.atleast_1d(axes)
    for ax, a, u in zip(axes, names, units, strict=False):
        ax.plot(ds.time, ds.tau_actuator.sel(actuator=a), color="C2", lw=1.0)
        ax.set_ylabel(f"{a} [{u}]")
    axes[0].set_title("Control inputs")
    axes[-1].set_xlabel("time [s]")
    return fig, axes


def plot_C_hat(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 5: every entry of Ĉ1 and Ĉ2 (their diagonals beyond three coordinates)."""
    fig, axes = subplots(2, 1, figsize=(7, 5.5), sharex=True, constrained_layout=True)
    n = ds["C1_hat"].shape[1]
    # Every entry up to 3 coordinates (the paper's ship); beyond, n² curves cannot be told
    # apart, and the diagonal is drawn (the data files have every entry).
    entries = [(i, j) for i in range(n) for j in range(n)] if n <= 3 else [(i, i) for i in range(n)]
    for ax, name, label in ((axes[0], "C1_hat", "Ĉ1"), (axes[1], "C2_hat", "Ĉ2")):
        arr = ds[name].values
        for i, j in entries:
            ax.plot(ds.time, arr[:, i, j], lw=1.0, label=f"{label}[{i + 1},{j + 1}]")
        ax.set_ylabel(label)
        _legend_outside(ax, ncol=1, fontsize=7)
    what = "" if n <= 3 else ", diagonal entries"
    axes[0].set_title(f"Adaptive parameters Ĉ1, Ĉ2{what}")
    axes[-1].set_xlabel("time [s]")
    return fig, axes


def plot_lambda(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 6: the robust gains λ̂_τ and λ̂_d."""
    fig, axes = subplots(2, 1, figsize=(7, 4.5), sharex=True, constrained_layout=True)
    axes[0].plot(ds.time, ds.lambda_tau, color="C4")
    axes[0].set_ylabel("λ̂_τ")
    axes[1].plot(ds.time, ds.lambda_d, color="C5")
    axes[1].set_ylabel("λ̂_d")
    axes[0].set_title("Robust adaptive gains")
    axes[-1].set_xlabel("time [s]")
    return fig, axes


def plot_weight_norm(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 7: the norm of the network weight estimate ‖Ŵ‖."""
    fig, ax = subplots(figsize=(7, 3.0), constrained_layout=True)
    ax.plot(ds.time, np.linalg.norm(ds.W_hat.values, axis=1), color="C6")
    ax.set_ylabel("‖Ŵ‖")
    ax.set_xlabel("time [s]")
    ax.set_title("Neural-network weight norm")
    return fig, np.array([ax])


def plot_tracking_error(ds: xr.Dataset) -> tuple[Figure, np.ndarray]:
    """Fig. 8: |z1| and |z2| on a log scale, with the dead-zone width σ marked."""
    fig, ax = subplots(figsize=(7, 3.5), constrained_layout=True)
    floor = 1e-12
    norms = [np.linalg.norm(ds[z].values, axis=1) for z in ("z1", "z2")]
    for label, norm in zip(("|z1|", "|z2|"), norms, strict=True):
        ax.semilogy(ds.time, np.maximum(norm, floor), label=label)
    sigma = _sigma(ds)
    if sigma is not None:
        ax.axhline(sigma, color="k", ls=":", label=f"σ = {sigma:g}")
    # The scale of what the errors do: z1(0) = 0 on the reference would put the floor in
    # and leave the errors a few decades at the top.
    shown = np.concatenate(norms)
    shown = shown[np.isfinite(shown) & (shown > floor)]
    if shown.size:
        top = max(float(shown.max()), sigma or 0.0)
        ax.set_ylim(0.3 * float(shown.min()), 3.0 * top)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("error norm")
    _legend_outside(ax)
    ax.set_title("Tracking errors")
    return fig, np.array([ax])


PAPER_FIGURES: dict[str, tuple[Callable, tuple[str, ...]]] = {
    "fig1_trajectory": (plot_trajectory, ()),
    "fig2_position": (plot_positions, ()),
    "fig3_velocity": (plot_velocities, ()),
    "fig4_control_inputs": (plot_control, ()),
    "fig5_C_hat": (plot_C_hat, ("C1_hat", "C2_hat")),
    "fig6_lambda": (plot_lambda, ("lambda_tau", "lambda_d")),
    "fig7_weight_norm": (plot_weight_norm, ("W_hat",)),
    "fig8_tracking_error": (plot_tracking_error, ()),
}


def save_figure(
    fig: Figure, folder: str | Path, name: str, formats: tuple[str, ...] = ("png", "svg")
) -> list[Path]:
    """Write ``fig`` as ``folder/name.<format>`` for each format, each whole or not at all."""
    paths = []
    for fmt in formats:
        path = Path(folder) / f"{name}.{fmt}"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=130)
        paths.append(path)
        # The layout found for the first format holds for the others: solving it again took
        # a third of the figures' time.
        fig.set_layout_engine("none")
    return paths


def remove_figure(folder: str | Path, name: str, formats: tuple[str, ...] = ("png", "svg")) -> None:
    """Remove ``folder/name.<format>``: a figure this result does not have must not be left
    from an earlier one in the same folder, beside files that do not match it."""
    for fmt in formats:
        (Path(folder) / f"{name}.{fmt}").unlink(missing_ok=True)


def thin(ds: xr.Dataset, max_points: int = 10_001) -> xr.Dataset:
    """Every k-th sample, k chosen so that at most ``max_points`` remain, the last one kept.

    Figures of a full 1 ms series would put 100 001 points in every SVG curve; the data
    files keep every sample, the figures draw a thinned copy.
    """
    n = ds.sizes.get("time", 0)
    if n <= max_points:
        return ds
    stride = -(-(n - 1) // (max_points - 1))
    index = np.unique(np.append(np.arange(0, n, stride), n - 1))
    return ds.isel(time=index)


def stop_note(ds: xr.Dataset) -> str | None:
    """``"run stopped at t = ...: why"`` for a run that stopped early, else None."""
    status = str(ds.attrs.get("status", "ok"))
    return None if status == "ok" else f"run {status}"


def save_paper_figures(
    ds: xr.Dataset, folder: str | Path, names: Sequence[str] | None = None
) -> list[Path]:
    """All figures whose variables the result has (a baseline has no Ĉ, Ŵ, λ̂).

    Drawn from :func:`thin` of the result: at most 10 001 samples per curve. ``names``
    restricts them to those of :data:`PAPER_FIGURES` named. A figure the result cannot have
    is removed from ``folder`` if an earlier run left it there.
    """
    if isinstance(names, str):
        names = (names,)
    unknown = sorted(set(names or ()) - set(PAPER_FIGURES))
    if unknown:
        raise ValueError(f"no such figure: {', '.join(unknown)} (see PAPER_FIGURES)")
    ds = thin(ds)
    written = []
    for name, (fn, needs) in PAPER_FIGURES.items():
        if names is not None and name not in names:
            continue
        # Two samples at least: a run that stopped at t = 0 has a point, not a curve.
        if all(v in ds for v in needs) and ds.sizes.get("time", 0) > 1:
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

"""What a finished campaign leaves behind: runs.csv, summaries, figures, the worst run replayed.

Statistics are over the runs that reached the horizon (status ``ok``); runs that stopped early
or had invalid parameters are counted apart, since their metrics cover only part of a run or
nothing. "Worst" means the largest value of a metric. The run replayed in full is a run that
stopped early when there is one (the first such), else the run with the largest value of the
spec's ``output.worst_metric``.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from ..atomic import atomic_path
from ..plots import PAPER_FIGURES, remove_figure, save_figure, subplots, thin
from ..report import write_run
from ..status import OK
from .session import CampaignRun
from .spec import Campaign
from .task import replay_run, write_replay_figure
from .waiting import result_of

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "metric_columns",
    "plot_metric_distributions",
    "plot_sensitivity",
    "summary_rows",
    "warm_up_figures",
    "worst_run",
    "write_report",
    "write_runs_csv",
    "write_summary",
]

QUANTILES = (5.0, 50.0, 95.0)


def metric_columns(ds: xr.Dataset) -> dict[str, np.ndarray]:
    """Every metric as one column per run: vector metrics split as ``name[actuator]``."""
    out: dict[str, np.ndarray] = {}
    for name in ds.attrs.get("metrics", []):
        if name not in ds:
            continue
        var = ds[name]
        if var.ndim == 1:
            out[name] = var.values.astype(float)
        else:
            for actuator in ds["actuator"].values:
                out[f"{name}[{actuator}]"] = var.sel(actuator=actuator).values.astype(float)
    return out


def _cell(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return "" if not math.isfinite(value) else repr(float(value))
    if isinstance(value, (np.integer, np.bool_)):
        return str(value.item())
    return str(value)


def write_runs_csv(ds: xr.Dataset, path: str | Path) -> Path:
    """One row per finished run: index, parameters by dotted key, status, metrics.

    Floats are written in their shortest exact form (they read back bit for bit); a missing
    metric (a window the run never reached) is an empty cell.
    """
    path = Path(path)
    params = [k for k in ds.attrs.get("parameters", []) if k in ds]
    metrics = metric_columns(ds)
    header = ["run", *params, "status_code", "status", "stop_time", *metrics]
    columns = [ds["run"].values]
    columns += [ds[k].values for k in params]
    columns += [ds["status_code"].values, ds["status"].values, ds["stop_time"].values]
    columns += list(metrics.values())
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in zip(*columns, strict=True):
            writer.writerow([_cell(v) for v in row])
    return path


def summary_rows(ds: xr.Dataset) -> list[dict[str, Any]]:
    """Per metric over the ``ok`` runs: count, median, 5th and 95th percentiles, worst run."""
    ok = ds["status_code"].values == OK
    runs = ds["run"].values
    rows = []
    for name, column in metric_columns(ds).items():
        values = column[ok]
        finite = np.isfinite(values)
        row: dict[str, Any] = {"metric": name, "runs": int(finite.sum())}
        if finite.any():
            p05, p50, p95 = np.percentile(values[finite], QUANTILES)
            j = int(np.flatnonzero(ok)[np.flatnonzero(finite)][np.argmax(values[finite])])
            row.update(
                median=float(p50),
                p05=float(p05),
                p95=float(p95),
                worst=float(column[j]),
                worst_run=int(runs[j]),
            )
        else:
            row.update(median=None, p05=None, p95=None, worst=None, worst_run=None)
        rows.append(row)
    return rows


def worst_run(ds: xr.Dataset, metric: str = "rms_z1") -> int | None:
    """The run to replay: the first that stopped early, else the largest ``metric``."""
    codes = ds["status_code"].values
    runs = ds["run"].values
    stopped = np.flatnonzero(codes > OK)
    if stopped.size:
        return int(runs[stopped[0]])
    values = np.where(codes == OK, ds[metric].values.astype(float), np.nan)
    if not np.isfinite(values).any():
        return None
    return int(runs[int(np.nanargmax(values))])


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def write_summary(
    ds: xr.Dataset,
    folder: str | Path,
    campaign: Campaign,
    session: CampaignRun | None = None,
    worst: int | None = None,
) -> list[Path]:
    """Write ``summary.csv`` and ``summary.md`` into ``folder``."""
    folder = Path(folder)
    rows = summary_rows(ds)
    keys = ["metric", "runs", "median", "p05", "p95", "worst", "worst_run"]
    csv_path = folder / "summary.csv"
    with atomic_path(csv_path) as tmp, tmp.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(keys)
        for row in rows:
            writer.writerow(["" if row[k] is None else _cell(row[k]) for k in keys])
    codes = ds["status_code"].values
    n_ok = int((codes == OK).sum())
    n_stopped = int((codes > OK).sum())
    n_invalid = int((codes < OK).sum())
    spec = campaign.spec
    lines = [
        f"# Campaign {spec.name}",
        "",
        spec.description,
        "",
        f"- base scenario: `{spec.scenario}`; master seed {spec.seed}",
        f"- runs: {ds.sizes['run']} of {campaign.runs}: {n_ok} ok, {n_stopped} stopped early, "
        f"{n_invalid} with invalid parameters",
        "- varied: " + (", ".join(f"`{p.key}` ({p.distribution})" for p in spec.vary) or "none"),
    ]
    if session is not None:
        rate = session.runs_done_now / session.wall_s if session.wall_s > 0 else float("nan")
        lines.append(
            f"- this session: {session.runs_done_now} runs in {session.wall_s:.1f} s "
            f"({rate:.3g} runs/s) on {session.workers} worker threads, chunks of "
            f"{session.chunk_size}; {session.runs_skipped} runs found done"
        )
        if session.compile_s:
            times = ", ".join(f"{t:.1f} s" for t in session.compile_s.values())
            lines.append(f"- kernel compile, once per worker process: {times}")
    if worst is not None:
        lines.append(f"- replayed in full: run {worst} (`worst_run/`)")
    lines += [
        "",
        "Statistics over the runs that reached the horizon; worst = largest value.",
        "",
        "| metric | runs | median | 5 % | 95 % | worst | worst run |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row[k]) for k in keys) + " |")
    stopped = [
        (int(r), str(s))
        for r, s, c in zip(ds["run"].values, ds["status"].values, codes, strict=True)
        if c != OK
    ]
    if stopped:
        lines += ["", "## Runs that did not reach the horizon", ""]
        lines += [f"- run {r}: {s}" for r, s in stopped[:50]]
        if len(stopped) > 50:
            lines.append(f"- ... and {len(stopped) - 50} more (see runs.csv)")
    if has_figures(ds):
        lines += ["", "Figures: `metrics.png` (distributions), `sensitivity.png`.", ""]
    else:
        lines += [
            "",
            "No figures: no run reached the horizon, there is no distribution to draw.",
            "",
        ]
    md_path = folder / "summary.md"
    with atomic_path(md_path) as tmp:
        tmp.write_text("\n".join(lines))
    return [csv_path, md_path]


def has_figures(ds: xr.Dataset) -> bool:
    """Whether the campaign's distribution figures have anything to draw: a run that
    reached the horizon."""
    return bool(ds.sizes["run"]) and bool((ds["status_code"].values == OK).any())


PLOTTED_METRICS = (
    "rms_z1",
    "max_z1",
    "max_z1_all",
    "max_abs_tau_late",
    "tv_tau_per_s",
    "loop_gain_max",
    "lambda_tau_final",
    "lambda_d_final",
    "W_hat_norm_final",
    "C1_hat_norm_final",
    "C2_hat_norm_final",
    "adapting_fraction",
)
"""The metrics :func:`plot_metric_distributions` draws by default (summary.csv has them all)."""


def plot_metric_distributions(
    ds: xr.Dataset, metrics: tuple[str, ...] = PLOTTED_METRICS
) -> tuple[Figure, np.ndarray]:
    """Histograms of metrics over the ``ok`` runs, with median and 5-95 % band.

    Parameters
    ----------
    ds : xarray.Dataset
        A campaign's results (:func:`eltrack.campaign.open_campaign`).
    metrics : tuple of str
        Metric names; a per-actuator metric gives one panel per component.
    """
    ok = ds["status_code"].values == OK
    columns = {k: v[ok] for k, v in metric_columns(ds).items() if k.split("[")[0] in set(metrics)}
    columns = {k: v[np.isfinite(v)] for k, v in columns.items()}
    columns = {k: v for k, v in columns.items() if v.size}
    cols = 4
    rows = max(1, math.ceil(len(columns) / cols))
    # A fixed grid: the constrained layout measures every tick label of the 16 panels and takes
    # 40 % of the figure's time (1.3 s against 0.75 s for PNG and SVG of 16 panels).
    height = 2.3 * rows
    fig, axes = subplots(
        rows, cols, figsize=(3.2 * cols, height), constrained_layout=False, squeeze=False
    )
    # Bottom and top margins from inches (the tick labels below; the suptitle and the first
    # row's titles above), so they hold for any number of rows.
    fig.subplots_adjust(
        left=0.04,
        right=0.99,
        bottom=0.4 / height,
        top=1.0 - 0.75 / height,
        wspace=0.28,
        hspace=0.55,
    )
    for ax, (name, values) in zip(axes.flat, columns.items(), strict=False):
        bins = min(40, max(5, int(np.sqrt(values.size))))
        ax.hist(values, bins=bins, color="C0", alpha=0.8, histtype="stepfilled")
        p05, p50, p95 = np.percentile(values, QUANTILES)
        ax.axvline(p50, color="k", lw=1.0)
        ax.axvspan(p05, p95, color="0.6", alpha=0.25, lw=0)
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.locator_params(axis="x", nbins=4)
    for ax in axes.flat[len(columns) :]:
        ax.set_visible(False)
    fig.suptitle(
        f"{ds.attrs.get('campaign', 'campaign')}: {int(ok.sum())} runs (median, 5-95 % band)",
        fontsize=10,
    )
    return fig, axes


def plot_sensitivity(ds: xr.Dataset, metric: str = "rms_z1") -> tuple[Figure, np.ndarray]:
    """``metric`` against each numeric varied parameter, one panel each (``ok`` runs)."""
    ok = ds["status_code"].values == OK
    keys = [k for k in ds.attrs.get("parameters", []) if k in ds and ds[k].dtype.kind in "if"]
    cols = min(3, max(1, len(keys)))
    rows = max(1, math.ceil(len(keys) / cols))
    fig, axes = subplots(
        rows, cols, figsize=(3.6 * cols, 2.8 * rows), constrained_layout=True, squeeze=False
    )
    y = ds[metric].values.astype(float)
    for ax, key in zip(axes.flat, keys, strict=False):
        x = ds[key].values.astype(float)
        ax.plot(x[ok], y[ok], ".", ms=3, alpha=0.6, color="C0")
        ax.set_xlabel(key, fontsize=8)
        ax.set_ylabel(metric, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(keys) :]:
        ax.set_visible(False)
    if not keys:
        axes.flat[0].set_visible(True)
        axes.flat[0].text(0.5, 0.5, "no numeric parameter varied", ha="center", va="center")
    return fig, axes


def warm_up_figures() -> None:
    """Draw a small figure with text to memory, as PNG and SVG, and forget it.

    What a process's first figure pays for once (matplotlib's import, its font cache, the
    fonts) is then paid: :func:`eltrack.campaign.run_campaign` calls this in a thread while
    its workers start, so that the report does not pay it.
    """
    fig, ax = subplots(figsize=(2.0, 2.0))
    ax.plot([0.0, 1.0], [0.0, 1.0], label="a")
    ax.set_title("a")
    ax.set_xlabel("a")
    ax.legend(loc="upper right")
    for fmt in ("png", "svg"):
        fig.savefig(io.BytesIO(), format=fmt)


def write_report(
    ds: xr.Dataset,
    campaign: Campaign,
    folder: str | Path,
    session: CampaignRun | None = None,
    client: Any = None,
    shared_folder: bool = False,
    check: Callable[[], None] | None = None,
) -> list[str]:
    """Write runs.csv, the summaries, the figures, and the worst run replayed in full.

    The replay goes to ``folder/worst_run/`` through :func:`eltrack.report.write_run`. With a
    ``client`` it runs on Dask workers, while this process draws the campaign's figures.
    Workers that see ``folder`` (``shared_folder``: the local cluster) write the replay's
    files themselves: the run is replayed once, and stays on its worker, which writes the data
    files; its figures are one task each, drawn from a thinned copy, on whichever worker is
    free. Otherwise one worker sends the run back. Without a client it runs here. Returns
    what it wrote, by name in ``folder`` (``"figures"`` for the distribution and sensitivity
    figures, which need a run that finished; ``"worst_run/"`` when a run could be replayed).
    If a replay task fails, its error is raised here and ``worst_run/`` may hold only the other
    tasks' files; running the command again rewrites them. ``check()``, called between the
    files, raises to stop (a Ctrl-C, see :func:`eltrack.campaign.run_campaign`): each file is
    whole, and running the command again writes the report anew.
    """
    if check is None:

        def check() -> None:
            pass

    folder = Path(folder)
    worst = worst_run(ds, campaign.spec.output.worst_metric)
    scenario = None if worst is None else campaign.scenario_for(worst).model_dump(mode="python")
    data = None  # the replay's data files and metrics, when workers write them themselves
    figures = []  # its figures, likewise
    future = None  # the replayed run, when a worker sends it back
    if worst is not None and client is not None:
        future = client.submit(replay_run, scenario, worst, pure=False)
        if shared_folder:
            # The full series (tens of megabytes) never leaves its worker; a figure task
            # elsewhere receives the thinned copy, which is what the figures plot anyway.
            # Absolute: a worker of the user's own cluster on this machine has its own
            # working directory.
            target = str(folder.absolute() / "worst_run")
            # The thinning first (it takes milliseconds), so that the figures can start on
            # another worker while this one writes the data files.
            thinned = client.submit(thin, future, pure=False, priority=1)
            data = client.submit(write_run, future, target, (), True, pure=False)
            figures = [
                client.submit(write_replay_figure, thinned, target, name, pure=False)
                for name in PAPER_FIGURES
            ]
    write_runs_csv(ds, folder / "runs.csv")
    check()
    write_summary(ds, folder, campaign, session, worst)
    written = ["runs.csv", "summary.md", "summary.csv"]
    if has_figures(ds):
        check()
        fig, _ = plot_metric_distributions(ds)
        save_figure(fig, folder, "metrics")
        check()
        fig, _ = plot_sensitivity(ds, campaign.spec.output.worst_metric)
        save_figure(fig, folder, "sensitivity")
        written.append("figures")
    else:
        # Not left from an earlier session of this folder beside a summary that says none.
        remove_figure(folder, "metrics")
        remove_figure(folder, "sensitivity")
    if worst is None:
        return written
    if data is not None:
        # Every task is awaited (the data task's result is the run's metrics).
        for fut in [*figures, data]:
            result_of(fut, check)
    else:
        check()
        replay = result_of(future, check) if future is not None else replay_run(scenario, worst)
        write_run(replay, folder / "worst_run")
    return [*written, "worst_run/"]

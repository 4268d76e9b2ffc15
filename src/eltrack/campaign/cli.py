"""The ``eltrack campaign`` command: progress bar, messages and exit codes around a campaign.

Kept apart from :mod:`eltrack.cli` so that the other commands do not import Dask.
"""

from __future__ import annotations

import logging
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

from ..interrupts import stop_requests
from ..scenario import ScenarioError, parse_overrides
from .report import summary_rows, write_runs_csv
from .run import check_scheduler_address, run_campaign
from .spec import Campaign, CampaignError, load_campaign
from .store import check_folder, finished_chunks, open_campaign

__all__ = ["run_campaign_command"]

EXIT_OK = 0
EXIT_INCOMPLETE = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class _RateColumn(ProgressColumn):
    """Runs per second over the recent chunks."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        return Text("" if speed is None else f"{speed:.3g} runs/s", style="progress.data.speed")


def _partial_runs_csv(out: Path, campaign: Campaign, write: bool = True) -> int:
    """Write runs.csv from the finished chunks of an unfinished campaign; the number of runs.

    With ``write=False`` only counted (the folder could not be written).
    """
    # Interrupted before the first chunk finished: there is nothing to tabulate yet.
    if not (out / "campaign.json").is_file() or not finished_chunks(out):
        return 0
    ds = open_campaign(out, campaign)
    if write:
        write_runs_csv(ds, out / "runs.csv")
    return int(ds.sizes["run"])


def _fail(err_console: Console, message: str) -> int:
    # Escaped: messages quote user input ("[index]", a path with brackets), not markup.
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    return EXIT_BAD_INPUT


def _cannot_connect(exc: OSError) -> bool:
    # distributed's own failures to reach a scheduler ("Timed out trying to connect", a
    # closed comm) carry no errno; what the system raised does (a full disk, a folder gone
    # read-only, a network file system timing out), and is reported as it is.
    return exc.errno is None


def run_campaign_command(
    spec: Path,
    out: Path,
    runs: int | None,
    set_: list[str],
    workers: int | None,
    scheduler: str | None,
    chunk_size: int | None,
    threads: int | None,
    console: Console,
    err_console: Console,
) -> int:
    """Load, run and report a campaign; returns the exit code.

    0: every run done (runs that stopped early are results, not errors); 1: chunks failed
    (rerun to retry them); 2: bad input (one line naming the problem); 130: interrupted
    (rerun to resume).
    """

    def fail(message: str) -> int:
        return _fail(err_console, message)

    if workers is not None and scheduler is not None:
        return fail("--workers sizes the local cluster; with --scheduler the cluster is yours")
    # Checked here rather than by the option parser, whose message takes a usage block.
    for option, value in (
        ("--workers", workers),
        ("--chunk-size", chunk_size),
        ("--threads", threads),
    ):
        if value is not None and value < 1:
            return fail(f"{option} {value}: must be at least 1")
    try:
        campaign = load_campaign(spec, runs, parse_overrides(set_))
        resuming = check_folder(out, campaign)
        if scheduler is not None:
            check_scheduler_address(scheduler)
    except (CampaignError, ScenarioError) as exc:
        return fail(str(exc))
    except KeyboardInterrupt:
        # Before the handler below is in place: nothing ran, nothing was written.
        err_console.print(
            "[bold yellow]interrupted[/] before the campaign started: nothing was run",
            highlight=False,
        )
        return EXIT_INTERRUPTED
    logging.getLogger("distributed").setLevel(logging.ERROR)
    logging.getLogger("tornado.application").setLevel(logging.NOTSET)
    # Ctrl-C and SIGTERM (a batch scheduler's kill, a closed terminal) take one path, at the
    # campaign's next safe point: cancel the chunks in flight, keep the finished ones, shut
    # the workers down (run_campaign, which asks). A second one raises at once.
    with stop_requests((signal.SIGINT, signal.SIGTERM)):
        return _run_command(
            campaign, out, resuming, workers, scheduler, chunk_size, threads, console, err_console
        )


def _run_command(
    campaign: Campaign,
    out: Path,
    resuming: bool,
    workers: int | None,
    scheduler: str | None,
    chunk_size: int | None,
    threads: int | None,
    console: Console,
    err_console: Console,
) -> int:
    def fail(message: str) -> int:
        return _fail(err_console, message)

    s = campaign.spec
    console.print(
        f"[bold]{escape(s.name)}[/]: {campaign.runs} runs of {escape(s.scenario)}, "
        f"{len(s.vary)} varied parameter{'s' if len(s.vary) != 1 else ''}, seed {s.seed}"
        + (f"; resuming {escape(str(out))}" if resuming else ""),
        highlight=False,
    )
    start = time.perf_counter()
    progress = Progress(
        TextColumn("{task.description:<26}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("runs"),
        _RateColumn(),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
        refresh_per_second=4,
    )
    task_id = None

    def update(done: int, total: int, phase: str) -> None:
        nonlocal task_id
        if task_id is None:
            task_id = progress.add_task(phase, total=total, completed=done)
        else:
            progress.update(task_id, completed=done, description=phase)

    try:
        with progress:
            result = run_campaign(
                campaign,
                out,
                workers=workers,
                scheduler=scheduler,
                chunk_size=chunk_size,
                threads=threads,
                progress=update,
            )
    except CampaignError as exc:
        return fail(str(exc))
    except OSError as exc:
        if scheduler is not None and _cannot_connect(exc):
            return fail(f"--scheduler {scheduler}: cannot connect ({exc})")
        # Every file goes through a temporary name, so what is there is whole; the chunks
        # finished are kept, and a rerun resumes from them.
        done = _partial_runs_csv(out, campaign, write=False)
        err_console.print(
            f"[bold red]error:[/] {escape(str(exc))}; the campaign in {escape(str(out))} "
            f"keeps the {done} of {campaign.runs} runs done: run the same command again to "
            "resume",
            highlight=False,
            soft_wrap=True,
        )
        return EXIT_INCOMPLETE
    except KeyboardInterrupt:
        try:
            done = _partial_runs_csv(out, campaign)
            where = f" ({escape(str(out))}/runs.csv)" if done else ""
        except KeyboardInterrupt:
            # Pressed again while the table of the runs done was written: counted only.
            done, where = _partial_runs_csv(out, campaign, write=False), ""
        err_console.print(
            f"[bold yellow]interrupted[/]: {done} of {campaign.runs} runs done{where}; "
            "run the same command again to resume",
            highlight=False,
        )
        return EXIT_INTERRUPTED
    total = time.perf_counter() - start
    ds = result.dataset
    # No run at all when every chunk failed: no table, the failures below say why.
    codes = ds["status_code"].values if "status_code" in ds else np.zeros(0, np.int64)
    if codes.size:
        console.print(_summary_table(ds, f"{s.name}: {ds.sizes['run']} runs"))
    compile_note = ""
    if result.compile_s:
        times = ", ".join(f"{t:.1f}" for t in result.compile_s.values())
        compile_note = f"; kernel compiled once per worker ({times} s)"
    console.print(
        f"{result.runs_done_now} runs in {total:.1f} s ({result.runs_skipped} found done), "
        f"{int((codes == 0).sum())} ok, {int((codes > 0).sum())} stopped early, "
        f"{int((codes < 0).sum())} invalid{compile_note}",
        highlight=False,
    )
    if result.failed_chunks:
        for line in result.failed_chunks:
            err_console.print(f"[bold red]chunk failed[/]: {escape(line)}", highlight=False)
        done = _partial_runs_csv(out, campaign)
        err_console.print(
            f"{len(result.failed_chunks)} chunks failed, {done} of {campaign.runs} runs done "
            f"({escape(str(out))}/runs.csv); run the same command again to retry",
            highlight=False,
        )
        return EXIT_INCOMPLETE
    if result.report:
        *first, last = result.report
        listed = f"{', '.join(first)} and {last}" if first else last
        console.print(f"wrote {escape(f'{out}/{listed}')}", highlight=False)
    return EXIT_OK


def _summary_table(ds: Any, title: str) -> Table:
    table = Table(title=title, header_style="bold")
    for col in ("metric", "median", "5 %", "95 %", "worst", "run"):
        table.add_column(col, justify="left" if col == "metric" else "right")
    for row in summary_rows(ds):
        if row["metric"] in ("rms_z1", "max_z1", "loop_gain_max", "lambda_tau_final"):
            table.add_row(
                row["metric"],
                *(
                    ("-" if row[k] is None else f"{row[k]:.4g}")
                    for k in ("median", "p05", "p95", "worst")
                ),
                "-" if row["worst_run"] is None else str(row["worst_run"]),
            )
    return table

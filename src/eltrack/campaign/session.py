"""What one session of a campaign did: the record :func:`eltrack.campaign.run_campaign` returns."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import xarray as xr

__all__ = ["CampaignRun", "Progress"]

Progress = Callable[[int, int, str], None]
"""``progress(runs_done, runs_total, phase)``, called as a campaign's chunks finish."""


@dataclass
class CampaignRun:
    """What :func:`eltrack.campaign.run_campaign` did, beyond the results.

    Attributes
    ----------
    dataset : xarray.Dataset
        Every finished run (this session's and earlier ones').
    runs_total, runs_skipped, runs_done_now : int
        Planned runs, runs found finished in the folder, runs simulated now.
    failed_chunks : list of str
        Chunks whose task failed (their runs are missing; a rerun retries them).
    compile_s : dict
        Compile time per worker process (``host:pid``) in this session.
    wall_s : float
        Time from start to the last chunk.
    workers : int
        Worker threads of the cluster.
    chunk_size : int
        Largest number of runs per chunk in this session (the last chunks are smaller).
    report : list of str
        What the report wrote in the folder (:func:`eltrack.campaign.report.write_report`);
        empty when it did not run (no folder, runs missing, chunks failed).
    """

    dataset: xr.Dataset
    runs_total: int
    runs_skipped: int
    runs_done_now: int
    failed_chunks: list[str]
    compile_s: dict[str, float]
    wall_s: float
    workers: int
    chunk_size: int
    report: list[str] = field(default_factory=list)

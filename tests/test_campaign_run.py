"""Campaigns on Dask: determinism across workers and chunks, the report, failing runs, the
folder's lock and damaged files.

The tests start real Dask LocalClusters (processes, one thread each) and keep horizons short.
"""

from __future__ import annotations

import json
import os
import re
import time

import numpy as np
import pytest
import xarray as xr
from campaign_specs import chunk_files, distributed, two_workers, write_spec
from rounding import assert_close
from typer.testing import CliRunner

from eltrack.campaign import (
    INVALID,
    CampaignError,
    load_campaign,
    open_campaign,
    run_campaign,
)
from eltrack.cli import app
from eltrack.experiment import run_scenario
from eltrack.metrics import METRIC_NAMES, compute_metrics
from eltrack.plots import PAPER_FIGURES, figures_for
from eltrack.status import OK


@pytest.fixture(scope="module")
def client():
    yield from two_workers()


def test_results_do_not_depend_on_workers_or_chunks(tmp_path, client):
    spec = write_spec(tmp_path, runs=10, extra="[output]\nseries_every = 250\n")
    campaign = load_campaign(spec)
    two = run_campaign(campaign, tmp_path / "two", client=client, chunk_size=3).dataset
    one_worker = distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40
    )
    with distributed.Client(one_worker) as c1:
        # One worker, five runs a chunk. (The parallel kernel against the serial one is
        # test_campaign_spec's run_chunk comparison: a cold compile of the parallel kernel in
        # this worker process would add some 20 s and prove nothing more here.)
        one = run_campaign(campaign, None, client=c1, chunk_size=5).dataset
    one_worker.close()
    assert list(two["run"].values) == list(range(10))
    # The same serial kernel in another process and other chunks: the same bits.
    for name in (*campaign.keys, "status_code", "status", "stop_time", *METRIC_NAMES, "p", "z1"):
        np.testing.assert_array_equal(one[name].values, two[name].values, err_msg=name)
    assert (two["status_code"].values == OK).all()
    # What the folder holds is what the call returned, and each run is the run simulate gives.
    reread = open_campaign(tmp_path / "two")
    xr.testing.assert_identical(reread, two)
    # And without a folder, the same Dataset.
    xr.testing.assert_identical(one, two)
    ds = run_scenario(campaign.scenario_for(6).with_overrides({"simulation.record_every": 250}))
    metrics = compute_metrics(ds)
    # The single-run driver: another compilation again.
    assert_close(two["rms_z1"].values[6], metrics["rms_z1"])
    for name in ("rms_z1_position", "rms_z1_heading"):
        # The per-unit RMS too, from the batch kernel's per-coordinate sums.
        assert_close(two[name].values[6], metrics[name], err_msg=name)
    assert_close(two["max_abs_tau"].values[6], metrics["max_abs_tau"])
    assert_close(two["z1"].values[6], ds["z1"].values)
    # The report: one row per run, summaries, figures and the replayed worst run.
    out = tmp_path / "two"
    rows = (out / "runs.csv").read_text().splitlines()
    assert len(rows) == 11 and rows[0].startswith("run,plant.mass_factor,controller.rbf.seed")
    assert {"rms_z1", "rms_z1_position", "rms_z1_heading"} <= set(rows[0].split(","))
    for name in ("summary.md", "summary.csv", "metrics.png", "metrics.svg", "sensitivity.png"):
        assert (out / name).is_file(), name
    worst = int(np.argmax(two["rms_z1"].values))
    replay = json.loads((out / "worst_run" / "metrics.json").read_text())
    # The replay is the single-run driver's, the row the batch kernel's (tests/rounding.py).
    assert_close(replay["rms_z1"], two["rms_z1"].values[worst])
    assert "| rms_z1 | 10 |" in (out / "summary.md").read_text()
    # The replay's files went out as one task each: every figure and the data file are there.
    written = {p.name for p in (out / "worst_run").iterdir()}
    with xr.open_dataset(out / "worst_run" / "results.nc") as replayed:
        names = figures_for(replayed)
    assert "fig1_trajectory" in names
    expected = {f"{name}.{fmt}" for name in names for fmt in ("png", "svg")}
    assert expected | {"results.nc", "metrics.json"} <= written


def test_the_report_replays_the_worst_run_once_for_all_its_files(tmp_path, client):
    campaign = load_campaign(write_spec(tmp_path, runs=2))
    with distributed.get_task_stream(client) as stream:
        run_campaign(campaign, tmp_path / "out", client=client)
    names = [task["key"].split("-")[0] for task in stream.data]
    # One replay; the data files beside it, one thinning, one task per figure.
    assert names.count("replay_run") == 1
    assert names.count("write_run") == 1 and names.count("thin") == 1
    assert names.count("write_replay_figure") == len(PAPER_FIGURES)
    worst = tmp_path / "out" / "worst_run"
    with xr.open_dataset(worst / "results.nc") as replayed:
        drawn = figures_for(replayed)
    assert {p.name for p in worst.iterdir()} == {"results.nc", "metrics.json"} | {
        f"{name}.{fmt}" for name in drawn for fmt in ("png", "svg")
    }
    # The data file holds every sample of the replayed run.
    sim = campaign.scenario.simulation
    with xr.open_dataset(worst / "results.nc") as ds:
        assert ds.sizes["time"] == round(sim.horizon / sim.dt) + 1
        assert ds.attrs["campaign_run"] in (0, 1)


def test_a_diverging_run_is_a_row_and_the_campaign_goes_on(tmp_path, client):
    extra = """
[[vary]]
key = "controller.K2"
distribution = "choice"
values = [27.0, 1e5]

[[vary]]
key = "plant.coriolis_factor"
distribution = "normal"
mean = 0.05
std = 0.1
"""
    campaign = load_campaign(write_spec(tmp_path, runs=16, extra=extra))
    result = run_campaign(campaign, tmp_path / "out", client=client)
    ds = result.dataset
    assert ds.sizes["run"] == 16 and not result.failed_chunks
    k2 = ds["controller.K2"].values
    coriolis = ds["plant.coriolis_factor"].values
    codes = ds["status_code"].values
    # A negative Coriolis factor is no valid scenario: the row says so.
    assert (codes[coriolis < 0] == INVALID).all() and (coriolis < 0).any()
    assert all("invalid: " in s and "coriolis_factor" in s for s in ds["status"].values[codes < 0])
    valid = coriolis >= 0
    stiff = valid & (k2 == 1e5)
    assert stiff.any() and (valid & (k2 == 27.0)).any()
    assert (codes[stiff] > OK).all()
    assert all(s.startswith("stopped at t = ") for s in ds["status"].values[stiff])
    assert (ds["stop_time"].values[stiff] < 1.0).all()
    assert (codes[valid & (k2 == 27.0)] == OK).all()
    rows = (tmp_path / "out" / "runs.csv").read_text().splitlines()
    assert len(rows) == 17
    assert result.report == ["runs.csv", "summary.md", "summary.csv", "figures", "worst_run/"]
    # The replayed run is the first that stopped, with the status its row gives.
    first = int(ds["run"].values[np.flatnonzero(codes > OK)[0]])
    replay = json.loads((tmp_path / "out" / "worst_run" / "metrics.json").read_text())
    assert replay["status"] == ds["status"].values[first]


def test_a_campaign_of_invalid_runs_reports_only_what_it_can(tmp_path, client):
    extra = """
[[vary]]
key = "plant.coriolis_factor"
distribution = "normal"
mean = -5.0
std = 0.1
"""
    result = run_campaign(load_campaign(write_spec(tmp_path, runs=4, extra=extra)), tmp_path / "o",
                          client=client)  # fmt: skip
    assert (result.dataset["status_code"].values == INVALID).all()
    # No run finished: no distribution to draw, no run to replay.
    assert result.report == ["runs.csv", "summary.md", "summary.csv"]
    assert not (tmp_path / "o" / "worst_run").exists()
    assert not (tmp_path / "o" / "metrics.png").exists()
    # The summary does not name figures that are not there, and says why.
    summary = (tmp_path / "o" / "summary.md").read_text()
    assert "metrics.png" not in summary and "No figures: no run reached the horizon" in summary


def test_workers_elsewhere_on_this_machine_write_into_the_campaign_folder(
    tmp_path, client, monkeypatch
):
    # A cluster of the user's own, its workers started in another folder: a relative --out
    # still means the command's folder, the replay's files included.
    monkeypatch.chdir(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    before = client.run(os.getcwd)
    client.run(os.chdir, str(elsewhere))
    try:
        result = run_campaign(load_campaign(write_spec(tmp_path, runs=4)), "out", client=client)
    finally:
        for cwd in set(before.values()):
            client.run(os.chdir, cwd)
    assert "worst_run/" in result.report
    assert (tmp_path / "out" / "worst_run" / "metrics.json").is_file()
    assert not (elsewhere / "out").exists()


def test_a_second_command_on_a_folder_in_use_stops_at_once(tmp_path, client):
    from eltrack.campaign.store import check_folder, folder_lock, write_manifest

    campaign = load_campaign(write_spec(tmp_path, runs=4))
    out = tmp_path / "out"
    out.mkdir()
    with folder_lock(out):
        # A lock file alone (a command stopped before its manifest) is no campaign of its own.
        assert not check_folder(out, campaign)
        write_manifest(out, campaign, {})
        with pytest.raises(CampaignError, match=f"pid {os.getpid()} on .* is running on this"):
            run_campaign(campaign, out, client=client)
        # Before any cluster: a scheduler nobody answers at would take its 30 s time-out.
        start = time.monotonic()
        with pytest.raises(CampaignError, match="is running on this folder"):
            run_campaign(campaign, out, scheduler="tcp://127.0.0.1:1")
        assert time.monotonic() - start < 5.0
        assert not (out / "chunks").exists()
    # A campaign that never started leaves no folder it made behind.
    with pytest.raises(CampaignError, match="scheduler nohost"):
        run_campaign(campaign, tmp_path / "never", scheduler="nohost")
    assert not (tmp_path / "never").exists()
    # Once the first command is done, the folder is free, and a finished campaign leaves no
    # lock file behind.
    assert run_campaign(campaign, out, client=client).runs_done_now == 4
    assert not (out / ".lock").exists()


def test_a_damaged_chunk_file_is_named(tmp_path, client):
    campaign = load_campaign(write_spec(tmp_path, runs=8))
    out = tmp_path / "out"
    run_campaign(campaign, out, client=client, report=False)
    damaged = out / "chunks" / chunk_files(out)[1]
    damaged.write_bytes(damaged.read_bytes()[:2000])
    with pytest.raises(CampaignError, match=f"{re.escape(str(damaged))}: unreadable chunk file"):
        run_campaign(load_campaign(write_spec(tmp_path, runs=12)), out, client=client, report=False)
    # Nor does a failed one.
    assert not (out / ".lock").exists()
    damaged.write_bytes(b"")
    result = CliRunner().invoke(app, ["campaign", str(write_spec(tmp_path)), "--out", str(out)])
    assert result.exit_code == 2 and "unreadable chunk file" in result.output, result.output
    damaged.unlink()
    first, last = (int(x) for x in damaged.stem.removeprefix("runs-").split("-"))
    again = run_campaign(campaign, out, client=client, report=False)
    assert again.runs_done_now == last - first + 1 and again.dataset.sizes["run"] == 8

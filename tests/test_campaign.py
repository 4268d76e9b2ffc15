"""Campaigns: sampling, determinism across workers and chunks, resume after kill -9, bad specs.

The tests start real Dask LocalClusters (processes, one thread each) and keep horizons short.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import dask
import numpy as np
import pytest
import xarray as xr
from scipy import stats
from typer.testing import CliRunner

from eltrack.campaign import (
    INVALID,
    CampaignError,
    _plan_chunks,
    load_campaign,
    open_campaign,
    run_campaign,
)
from eltrack.campaign_report import write_runs_csv
from eltrack.cli import app
from eltrack.controllers.base import OK
from eltrack.experiment import run_scenario
from eltrack.metrics import METRIC_NAMES, compute_metrics
from eltrack.plots import PAPER_FIGURES

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
ELTRACK = [sys.executable, "-m", "eltrack.cli"]

SPEC = """
name = "test"
scenario = "paper_usv"
runs = {runs}
seed = 7
chunk_size = 4

[set]
"simulation.horizon" = {horizon}

[[vary]]
key = "plant.mass_factor"
distribution = "uniform"
low = 0.8
high = 1.2

[[vary]]
key = "controller.rbf.seed"
distribution = "integer"
low = 0
high = 1000
{extra}
"""


def _spec(folder: Path, runs: int = 12, horizon: float = 1.0, extra: str = "") -> Path:
    path = folder / "spec.toml"
    path.write_text(SPEC.format(runs=runs, horizon=horizon, extra=extra))
    return path


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40
    )
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


# --- the spec and its sampling (no cluster) ---------------------------------------------


DISTRIBUTIONS = """
[[vary]]
key = "plant.damping_factor"
distribution = "normal"
mean = 1.0
std = 0.1

[[vary]]
key = "controller.gamma_tau"
distribution = "log-uniform"
low = 1e-4
high = 1e-2

[[vary]]
key = "controller.K2"
distribution = "choice"
values = [20.0, 27.0, 35.0]
weights = [1.0, 2.0, 1.0]

[[vary]]
key = "plant.disturbance.sin_amplitude[0]"
distribution = "grid"
values = [0.0, 0.5]

[[vary]]
key = "controller.sigma"
distribution = "grid"
values = [0.2, 0.35, 0.5]
"""


def test_sampled_parameters_follow_their_distributions(tmp_path):
    n = 3000
    campaign = load_campaign(_spec(tmp_path, runs=n, extra=DISTRIBUTIONS))
    draws = [campaign.parameters(i) for i in range(n)]

    def column(key):
        return np.array([d[key] for d in draws])

    mass = column("plant.mass_factor")
    assert stats.kstest(mass, stats.uniform(0.8, 0.4).cdf).pvalue > 1e-3
    assert mass.min() >= 0.8 and mass.max() < 1.2
    damping = column("plant.damping_factor")
    assert stats.kstest(damping, stats.norm(1.0, 0.1).cdf).pvalue > 1e-3
    # The sample mean and standard deviation within 5 standard errors.
    assert abs(damping.mean() - 1.0) < 5 * 0.1 / math.sqrt(n)
    assert abs(damping.std() - 0.1) < 5 * 0.1 / math.sqrt(2 * n)
    gamma = np.log(column("controller.gamma_tau"))
    assert stats.kstest(gamma, stats.uniform(math.log(1e-4), math.log(100.0)).cdf).pvalue > 1e-3
    seeds = column("controller.rbf.seed")
    assert seeds.dtype.kind == "i" and seeds.min() >= 0 and seeds.max() <= 1000
    assert abs(seeds.mean() - 500.0) < 5 * math.sqrt((1001**2 - 1) / 12 / n)
    k2 = column("controller.K2")
    for value, p in ((20.0, 0.25), (27.0, 0.5), (35.0, 0.25)):
        share = np.mean(k2 == value)
        assert abs(share - p) < 5 * math.sqrt(p * (1 - p) / n), value
    # The grid cycles through its Cartesian product, the first key slowest.
    grid = [(d["plant.disturbance.sin_amplitude[0]"], d["controller.sigma"]) for d in draws[:7]]
    assert grid == [
        (0.0, 0.2),
        (0.0, 0.35),
        (0.0, 0.5),
        (0.5, 0.2),
        (0.5, 0.35),
        (0.5, 0.5),
        (0.0, 0.2),
    ]
    assert campaign.grid_points == 6


def test_a_run_depends_on_the_seed_and_its_index_only(tmp_path):
    small = load_campaign(_spec(tmp_path, runs=5))
    large = load_campaign(_spec(tmp_path, runs=500))
    assert [small.parameters(i) for i in range(5)] == [large.parameters(i) for i in range(5)]
    assert large.parameters(499) == large.parameters(499)
    assert small.parameters(0) != small.parameters(1)
    # A list entry becomes an override of the whole list, the other entries kept.
    indexed = load_campaign(
        _spec(tmp_path, extra=DISTRIBUTIONS.replace("sin_amplitude[0]", "sin_amplitude[2]"))
    )
    sc = indexed.scenario_for(3)
    assert sc.plant.disturbance.sin_amplitude == [0.5, 0.0, 0.5]


BAD_SPECS = [
    ("runs = 12", "runs = 0", "runs"),
    ('distribution = "uniform"', 'distribution = "triangular"', "unknown distribution"),
    ('key = "plant.mass_factor"', 'key = "plant.mas_factor"', "plant.mas_factor"),
    ("low = 0.8", "low = 1.3", "low < high"),
    ('distribution = "integer"', 'distribution = "uniform"', "is an integer"),
    ('scenario = "paper_usv"', 'scenario = "no_such_scenario"', "no_such_scenario"),
    ("seed = 7", "seed = 7\ncolour = 3", "colour: unknown key"),
    ('"simulation.horizon" = 1.0', '"simulation.horizon" = -1.0', "simulation.horizon"),
    (
        '"simulation.horizon" = 1.0',
        '"simulation.horizon" = 1.0\n"plant.mass_factor" = 5.0',
        "set: plant.mass_factor: the campaign varies this key",
    ),
    (
        '[[vary]]\nkey = "controller.rbf.seed"',
        '[[vary]]\nkey = "plant.parameters"\ndistribution = "choice"\n'
        'values = ["cybership2", "nonexistent"]\n\n[[vary]]\nkey = "controller.rbf.seed"',
        "vary[1] (plant.parameters): value 'nonexistent': unknown ship parameter set",
    ),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD_SPECS)
def test_a_malformed_spec_exits_2_naming_the_problem(tmp_path, old, new, message):
    path = _spec(tmp_path)
    path.write_text(path.read_text().replace(old, new, 1))
    with pytest.raises(CampaignError, match=re.escape(message)):
        load_campaign(path)
    result = CliRunner().invoke(app, ["campaign", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert message in result.output
    assert not (tmp_path / "o").exists()


def test_a_bad_folder_scheduler_or_run_count_exits_2(tmp_path):
    spec = _spec(tmp_path)
    (tmp_path / "afile").write_text("")
    for out, message in [
        (tmp_path / "afile" / "sub", "afile is not a folder"),
        (Path("/proc/eltrack-test"), "cannot write there"),
    ]:
        result = CliRunner().invoke(app, ["campaign", str(spec), "--out", str(out)])
        assert result.exit_code == 2 and message in result.output, result.output
    before = dask.config.get("scheduler", None)
    result = CliRunner().invoke(
        app, ["campaign", str(spec), "--out", str(tmp_path / "o"), "--scheduler", "nohost"]
    )
    assert result.exit_code == 2 and "scheduler nohost:" in result.output, result.output
    assert dask.config.get("scheduler", None) == before
    # Checked before anything is printed or connected: one line, naming the problem.
    with socket.socket() as probe:  # a port nothing listens at once this closes
        probe.bind(("127.0.0.1", 0))
        closed = f"tcp://127.0.0.1:{probe.getsockname()[1]}"
    for address, reason in [
        ("nohost", "missing port number"),
        ("foo://x:1", "unknown address"),
        (closed, "cannot connect (Connection refused)"),
    ]:
        result = CliRunner().invoke(
            app, ["campaign", str(spec), "--out", str(tmp_path / "o"), "--scheduler", address]
        )
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert result.exit_code == 2 and len(lines) == 1 and reason in lines[0], result.output
    # Something that accepts and says nothing (a dashboard's HTTP port): distributed's client
    # would wait on it for ever.
    from eltrack.campaign import check_scheduler_address

    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        with pytest.raises(
            CampaignError, match=r"not a dask scheduler \(no handshake within 0.2 s\)"
        ):
            check_scheduler_address(address, timeout=0.2)
    # The spec's own count is checked even when --runs replaces it.
    spec.write_text(spec.read_text().replace("runs = 12", "runs = 0"))
    with pytest.raises(CampaignError, match="runs: Input should be greater than or equal to 1"):
        load_campaign(spec, runs=2)
    result = CliRunner().invoke(app, ["campaign", str(tmp_path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "is a folder, not a campaign spec" in result.output
    assert not (tmp_path / "o").exists()


def test_bad_toml_and_bad_command_line_exit_2(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("runs = [1,\n")
    result = CliRunner().invoke(app, ["campaign", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "malformed TOML" in result.output
    spec = _spec(tmp_path)
    result = CliRunner().invoke(
        app, ["campaign", str(spec), "--out", str(tmp_path / "o"), "--set", "plant.mass_factor=1"]
    )
    assert result.exit_code == 2 and "varies this key" in result.output
    for option, message in [
        ("--workers", "--workers 0: must be at least 1"),
        ("--runs", "--runs 0: needs at least one run"),
        ("--chunk-size", "--chunk-size 0: must be at least 1"),
        ("--threads", "--threads 0: must be at least 1"),
    ]:
        result = CliRunner().invoke(
            app, ["campaign", str(spec), "--out", str(tmp_path / "o"), option, "0"]
        )
        assert result.exit_code == 2 and result.output.strip() == f"error: {message}"


def test_a_ctrl_c_while_the_spec_is_read_says_nothing_ran(tmp_path, monkeypatch):
    from eltrack import campaign_cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(campaign_cli, "load_campaign", interrupted)
    out = tmp_path / "o"
    result = CliRunner().invoke(app, ["campaign", str(_spec(tmp_path)), "--out", str(out)])
    assert result.exit_code == 130
    assert "interrupted before the campaign started: nothing was run" in result.output
    assert not out.exists()


def test_no_fork_server_means_spawned_workers_not_an_error(tmp_path, monkeypatch):
    import multiprocessing.forkserver

    from eltrack.forkserver import start_forkserver

    def refuse():
        raise OSError("AF_UNIX path too long")

    monkeypatch.setattr(multiprocessing.forkserver, "ensure_running", refuse)
    assert start_forkserver() is False
    # From the command, in a temporary folder too deep for a Unix socket's path: bad input
    # still gets its one line and exit status 2.
    deep = tmp_path / ("d" * 120)
    deep.mkdir()
    env = {**os.environ, "TMPDIR": str(deep)}
    out = subprocess.run(
        [*ELTRACK, "campaign", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
    )
    assert out.returncode == 2, out.stderr
    assert "file not found" in out.stderr and "Traceback" not in out.stderr


# --- running on Dask --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pending", "size", "slots"),
    [(range(1000), 25, 2), ([i for i in range(300) if i % 70], 10, 4), (range(7), 100, 2)],
)
def test_chunks_cover_the_pending_runs_once_and_shrink_toward_the_end(pending, size, slots):
    pending = list(pending)
    chunks = _plan_chunks(pending, size, slots)
    assert [i for c in chunks for i in c] == pending
    assert all(c == list(range(c[0], c[0] + len(c))) for c in chunks)
    sizes = [len(c) for c in chunks]
    assert max(sizes) <= size
    # Guided: no chunk takes more than a (2 * slots)-th of what is left from it on, and none is
    # cut below an eighth of the size unless its block of consecutive runs ends there.
    left = len(pending)
    for c in chunks:
        assert len(c) <= max(math.ceil(size / 8), math.ceil(left / (2 * slots)))
        ends_block = c[-1] + 1 not in pending
        assert len(c) >= math.ceil(size / 8) or ends_block or len(c) == left
        left -= len(c)


def test_results_do_not_depend_on_workers_or_chunks(tmp_path, client):
    spec = _spec(tmp_path, runs=10, extra="[output]\nseries_every = 250\n")
    campaign = load_campaign(spec)
    two = run_campaign(campaign, tmp_path / "two", client=client, chunk_size=3).dataset
    one_worker = distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40
    )
    with distributed.Client(one_worker) as c1:
        # One worker, five runs a chunk, the parallel kernel on two threads.
        one = run_campaign(campaign, None, client=c1, chunk_size=5, threads=2).dataset
    one_worker.close()
    assert list(two["run"].values) == list(range(10))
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
    assert two["rms_z1"].values[6] == metrics["rms_z1"]
    assert list(two["max_abs_tau"].values[6]) == metrics["max_abs_tau"]
    np.testing.assert_array_equal(two["z1"].values[6], ds["z1"].values)
    # The report: one row per run, summaries, figures and the replayed worst run.
    out = tmp_path / "two"
    rows = (out / "runs.csv").read_text().splitlines()
    assert len(rows) == 11 and rows[0].startswith("run,plant.mass_factor,controller.rbf.seed")
    for name in ("summary.md", "summary.csv", "metrics.png", "metrics.svg", "sensitivity.png"):
        assert (out / name).is_file(), name
    worst = int(np.argmax(two["rms_z1"].values))
    replay = json.loads((out / "worst_run" / "metrics.json").read_text())
    assert replay["rms_z1"] == two["rms_z1"].values[worst]
    assert "| rms_z1 | 10 |" in (out / "summary.md").read_text()
    # The replay's files went out as one task each: every figure and the data file are there.
    written = {p.name for p in (out / "worst_run").iterdir()}
    expected = {f"{name}.{fmt}" for name in PAPER_FIGURES for fmt in ("png", "svg")}
    assert expected | {"results.nc", "metrics.json"} <= written


def test_the_report_replays_the_worst_run_once_for_all_its_files(tmp_path, client):
    campaign = load_campaign(_spec(tmp_path, runs=2))
    with distributed.get_task_stream(client) as stream:
        run_campaign(campaign, tmp_path / "out", client=client)
    names = [task["key"].split("-")[0] for task in stream.data]
    # One replay; the data files beside it, one thinning, one task per figure.
    assert names.count("replay_run") == 1
    assert names.count("write_run") == 1 and names.count("thin") == 1
    assert names.count("write_replay_figure") == len(PAPER_FIGURES)
    worst = tmp_path / "out" / "worst_run"
    assert {p.name for p in worst.iterdir()} == {"results.nc", "metrics.json"} | {
        f"{name}.{fmt}" for name in PAPER_FIGURES for fmt in ("png", "svg")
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
    campaign = load_campaign(_spec(tmp_path, runs=16, extra=extra))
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


def _start(spec: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [*ELTRACK, "campaign", str(spec), "--out", str(out), "--workers", "2"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _chunk_files(out: Path) -> list[str]:
    folder = out / "chunks"
    return sorted(p.name for p in folder.glob("runs-*.npz")) if folder.is_dir() else []


def _wait_for_more_chunks(proc: subprocess.Popen, out: Path, than: int) -> None:
    # Generous: on a loaded machine with an empty numba cache each worker compiles first.
    deadline = time.monotonic() + 300
    while len(_chunk_files(out)) <= than:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "no new chunk within 300 s"
        time.sleep(0.005)


def test_a_ctrl_c_lost_in_a_finalizer_still_stops_run_campaign(tmp_path, client):
    # The interrupt lands in a finalizer (as in distributed's Future.__del__) while the
    # campaign waits for chunks: run_campaign must still end in a KeyboardInterrupt.
    class Finalized:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):
                pass

    phases = []

    def progress(done: int, total: int, phase: str) -> None:
        phases.append(phase)
        if phase == "simulating" and phases.count("simulating") == 1:
            Finalized()

    campaign = load_campaign(_spec(tmp_path, runs=12, horizon=2.0))
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_campaign(campaign, None, client=client, chunk_size=1, progress=progress)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert phases.count("simulating") < 12


def test_resume_after_interrupts_loses_and_repeats_nothing(tmp_path, client):
    spec = _spec(tmp_path, runs=40, horizon=8.0)
    spec.write_text(spec.read_text().replace("chunk_size = 4", "chunk_size = 2"))
    out = tmp_path / "out"

    # Ctrl-C (SIGINT to the whole command, as a terminal sends it): a clean stop.
    proc = _start(spec, out)
    _wait_for_more_chunks(proc, out, 0)
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=300) == 130
    stderr = proc.stderr.read()
    # The command's one line; the workers, which got the signal too, print nothing.
    assert "interrupted" in stderr and "Traceback" not in stderr, stderr
    after_ctrl_c = _chunk_files(out)
    rows = (out / "runs.csv").read_text().splitlines()
    assert len(rows) - 1 == 2 * len(after_ctrl_c) < 40

    # kill -9 of the whole command (the CLI and its cluster's processes): nothing runs on.
    proc = _start(spec, out)
    _wait_for_more_chunks(proc, out, len(after_ctrl_c))
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_at_kill = _chunk_files(out)
    assert set(after_ctrl_c) < set(done_at_kill)
    assert len(done_at_kill) < 20
    stamps = {name: (out / "chunks" / name).stat().st_mtime_ns for name in done_at_kill}

    rerun = subprocess.run(
        [*ELTRACK, "campaign", str(spec), "--out", str(out), "--workers", "2"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert rerun.returncode == 0, rerun.stderr
    assert "resuming" in rerun.stdout
    assert f"({2 * len(done_at_kill)} found done)" in " ".join(rerun.stdout.split())
    # Finished chunks were kept as they were, not redone.
    assert {name: (out / "chunks" / name).stat().st_mtime_ns for name in done_at_kill} == stamps
    rows = (out / "runs.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(40))

    reference = run_campaign(load_campaign(spec), None, client=client, report=False)
    write_runs_csv(reference.dataset, tmp_path / "reference.csv")
    assert (out / "runs.csv").read_text() == (tmp_path / "reference.csv").read_text()

    # The same folder refuses another campaign.
    other = CliRunner().invoke(
        app, ["campaign", str(spec), "--out", str(out), "--set", "controller.sigma=0.3"]
    )
    assert other.exit_code == 2, other.output
    assert (
        "holds another campaign (scenario differs: controller.sigma = 0.35 there, 0.3 here)"
        in " ".join(other.output.split())
    )


def test_the_command_runs_on_an_existing_scheduler(tmp_path, client):
    spec = _spec(tmp_path, runs=6)
    out = tmp_path / "out"
    address = client.scheduler.address
    result = CliRunner().invoke(
        app, ["campaign", str(spec), "--out", str(out), "--scheduler", address]
    )
    assert result.exit_code == 0, result.output
    ds = open_campaign(out)
    assert list(ds["run"].values) == list(range(6)) and (ds["status_code"].values == OK).all()
    direct = run_campaign(load_campaign(spec), None, client=client, report=False).dataset
    np.testing.assert_array_equal(ds["rms_z1"].values, direct["rms_z1"].values)
    assert (out / "worst_run" / "metrics.json").is_file()
    bad = CliRunner().invoke(
        app, ["campaign", str(spec), "--out", str(out), "--scheduler", address, "--workers", "2"]
    )
    assert bad.exit_code == 2 and "--workers" in bad.output


def test_a_full_disk_ends_the_command_with_one_line_and_keeps_the_runs_done(
    tmp_path, client, monkeypatch
):
    # The disk fills after the first chunk's file (its size the campaign's choice): one
    # line (not a traceback, nor "cannot connect" for the scheduler given), no temporary
    # file left, and a rerun resumes.
    import errno

    spec = _spec(tmp_path, runs=6)
    out = tmp_path / "out"
    address = client.scheduler.address
    savez = np.savez
    calls = []

    def filling(*args, **kwargs):
        calls.append(None)
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, "No space left on device")
        savez(*args, **kwargs)

    monkeypatch.setattr(np, "savez", filling)
    args = ["campaign", str(spec), "--out", str(out), "--scheduler", address, "--chunk-size", "2"]
    result = CliRunner().invoke(app, args)
    text = " ".join(result.output.split())
    assert result.exit_code == 1, result.output
    assert f"error: [Errno {errno.ENOSPC}] No space left on device; the campaign in {out}" in text
    from eltrack.campaign import _finished_chunks

    kept = sum(last - first + 1 for first, last, _ in _finished_chunks(out))
    assert kept >= 1 and f"keeps the {kept} of 6 runs done: run the same command again" in text
    assert "Traceback" not in text and "cannot connect" not in text
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    monkeypatch.setattr(np, "savez", savez)
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0, again.output
    assert list(open_campaign(out)["run"].values) == list(range(6))


def test_interrupt_before_any_chunk_leaves_no_table(tmp_path):
    # Ctrl-C while the workers still compile: the folder has its manifest but no chunk; the
    # interrupt path must report 0 runs and write no runs.csv rather than fail on no data.
    from eltrack.campaign import _write_manifest
    from eltrack.campaign_cli import _partial_runs_csv

    campaign = load_campaign(_spec(tmp_path))
    out = tmp_path / "out"
    out.mkdir()
    _write_manifest(out, campaign, {})
    assert _partial_runs_csv(out, campaign) == 0
    assert not (out / "runs.csv").exists()


# --- a user's model that raises -------------------------------------------------------------

RAISING_MODULE = """
import numpy as np

from eltrack_example_user_plant import coriolis, disturbance, inertia, gravity as _gravity


def gravity(p):
    # A model valid for theta up to 0.7 rad only (a table that ends there, say).
    if p[0] > 0.7:
        raise RuntimeError(f"theta beyond the table: {p[0]:.3f}")
    return _gravity(p)
"""

RAISING_SPEC = """
name = "raising"
scenario = "{scenario}"
runs = 4
seed = 3
[set]
"simulation.horizon" = 3.0
"simulation.late_start" = 1.0
"controller.rbf.nodes" = 10
[[vary]]
key = "reference.amplitude[0]"
distribution = "grid"
values = [0.1, 0.6]
"""


def test_a_model_that_raises_is_a_row_of_its_own(tmp_path, monkeypatch):
    # The chunk's batch call cannot say which run raised: each then runs alone, and only the
    # run whose model raised is a stopped row; the others are what `eltrack run` gives.
    from eltrack.campaign import ChunkTask, run_chunk
    from eltrack.controllers.base import MODEL_RAISED

    (tmp_path / "eltrack_example_user_plant.py").write_text(
        (ROOT / "examples/user_plant.py").read_text()
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    module = tmp_path / "raising.py"
    module.write_text(RAISING_MODULE)
    scenario = tmp_path / "raising.toml"
    scenario.write_text(
        (ROOT / "examples/user_plant.toml").read_text().replace('"user_plant.py"', f'"{module}"')
    )
    spec = tmp_path / "spec.toml"
    spec.write_text(RAISING_SPEC.format(scenario=scenario))
    campaign = load_campaign(spec)
    base = campaign.scenario.model_dump(mode="python")
    runs = tuple((i, campaign.overrides(i)) for i in range(campaign.runs))
    serial = run_chunk(ChunkTask(scenario=base, runs=runs, series_every=10, threads=1))
    threaded = run_chunk(ChunkTask(scenario=base, runs=runs, series_every=10, threads=2))
    xr.testing.assert_identical(serial.drop_attrs(), threaded.drop_attrs())
    codes = serial["status_code"].values
    # Grid point 1 (amplitude 0.6 around 0.3 rad) passes 0.7 rad; point 0 never does.
    assert list(codes) == [OK, MODEL_RAISED, OK, MODEL_RAISED]
    for i in range(campaign.runs):
        alone = run_scenario(campaign.scenario_for(i))
        row = serial.sel(run=i)
        assert str(row["status"].values) == alone.attrs["status"]
        assert float(row["rms_z1"]) == compute_metrics(alone)["rms_z1"]
    assert "a model raised in the RK4 step to t = " in str(serial["status"].values[1])
    assert ": RuntimeError: theta beyond the table" in str(serial["status"].values[1])
    assert 0.0 < float(serial["stop_time"].values[1]) < 3.0


def test_a_campaign_whose_every_chunk_failed_says_why(tmp_path, monkeypatch):
    # No run came back (say the workers cannot read the plant's module): the command lists
    # the failures and exits 1, with no table of runs it does not have.
    from eltrack import campaign_cli
    from eltrack.campaign import CampaignRun, _combine

    def every_chunk_failed(campaign, out, **kwargs):
        return CampaignRun(
            dataset=_combine([], campaign),
            runs_total=campaign.runs,
            runs_skipped=0,
            runs_done_now=0,
            failed_chunks=["runs 0-11: ScenarioError: plant.module: file not found: x.py"],
            compile_s={},
            wall_s=1.0,
            workers=2,
            chunk_size=4,
        )

    monkeypatch.setattr(campaign_cli, "run_campaign", every_chunk_failed)
    result = CliRunner().invoke(
        app, ["campaign", str(_spec(tmp_path)), "--out", str(tmp_path / "o")]
    )
    text = result.output
    assert result.exit_code == 1, text
    assert "chunk failed: runs 0-11: ScenarioError: plant.module: file not found" in text
    assert "0 runs in" in text and "Traceback" not in text and "median" not in text


def test_a_campaign_of_invalid_runs_reports_only_what_it_can(tmp_path, client):
    extra = """
[[vary]]
key = "plant.coriolis_factor"
distribution = "normal"
mean = -5.0
std = 0.1
"""
    result = run_campaign(load_campaign(_spec(tmp_path, runs=4, extra=extra)), tmp_path / "o",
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
        result = run_campaign(load_campaign(_spec(tmp_path, runs=4)), "out", client=client)
    finally:
        for cwd in set(before.values()):
            client.run(os.chdir, cwd)
    assert "worst_run/" in result.report
    assert (tmp_path / "out" / "worst_run" / "metrics.json").is_file()
    assert not (elsewhere / "out").exists()


def test_a_user_module_is_named_absolutely_and_its_content_fixes_the_campaign(
    tmp_path, monkeypatch
):
    from eltrack.campaign import _write_manifest, check_folder

    monkeypatch.chdir(tmp_path)
    (tmp_path / "eltrack_example_user_plant.py").write_text(
        (ROOT / "examples/user_plant.py").read_text()
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    Path("raising.py").write_text(RAISING_MODULE)
    Path("raising.toml").write_text(
        (ROOT / "examples/user_plant.toml").read_text().replace('"user_plant.py"', '"raising.py"')
    )
    Path("spec.toml").write_text(RAISING_SPEC.format(scenario="raising.toml"))
    campaign = load_campaign("spec.toml")
    # The workers may have another working directory: they get the file's absolute path.
    assert campaign.scenario.plant.module == str(tmp_path / "raising.py")
    (tmp_path / "out").mkdir()
    _write_manifest(tmp_path / "out", campaign, {})
    assert check_folder("out", load_campaign("spec.toml"))
    # The same spec over an edited model is another campaign: no resume into its folder.
    Path("raising.py").write_text(RAISING_MODULE.replace("0.7", "0.8"))
    with pytest.raises(CampaignError, match="the file that plant.module names has changed"):
        check_folder("out", load_campaign("spec.toml"))


def test_overlapping_chunk_files_are_refused_by_name(tmp_path):
    from eltrack.campaign import _finished_chunks

    chunks = tmp_path / "chunks"
    chunks.mkdir()
    for name in ("runs-0000000-0000003.npz", "runs-0000004-0000007.npz"):
        (chunks / name).touch()
    assert [(a, b) for a, b, _ in _finished_chunks(tmp_path)] == [(0, 3), (4, 7)]
    (chunks / "runs-0000006-0000009.npz").touch()
    with pytest.raises(CampaignError, match=r"runs-0000006-0000009.npz and .*runs-0000004-0000007"):
        _finished_chunks(tmp_path)


def test_a_second_command_on_a_folder_in_use_stops_at_once(tmp_path, client):
    from eltrack.campaign import _folder_lock, _write_manifest, check_folder

    campaign = load_campaign(_spec(tmp_path, runs=4))
    out = tmp_path / "out"
    out.mkdir()
    with _folder_lock(out):
        # A lock file alone (a command stopped before its manifest) is no campaign of its own.
        assert not check_folder(out, campaign)
        _write_manifest(out, campaign, {})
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
    # Once the first command is done, the folder is free.
    assert run_campaign(campaign, out, client=client).runs_done_now == 4


def test_a_damaged_chunk_file_is_named(tmp_path, client):
    campaign = load_campaign(_spec(tmp_path, runs=8))
    out = tmp_path / "out"
    run_campaign(campaign, out, client=client, report=False)
    damaged = out / "chunks" / _chunk_files(out)[1]
    damaged.write_bytes(damaged.read_bytes()[:2000])
    with pytest.raises(CampaignError, match=f"{re.escape(str(damaged))}: unreadable chunk file"):
        run_campaign(load_campaign(_spec(tmp_path, runs=12)), out, client=client, report=False)
    damaged.write_bytes(b"")
    result = CliRunner().invoke(app, ["campaign", str(_spec(tmp_path)), "--out", str(out)])
    assert result.exit_code == 2 and "unreadable chunk file" in result.output, result.output
    damaged.unlink()
    first, last = (int(x) for x in damaged.stem.removeprefix("runs-").split("-"))
    again = run_campaign(campaign, out, client=client, report=False)
    assert again.runs_done_now == last - first + 1 and again.dataset.sizes["run"] == 8


def test_files_a_varied_value_names_are_absolute_and_in_the_fingerprint(tmp_path, monkeypatch):
    # A choice of ship parameter files, named relative to the working directory: each run is
    # given the file absolutely (a worker of a cluster of the user's own works elsewhere),
    # and an edited file is another campaign (resuming would mix old and new runs).
    import shutil

    import eltrack

    ships = tmp_path / "ships"
    ships.mkdir()
    shipped = Path(eltrack.__file__).parent / "plants" / "data" / "cybership2.toml"
    for name in ("a.toml", "b.toml"):
        shutil.copy(shipped, ships / name)
    monkeypatch.chdir(tmp_path)
    extra = '[[vary]]\nkey = "plant.parameters"\ndistribution = "choice"\n'
    extra += 'values = ["ships/a.toml", "ships/b.toml"]\n'
    spec = _spec(tmp_path, extra=extra)
    campaign = load_campaign(spec)
    drawn = {campaign.parameters(i)["plant.parameters"] for i in range(campaign.runs)}
    assert drawn == {"ships/a.toml", "ships/b.toml"}  # runs.csv keeps what the spec says
    given = {campaign.overrides(i)["plant.parameters"] for i in range(campaign.runs)}
    assert given == {str(ships / "a.toml"), str(ships / "b.toml")}
    before = campaign.fingerprint()["files"]
    assert set(before) == {"plant.parameters = ships/a.toml", "plant.parameters = ships/b.toml"}
    text = (ships / "b.toml").read_text()
    (ships / "b.toml").write_text(text.replace("23.8", "60.0", 1))
    after = load_campaign(spec).fingerprint()["files"]
    assert after["plant.parameters = ships/a.toml"] == before["plant.parameters = ships/a.toml"]
    assert after["plant.parameters = ships/b.toml"] != before["plant.parameters = ships/b.toml"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        # One entry, one spelling: [01] would be varied beside [1] and reported as used.
        ('[[vary]]\nkey = "plant.initial_position[01]"\ndistribution = "uniform"\n'
         "low = 0.0\nhigh = 1.0\n", "expected a dotted key"),
        ('[[vary]]\nkey = "plant.damping_factor"\ndistribution = "uniform"\n'
         "low = -1e308\nhigh = 1e308\n", "high - low must be a finite number"),
        ('[[vary]]\nkey = "controller.sigma"\ndistribution = "choice"\n'
         "values = [0.1, 0.2]\nweights = [1e308, 1e308]\n", "a positive sum"),
        # A range reaching outside what the key accepts, found before anything runs.
        ('[[vary]]\nkey = "controller.rbf.nodes"\ndistribution = "integer"\n'
         "low = -5\nhigh = 10\n", r"value -5: .*greater than or equal to 1"),
        ('[[vary]]\nkey = "controller.loop_guard"\ndistribution = "uniform"\n'
         "low = 0.5\nhigh = 2.0\n", "less than 1"),
    ],
)  # fmt: skip
def test_specs_refused_before_anything_runs(tmp_path, extra, message):
    with pytest.raises(CampaignError, match=message):
        load_campaign(_spec(tmp_path, extra=extra))


def test_a_range_up_to_an_open_bound_is_accepted(tmp_path):
    # loop_guard < 1: a uniform up to 1 never draws 1, so it is a valid range.
    extra = '[[vary]]\nkey = "controller.loop_guard"\ndistribution = "uniform"\n'
    extra += "low = 0.5\nhigh = 1.0\n"
    campaign = load_campaign(_spec(tmp_path, extra=extra))
    assert all(0.5 <= campaign.parameters(i)["controller.loop_guard"] < 1.0 for i in range(20))


def test_unreadable_specs_and_manifests_and_large_run_indices(tmp_path):
    from eltrack.campaign import _chunk_path, _finished_chunks, check_folder

    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(CampaignError, match=r"not UTF-8 text \(byte 0xe9"):
        load_campaign(latin)
    campaign = load_campaign(_spec(tmp_path))
    for text in ("[]", '{"fingerprint": []}'):
        folder = tmp_path / f"m{len(text)}"
        folder.mkdir()
        (folder / "campaign.json").write_text(text)
        with pytest.raises(CampaignError, match="unreadable; not a campaign folder"):
            check_folder(folder, campaign)
    # Run indices past seven digits keep their chunk files findable.
    path = _chunk_path(tmp_path / "big", 10_000_000, 10_000_009)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"")
    assert [(a, b) for a, b, _ in _finished_chunks(tmp_path / "big")] == [(10_000_000, 10_000_009)]


def test_an_error_quoting_brackets_is_printed_whole(tmp_path):
    spec = _spec(tmp_path)
    spec.write_text(
        spec.read_text().replace("[set]\n", '[set]\n"plant.initial_position[0]" = 5.0\n')
    )
    result = CliRunner().invoke(app, ["campaign", str(spec), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "an [index] is for a campaign's [[vary]] keys" in result.output, result.output
    # Named where it was written: the spec's [set] table, not the command's --set.
    assert "scenario: [set] plant.initial_position[0]:" in " ".join(result.output.split())


def test_a_malformed_set_key_of_the_command_is_named_as_such(tmp_path):
    spec = _spec(tmp_path)
    args = ["campaign", str(spec), "--out", str(tmp_path / "o"), "--set", "plant..x=1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2
    assert "--set plant..x: malformed key" in " ".join(result.output.split()), result.output

"""Campaigns stopped and resumed: Ctrl-C, kill -9, a full disk; the command on a scheduler.

The tests start real Dask LocalClusters (processes, one thread each) and keep horizons short.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from campaign_specs import ELTRACK, ROOT, chunk_files, two_workers, write_spec
from typer.testing import CliRunner

from eltrack.campaign import (
    load_campaign,
    open_campaign,
    run_campaign,
)
from eltrack.campaign.report import write_runs_csv
from eltrack.cli import app
from eltrack.interrupts import Interrupted
from eltrack.status import OK


@pytest.fixture(scope="module")
def client():
    yield from two_workers()


def _start(spec: Path, out: Path) -> subprocess.Popen:
    # One worker: the signals reach a command and its cluster's process all the same, and the
    # resumed run below, on two workers, takes over chunks a one-worker run wrote.
    return subprocess.Popen(
        [*ELTRACK, "campaign", str(spec), "--out", str(out), "--workers", "1"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _wait_for_more_chunks(proc: subprocess.Popen, out: Path, than: int) -> None:
    # Generous: on a loaded machine with an empty numba cache each worker compiles first.
    deadline = time.monotonic() + 300
    while len(chunk_files(out)) <= than:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "no new chunk within 300 s"
        time.sleep(0.005)


def test_a_ctrl_c_in_a_finalizer_stops_the_campaign_at_the_next_chunk(tmp_path, client):
    # The signal lands in a finalizer (as in distributed's Future.__del__, in this thread)
    # as the first chunk arrives: noted there, acted on at the next safe point. The chunks
    # done are kept, the folder is unlocked, and the next call resumes from them.
    class Finalized:
        def __del__(self) -> None:
            signal.raise_signal(signal.SIGINT)

    phases = []

    def progress(done: int, total: int, phase: str) -> None:
        phases.append(phase)
        if phase == "simulating" and phases.count("simulating") == 1:
            Finalized()

    campaign = load_campaign(write_spec(tmp_path, runs=12, horizon=2.0))
    out = tmp_path / "out"
    with pytest.raises(Interrupted) as stop:
        run_campaign(campaign, out, client=client, chunk_size=1, progress=progress)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    # Stopped before the next chunk was taken in: the one that came with the signal is kept.
    assert phases.count("simulating") == 1
    kept = stop.value.result
    assert str(stop.value) == "after 1 of 12 runs" and kept.sizes["run"] == 1
    assert chunk_files(out) == [f"runs-{kept['run'].values[0]:07d}-{kept['run'].values[0]:07d}.npz"]
    assert not (out / ".lock").exists()
    again = run_campaign(campaign, out, client=client, chunk_size=1, report=False)
    assert again.runs_skipped == 1 and again.runs_done_now == 11
    assert not (out / ".lock").exists()


def test_a_ctrl_c_while_the_local_cluster_starts_closes_it_and_leaves_nothing(
    tmp_path, monkeypatch
):
    # Noted during the start (raised there, a Ctrl-C would leave a half-started cluster no
    # one could close): acted on once the cluster exists, which is then closed.
    from eltrack.campaign import run as run_module

    made = []

    class Cluster:
        def __init__(self, **kwargs) -> None:
            signal.raise_signal(signal.SIGINT)
            self.closed = False
            made.append(self)

        def close(self, timeout: float) -> None:
            self.closed = True

    class Client:
        def __init__(self, cluster: Cluster) -> None:
            self.closed = False
            made.append(self)

        def close(self, timeout: float) -> None:
            self.closed = True

    monkeypatch.setattr(run_module, "start_forkserver", lambda: False)
    monkeypatch.setattr(run_module, "LocalCluster", Cluster)
    monkeypatch.setattr(run_module, "Client", Client)
    campaign = load_campaign(write_spec(tmp_path, runs=4))
    with pytest.raises(Interrupted, match="after 0 of 4 runs"):
        run_campaign(campaign, tmp_path / "out", workers=1, report=False)
    assert [type(x).__name__ for x in made] == ["Cluster", "Client"]
    assert all(x.closed for x in made)
    # It never started: the folder it made is gone, lock file and all.
    assert not (tmp_path / "out").exists()


def test_the_command_reports_an_interrupted_campaign_and_sigterm_is_one(tmp_path, monkeypatch):
    from eltrack.campaign import cli as campaign_cli
    from eltrack.campaign.store import write_manifest

    out = tmp_path / "out"
    during = []

    def stopped(campaign, folder, **kwargs):
        during.append(signal.getsignal(signal.SIGTERM))
        folder.mkdir()
        write_manifest(folder, campaign, {})
        raise Interrupted(None, "after 0 of 6 runs")

    monkeypatch.setattr(campaign_cli, "run_campaign", stopped)
    spec = write_spec(tmp_path, runs=6)
    result = CliRunner().invoke(app, ["campaign", str(spec), "--out", str(out)])
    assert result.exit_code == 130, result.output
    text = " ".join(result.output.split())
    assert "interrupted: 0 of 6 runs done; run the same command again to resume" in text
    assert not (out / "runs.csv").exists()
    # SIGTERM (a batch system's stop, a closed terminal) is a request to stop too while the
    # campaign runs, and its default action is back afterwards.
    assert during[0] is not signal.SIG_DFL
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_resume_after_interrupts_loses_and_repeats_nothing(tmp_path, client):
    spec = write_spec(tmp_path, runs=40, horizon=8.0)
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
    after_ctrl_c = chunk_files(out)
    rows = (out / "runs.csv").read_text().splitlines()
    assert len(rows) - 1 == 2 * len(after_ctrl_c) < 40

    # kill -9 of the whole command (the CLI and its cluster's processes): nothing runs on.
    proc = _start(spec, out)
    _wait_for_more_chunks(proc, out, len(after_ctrl_c))
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_at_kill = chunk_files(out)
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
    spec = write_spec(tmp_path, runs=6)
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

    spec = write_spec(tmp_path, runs=6)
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
    from eltrack.campaign.store import finished_chunks

    kept = sum(last - first + 1 for first, last, _ in finished_chunks(out))
    assert kept >= 1 and f"keeps the {kept} of 6 runs done: run the same command again" in text
    assert "Traceback" not in text and "cannot connect" not in text
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    monkeypatch.setattr(np, "savez", savez)
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0, again.output
    assert list(open_campaign(out)["run"].values) == list(range(6))

"""Running a campaign: its chunks on Dask, each written to the folder as it arrives.

Work goes out in chunks of consecutive runs (:mod:`eltrack.campaign.plan`), one task each on a
Dask worker (:func:`eltrack.campaign.task.run_chunk`). The client writes each finished chunk
to the folder (:mod:`eltrack.campaign.store`) as it arrives, so that an interrupted campaign
loses at most the chunks in flight, and once every run is done writes the report
(:mod:`eltrack.campaign.report`). A Ctrl-C is a request to stop (:mod:`eltrack.interrupts`),
acted on as the cluster has started and while the client waits for chunks: the chunks in
flight are cancelled, the finished ones kept, the cluster closed.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import dask
import xarray as xr
from distributed import Client, LocalCluster
from distributed.comm import registry
from distributed.comm.addressing import parse_address, parse_host_port

from ..interrupts import Interrupted, stop_requests
from .forkserver import start_forkserver
from .plan import chunk_tasks, default_chunk_size
from .report import warm_up_figures, write_report
from .session import CampaignRun, Progress
from .spec import Campaign, CampaignError
from .store import (
    as_read,
    check_folder,
    chunk_path,
    combine,
    finished_chunks,
    folder_lock,
    load_chunk,
    remove_unused,
    with_parameters,
    write_manifest,
)
from .task import run_chunk
from .waiting import as_finished

__all__ = ["LOCAL_CLUSTER_CONFIG", "check_scheduler_address", "run_campaign"]

# Settings of the embedded cluster. A chunk is seconds of one compiled call, so distributed's
# defaults for many short Python tasks only cost here: its statistical profiler samples each
# worker's thread 100 times a second, work stealing rebalances every second, the event loops
# check their own latency every 20 ms, the system monitor runs every 500 ms and the nannies
# and workers read the workers' memory every 100 ms (for a limit a chunk's few megabytes never
# near). Idle, a two-worker cluster took 11 % of a core with the defaults, 3.9 % without the
# first four and 1.7 % with the memory read once a second (docs/performance.md).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.scheduler.work-stealing": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.tick.interval": "1s",
    # Each worker runs this module's dask_setup: it lets the command handle Ctrl-C.
    "distributed.worker.preload": ["eltrack.campaign.worker_image"],
}


def check_scheduler_address(address: str, timeout: float = 5.0) -> None:
    """Refuse an address distributed cannot parse (scheme, host and port), or one where
    nothing accepts a connection within ``timeout`` seconds: :class:`CampaignError` with the
    reason. distributed's client would retry for its 30 s time-out before saying so."""
    try:
        scheme, location = parse_address(address)
        registry.get_backend(scheme)
        host_port = parse_host_port(location) if scheme in ("tcp", "tls", "ws", "wss") else None
    except ValueError as exc:
        raise CampaignError(f"scheduler {address}: {exc}") from None
    if host_port is not None:
        try:
            conn = socket.create_connection(host_port, timeout=timeout)
        except OSError as exc:
            reason = "no answer" if isinstance(exc, TimeoutError) else exc.strerror or str(exc)
            raise CampaignError(
                f"scheduler {address}: cannot connect ({reason}); is `dask scheduler` running "
                "there?"
            ) from None
        with conn:
            if scheme == "tcp":
                # A scheduler sends its handshake as soon as it accepts. Something else that
                # accepts (the dashboard's HTTP port) sends nothing, and distributed's client
                # then waits on it for ever, whatever its time-out (distributed 2026.11).
                try:
                    spoke = bool(conn.recv(1))
                except OSError:
                    spoke = False
                if not spoke:
                    raise CampaignError(
                        f"scheduler {address}: something accepts connections there but is not "
                        f"a dask scheduler (no handshake within {timeout:g} s); the dashboard's "
                        "port (8787) instead of the scheduler's (8786)?"
                    )


def _sees_folder(client: Any, cluster: Any) -> bool:
    """Whether the workers share this machine's files (the local cluster, or loopback ones)."""
    if cluster is not None:
        return True
    hosts = {urlparse(address).hostname for address in client.scheduler_info()["workers"]}
    return bool(hosts) and hosts <= {"127.0.0.1", "localhost", "::1", socket.gethostname()}


def _local_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def run_campaign(
    campaign: Campaign,
    out: str | Path | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    chunk_size: int | None = None,
    threads: int | None = None,
    progress: Progress | None = None,
    report: bool = True,
) -> CampaignRun:
    """Run a campaign on Dask, writing each finished chunk to ``out`` as it arrives.

    Parameters
    ----------
    campaign : Campaign
        From :func:`load_campaign`.
    out : str or Path, optional
        The campaign folder. Finished runs found there are skipped (after checking the folder
        holds the same campaign); without it nothing is written and nothing resumes.
    workers : int, optional
        Worker processes of the embedded ``LocalCluster`` (default: one per core).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``) instead of a local cluster.
    client : distributed.Client, optional
        An existing client to use (neither closed nor restarted here).
    chunk_size : int, optional
        Largest number of runs per chunk (default: the spec's, else
        :func:`eltrack.campaign.plan.default_chunk_size`).
    threads : int, optional
        Threads per chunk (default: cores / workers on the local cluster, else 1).
    progress : callable, optional
        ``progress(runs_done, runs_total, phase)``, called as chunks finish.
    report : bool
        With ``out``: write ``runs.csv``, the summaries, the figures and the replayed worst run
        (:mod:`eltrack.campaign.report`) once every run is done.

    Returns
    -------
    CampaignRun
        The results as a Dataset with a ``run`` dimension, and what the session did.

    Raises
    ------
    eltrack.interrupts.Interrupted
        Ctrl-C: the campaign stopped at its next safe point (the local cluster started, a
        chunk arrived, a report file written, or within
        :data:`eltrack.campaign.waiting.POLL_S` while it waits); its
        ``result`` is the Dataset of the runs finished, which the folder keeps. A second
        Ctrl-C raises KeyboardInterrupt at once.
    """
    with stop_requests() as stop_requested:
        return _run(
            campaign,
            None if out is None else Path(out),
            workers,
            scheduler,
            client,
            chunk_size,
            threads,
            progress,
            report,
            stop_requested,
        )


def _run(
    campaign: Campaign,
    folder: Path | None,
    workers: int | None,
    scheduler: str | None,
    client: Any,
    chunk_size: int | None,
    threads: int | None,
    progress: Progress | None,
    report: bool,
    stop_requested: Callable[[], bool],
) -> CampaignRun:
    local = client is None and scheduler is None
    start_method = "forkserver" if local and start_forkserver() else "spawn"
    done: set[int] = set()
    parts: list[xr.Dataset] = []  # this session's chunks
    earlier: list[tuple[int, int, Path]] = []  # the chunk files found at the start
    # The folder's lock, held from before the cluster starts to the end: a second command on
    # the folder stops at once, before it starts workers of its own.
    lock = ExitStack()
    made_folder = False
    if folder is not None:
        check_folder(folder, campaign)
        made_folder = not folder.exists()
        folder.mkdir(parents=True, exist_ok=True)
        try:
            lock.enter_context(folder_lock(folder))
            earlier = finished_chunks(folder)
        except BaseException:
            lock.close()
            remove_unused(folder, made_folder)
            raise
        for first, last, _ in earlier:
            done.update(range(first, last + 1))
    pending = [i for i in range(campaign.runs) if i not in done]
    skipped = campaign.runs - len(pending)

    loaded: list[xr.Dataset] = []  # the earlier sessions' chunks, once read

    done_now = 0  # runs simulated in this session

    def stop_if_requested() -> None:
        if stop_requested():
            if earlier and not loaded:
                loaded.extend(
                    load_chunk(path) for first, _, path in earlier if first < campaign.runs
                )
            ds = combine(parts + loaded, campaign)
            raise Interrupted(ds, f"after {skipped + done_now} of {campaign.runs} runs")

    # The report's own figures are drawn here, at the end. The first figure of a process
    # pays for matplotlib's import, font cache and fonts (0.4 s): paid here, in a thread,
    # while this process would only wait for the workers to start.
    warm_up = None
    if folder is not None and report:
        warm_up = threading.Thread(target=warm_up_figures, name="eltrack-warm-up", daemon=True)
        warm_up.start()

    cluster = None
    own_client = client is None
    cores = _local_cores()
    start = time.perf_counter()
    futures: dict[Any, tuple[int, int]] = {}
    stopping = False
    if progress:
        progress(skipped, campaign.runs, "starting workers")
    try:
        if client is None:
            if scheduler is not None:
                client = _connect(scheduler)
            else:
                n_workers = workers or cores
                config = {
                    **LOCAL_CLUSTER_CONFIG,
                    "distributed.worker.multiprocessing-method": start_method,
                }
                # A first Ctrl-C during the start is only noted: the cluster exists when it is
                # acted on, and can be closed.
                with dask.config.set(config):
                    cluster = LocalCluster(
                        n_workers=n_workers,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=":0",
                        # Every task's failure reaches the client as its exception, which the
                        # command reports in one line: the worker's own "Compute Failed"
                        # record of it (ERROR) would print it once more.
                        silence_logs=logging.CRITICAL,
                    )
                client = Client(cluster)
                if threads is None:
                    threads = max(1, cores // n_workers)
        stop_if_requested()
        slots = sum(client.nthreads().values()) or 1
        if folder is not None:
            # Only once there is a cluster to run on: a campaign that never started leaves
            # no campaign behind (and no folder, when it made it).
            write_manifest(folder, campaign, {})
            made_folder = False
        size = chunk_size or campaign.spec.chunk_size or default_chunk_size(len(pending), slots)
        threads = threads or 1
        for task in chunk_tasks(campaign, pending, size, slots, threads):
            first, last = task.runs[0][0], task.runs[-1][0]
            fut = client.submit(
                run_chunk,
                task,
                pure=False,
                key=f"chunk-{first}-{last}-{os.getpid()}-{time.monotonic_ns()}",
            )
            futures[fut] = (first, last)
        if progress:
            progress(skipped, campaign.runs, "compiling on the workers")
        # Earlier sessions' chunks, read while the workers start on the pending ones: a
        # damaged file stops the command now, not after the simulations.
        loaded += [load_chunk(path) for first, _, path in earlier if first < campaign.runs]
        compile_s: dict[str, float] = {}
        failed: list[str] = []
        for fut in as_finished(futures, stop_if_requested):
            first, last = futures.pop(fut)
            try:
                chunk = fut.result()
            except Exception as exc:  # noqa: BLE001 - any task failure is a lost chunk
                failed.append(f"runs {first}-{last}: {type(exc).__name__}: {exc}")
                continue
            chunk = with_parameters(chunk, campaign)
            worker = f"{chunk.attrs['worker_host']}:{chunk.attrs['worker_pid']}"
            if chunk.attrs["compile_s"] > 0:
                compile_s[worker] = compile_s.get(worker, 0.0) + chunk.attrs["compile_s"]
            # Kept as read back from its file: the campaign's Dataset at the end is then
            # what open_campaign gives, without reading every file again (0.45 s for
            # 1000 runs, while the workers would wait for the report's first task).
            path = None if folder is None else chunk_path(folder, first, last)
            parts.append(as_read(chunk, path))
            done_now += last - first + 1
            if progress:
                progress(skipped + done_now, campaign.runs, "simulating")
        wall_s = time.perf_counter() - start
        ds = combine(parts + loaded, campaign)
        result = CampaignRun(
            dataset=ds,
            runs_total=campaign.runs,
            runs_skipped=skipped,
            runs_done_now=done_now,
            failed_chunks=failed,
            compile_s=compile_s,
            wall_s=wall_s,
            workers=slots,
            chunk_size=size,
        )
        if folder is not None:
            write_manifest(
                folder,
                campaign,
                {
                    "last_session": {
                        "workers": slots,
                        "chunk_size": size,
                        "threads_per_chunk": threads,
                        "runs_done": done_now,
                        "runs_skipped": skipped,
                        "wall_s": wall_s,
                        "compile_s": compile_s,
                        "failed_chunks": failed,
                    }
                },
            )
            if report and ds.sizes["run"] == campaign.runs and not failed:
                if progress:
                    progress(campaign.runs, campaign.runs, "replaying the worst run")
                warm_up.join()
                result.report = write_report(
                    ds,
                    campaign,
                    folder,
                    result,
                    client,
                    _sees_folder(client, cluster),
                    stop_if_requested,
                )
        return result
    except KeyboardInterrupt:
        stopping = True
        raise
    finally:
        for fut in futures:
            fut.cancel()
        # Bounded waits: after an interrupt a worker may still be inside a compiled call, and
        # an unbounded close would keep the command alive after the user asked it to stop.
        with _quiet(stopping):
            try:
                if own_client and client is not None:
                    client.close(timeout=10)
            finally:
                # Even when the client's close failed or was interrupted: the workers ignore
                # Ctrl-C, and nothing else would stop them before this process exits.
                if cluster is not None:
                    cluster.close(timeout=20)
        if warm_up is not None:
            warm_up.join()
        lock.close()
        if folder is not None:
            remove_unused(folder, made_folder)


def _connect(scheduler: str) -> Any:
    """A client of the scheduler at ``scheduler``, once :func:`check_scheduler_address` has
    checked the address."""
    check_scheduler_address(scheduler)
    before = dask.config.get("scheduler", None)
    try:
        return Client(scheduler, timeout="30s")
    except BaseException as exc:
        # The client names itself dask's scheduler before it connects and leaves it so when
        # it fails: every later dask computation in this process would then ask for a client
        # that does not exist.
        dask.config.set(scheduler=before)
        if isinstance(exc, ValueError):  # an address distributed cannot parse
            raise CampaignError(f"scheduler {scheduler}: {exc}") from None
        raise


@contextmanager
def _quiet(stopping: bool) -> Iterator[None]:
    """While a stopped campaign's cluster closes: its complaints about the tasks it is told
    to forget (and the scheduler's about workers that go) are expected then, not news."""
    if not stopping:
        yield
        return
    loggers = [logging.getLogger(name) for name in ("distributed", "tornado.application")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)

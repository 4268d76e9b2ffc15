"""The fork server the embedded Dask cluster's worker processes are forked from (Linux).

Without it, each worker process of :func:`eltrack.campaign.run_campaign`'s local cluster is
a fresh interpreter that imports numba, xarray, Dask and eltrack before it runs anything: a
second of CPU apiece. multiprocessing's fork server imports them once, and each worker is a
fork of it. This module imports only the standard library, so that the ``eltrack campaign``
command can start the server before its own imports and the two run side by side
(docs/performance.md).
"""

from __future__ import annotations

import multiprocessing
import sys

__all__ = ["PRELOAD", "start_forkserver", "worker_start_method"]

# The workers' starting point: imports, numba set up, objects frozen (see the module).
PRELOAD = ["eltrack.worker_image"]


def worker_start_method() -> str:
    """``"forkserver"`` on Linux, else ``"spawn"`` (distributed's default)."""
    if sys.platform.startswith("linux") and "forkserver" in multiprocessing.get_all_start_methods():
        return "forkserver"
    return "spawn"


def start_forkserver() -> bool:
    """Start multiprocessing's fork server with :data:`PRELOAD` imported, where there is one.

    Returns whether the workers should be started with it. Nothing is awaited: the server
    imports in its own process while the caller goes on, and the first fork waits for it.
    A server that is already running is kept as it is. The server has no threads, so forking
    it is safe; it lives as long as this process, and the workers forked from it see the
    environment variables of the moment it started.
    """
    if worker_start_method() != "forkserver":
        return False
    import multiprocessing.forkserver

    # Set before distributed first asks for the context: its own list (distributed and its
    # dependencies) replaces an earlier one, but a running server keeps what it started with.
    multiprocessing.get_context("forkserver").set_forkserver_preload(PRELOAD)
    multiprocessing.forkserver.ensure_running()
    return True

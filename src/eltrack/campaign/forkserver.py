"""The fork server the embedded Dask cluster's worker processes are forked from (Linux).

Without it, each worker process of :func:`eltrack.campaign.run_campaign`'s local cluster is
a fresh interpreter that imports numba, xarray, Dask and eltrack before it runs anything: a
second of CPU apiece. multiprocessing's fork server imports them once, and each worker is a
fork of it. This module imports only the standard library (and its package, whose names load
on first use), so that the ``eltrack campaign`` command can start the server before its own
imports and the two run side by side (docs/performance.md).
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import os
import sys

__all__ = ["PRELOAD", "SERVER_ENVIRONMENT", "start_forkserver"]

# The workers' starting point: imports, numba set up, objects frozen (see the module).
PRELOAD = ["eltrack.campaign.worker_image"]

# distributed's nanny sets these before it spawns a worker (its default
# ``distributed.nanny.pre-spawn-environ``): read when the libraries load, so a forked worker
# has them only if the server had them when it imported. A value already in the environment
# is kept.
SERVER_ENVIRONMENT = {
    "MALLOC_TRIM_THRESHOLD_": "65536",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}


def start_forkserver() -> bool:
    """Start multiprocessing's fork server with :data:`PRELOAD` imported, where there is one.

    Returns whether the workers should be forked from it: False off Linux, and when the
    server cannot start (a socket path too long for the temporary folder, say), in which case
    the workers are spawned as distributed does by default. Nothing is awaited: the server
    imports in its own process while the caller goes on, and the first fork waits for it. A
    server that is already running is kept as it is. It lives as long as this process, and
    the workers forked from it see the environment variables of the moment it started, with
    :data:`SERVER_ENVIRONMENT` added.
    """
    if not sys.platform.startswith("linux"):
        return False
    if "forkserver" not in multiprocessing.get_all_start_methods():  # pragma: no cover
        return False
    # Set before distributed first asks for the context: its own list (distributed and its
    # dependencies) replaces an earlier one, but a running server keeps what it started with.
    multiprocessing.get_context("forkserver").set_forkserver_preload(PRELOAD)
    added = {k: v for k, v in SERVER_ENVIRONMENT.items() if k not in os.environ}
    # The server inherits this process's environment when it starts, here and only here.
    os.environ.update(added)
    try:
        multiprocessing.forkserver.ensure_running()
    except OSError:
        return False
    finally:
        for key in added:
            del os.environ[key]
    return True

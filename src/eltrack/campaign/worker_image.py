"""What every campaign worker starts from: a module imported for its effect.

The workers' fork server (:mod:`eltrack.campaign.forkserver`) imports it, and each worker process is
a fork of that server. So the server does, once, what every worker would otherwise do first:
import Dask's worker, the campaign's task and the batched kernel it calls, and matplotlib's
figure and backends (for the worst run's figures, drawn on the workers); set up numba's CPU
target; and leave the result out of the garbage collector's sweeps. Each worker then runs
its :func:`dask_setup` (the command handles Ctrl-C, not the workers). Nothing else of
eltrack imports it (off Linux, where workers are spawned, each imports it as its preload).
"""

from __future__ import annotations

import signal

# First: a Ctrl-C at the terminal reaches every process of the command's group, this server
# included, and would print a traceback of an import the command no longer needs. The
# server's children get the default handler back at the end; dask_setup below is for the
# workers.
signal.signal(signal.SIGINT, signal.SIG_IGN)

import gc  # noqa: E402
import logging  # noqa: E402
from types import FrameType  # noqa: E402

import distributed  # noqa: E402, F401
import matplotlib.backends.backend_agg  # noqa: E402, F401
import matplotlib.backends.backend_svg  # noqa: E402, F401
import matplotlib.figure  # noqa: E402, F401
import numpy as np  # noqa: E402

import eltrack.campaign.report  # noqa: E402, F401
import eltrack.campaign.task  # noqa: E402, F401
import eltrack.sim.batch  # noqa: E402, F401
from eltrack._jit.linalg import norm2  # noqa: E402

# numba sets up its CPU target (its registries, numpy's BLAS bindings through scipy) at the
# first compiled call in a process, whatever the function: 0.3 s that each worker's first
# chunk paid. The call loads a two-line function from cache.
norm2(np.zeros(1))

# Everything imported above lives as long as the worker. Frozen, it is skipped by every
# collection the worker makes, its last one at exit included (Python's documentation
# recommends this before forking, and it keeps the pages shared with the server).
gc.freeze()


def _stopping_soon(signum: int, frame: FrameType | None) -> None:
    # The command stops this worker next; a heartbeat that meets the closing scheduler then
    # logs an error with its traceback, expected and not news.
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


def dask_setup(worker: object) -> None:
    """Run by each worker of the local cluster as it starts (``distributed.worker.preload``).

    The worker ignores Ctrl-C from then on: the command that owns it handles the signal (it
    cancels the chunks in flight, keeps the finished ones and closes the cluster, whose
    nannies stop the workers), and the worker's own KeyboardInterrupt only printed a traceback
    of distributed's nanny code above the command's message. The signal silences the
    worker's logs instead. Only Dask's workers: other children of the fork server keep
    Python's default handler.
    """
    signal.signal(signal.SIGINT, _stopping_soon)


signal.signal(signal.SIGINT, signal.default_int_handler)

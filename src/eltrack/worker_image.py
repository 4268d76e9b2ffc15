"""What every campaign worker starts from: a module imported for its effect.

The workers' fork server (:mod:`eltrack.forkserver`) imports it, and each worker process is
a fork of that server. So the server does, once, what every worker would otherwise do first:
import Dask's worker, the campaign's task and the batched kernel it calls, and matplotlib's
figure and backends (for the worst run's figures, drawn on the workers); set up numba's CPU
target; and leave the result out of the garbage collector's sweeps. Nothing else imports it.
"""

from __future__ import annotations

import signal

# First: a Ctrl-C meant for the command reaches this process too while it imports (the fork
# server ignores SIGINT only once its preload is done), and would print a traceback of an
# import the command no longer needs. The workers get the default handler back below.
signal.signal(signal.SIGINT, signal.SIG_IGN)

import gc  # noqa: E402

import distributed  # noqa: E402, F401
import matplotlib.backends.backend_agg  # noqa: E402, F401
import matplotlib.backends.backend_svg  # noqa: E402, F401
import matplotlib.figure  # noqa: E402, F401
import numpy as np  # noqa: E402

import eltrack.campaign  # noqa: E402, F401
import eltrack.sim.batch  # noqa: E402, F401
from eltrack.linalg import norm2  # noqa: E402

# numba sets up its CPU target (its registries, numpy's BLAS bindings through scipy) at the
# first compiled call in a process, whatever the function: 0.3 s that each worker's first
# chunk paid. The call loads a two-line function from cache.
norm2(np.zeros(1))

# Everything imported above lives as long as the worker. Frozen, it is skipped by every
# collection the worker makes, its last one at exit included (Python's documentation
# recommends this before forking, and it keeps the pages shared with the server).
gc.freeze()

signal.signal(signal.SIGINT, signal.default_int_handler)

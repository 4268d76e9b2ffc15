"""Readies a process for eltrack's compiled kernels: a module imported for its effect.

The campaign workers' fork server imports it (:data:`eltrack.forkserver.PRELOAD`), so that
every worker forked from it starts ready. Nothing else imports it.
"""

from __future__ import annotations

import numpy as np

from ..linalg import norm2

# numba sets up its CPU target (its registries, numpy's BLAS bindings through scipy) at the
# first compiled call in a process, whatever the function: 0.3 s that each worker's first
# chunk paid, paid here once before the fork. The call loads a two-line function from cache.
norm2(np.zeros(1))

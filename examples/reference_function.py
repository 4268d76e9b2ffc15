"""A joint-space reference written in Python: ``f(t, **options) -> (p_d, p_d', p_d'')``.

``lissajous`` is plain numpy (called back from the compiled loop); ``lissajous_jit`` is the
same under ``numba.njit`` (compiled into the loop). eltrack checks both derivatives against
central differences of the positions when it loads the function.
"""

import numpy as np
from numba import njit


def lissajous(t, amplitude=0.3, rate=0.8):
    """``q = [0.4 + a sin(w t), 0.9 + a sin(2 w t) / 2]`` with its first two derivatives."""
    a, w = amplitude, rate
    s1, c1 = np.sin(w * t), np.cos(w * t)
    s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
    p = np.array([0.4 + a * s1, 0.9 + 0.5 * a * s2])
    v = np.array([a * w * c1, a * w * c2])
    acc = np.array([-a * w * w * s1, -2 * a * w * w * s2])
    return p, v, acc


@njit
def lissajous_jit(t, amplitude=0.3, rate=0.8):
    """:func:`lissajous`, compiled: one (3, n) array."""
    a, w = amplitude, rate
    s1, c1 = np.sin(w * t), np.cos(w * t)
    s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
    out = np.empty((3, 2))
    out[0, 0], out[0, 1] = 0.4 + a * s1, 0.9 + 0.5 * a * s2
    out[1, 0], out[1, 1] = a * w * c1, a * w * c2
    out[2, 0], out[2, 1] = -a * w * w * s1, -2 * a * w * w * s2
    return out

"""The reference protocol: a desired trajectory p_d(t) as a compiled kernel and its parameters.

A reference is a compiled kernel ``kernel(t, params, out)`` writing ``[p_d, p_d', p_d'']``
(3n values) into ``out``, plus its parameter vector. The controller needs p_d'' in Ω (eq. 16),
so derivatives are analytic, never finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .._jit import bridge
from ..plants.base import vector

__all__ = ["Reference"]


@dataclass(frozen=True)
class Reference:
    """A desired trajectory in generalized coordinates.

    Parameters
    ----------
    name : str
        Kind of the reference.
    n : int
        Number of generalized coordinates.
    params : ndarray
        Parameter vector read by ``kernel``.
    kernel : numba dispatcher
        ``kernel(t, params, out)`` writes ``p_d``, ``p_d'``, ``p_d''`` into ``out[0:3n]``.
    """

    name: str
    n: int
    params: np.ndarray
    kernel: Any

    def __post_init__(self) -> None:
        # As a plant's: float64 and contiguous, as the compiled driver reads it (Plant).
        params = vector(
            self.params, np.size(self.params), f"the {self.name} reference's parameters"
        )
        object.__setattr__(self, "params", params)
        if bridge.is_caller(self.kernel):
            # A Python function behind the callback, found by the key the parameters end
            # with: held while this reference (or any copy of it) lives, as a plant's model.
            bridge.hold(int(self.params[-1]), self)

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        # Copies and pickles go through the constructor, so a copy holds the function too.
        return _reference_from_fields, ({f.name: getattr(self, f.name) for f in fields(self)},)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate ``(p_d, p_d', p_d'')`` at time ``t``."""
        out = np.empty(3 * self.n)
        with bridge.reraised():
            self.kernel(float(t), self.params, out)
        n = self.n
        return out[:n].copy(), out[n : 2 * n].copy(), out[2 * n :].copy()

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Evaluate at many times; returns shape ``(len(times), 3, n)``."""
        out = np.empty((len(times), 3 * self.n))
        with bridge.reraised():
            for i, t in enumerate(times):
                self.kernel(float(t), self.params, out[i])
        return out.reshape(len(times), 3, self.n)


def _reference_from_fields(values: dict[str, Any]) -> Reference:
    return Reference(**values)

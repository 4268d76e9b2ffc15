"""Gaussian radial-basis-function network of Section 2.3 (eq. 10).

The features are evaluated in the hot loop (four times per RK4 step), where 50 calls of the
C library's scalar ``exp`` would cost more than the rest of the closed loop. Centers are
therefore stored transposed (one row per input component, so the distance loop runs along
nodes and vectorizes), and the exponential is computed in a form the compiler vectorizes:
Cody-Waite range reduction ``x = k ln2 + r``, a degree-13 Taylor polynomial for ``e^r`` on
``|r| <= ln2/2`` (truncation below 1e-17), and ``2^k`` assembled from its exponent bits. It
agrees with ``numpy.exp`` to within one unit in the last place (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from llvmlite import ir as llvm_ir
from numba import njit, types
from numba.extending import intrinsic

from .._jit.linalg import fma as _fma

__all__ = ["RBFNetwork", "exp_nonpositive", "padded_nodes", "rbf_features"]

_LOG2E = 1.4426950408889634
# ln 2 split so that k * _LN2_HI is exact for |k| < 2^21 (Cody and Waite, 1980).
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
# Below this argument the result is under 1e-304: returned as that tiny normal value rather
# than letting the exponent bits underflow.
_EXP_FLOOR = -700.0


@intrinsic
def _float64_from_bits(typingctx, bits):
    """Reinterpret an int64 as the float64 with the same bits (LLVM bitcast, no memory)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], llvm_ir.DoubleType())

    return sig, codegen


@intrinsic
def _prefer_wide_vectors(typingctx):
    """Let the compiler vectorize the enclosing function with 512-bit registers.

    LLVM vectorizes for 256-bit registers by default on CPUs with AVX-512 (a tuning choice
    against frequency drops on older parts); the network's exponentials are throughput
    bound, so twice the width halves their cost. Function attributes only: on a CPU without
    512-bit registers they change nothing.
    """
    sig = types.none()

    def codegen(context, builder, signature, args):
        attributes = builder.function.attributes
        # llvmlite validates only its list of keyword attributes; LLVM reads these string
        # attributes from the function definition.
        set.add(attributes, '"prefer-vector-width"="512"')
        set.add(attributes, '"min-legal-vector-width"="512"')
        return context.get_dummy_value()

    return sig, codegen


# Inlined at numba's IR level into its callers, so the offsets become the callers' constants:
# numba then drops its negative-index wraparound and the loop vectorizes (measured: the
# out-of-line form runs scalar with a wraparound test per element).
@njit(cache=True, inline="always")
def _exp_nonpositive(x):
    """``exp(x)`` for one argument, clamped at -700 (see the module docstring)."""
    xi = max(x, _EXP_FLOOR)
    k = np.floor(_fma(xi, _LOG2E, 0.5))
    r = _fma(-k, _LN2_LO, _fma(-k, _LN2_HI, xi))
    p = 1.0 / 6227020800.0
    p = _fma(p, r, 1.0 / 479001600.0)
    p = _fma(p, r, 1.0 / 39916800.0)
    p = _fma(p, r, 1.0 / 3628800.0)
    p = _fma(p, r, 1.0 / 362880.0)
    p = _fma(p, r, 1.0 / 40320.0)
    p = _fma(p, r, 1.0 / 5040.0)
    p = _fma(p, r, 1.0 / 720.0)
    p = _fma(p, r, 1.0 / 120.0)
    p = _fma(p, r, 1.0 / 24.0)
    p = _fma(p, r, 1.0 / 6.0)
    p = _fma(p, r, 0.5)
    p = _fma(p, r, 1.0)
    p = _fma(p, r, 1.0)
    return p * _float64_from_bits((np.int64(k) + 1023) << 52)


@njit(cache=True, inline="always")
def exp_nonpositive(x, ox, out, oo, m):
    """``out[oo+i] = exp(x[ox+i])`` for ``i < m``, arguments clamped at -700.

    ``out`` may be ``x`` at the same offset (in place). See the module docstring for the
    method.
    """
    for i in range(m):
        out[oo + i] = _exp_nonpositive(x[ox + i])


@njit(cache=True, inline="always")
def padded_nodes(q):
    """q nodes rounded up to a whole number of 8-wide vectors: the length of each row of
    :meth:`RBFNetwork.packed`, so the network's loops have no scalar remainder."""
    return (q + 7) // 8 * 8


@njit(cache=True, inline="always")
def rbf_features(a, na, b, nb, params, oc, ow, q, h, oh):
    """Eq. (10), ``h_l(Z) = exp(-|Z - d_l|^2 / g_l^2)``, for ``Z = [a[:na]; b[:nb]]``.

    The law passes ``a = p`` and ``b = v`` as they are. ``params[oc:]`` holds the layout of
    :meth:`RBFNetwork.packed` with rows of length q (the padded node count): centers
    transposed at ``params[oc:oc+(na+nb)*q]``, ``1/g_l^2`` at ``params[ow:ow+q]``. The
    features go to ``h[oh:oh+q]`` (a padding node's feature is 1 and is never read), which must be
    another array than ``a`` and ``b``: the compiler can then
    vectorize the loop over nodes (measured: with ``Z`` in the same buffer as ``h`` it runs
    scalar, and accumulating one input component at a time over all nodes is a tenth
    slower). Each node's sum runs over the components in order.
    """
    _prefer_wide_vectors()
    for node in range(q):
        s = 0.0
        for k in range(na):
            d = a[k] - params[oc + k * q + node]
            s = _fma(d, d, s)
        for k in range(nb):
            d = b[k] - params[oc + (na + k) * q + node]
            s = _fma(d, d, s)
        h[oh + node] = -s * params[ow + node]
    # The exponential in a loop of its own: fused into the distance loop it ran slower.
    exp_nonpositive(h, oh, h, oh, q)


@dataclass(frozen=True)
class RBFNetwork:
    """Centers and widths of a Gaussian RBF network.

    Parameters
    ----------
    centers : ndarray, shape (q, m)
        One center per row.
    widths : ndarray, shape (q,)
        The width ``g_l`` of each node (eq. 10).
    """

    centers: np.ndarray
    widths: np.ndarray

    def __post_init__(self) -> None:
        c = np.ascontiguousarray(self.centers, dtype=np.float64)
        w = np.ascontiguousarray(self.widths, dtype=np.float64)
        if c.ndim != 2 or w.shape != (c.shape[0],):
            raise ValueError("RBF centers must be (q, m) and widths (q,)")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(w))):
            raise ValueError("RBF centers and widths must be finite")
        if np.any(w <= 0.0):
            raise ValueError("RBF widths must be positive")
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "widths", w)

    @classmethod
    def uniform_box(
        cls,
        nodes: int,
        lower: np.ndarray,
        upper: np.ndarray,
        width: float,
        seed: int,
    ) -> RBFNetwork:
        """Centers drawn uniformly in the box ``[lower, upper]`` (notes §5) by a seeded generator.

        Parameters
        ----------
        nodes : int
            Number of nodes q.
        lower, upper : ndarray, shape (m,)
            Box corners, one entry per input component.
        width : float
            Common width g of every node.
        seed : int
            Seed of the ``numpy.random.Generator`` that draws the centers.
        """
        lower = np.asarray(lower, dtype=np.float64)
        upper = np.asarray(upper, dtype=np.float64)
        if isinstance(nodes, bool) or not isinstance(nodes, (int, np.integer)):
            raise ValueError(f"nodes must be an integer, got {nodes!r}")
        if nodes < 1:
            raise ValueError("the network needs at least one node")
        if lower.ndim != 1 or lower.shape != upper.shape:
            raise ValueError(
                f"RBF box: lower and upper must be vectors of one length, got shapes "
                f"{lower.shape} and {upper.shape}"
            )
        # numpy draws from [lower, upper) through upper - lower, which must be finite too.
        with np.errstate(over="ignore"):
            size = upper - lower
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(size))):
            raise ValueError("RBF box: the bounds and the box's size must be finite")
        if np.any(upper < lower):
            raise ValueError("RBF box: every upper bound must be at least its lower bound")
        rng = np.random.default_rng(seed)
        centers = rng.uniform(lower, upper, size=(nodes, lower.shape[0]))
        return cls(centers=centers, widths=np.full(nodes, float(width)))

    @property
    def nodes(self) -> int:
        """Number of nodes q."""
        return int(self.centers.shape[0])

    @property
    def input_size(self) -> int:
        """Input dimension m."""
        return int(self.centers.shape[1])

    def packed(self) -> np.ndarray:
        """``[centers transposed (m rows), 1/g^2 (1 row)]``, the layout :func:`rbf_features`
        reads, each row padded with zeros to ``padded_nodes(q)`` entries."""
        q, m = self.nodes, self.input_size
        qp = padded_nodes(q)
        rows = np.zeros((m + 1, qp))
        rows[:m, :q] = self.centers.T
        rows[m, :q] = 1.0 / self.widths**2
        return rows.ravel()

    def features(self, Z: np.ndarray) -> np.ndarray:
        """Evaluate ``h(Z)`` (eq. 10) for one input vector."""
        Z = np.ascontiguousarray(Z, dtype=np.float64)
        if Z.shape != (self.input_size,):
            raise ValueError(f"RBF input must have {self.input_size} entries")
        q, m = self.nodes, self.input_size
        qp = padded_nodes(q)
        h = np.empty(qp)
        rbf_features(Z, m, Z, 0, self.packed(), 0, m * qp, qp, h, 0)
        return h[:q].copy()

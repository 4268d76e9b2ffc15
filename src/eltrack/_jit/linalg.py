"""Small dense linear-algebra kernels for the compiled hot loop.

The controller inverts an n-by-n estimate (n <= 7 in practice) at every right-hand-side
evaluation. ``numpy.linalg`` inside numba allocates and calls LAPACK per call, which dominates
the cost at this size; these kernels work in caller-provided storage instead.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir as llvm_ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = [
    "dot",
    "dot_at",
    "fma",
    "invert",
    "invert_at",
    "matvec",
    "matvec_at",
    "norm2",
    "norm2_at",
]


@intrinsic
def fma(typingctx, a, b, c):
    """``a * b + c`` with one rounding (LLVM's ``fma``), for compiled code.

    The hot loop fuses its multiply-adds by request rather than by a fast-math flag: with
    contraction left to the compiler, a batch kernel that inlines the closed loop could fuse
    differently from a single run and their results would differ in the last bits.
    """
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        double = llvm_ir.DoubleType()
        fnty = llvm_ir.FunctionType(double, [double, double, double])
        fn = builder.module.declare_intrinsic("llvm.fma", [double], fnty)
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True)
def norm2(x: np.ndarray) -> float:
    """Euclidean norm of a 1-D array."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * x[i]
    return np.sqrt(s)


@njit(cache=True)
def dot(x: np.ndarray, y: np.ndarray) -> float:
    """Inner product of two 1-D arrays of equal length."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * y[i]
    return s


@njit(cache=True)
def matvec(A: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """``out = A @ x`` for ``A`` stored row-major in a flat array of length n*n."""
    n = x.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += A[i * n + j] * x[j]
        out[i] = s


# The *_at variants address sub-vectors by offset. Slicing inside the hot kernels would create
# array views, and every view costs an atomic reference-count increment and decrement in
# numba's runtime; at this problem size those dominate the arithmetic. They are inlined at
# numba's IR level, so a caller's constant offsets reach the loops: the index is then known
# non-negative, numba's wraparound test folds away and the small loops unroll.


@njit(cache=True, inline="always")
def dot_at(x: np.ndarray, ox: int, y: np.ndarray, oy: int, m: int) -> float:
    """Inner product of ``x[ox:ox+m]`` and ``y[oy:oy+m]``.

    Four interleaved partial sums, added pairwise at the end: a fixed summation order with
    four independent chains the processor overlaps, where one running sum is a serial chain
    of m dependent additions (measured: the 50-term network sum was an eighth of the law's
    time). The compiled code stays scalar; an eight-lane form on a stack accumulator was no
    faster.
    """
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    i = 0
    while i + 4 <= m:
        s0 = fma(x[ox + i], y[oy + i], s0)
        s1 = fma(x[ox + i + 1], y[oy + i + 1], s1)
        s2 = fma(x[ox + i + 2], y[oy + i + 2], s2)
        s3 = fma(x[ox + i + 3], y[oy + i + 3], s3)
        i += 4
    while i < m:
        s0 = fma(x[ox + i], y[oy + i], s0)
        i += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, inline="always")
def norm2_at(x: np.ndarray, o: int, m: int) -> float:
    """Euclidean norm of ``x[o:o+m]`` (summed as in :func:`dot_at`)."""
    return np.sqrt(dot_at(x, o, x, o, m))


@njit(cache=True, inline="always")
def matvec_at(
    A: np.ndarray, oa: int, x: np.ndarray, ox: int, out: np.ndarray, oo: int, n: int
) -> None:
    """``out[oo:oo+n] = A @ x[ox:ox+n]``, ``A`` flat row-major n*n starting at ``A[oa]``."""
    for i in range(n):
        s = 0.0
        base = oa + i * n
        for j in range(n):
            s = fma(A[base + j], x[ox + j], s)
        out[oo + i] = s


@njit(cache=True, inline="always")
def _rcond_at(A: np.ndarray, oa: int, n: int, Ainv: np.ndarray, oi: int) -> float:
    """``1 / (|A|_1 |A^-1|_1)`` from a matrix and its computed inverse; 0.0 if degenerate."""
    norm_a = 0.0
    norm_i = 0.0
    for j in range(n):
        sa = 0.0
        si = 0.0
        for i in range(n):
            sa += abs(A[oa + i * n + j])
            si += abs(Ainv[oi + i * n + j])
        norm_a = max(norm_a, sa)
        norm_i = max(norm_i, si)
    if norm_a == 0.0 or norm_i == 0.0 or not np.isfinite(norm_i):
        return 0.0
    return 1.0 / (norm_a * norm_i)


@njit(cache=True, inline="always")
def _invert3_at(A: np.ndarray, oa: int, Ainv: np.ndarray, oi: int) -> bool:
    """3-by-3 inverse as adjugate over determinant; False when the determinant is 0 or not
    finite."""
    a00 = A[oa]
    a01 = A[oa + 1]
    a02 = A[oa + 2]
    a10 = A[oa + 3]
    a11 = A[oa + 4]
    a12 = A[oa + 5]
    a20 = A[oa + 6]
    a21 = A[oa + 7]
    a22 = A[oa + 8]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0 or not np.isfinite(det):
        return False
    r = 1.0 / det
    Ainv[oi] = c00 * r
    Ainv[oi + 1] = (a02 * a21 - a01 * a22) * r
    Ainv[oi + 2] = (a01 * a12 - a02 * a11) * r
    Ainv[oi + 3] = c01 * r
    Ainv[oi + 4] = (a00 * a22 - a02 * a20) * r
    Ainv[oi + 5] = (a02 * a10 - a00 * a12) * r
    Ainv[oi + 6] = c02 * r
    Ainv[oi + 7] = (a01 * a20 - a00 * a21) * r
    Ainv[oi + 8] = (a00 * a11 - a01 * a10) * r
    return True


@njit(cache=True, inline="always")
def invert_at(
    A: np.ndarray, oa: int, n: int, Ainv: np.ndarray, oi: int, work: np.ndarray, ow: int
) -> float:
    """:func:`invert` with every matrix addressed by offset (hot-loop form)."""
    if n == 3:
        # The ship's case, by cofactors: branch-free, a third of the cost of the pivoted
        # elimination in the law (n is a compile-time constant there, so this test folds).
        if not _invert3_at(A, oa, Ainv, oi):
            return 0.0
        return _rcond_at(A, oa, n, Ainv, oi)
    for i in range(n * n):
        work[ow + i] = A[oa + i]
        Ainv[oi + i] = 0.0
    for i in range(n):
        Ainv[oi + i * n + i] = 1.0
    for col in range(n):
        piv = col
        best = abs(work[ow + col * n + col])
        for r in range(col + 1, n):
            val = abs(work[ow + r * n + col])
            if val > best:
                best = val
                piv = r
        if best == 0.0 or not np.isfinite(best):
            return 0.0
        if piv != col:
            for j in range(n):
                tmp = work[ow + col * n + j]
                work[ow + col * n + j] = work[ow + piv * n + j]
                work[ow + piv * n + j] = tmp
                tmp = Ainv[oi + col * n + j]
                Ainv[oi + col * n + j] = Ainv[oi + piv * n + j]
                Ainv[oi + piv * n + j] = tmp
        inv_p = 1.0 / work[ow + col * n + col]
        for j in range(n):
            work[ow + col * n + j] *= inv_p
            Ainv[oi + col * n + j] *= inv_p
        for r in range(n):
            if r != col:
                fac = work[ow + r * n + col]
                if fac != 0.0:
                    for j in range(n):
                        work[ow + r * n + j] -= fac * work[ow + col * n + j]
                        Ainv[oi + r * n + j] -= fac * Ainv[oi + col * n + j]
    return _rcond_at(A, oa, n, Ainv, oi)


@njit(cache=True)
def invert(A: np.ndarray, n: int, Ainv: np.ndarray, work: np.ndarray) -> float:
    """Invert a flat row-major n-by-n matrix by Gauss-Jordan with partial pivoting.

    Parameters
    ----------
    A : ndarray
        Flat row-major matrix, length n*n; not modified.
    n : int
        Dimension.
    Ainv : ndarray
        Output, flat row-major, length n*n.
    work : ndarray
        Scratch of length at least n*n.

    Returns
    -------
    float
        The reciprocal condition number in the 1-norm, ``1 / (|A|_1 |A^-1|_1)``; 0.0 when a
        pivot vanishes. The caller decides what is singular: an exact zero pivot is rare in
        floating point, a tiny rcond is the meaningful test.
    """
    return invert_at(A, 0, n, Ainv, 0, work, 0)

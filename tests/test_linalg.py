"""The hot loop's small dense kernels against numpy."""

from __future__ import annotations

import numpy as np
import pytest

from eltrack._jit.linalg import dot_at, invert, matvec_at, norm2_at


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7])
def test_inverse_and_rcond_match_numpy(n, rng):
    for _ in range(50):
        A = rng.normal(size=(n, n)) + 0.1 * np.eye(n)
        inv = np.empty(n * n)
        rcond = invert(A.ravel().copy(), n, inv, np.empty(n * n))
        ref = np.linalg.inv(A)
        cond = np.linalg.cond(A, 1)
        # Backward-error bound of a stable inverse: relative error of order cond * eps.
        tol = 64 * cond * np.finfo(float).eps
        assert np.max(np.abs(inv.reshape(n, n) - ref)) <= tol * np.max(np.abs(ref))
        assert rcond == pytest.approx(1.0 / cond, rel=1e-6)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_singular_matrix_has_zero_rcond(n):
    A = np.ones((n, n))
    assert invert(A.ravel().copy(), n, np.empty(n * n), np.empty(n * n)) <= 1e-15


def test_nonfinite_matrix_is_singular():
    A = np.eye(3)
    A[1, 2] = np.nan
    assert not invert(A.ravel().copy(), 3, np.empty(9), np.empty(9)) > 0.0


@pytest.mark.parametrize("m", [1, 3, 4, 9, 50, 51])
def test_offset_kernels_match_numpy(m, rng):
    x = rng.normal(size=m + 5)
    y = rng.normal(size=m + 7)
    assert dot_at(x, 2, y, 3, m) == pytest.approx(x[2 : 2 + m] @ y[3 : 3 + m], rel=1e-13)
    assert norm2_at(x, 1, m) == pytest.approx(np.linalg.norm(x[1 : 1 + m]), rel=1e-14)
    A = rng.normal(size=3 + m * m)
    out = np.zeros(m + 2)
    matvec_at(A, 3, x, 2, out, 1, m)
    np.testing.assert_allclose(out[1 : 1 + m], A[3:].reshape(m, m) @ x[2 : 2 + m], rtol=1e-12)

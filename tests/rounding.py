"""Comparing the numbers of two different compilations of the same arithmetic.

Bitwise equality holds only for one compiled kernel run again (another worker, another
chunking, a rerun). Two compilations of the same arithmetic (the batch kernel and the single-run
driver, the plain and the projected law, a built-in kernel and a user's, a stepper and the
closed loop) may round differently on another CPU, where LLVM orders, fuses or vectorises the
operations otherwise for that target: seen as 4.7e-16 relative (4.5e-13 absolute on a force of
about 1e3 N) on a Zen 2 machine. A unit in the last place is 1.1e-16 relative at a step; a
stable closed loop carries it over the short runs of the tests without growth beyond a few
hundred units, so ``RTOL = 1e-12`` separates rounding from a real difference (which shows at
1e-6 and above) with room on either side.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

RTOL = 1e-12


def assert_close(actual: Any, expected: Any, err_msg: str = "", rtol: float = RTOL) -> None:
    """Equal to rounding: each entry within ``rtol`` of the series' own scale.

    The absolute part, ``rtol`` times the largest finite magnitude of ``expected``, keeps an entry
    that crosses zero from demanding a relative agreement its rounding cannot give. NaNs must be
    at the same places.
    """
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    finite = expected[np.isfinite(expected)]
    scale = float(np.max(np.abs(finite), initial=0.0))
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale, err_msg=err_msg)


def assert_metrics_close(a: Mapping[str, Any], b: Mapping[str, Any], names: Any) -> None:
    """Metrics of two compilations: numbers to rounding, everything else equal."""
    for name in names:
        _assert_value_close(a[name], b[name], name)


def _assert_value_close(x: Any, y: Any, name: str) -> None:
    if isinstance(x, Mapping) and isinstance(y, Mapping):
        assert x.keys() == y.keys(), name
        for key in x:
            _assert_value_close(x[key], y[key], f"{name}.{key}")
    elif isinstance(x, str | bool | None) or isinstance(y, str | bool | None):
        assert x == y, name
    else:
        assert_close(x, y, err_msg=name)


def assert_datasets_close(a: Any, b: Any) -> None:
    """Two Datasets of two compilations: the same variables, coordinates and attributes, the
    floating-point numbers to rounding and everything else equal."""
    assert set(a.data_vars) == set(b.data_vars)
    assert set(a.coords) == set(b.coords)
    assert a.attrs == b.attrs
    for name in [*a.coords, *a.data_vars]:
        x, y = a[name], b[name]
        assert x.dims == y.dims and x.attrs == y.attrs, name
        if np.issubdtype(x.dtype, np.floating):
            assert_close(x.values, y.values, err_msg=name)
        else:
            np.testing.assert_array_equal(x.values, y.values, err_msg=name)

"""The RBF network of eq. (10) and its vectorizable exponential."""

from __future__ import annotations

import numpy as np
import pytest

from eltrack.nn.rbf import RBFNetwork, exp_nonpositive


def test_features_match_equation_10(network, rng):
    for _ in range(20):
        Z = rng.uniform(-12, 12, size=6)
        arg = -np.sum((Z - network.centers) ** 2, axis=1) / 3.0**2
        direct = np.exp(arg)
        # exp amplifies a relative rounding of its argument by |arg|: that is the bound.
        rel = np.abs(network.features(Z) - direct) / direct
        assert np.all(rel <= 8 * np.finfo(float).eps * (1.0 + np.abs(arg)))


def test_exponential_within_one_ulp_of_numpy(rng):
    x = np.concatenate([-rng.uniform(0, 700, 100_000), -rng.uniform(0, 1, 1000), [0.0, -1e-300]])
    out = np.empty_like(x)
    exp_nonpositive(x, 0, out, 0, x.size)
    ref = np.exp(x)
    ulp = np.spacing(ref)
    assert np.max(np.abs(out - ref) / ulp) <= 1.0


def test_exponential_clamps_far_arguments():
    x = np.array([-800.0, -1e6, -np.inf])
    out = np.empty(3)
    exp_nonpositive(x, 0, out, 0, 3)
    assert np.all(out >= 0.0) and np.all(out < 1e-300)


def test_uniform_box_is_seeded_and_in_box():
    a = RBFNetwork.uniform_box(50, [-10, -2], [10, 2], 3.0, seed=7)
    b = RBFNetwork.uniform_box(50, [-10, -2], [10, 2], 3.0, seed=7)
    c = RBFNetwork.uniform_box(50, [-10, -2], [10, 2], 3.0, seed=8)
    np.testing.assert_array_equal(a.centers, b.centers)
    assert not np.array_equal(a.centers, c.centers)
    assert np.all(np.abs(a.centers[:, 0]) <= 10) and np.all(np.abs(a.centers[:, 1]) <= 2)
    assert np.all(a.widths == 3.0)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((5.0, [-1, -1], [1, 1]), "nodes must be an integer"),
        ((0, [-1, -1], [1, 1]), "at least one node"),
        ((5, [-1, -1], [1, 1, 1]), "vectors of one length"),
        ((5, -1.0, 1.0), "vectors of one length"),
        ((5, [-1, np.nan], [1, 1]), "must be finite"),
        ((5, [-1e308, -1], [1e308, 1]), "the box's size must be finite"),
        ((5, [1, -1], [-1, 1]), "upper bound must be at least"),
    ],
)
def test_a_bad_box_is_named(args, message):
    with pytest.raises(ValueError, match=message):
        RBFNetwork.uniform_box(*args, 1.0, 0)

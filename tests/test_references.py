"""The paper's circle and its analytic derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from eltrack.references import circle_reference


def test_circle_matches_paper_and_finite_differences():
    ref = circle_reference()
    h = 1e-5
    for t in (0.0, 3.7, 41.2):
        pd, pd1, pd2 = ref(t)
        np.testing.assert_allclose(
            pd, [5 * np.cos(0.2 * t), 5 * np.sin(0.2 * t), 0.2 * t + np.pi / 2], atol=1e-15
        )
        fd1 = (ref(t + h)[0] - ref(t - h)[0]) / (2 * h)
        fd2 = (ref(t + h)[1] - ref(t - h)[1]) / (2 * h)
        np.testing.assert_allclose(pd1, fd1, atol=1e-8)
        np.testing.assert_allclose(pd2, fd2, atol=1e-8)


def test_heading_is_path_tangent():
    ref = circle_reference()
    for t in np.linspace(0, 30, 7):
        pd, pd1, _ = ref(t)
        tangent = np.arctan2(pd1[1], pd1[0])
        assert abs(np.angle(np.exp(1j * (pd[2] - tangent)))) < 1e-12


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"radius": float("nan")}, "every value must be finite"),
        ({"angular_rate": float("inf")}, "every value must be finite"),
        ({"radius": -5.0}, "radius: must be positive"),
        ({"center": (0.0, 0.0, 1.0)}, "center: expected two numbers"),
        ({"center": (1.0,)}, "center: expected two numbers"),
    ],
)
def test_a_bad_circle_is_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        circle_reference(**kwargs)

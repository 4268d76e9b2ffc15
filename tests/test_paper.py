"""The paper's experiment (Section 4), run in full: bounded, accurate, smooth."""

from __future__ import annotations

import numpy as np
import pytest

from eltrack import compute_metrics, run_scenario


@pytest.fixture(scope="module")
def paper_run(paper_scenario):
    return run_scenario(paper_scenario)


@pytest.fixture(scope="module")
def paper_metrics(paper_run):
    return compute_metrics(paper_run)


def test_runs_to_the_end_and_stays_bounded(paper_run, paper_metrics):
    assert paper_metrics["status"] == "ok"
    assert paper_metrics["n_steps"] == 100_000
    for name in ("eta", "nu", "C1_hat", "C2_hat", "W_hat", "lambda_tau", "lambda_d"):
        assert np.all(np.isfinite(paper_run[name].values)), name
    # Theorem 1: all signals bounded. The estimates settle: their last 20 s move less than 1 %.
    late = paper_run.time.values >= 80.0
    for name in ("W_hat", "C2_hat"):
        norm = np.linalg.norm(paper_run[name].values.reshape(len(paper_run.time), -1), axis=1)
        assert np.ptp(norm[late]) <= 0.01 * max(norm.max(), 1e-12), name
    assert paper_metrics["loop_gain_max"] < 1.0


def test_tracking_error_below_five_millimetres(paper_metrics):
    assert paper_metrics["rms_z1"] < 5e-3
    assert paper_metrics["max_z1"] < 1e-2


def test_residual_error_inside_the_theorem_set(paper_run):
    # Eq. (27): |z| <= sqrt(Δ(σ) / λ_min(K)) once the errors have settled, Δ(σ) evaluated
    # along the run (σ times the bracket of Ψ).
    late = paper_run.time.values >= 20.0
    z = np.hypot(
        np.linalg.norm(paper_run.z1.values, axis=1), np.linalg.norm(paper_run.z2.values, axis=1)
    )
    bound = np.sqrt(0.35 * paper_run.robust_gain.values / 6.0)
    assert np.all(z[late] <= bound[late])


def test_control_is_free_of_chattering(paper_metrics):
    # The force has to cancel d(t) = [0.5 sin t, -0.1 cos t, 0.1]: its own total variation per
    # second over the window is 0.5 * 2/pi, 0.1 * 2/pi, 0. A chattering law exceeds that by
    # orders of magnitude; a smooth one stays close.
    t = np.linspace(20.0, 100.0, 800_001)
    d = np.stack([0.5 * np.sin(t), -0.1 * np.cos(t), np.full_like(t, 0.1)])
    tv_d = np.abs(np.diff(d, axis=1)).sum(axis=1) / 80.0
    tv = np.array(paper_metrics["tv_tau_per_s"])
    assert np.all(np.abs(tv - tv_d) <= 0.1 * tv_d + 0.01), (tv, tv_d)


def test_metrics_refuse_a_result_cut_in_time(paper_run, paper_metrics):
    # The metrics are the whole run's (per-step sums): a slice must not pass for them, while
    # a thinned copy that still spans the run gives the same.
    from eltrack.plots import thin

    with pytest.raises(ValueError, match=r"holds t = 0 \.\. 50 s of a run of 0 \.\. 100 s"):
        compute_metrics(paper_run.sel(time=slice(0.0, 50.0)))
    # The per-unit RMS of z1 too: from the kernel's per-coordinate sums, not the samples kept.
    thinned = compute_metrics(thin(paper_run, 1001))
    assert thinned == paper_metrics

"""The per-unit RMS of z1 beside the paper's mixed ‖z1‖ metric."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rounding import assert_close

from eltrack import compute_metrics, load_scenario, run_scenario
from eltrack.metrics import (
    METRIC_NAMES,
    metric_names,
    metrics_from_accumulators,
    rms_z1_by_unit,
    run_metrics,
)
from eltrack.sim.accumulators import z1sq_offset
from eltrack.sim.batch import simulate_batch

SHIP = {"simulation.horizon": 1.0}
PER_UNIT = ("rms_z1_position", "rms_z1_heading")


@pytest.fixture(scope="module")
def ship_run():
    # Every step recorded: the series holds every sample the kernel's sums saw.
    return run_scenario(load_scenario("paper_usv", SHIP))


@pytest.fixture(scope="module")
def decimated_run():
    # The same kernel and steps, every tenth sample kept.
    return run_scenario(load_scenario("paper_usv", {**SHIP, "simulation.record_every": 10}))


def _window(ds):
    return ds.time.values >= ds.attrs["late_start"]


def test_the_ship_s_rms_splits_into_metres_and_radians(ship_run):
    ds = ship_run
    metrics = compute_metrics(ds)
    z1 = ds.z1.values[_window(ds)]
    # Independently, from the series: x and y in metres, psi in radians.
    position = np.sqrt(np.mean(z1[:, 0] ** 2 + z1[:, 1] ** 2))
    heading = np.sqrt(np.mean(z1[:, 2] ** 2))
    # Summed in another order than numpy's: equal to rounding, not bitwise.
    assert metrics["rms_z1_position"] == pytest.approx(position, rel=1e-12)
    assert metrics["rms_z1_heading"] == pytest.approx(heading, rel=1e-12)
    # The kernel's mixed norm, accumulated over every step, is the two groups together.
    assert np.hypot(position, heading) == pytest.approx(metrics["rms_z1"], rel=1e-12)
    # Listed right after the metric they split (the terminal table reads them together).
    assert list(metrics)[:3] == ["rms_z1", "rms_z1_position", "rms_z1_heading"]


def test_the_per_unit_rms_is_the_whole_run_s_whatever_is_recorded(ship_run, decimated_run):
    full, thinned = compute_metrics(ship_run), compute_metrics(decimated_run)
    assert decimated_run.sizes["time"] < ship_run.sizes["time"] // 5
    for key in PER_UNIT:
        # One compiled kernel, the same steps: the same sums, bit for bit.
        assert thinned[key] == full[key], key
        # Not the RMS of the samples the decimated series kept.
        assert thinned[key] != pytest.approx(rms_z1_by_unit(decimated_run)[key], rel=1e-6), key
    # The groups' squares are rms_z1's, the same samples split by coordinate (summed in
    # another order: equal to rounding).
    assert full["rms_z1_position"] ** 2 + full["rms_z1_heading"] ** 2 == pytest.approx(
        full["rms_z1"] ** 2, rel=1e-12
    )


def test_a_batch_reports_the_per_unit_rms_of_the_single_run(ship_run):
    comps = load_scenario("paper_usv", SHIP).build()
    sim = load_scenario("paper_usv", SHIP).simulation
    (res,), _ = simulate_batch([comps], sim.dt, sim.horizon, late_start=sim.late_start, threads=1)
    got = run_metrics(res, comps[0].coordinate_units)
    want = compute_metrics(ship_run)
    assert list(got)[:3] == ["rms_z1", *PER_UNIT]
    for key in PER_UNIT:
        # The batch kernel and the single-run driver: two compilations (tests/rounding.py).
        assert_close(got[key], want[key], err_msg=key)
    # Without the plant's units, the metrics every plant has.
    assert tuple(run_metrics(res)) == (*METRIC_NAMES, "window")


def test_a_file_without_the_per_coordinate_sums_uses_its_recorded_series(ship_run):
    # An eltrack that did not accumulate them wrote the array up to where they start.
    old = ship_run.copy()
    nu = int(old.attrs["n_actuators"])
    old.attrs = {**old.attrs, "accumulators": old.attrs["accumulators"][: z1sq_offset(nu)]}
    got, want = compute_metrics(old), compute_metrics(ship_run)
    assert list(got) == list(want)
    for key in PER_UNIT:
        # numpy over the recorded samples against the kernel's sums: equal to rounding.
        assert got[key] == pytest.approx(want[key], rel=1e-12)
    assert {k: got[k] for k in METRIC_NAMES} == {k: want[k] for k in METRIC_NAMES}
    with pytest.raises(ValueError, match="no per-unit RMS"):
        metrics_from_accumulators(
            old.attrs["accumulators"], nu, 0.5, 1.0, 1e-3, units=["m", "m", "rad"]
        )


def test_the_names_follow_the_plant_s_units():
    assert metric_names(["m", "m", "rad"])[:3] == ("rms_z1", *PER_UNIT)
    assert metric_names(["rad", "rad"])[:2] == ("rms_z1", "rms_z1_heading")
    assert metric_names() == METRIC_NAMES


def test_an_arm_s_joint_angles_are_one_group_in_radians():
    overrides = {"simulation.horizon": 0.01, "simulation.record_every": 1}
    metrics = compute_metrics(run_scenario(load_scenario("arm2", overrides)))
    assert "rms_z1_position" not in metrics
    assert metrics["rms_z1_heading"] == pytest.approx(metrics["rms_z1"], rel=1e-12)


def test_a_decimated_series_gives_the_rms_of_its_recorded_samples(ship_run):
    ds = ship_run.isel(time=slice(None, None, 10))
    z1 = ds.z1.values[_window(ds)]
    got = rms_z1_by_unit(ds)
    assert got["rms_z1_heading"] == pytest.approx(np.sqrt(np.mean(z1[:, 2] ** 2)), rel=1e-12)
    assert len(z1) == int(np.sum(_window(ship_run)) // 10) + 1


def test_a_window_without_samples_gives_none(ship_run):
    ds = ship_run.copy()
    ds.attrs = {**ds.attrs, "late_start": 2.0}
    assert rms_z1_by_unit(ds) == {"rms_z1_position": None, "rms_z1_heading": None}


def test_a_unit_outside_the_table_names_its_own_group(ship_run):
    ds = ship_run.copy()
    ds["z1"] = ds.z1.copy()
    ds.z1.attrs = {**ds.z1.attrs, "component_units": ["m", "m", "deg"]}
    assert list(rms_z1_by_unit(ds)) == ["rms_z1_position", "rms_z1_deg"]


ROOT = Path(__file__).resolve().parents[1]


def test_every_metric_is_defined_in_docs_metrics(ship_run):
    text = (ROOT / "docs" / "metrics.md").read_text()
    reported = [k for k in compute_metrics(ship_run) if k not in ("window",)]
    for name in [*METRIC_NAMES, *reported, "window"]:
        assert f"`{name}`" in text, name


def test_the_docs_cite_no_file_the_repository_does_not_contain():
    # The specification's notes are not shipped: a citation of "notes §k" sends the reader
    # nowhere. Every decision is numbered in docs/equations.md instead.
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = path.read_text()
        assert "notes §" not in text and "notes.md" not in text, path.name
    assert "## Decisions" in (ROOT / "docs" / "equations.md").read_text()

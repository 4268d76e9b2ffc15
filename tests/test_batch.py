"""The batched kernel: every run of a batch computes what simulate computes for it, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rounding import assert_close, assert_metrics_close

from eltrack import load_scenario, simulate
from eltrack.metrics import METRIC_NAMES, compute_metrics, run_metrics
from eltrack.result import make_dataset
from eltrack.sim.batch import run_batch, simulate_batch
from eltrack.sim.closed_loop import build_closed_loop
from eltrack.sim.simulate import run_loop
from eltrack.status import LOOP_GAIN, NONFINITE_CONTROL, NONFINITE_STATE, OK

HORIZON = 2.0
DT = 1e-3


def _runs(overrides: list[dict]) -> list[tuple]:
    base = load_scenario("paper_usv", {"simulation.horizon": HORIZON})
    return [base.with_overrides(o).build() for o in overrides]


VARIED = [
    {"plant.mass_factor": 0.8, "controller.rbf.seed": 1},
    {"plant.mass_factor": 1.2, "plant.damping_factor": 0.9, "controller.rbf.seed": 2},
    {"plant.coriolis_factor": 1.1, "controller.rbf.width": 2.0, "controller.rbf.seed": 4},
    {"controller.K2": 1e5},  # far too stiff for the step: the run blows up and stops
    {"plant.disturbance.sin_amplitude": [2.0, 0.5, 0.1], "controller.sigma": 0.1},
]


@pytest.fixture(scope="module")
def components():
    return _runs(VARIED)


@pytest.fixture(scope="module")
def one_by_one(components):
    return [simulate(*c, dt=DT, horizon=HORIZON, record_every=50) for c in components]


def _same_metrics(a: dict, b: dict) -> None:
    # The batch kernel and the single-run driver are two compilations (tests/rounding.py).
    assert_metrics_close(a, b, (*METRIC_NAMES, "window"))


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_metrics_bit_identical_to_simulate(components, one_by_one, threads):
    runs, timings = simulate_batch(components, DT, HORIZON, threads=threads)
    assert timings.groups == 1
    assert timings.threads == threads
    for res, ds in zip(runs, one_by_one, strict=True):
        _same_metrics(run_metrics(res), compute_metrics(ds))
        assert res.status == ds.attrs["status_code"]
        assert res.stop_time == ds.attrs["stop_time"]
        assert_close(res.fault_value, ds.attrs["fault_value"])


def test_threads_share_out_one_kernel_bit_for_bit(components):
    # Threads run row slices through the one compiled batch kernel: whatever the count and
    # the slices, each run computes the same bits (the diverging run included).
    serial, _ = simulate_batch(components, DT, HORIZON, record_every=50, threads=1)
    threaded, timings = simulate_batch(components, DT, HORIZON, record_every=50, threads=2)
    assert timings.threads == 2
    for a, b in zip(serial, threaded, strict=True):
        assert (a.status, a.k_done) == (b.status, b.k_done)
        np.testing.assert_array_equal(a.acc, b.acc)
        np.testing.assert_array_equal(a.rec_y, b.rec_y)
        np.testing.assert_array_equal(a.rec_aux, b.rec_aux)


def test_the_diverging_run_stops_and_the_others_finish(components, one_by_one):
    runs, _ = simulate_batch(components, DT, HORIZON, threads=2)
    codes = [r.status for r in runs]
    assert codes[3] in (LOOP_GAIN, NONFINITE_STATE, NONFINITE_CONTROL)
    assert runs[3].stop_time < HORIZON
    assert [c for i, c in enumerate(codes) if i != 3] == [OK] * 4
    assert all(r.stop_time == HORIZON for i, r in enumerate(runs) if i != 3)


def test_decimated_series_equal_the_single_run_record(components, one_by_one):
    runs, _ = simulate_batch(components, DT, HORIZON, record_every=50, threads=2)
    for res, comps, ds in zip(runs, components, one_by_one, strict=True):
        loop = build_closed_loop(*comps)
        batch_ds = make_dataset(res.raw(), *comps, loop.layout)
        for name in ("p", "z1", "tau_actuator", "C2_hat", "W_hat", "lambda_tau"):
            assert_close(batch_ds[name].values, ds[name].values, err_msg=name)
        assert_close(batch_ds["time"].values, ds["time"].values)


# Ĉ2 adapting far too fast: the loop gain reaches 1 at t = 0.132 s, in an RK4 stage, between
# two recorded samples.
STOPS_MID_RUN = {"controller.Gamma_C2": 10.0}


@pytest.mark.parametrize("stopping", [0, 1])
def test_a_run_that_stops_between_records_and_its_neighbours_match_single_runs(stopping):
    """A stop inside an RK4 stage, off the record grid, beside runs that finish: each run of
    the batch equals its own single run (records, the kept last sample, fault value)."""
    overrides = [{"controller.rbf.seed": 5}, {"plant.mass_factor": 0.9}]
    overrides.insert(stopping, STOPS_MID_RUN)
    comps = _runs(overrides)
    runs, _ = simulate_batch(comps, DT, HORIZON, record_every=50, threads=1)
    assert runs[stopping].status == LOOP_GAIN
    assert 0.1 < runs[stopping].stop_time < 0.2
    assert [r.status for i, r in enumerate(runs) if i != stopping] == [OK, OK]
    for res, c in zip(runs, comps, strict=True):
        ds = simulate(*c, dt=DT, horizon=HORIZON, record_every=50)
        _same_metrics(run_metrics(res), compute_metrics(ds))
        assert res.stop_time == ds.attrs["stop_time"]
        assert_close(res.fault_value, ds.attrs["fault_value"])
        batch_ds = make_dataset(res.raw(), *c, build_closed_loop(*c).layout)
        assert_close(batch_ds["time"].values, ds["time"].values)
        for name in ("p", "tau_actuator", "C2_hat", "lambda_tau"):
            assert_close(batch_ds[name].values, ds[name].values, err_msg=name)


def test_runs_with_other_shapes_form_their_own_group(components):
    # The ship under PID: other controller state and parameter sizes, and the closed loop
    # the baselines' tests compile.
    small = load_scenario(
        "paper_usv", {"simulation.horizon": HORIZON, "controller.kind": "pid"}
    ).build()
    mixed = [components[0], small, components[1]]
    runs, timings = simulate_batch(mixed, DT, HORIZON, threads=1)
    assert timings.groups == 2
    reference = simulate(*small, dt=DT, horizon=HORIZON)
    _same_metrics(run_metrics(runs[1]), compute_metrics(reference))
    assert runs[1].y_final.shape != runs[0].y_final.shape


def test_the_batch_drives_each_run_with_the_single_runs_compiled_driver(components):
    # One specialization of the closed loop's driver for both: the batch compiles it (or
    # loads it from the disk cache) as a single run does, before its own kernel, and never a
    # second copy typed on a literal start index.
    plant, reference, controller = components[0]
    loop = build_closed_loop(plant, reference, controller)
    y0 = np.concatenate([plant.initial_state, controller.initial_state])
    for threads in (1, 2):
        runs, _ = run_batch(
            loop,
            [plant.params],
            [reference.params],
            [controller.params],
            [y0],
            plant.actuator_size,
            DT,
            20,
            1.0,
            threads=threads,
        )
        assert runs[0].status == OK and runs[0].k_done == 21
    raw = run_loop(loop, plant, reference, controller, DT, 20, 1)
    assert raw.status == OK
    assert len(loop.advance.signatures) == 1
    # ...and one of the right-hand side, which compile_driver compiles first on its own.
    assert len(loop.rhs.signatures) == 1
    assert_close(raw.y[-1], runs[0].y_final)


def test_read_only_parameters_compile_no_second_right_hand_side(components):
    # The driver passes borrowed (writable) views to the right-hand side whatever the
    # caller's arrays are: compiled first, it must be compiled for those, not for the
    # caller's read-only type, which would compile it a second time under the driver.
    plant, reference, controller = components[1]
    params = plant.params.copy()
    params.setflags(write=False)
    plant = dataclasses.replace(plant, params=params)
    loop = build_closed_loop(plant, reference, controller)
    raw = run_loop(loop, plant, reference, controller, DT, 20, 1)
    assert raw.status == OK
    assert len(loop.rhs.signatures) == 1


def test_run_batch_rejects_arrays_that_do_not_stack(components):
    small = _runs([{"controller.rbf.nodes": 7}])[0]
    plant, reference, controller = components[0]
    loop = build_closed_loop(plant, reference, controller)
    with pytest.raises(ValueError, match="controller parameters: runs of one batch need equal"):
        run_batch(
            loop,
            [plant.params, plant.params],
            [reference.params, reference.params],
            [controller.params, small[2].params],
            [np.concatenate([plant.initial_state, controller.initial_state])] * 2,
            plant.actuator_size,
            DT,
            10,
            1.0,
        )


def test_simulate_batch_names_an_entry_that_is_not_a_triple(components):
    plant, reference, _ = components[0]
    with pytest.raises(ValueError, match=r"runs\[1\]: expected a \(plant, reference, controller\)"):
        simulate_batch([components[0], (plant, reference)], DT, HORIZON)


def test_interpreted_batch_matches_interpreted_simulate():
    comps = _runs(
        [{"controller.rbf.nodes": 5}, {"controller.rbf.nodes": 5, "plant.mass_factor": 1.0}]
    )
    runs, timings = simulate_batch(comps, DT, 0.02, compiled=False)
    assert timings.threads == 1
    for res, c in zip(runs, comps, strict=True):
        ds = simulate(*c, dt=DT, horizon=0.02, compiled=False)
        _same_metrics(run_metrics(res), compute_metrics(ds))


def _longest_stall_during(call) -> tuple[float, float]:
    """(longest pause of this thread's loop, duration of ``call``) with ``call`` in a thread.

    The other thread starts ``call`` only once this one is looping.
    """
    import threading
    import time

    looping, done = threading.Event(), threading.Event()
    took = []

    def target():
        try:
            looping.wait(10)
            start = time.perf_counter()
            call()
            took.append(time.perf_counter() - start)
        finally:
            done.set()

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    longest, last = 0.0, time.perf_counter()
    deadline = last + 120
    while not done.is_set() and last < deadline:
        looping.set()
        now = time.perf_counter()
        longest, last = max(longest, now - last), now
    worker.join(10)
    assert took, "the call failed or did not end"
    return longest, took[0]


def test_the_compiled_calls_release_the_gil(components):
    # A compiled call holding the GIL stops this thread for all of it; without the GIL this
    # thread only waits for the operating system's scheduler, milliseconds. The serial batch
    # kernel (a Dask worker's) and the single-run driver in one call (simulate makes fifty,
    # for its progress callback); numba's threaded kernel gives up the GIL in its parallel
    # region whatever the flag, so it would prove nothing here.
    from eltrack.sim.simulate import run_loop

    plant, reference, controller = components[0]
    loop = build_closed_loop(plant, reference, controller)
    simulate_batch([components[0]], DT, 0.01, threads=1)
    run_loop(loop, plant, reference, controller, DT, 10)
    stall, took = _longest_stall_during(
        lambda: simulate_batch(components[:2] * 2, DT, 200.0, threads=1)
    )
    assert stall < 0.3 * took, (stall, took)
    stall, took = _longest_stall_during(
        lambda: run_loop(loop, plant, reference, controller, DT, 400_000, 1000, chunks=1)
    )
    assert stall < 0.3 * took, (stall, took)


@pytest.mark.parametrize("threads", [1, 2])
def test_a_run_whose_model_raises_is_a_run_of_its_own(threads):
    # The kernel call unwinds every run of its group: simulate_batch then runs them one at a
    # time, and only the run whose model raised stops; the other is the single run, exactly.
    from pathlib import Path

    from eltrack.plants.user import load_user_module
    from eltrack.status import MODEL_RAISED

    root = Path(__file__).parents[1]
    example = load_user_module(str(root / "examples/user_plant.py"))

    def gravity(p):
        if p[0] > 0.7:  # a table that ends at 0.7 rad
            raise RuntimeError(f"theta beyond the table: {p[0]:.3f}")
        return example.gravity(p)

    scenario = load_scenario(root / "examples/user_plant.toml", {"simulation.horizon": 2.0})
    _, _, controller = scenario.build()
    from eltrack import el_plant, sinusoid_reference

    plant = el_plant(example.inertia, example.coriolis, gravity, initial_position=[0.3, 0.8])
    runs = [
        (plant, sinusoid_reference([0.3, 0.8], [a, 0.2], [0.7, 1.1]), controller)
        for a in (0.1, 0.6)
    ]
    out, _ = simulate_batch(runs, 1e-3, 2.0, record_every=10, late_start=1.0, threads=threads)
    alone = [simulate(*r, dt=1e-3, horizon=2.0, record_every=10, late_start=1.0) for r in runs]
    assert [r.status for r in out] == [OK, MODEL_RAISED]
    assert "RuntimeError: theta beyond the table" in out[1].error
    # The raise stops the run at the step in which it came: the reference 0.3 + 0.6 sin 0.7 t
    # passes 0.7 rad at t = 1.04 s, the arm a few milliseconds after.
    assert out[1].error == (
        f"in the RK4 step to t = {out[1].stop_time + 1e-3:.10g} s: RuntimeError: theta "
        "beyond the table: 0.700"
    )
    assert 1.04 < out[1].stop_time < 1.1
    for res, ds, comps in zip(out, alone, runs, strict=True):
        assert res.stop_time == ds.attrs["stop_time"]
        again = make_dataset(res.raw(), *comps, build_closed_loop(*comps).layout)
        assert again.attrs["status"] == ds.attrs["status"]
        assert_close(again.p.values, ds.p.values)
        assert_close(run_metrics(res)["rms_z1"], compute_metrics(ds)["rms_z1"])

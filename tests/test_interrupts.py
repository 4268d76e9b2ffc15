"""Ctrl-C in the campaign command: never lost, never in the middle of the cluster's start."""

from __future__ import annotations

import _thread
import gc
import logging
import os
import signal
import sys
import threading
import time
import weakref

import numpy as np
import pytest

from eltrack import campaign_cli
from eltrack.interrupts import held_interrupts, interrupts_outside_finalizers, stop_requests


def _busy(seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(0.005)


def _signal_here() -> None:
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(1000):  # the handler runs at this loop's first check, in the finalizer
        pass


class _Finalized:
    def __del__(self) -> None:
        _signal_here()


class _Object:
    pass


def _in_del() -> None:
    _Finalized()


def _in_weakref_callback() -> None:
    obj = _Object()
    ref = weakref.ref(obj, lambda _: _signal_here())
    del obj
    assert ref() is None


def _in_weakref_finalize() -> None:
    obj = _Object()
    weakref.finalize(obj, _signal_here)
    del obj


def _in_generator_closed_by_collection() -> None:
    def counting():
        try:
            yield 1
        finally:
            _signal_here()

    it = counting()
    next(it)
    del it


def _in_gc_callback() -> None:
    def callback(phase, info):
        if phase == "start":
            _signal_here()

    gc.callbacks.append(callback)
    try:
        gc.collect()
    finally:
        gc.callbacks.remove(callback)


def _seconds_to_interrupt(handler, finalize=_in_del) -> float | None:
    """Run a finalizer that gets SIGINT, then wait up to 2 s: how long after the finalizer's
    call the KeyboardInterrupt came (0 if during it), or None."""
    previous = signal.signal(signal.SIGINT, handler)
    returned = []
    try:
        try:
            with interrupts_outside_finalizers():
                # The call may take long (a full collection in a large process): the time
                # that counts is from its end.
                finalize()
                returned.append(time.monotonic())
                _busy(2.0)
        except KeyboardInterrupt:
            return time.monotonic() - returned[0] if returned else 0.0
        return None
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize(
    "finalize",
    [
        _in_del,
        _in_weakref_callback,
        _in_weakref_finalize,
        _in_generator_closed_by_collection,
        _in_gc_callback,
    ],
)
def test_a_ctrl_c_handled_inside_a_finalizer_is_raised_outside_it(finalize, capfd):
    # Python drops an exception raised in a finalizer; distributed's Future.__del__ runs in
    # the campaign's main thread, so the signal can be handled there (seen: one Ctrl-C in
    # eight lost by the command).
    waited = _seconds_to_interrupt(signal.default_int_handler, finalize)
    assert waited is not None and waited < 0.5
    assert "Exception ignored" not in capfd.readouterr().err


def test_an_interrupt_redelivered_while_the_hook_still_runs_is_not_lost(monkeypatch, capfd):
    # The hook starts the thread that redelivers the interrupt; on a loaded machine the main
    # thread can still be inside that start when the 10 ms are up, and an exception raised in
    # the hook is dropped as well (seen once in a test run: "Exception ignored in
    # sys.unraisablehook", and the campaign ran on). Here the start always outlasts them.
    class SlowStart(threading.Timer):
        def start(self) -> None:
            super().start()
            if threading.current_thread() is threading.main_thread():
                time.sleep(0.05)

    monkeypatch.setattr(threading, "Timer", SlowStart)
    waited = _seconds_to_interrupt(signal.default_int_handler)
    assert waited is not None and waited < 0.5
    assert "Exception ignored" not in capfd.readouterr().err


def test_an_interrupt_redelivered_while_the_hook_reports_another_error_is_not_lost(
    monkeypatch, capfd
):
    # Right after the dropped Ctrl-C, another finalizer fails, and the hook that was there
    # before (pytest's, rich's redirected stderr in the command) takes its time to report it:
    # the redelivery must wait for that too.
    def slow_report(unraisable) -> None:
        deadline = time.monotonic() + 0.05
        while time.monotonic() < deadline:
            pass
        sys.stderr.write(f"reported {unraisable.exc_type.__name__}\n")

    class _Failing:
        def __del__(self) -> None:
            raise ValueError("another finalizer's error")

    monkeypatch.setattr(sys, "unraisablehook", slow_report)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt), interrupts_outside_finalizers():
            _Finalized()
            _Failing()
            _busy(1.0)
    finally:
        signal.signal(signal.SIGINT, previous)
    err = capfd.readouterr().err
    assert "reported ValueError" in err
    assert "Exception ignored" not in err


def test_an_interrupt_redelivered_as_the_block_ends_is_raised_by_the_block(monkeypatch):
    # The redelivery marks SIGINT from its timer thread while the block is ending: the mark
    # must come before the block's end (which then raises it), not after, in the caller's
    # code. Here the mark is slow enough for the block to end in between, if it may.
    ended = threading.Event()
    mark = _thread.interrupt_main

    def slow_mark(*args) -> None:
        ended.wait(0.3)
        mark(*args)

    monkeypatch.setattr(_thread, "interrupt_main", slow_mark)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    where = "nowhere"
    try:
        try:
            with interrupts_outside_finalizers():
                _Finalized()
                _busy(0.2)
            ended.set()
            _busy(0.6)
        except KeyboardInterrupt:
            where = "after the block" if ended.is_set() else "from the block"
    finally:
        signal.signal(signal.SIGINT, previous)
    assert where == "from the block"


def test_an_interrupt_due_when_the_block_ends_is_raised_by_the_block():
    # A local's finalizer runs as the function returns, inside the decorator: the
    # KeyboardInterrupt must come from the call, not later in the caller's code.
    @interrupts_outside_finalizers()
    def run() -> str:
        finalized = _Finalized()  # noqa: F841 - let go of as the frame goes
        return "result"

    hook = sys.unraisablehook
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            run()
        _busy(0.1)  # nothing comes after
    finally:
        signal.signal(signal.SIGINT, previous)
    assert sys.unraisablehook is hook


def test_the_command_s_handler_gets_the_interrupt_from_outside_the_finalizer_too():
    level = logging.getLogger("distributed").level
    try:
        waited = _seconds_to_interrupt(campaign_cli._interrupt)
    finally:
        logging.getLogger("distributed").setLevel(level)
    assert waited is not None and waited < 0.5
    # ...and remembers it, for a KeyboardInterrupt that a library might catch.
    assert campaign_cli._INTERRUPTED.is_set()
    campaign_cli._INTERRUPTED.clear()


def test_a_signal_during_a_held_block_reaches_its_handler_when_the_block_ends():
    seen = []

    def record(signum, frame):
        seen.append(signum)

    previous = signal.signal(signal.SIGINT, record)
    try:
        with held_interrupts():
            os.kill(os.getpid(), signal.SIGINT)
            _busy(0.05)
            inside = list(seen)
        after = list(seen)
        assert signal.getsignal(signal.SIGINT) is record
    finally:
        signal.signal(signal.SIGINT, previous)
    assert inside == [] and after == [signal.SIGINT]


def test_the_default_handler_raises_after_the_held_block_and_a_second_signal_inside_it():
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        finished = False
        with pytest.raises(KeyboardInterrupt), held_interrupts():
            os.kill(os.getpid(), signal.SIGINT)
            _busy(0.05)
            finished = True
        assert finished
        # Pressed twice, Ctrl-C is not held: the block stops at the second.
        reached = False
        with pytest.raises(KeyboardInterrupt), held_interrupts():
            os.kill(os.getpid(), signal.SIGINT)
            _busy(0.05)
            os.kill(os.getpid(), signal.SIGINT)
            _busy(0.05)
            reached = True
        assert not reached
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


# --- a single run: Ctrl-C stops it between stretches of steps, and keeps them ---------------


def _ship(horizon: float):
    from eltrack import load_scenario

    return load_scenario(
        "paper_usv", {"simulation.horizon": horizon, "simulation.record_every": 10}
    )


def test_stop_requests_notes_the_first_signal_and_passes_the_second_on():
    with stop_requests() as requested:
        assert not requested()
        signal.raise_signal(signal.SIGINT)
        assert requested()
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_ctrl_c_during_a_run_keeps_the_steps_taken_bit_for_bit():
    from eltrack import SimulationInterrupted, compute_metrics, run_scenario
    from eltrack.controllers.base import INTERRUPTED

    whole = run_scenario(_ship(10.0))

    def press_ctrl_c(fraction: float) -> None:
        if 0.4 <= fraction < 0.42:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(SimulationInterrupted) as stop:
        run_scenario(_ship(10.0), progress=press_ctrl_c)
    assert isinstance(stop.value, KeyboardInterrupt)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    cut = stop.value.dataset
    # Stopped at the end of the stretch (a fiftieth of the 10 001 steps) in which it came.
    assert cut.attrs["status_code"] == INTERRUPTED
    assert cut.attrs["status"] == f"stopped at t = {cut.attrs['stop_time']:.10g} s: interrupted"
    assert 4.0 <= cut.attrs["stop_time"] < 4.0 + 10.0 / 50 + 1e-3
    assert cut.attrs["n_steps"] == round(cut.attrs["stop_time"] / 1e-3)
    assert "[controller]" in cut.attrs["scenario"]
    # Every regular sample as the whole run has it, then the last step taken (a stop keeps
    # its last moment), as a run that records every step has it.
    kept = whole.isel(time=slice(0, cut.sizes["time"] - 1))
    assert cut.time.values[-1] == cut.attrs["stop_time"]
    every = run_scenario(_ship(10.0).with_overrides({"simulation.record_every": 1}))
    last = every.isel(time=round(cut.attrs["stop_time"] / 1e-3))
    for name in ("eta", "nu", "tau", "C2_hat", "W_hat", "loop_gain"):
        np.testing.assert_array_equal(cut[name].values[:-1], kept[name].values)
        np.testing.assert_array_equal(cut[name].values[-1], last[name].values)
    metrics = compute_metrics(cut)
    assert metrics["status"] == cut.attrs["status"] and metrics["n_steps"] == cut.attrs["n_steps"]


def test_a_ctrl_c_as_the_run_ends_still_raises_with_the_whole_run():
    from eltrack import SimulationInterrupted, run_scenario

    def at_the_end(fraction: float) -> None:
        if fraction == 1.0:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(SimulationInterrupted) as stop:
        run_scenario(_ship(2.0), progress=at_the_end)
    assert stop.value.dataset.attrs["status"] == "ok"
    assert stop.value.dataset.attrs["n_steps"] == 2000


def test_a_second_ctrl_c_during_a_run_stops_it_at_once():
    from eltrack import SimulationInterrupted, run_scenario

    def twice(fraction: float) -> None:
        # Both before the run reaches its next check: the user pressed Ctrl-C again.
        if fraction >= 0.2:
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt) as stop:
        run_scenario(_ship(2.0), progress=twice)
    assert not isinstance(stop.value, SimulationInterrupted)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_ctrl_c_during_a_comparison_keeps_the_controllers_run():
    from eltrack.controllers.base import INTERRUPTED
    from eltrack.interrupts import Interrupted
    from eltrack.studies.compare import compare

    def during_pid(name: str, fraction: float) -> None:
        if name == "pid" and 0.5 <= fraction < 0.52:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(Interrupted) as stop:
        compare(_ship(4.0), ["ranb", "pid", "sliding_mode_sat"], progress=during_pid)
    assert str(stop.value) == "during pid, after 1 of 3 controllers"
    first, cut = stop.value.result.runs
    assert first.status == "ok" and first.dataset.attrs["n_steps"] == 4000
    assert cut.name == "pid" and cut.dataset.attrs["status_code"] == INTERRUPTED
    assert cut.status.endswith(": interrupted") and 2.0 <= cut.dataset.attrs["stop_time"] < 2.1


def test_ctrl_c_during_a_sweep_keeps_the_values_run(tmp_path):
    from eltrack.interrupts import Interrupted
    from eltrack.studies.sweep import sweep

    def at_the_second(value: float, fraction: float) -> None:
        if value == 0.2 and 0.25 <= fraction < 0.27:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(Interrupted) as stop:
        sweep(_ship(4.0), "controller.sigma", [0.1, 0.2, 0.3], progress=at_the_second)
    assert str(stop.value) == "at controller.sigma = 0.2, after 1 of 3 values"
    result = stop.value.result
    assert [pt.value for pt in result.points] == [0.1, 0.2]
    assert result.points[1].metrics["status"].endswith(": interrupted")
    result.write(tmp_path)
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[2].endswith("interrupted")


# --- the command's first moments ------------------------------------------------------------


class _CtrlCOnImport:
    """A finder that is pressed Ctrl-C on while the command line's module is imported."""

    def find_spec(self, name, path=None, target=None):
        if name == "eltrack.cli":
            raise KeyboardInterrupt
        return None


def test_ctrl_c_while_the_command_line_is_imported_exits_130(monkeypatch):
    from eltrack.__main__ import main

    monkeypatch.delitem(sys.modules, "eltrack.cli", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_CtrlCOnImport(), *sys.meta_path])
    with pytest.raises(SystemExit) as stop:
        main()
    assert stop.value.code == 130


def test_ctrl_c_while_typer_builds_the_command_exits_130(monkeypatch):
    from eltrack import cli

    def building() -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "app", building)
    monkeypatch.setattr(cli, "_OWN_PROCESS", False)  # main() sets it; put back after
    monkeypatch.setattr(gc, "freeze", lambda: None)  # main() freezes the collector on exit
    with pytest.raises(SystemExit) as stop:
        cli.main()
    assert stop.value.code == 130


def test_a_long_run_is_stepped_in_bounded_stretches(monkeypatch):
    # A Ctrl-C is seen between compiled calls only: their length is capped (here at 100
    # steps instead of a fiftieth, 200), and the result does not depend on it.
    from eltrack import run_scenario
    from eltrack.sim import simulate as simulate_module

    whole = run_scenario(_ship(10.0))
    calls: list[float] = []
    monkeypatch.setattr(simulate_module, "MAX_STRETCH", 100)
    capped = run_scenario(_ship(10.0), progress=calls.append)
    assert len(calls) == 101 and calls[-1] == 1.0
    for name in ("eta", "tau", "W_hat"):
        np.testing.assert_array_equal(capped[name].values, whole[name].values)

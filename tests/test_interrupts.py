"""Ctrl-C as a request: noted by the handler, acted on at safe points, never lost."""

from __future__ import annotations

import gc
import signal
import sys
import threading

import numpy as np
import pytest

from eltrack.interrupts import stop_requests


class _Finalized:
    def __del__(self) -> None:
        signal.raise_signal(signal.SIGINT)


def test_a_block_notes_the_first_signal_raises_the_second_and_puts_the_handler_back():
    previous = signal.getsignal(signal.SIGINT)
    with stop_requests() as requested:
        assert not requested()
        signal.raise_signal(signal.SIGINT)
        assert requested()
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is previous
    # The answer stays after the block, and the next block starts afresh.
    assert requested()
    with stop_requests() as again:
        assert not again()


def test_a_signal_in_a_finalizer_is_noted_not_lost(capfd):
    # Python drops an exception raised in a finalizer (distributed's Future.__del__ runs in
    # the campaign's main thread): a handler that raised would lose the Ctrl-C there.
    with stop_requests() as requested:
        _Finalized()
        gc.collect()
        assert requested()
    assert "Exception ignored" not in capfd.readouterr().err


def test_nested_blocks_share_their_requests():
    # A campaign's replay (a run with its own block) inside the campaign's block: a Ctrl-C
    # during the inner one stops the outer one too, and a second raises at once.
    with stop_requests() as outer:
        with stop_requests() as inner:
            signal.raise_signal(signal.SIGINT)
            assert inner() and outer()
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)
        assert outer()
        # The inner block did not take the outer one's handler away.
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_sigterm_is_a_request_too_when_asked_and_its_default_comes_back():
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    with stop_requests((signal.SIGINT, signal.SIGTERM)) as requested:
        # Replaced, or the signal below would end the test process.
        assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
        signal.raise_signal(signal.SIGTERM)
        assert requested()
        # A second, whose default would end the process, raises instead: what is open closes.
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_an_ignored_signal_and_other_threads_are_left_alone():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with stop_requests() as requested:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)
            assert not requested()
    finally:
        signal.signal(signal.SIGINT, previous)
    seen = []

    def in_a_thread() -> None:
        with stop_requests() as requested:
            seen.append((signal.getsignal(signal.SIGINT), requested()))

    thread = threading.Thread(target=in_a_thread)
    thread.start()
    thread.join()
    assert seen == [(signal.default_int_handler, False)]


def test_a_second_signal_goes_to_the_program_s_own_handler():
    calls = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: calls.append(signum))
    try:
        with stop_requests() as requested:
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGINT)
            assert requested() and calls == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, previous)


# --- a single run: Ctrl-C stops it between stretches of steps, and keeps them ---------------


def _ship(horizon: float):
    from eltrack import load_scenario

    return load_scenario(
        "paper_usv", {"simulation.horizon": horizon, "simulation.record_every": 10}
    )


def test_ctrl_c_during_a_run_keeps_the_steps_taken_bit_for_bit():
    from eltrack import SimulationInterrupted, compute_metrics, run_scenario
    from eltrack.status import INTERRUPTED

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
    from eltrack.interrupts import Interrupted
    from eltrack.status import INTERRUPTED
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

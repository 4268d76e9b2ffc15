"""References from a user's Python function and from CSV samples: the load-time derivative
check, the splines against scipy and finite differences, the holds, the smoothness warning, the
malformed files, the scenario tables, and closed loops on them."""

from __future__ import annotations

import copy
import gc
import pickle
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from numba import njit
from rounding import assert_close
from scipy.interpolate import BPoly, make_interp_spline

from eltrack import (
    SmoothnessWarning,
    csv_reference,
    load_campaign,
    load_scenario,
    pid_controller,
    python_reference,
    simulate,
    spline_reference,
    waypoint_reference,
)
from eltrack._jit import bridge
from eltrack.controllers.gain_rules import input_scale
from eltrack.references import check_derivatives
from eltrack.scenario import ScenarioError
from eltrack.sim.closed_loop import build_closed_loop
from eltrack.status import MODEL_RAISED

EPS = np.finfo(float).eps


# --- a user's function --------------------------------------------------------------------


def _lissajous(t, a=1.0, w=2.0):
    """p = [a sin wt, t^2 / 2]: its derivatives by hand."""
    s, c = np.sin(w * t), np.cos(w * t)
    return (
        np.array([a * s, 0.5 * t * t]),
        np.array([a * w * c, t]),
        np.array([-a * w * w * s, 1.0]),
    )


def _wrong_rate(t, a=1.0, w=2.0):
    p, v, acc = _lissajous(t, a, w)
    v[1] *= 1.0 + 1e-5  # a derivative off by 10 ppm: wrong, and the check must see it
    return p, v, acc


def _wrong_acceleration(t, a=1.0, w=2.0):
    p, v, acc = _lissajous(t, a, w)
    return p, v, -acc  # a sign error in p_d''


@njit
def _lissajous_compiled(t, a, w):
    s, c = np.sin(w * t), np.cos(w * t)
    out = np.empty((3, 2))
    out[0, 0], out[0, 1] = a * s, 0.5 * t * t
    out[1, 0], out[1, 1] = a * w * c, t
    out[2, 0], out[2, 1] = -a * w * w * s, 1.0
    return out


@njit
def _compiled_wrong_rate(t, a, w):
    out = _lissajous_compiled(t, a, w)
    out[1, 0] = -out[1, 0]
    return out


def test_right_derivatives_pass_and_the_values_are_the_functions():
    ref = python_reference(_lissajous, {"a": 3.0}, horizon=20.0)
    assert ref.n == 2
    for t in (0.0, 1.3, 17.9):
        got = ref(t)
        want = _lissajous(t, 3.0)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)  # the same Python function, called back


def test_a_copy_of_a_python_reference_keeps_its_function_after_the_original_goes():
    ref = python_reference(_lissajous, {"a": 3.0}, horizon=5.0)
    key = int(ref.params[-1])
    copies = [pickle.loads(pickle.dumps(ref)), copy.copy(ref), copy.deepcopy(ref)]
    del ref
    gc.collect()
    for c in copies:
        np.testing.assert_array_equal(np.stack(c(1.1)), np.stack(_lissajous(1.1, 3.0)))
    # And once none is left, the function is let go (no registry that only grows).
    del copies, c
    gc.collect()
    assert key not in bridge._models


def test_a_fast_large_reference_is_not_flagged():
    # |p'''| = 1e3 * 40^3: the truncation error of a fixed-tolerance check would flag it; the
    # tolerance estimated from the differences themselves does not.
    def fast(t):
        s, c = np.sin(40.0 * t), np.cos(40.0 * t)
        return np.array([1e3 * s]), np.array([4e4 * c]), np.array([-1.6e6 * s])

    python_reference(fast, horizon=100.0)


@pytest.mark.parametrize(
    ("function", "derivative", "of"),
    [(_wrong_rate, "p_d'[1]", "p_d[1]"), (_wrong_acceleration, "p_d''[0]", "p_d'[0]")],
)
def test_a_wrong_derivative_is_named_with_its_time_and_both_values(function, derivative, of):
    with pytest.raises(ValueError, match="is not the derivative") as info:
        python_reference(function, horizon=10.0)
    text = str(info.value)
    i = int(derivative[-2])
    assert f"{derivative} (coordinate {i}) is not the derivative of its {of} at t = " in text
    found = re.search(r"at t = (\S+) s: the function gives (\S+), central differences of "
                      r"\S+ give (\S+)$", text)  # fmt: skip
    assert found is not None, text
    shown, given, differenced = (float(g) for g in found.groups())
    # The first check time, 10 (sqrt 5 - 1) / 2 / 8 s; the function's own value there; and
    # the central difference, which is the true derivative to well inside the 10 ppm error.
    t = 10.0 * (np.sqrt(5.0) - 1.0) / 16
    assert shown == pytest.approx(t, rel=1e-6)
    d = 1 if derivative.startswith("p_d'[") else 2
    assert given == pytest.approx(function(t)[d][i], rel=1e-8)
    assert differenced == pytest.approx(_lissajous(t)[d][i], rel=1e-7)


def test_a_compiled_function_runs_compiled_and_is_checked_too():
    ref = python_reference(_lissajous_compiled, {"a": 3.0, "w": 0.5}, horizon=20.0)
    assert hasattr(ref.kernel, "py_func")
    np.testing.assert_array_equal(ref.params, [3.0, 0.5])  # the options, as data
    for t in (0.0, 2.2, 19.0):
        # numba's sin and numpy's round alike to an ulp or so (two compilations).
        np.testing.assert_allclose(np.stack(ref(t)), _lissajous(t, 3.0, 0.5), rtol=1e-14)
    with pytest.raises(ValueError, match=r"p_d'\[0\] \(coordinate 0\) is not the derivative"):
        python_reference(_compiled_wrong_rate, {"a": 1.0, "w": 1.0}, horizon=5.0)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"b": 1.0}, r"options: _lissajous\(t, \*\*options\): .*'b'"),
        ({"a": "big"}, "options.a: must be a real number"),
        ({"a": float("nan")}, "options.a: must be finite"),
    ],
)
def test_bad_options_are_named(options, message):
    with pytest.raises(ValueError, match=message):
        python_reference(_lissajous, options, horizon=1.0)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ((np.zeros(2), np.zeros(2)), "returned a tuple of 2"),
        (np.zeros((2, 2)), r"returned shape \(2, 2\)"),
        ("p", "returned str"),
    ],
)
def test_a_result_of_the_wrong_form_is_named(value, message):
    with pytest.raises(ValueError, match=message):
        python_reference(lambda t: value, horizon=1.0)


def test_a_function_that_raises_later_is_named_with_the_time():
    def late(t):
        if t > 3.0:
            raise ZeroDivisionError("no")
        return _lissajous(t)

    with pytest.raises(ValueError, match=r"raised ZeroDivisionError near t = 3\.\d+ s: no"):
        python_reference(late, horizon=10.0)


# --- splines through samples --------------------------------------------------------------


def _series(m: int = 41, horizon: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, horizon, m)
    return t, np.stack([0.4 + 0.6 * np.sin(0.8 * t), 0.9 + 0.5 * np.sin(1.3 * t + 0.5)], 1)


def _rounding_bound(ref, t: float) -> np.ndarray:
    """A bound of the power-basis Horner rounding at t, per coordinate and derivative:
    (k + 1) ulps of the sum of |c_r| s^(k - r) (and of the derivatives' terms)."""
    params = ref.params
    n, m, order = (int(v) for v in params[:3])
    x = params[3 : 4 + m]
    j = min(max(int(np.searchsorted(x, t, side="right")) - 1, 0), m - 1)
    s = abs(t - x[j])
    c = np.abs(params[4 + m :].reshape(m, n, order)[j])
    k = order - 1
    powers = k - np.arange(order)
    terms = [
        c @ s**powers,
        c[:, :-1] @ (powers[:-1] * s ** (powers[:-1] - 1.0)),
        c[:, :-2] @ (powers[:-2] * (powers[:-2] - 1) * s ** (powers[:-2] - 2.0)),
    ]
    return 4 * (k + 1) * EPS * np.stack(terms)


def test_the_spline_is_scipys_quintic_through_the_samples():
    t, p = _series()
    ref = spline_reference(t, p)
    got = ref.sample(t)
    # Through the samples, to rounding of the samples' size.
    np.testing.assert_allclose(got[:, 0], p, rtol=0, atol=8 * EPS * np.abs(p).max())
    # At rest at the ends (the "rest" conditions).
    np.testing.assert_allclose(got[[0, -1], 1:], 0.0, atol=1e-12)
    # scipy's own evaluation (de Boor) of the same spline, between the samples.
    bc = [(1, 0.0), (2, 0.0)]
    splines = [make_interp_spline(t, p[:, i], k=5, bc_type=(bc, bc)) for i in range(2)]
    for tk in np.linspace(0.0, 4.0, 97)[1:-1] + 0.013:
        mine = ref(tk)
        bound = _rounding_bound(ref, tk)
        for d in range(3):
            theirs = np.array([s(tk, nu=d) for s in splines])
            # Two evaluations of one polynomial, each to its own rounding: the power form's
            # bound, plus de Boor's (a few ulps of the values' scale at each derivative order).
            scale = np.abs(np.stack([s(t, nu=d) for s in splines])).max(axis=1)
            np.testing.assert_array_less(np.abs(mine[d] - theirs), bound[d] + 64 * EPS * scale)


def test_the_splines_derivatives_are_those_of_its_position():
    t, p = _series()
    for ref in (spline_reference(t, p), waypoint_reference(t[::8], p[::8])):
        # The same check a user's function gets, over the samples' span.
        check_derivatives(ref, 4.0)
        # And by hand at a few points with step 1e-4 s: O(h^2) error, h^2 |p'''| ~ 1e-8.
        h = 1e-4
        for tk in (0.37, 1.91, 3.33):
            lo, mid, hi = ref(tk - h), ref(tk), ref(tk + h)
            np.testing.assert_allclose(mid[1], (hi[0] - lo[0]) / (2 * h), atol=1e-7)
            np.testing.assert_allclose(mid[2], (hi[1] - lo[1]) / (2 * h), atol=1e-6)


def test_waypoints_are_reached_at_rest_along_minimum_jerk_segments():
    t = np.array([0.0, 1.0, 3.0, 3.5])
    p = np.array([[0.0, 1.0], [2.0, 1.0], [-1.0, 0.0], [0.0, 0.5]])
    ref = waypoint_reference(t, p)
    got = ref.sample(t)
    np.testing.assert_allclose(got[:, 0], p, atol=1e-15)
    np.testing.assert_allclose(got[:, 1:], 0.0, atol=1e-13)
    # The minimum-jerk segment p_a + (p_b - p_a)(10 s^3 - 15 s^4 + 6 s^5), s = (t - t_a) / T.
    for tk in (0.3, 1.7, 3.2):
        j = int(np.searchsorted(t, tk)) - 1
        T = t[j + 1] - t[j]
        s = (tk - t[j]) / T
        shape = 10 * s**3 - 15 * s**4 + 6 * s**5
        rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        acc = (60 * s - 180 * s**2 + 120 * s**3) / T**2
        dp = p[j + 1] - p[j]
        pd, pd1, pd2 = ref(tk)
        np.testing.assert_allclose(pd, p[j] + dp * shape, atol=1e-14)
        np.testing.assert_allclose(pd1, dp * rate, atol=1e-13)
        np.testing.assert_allclose(pd2, dp * acc, atol=1e-12)
        bp = [BPoly.from_derivatives(t, np.stack([p[:, i], 0 * t, 0 * t], 1)) for i in range(2)]
        np.testing.assert_allclose(pd2, [b(tk, nu=2) for b in bp], atol=1e-12)


def test_the_reference_holds_its_first_and_last_positions_at_rest():
    t, p = _series()
    t = t + 1.0  # starts at 1 s: held at the first sample before
    ref = spline_reference(t, p)
    for tk, row in ((0.0, 0), (0.5, 0), (5.0, -1), (1e4, -1)):
        pd, pd1, pd2 = ref(tk)
        np.testing.assert_allclose(pd, p[row], atol=8 * EPS)
        np.testing.assert_array_equal(pd1, 0.0)
        np.testing.assert_array_equal(pd2, 0.0)


def test_a_reference_whose_derivatives_jump_warns_and_a_smooth_one_does_not():
    t, p = _series()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        spline_reference(t, p)  # at rest at both ends: the holds join smoothly
        waypoint_reference(t[::10], p[::10])  # C2; its third derivative jumps, allowed
    # Still moving at its last sample, 4 s: the hold stops it at once. It moves at its first
    # too, but at t = 0, where the run starts: no hold before it is ever reached.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        spline_reference(t, p, ends="natural")
    assert [w.category for w in caught] == [SmoothnessWarning]
    assert re.search(r"p_d'\[0\] jumps at t = 4 s \(the last sample\)", str(caught[0].message))
    # Starting later than 0 s, moving: the hold before it jumps too (the first is named).
    with pytest.warns(SmoothnessWarning, match=r"jumps at t = 1 s \(the first sample\).*α̇"):
        spline_reference(t + 1.0, p, ends="natural")


# --- CSV files ------------------------------------------------------------------------------


def _write(path, header: str, rows: np.ndarray) -> None:
    lines = [header] + [",".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")


def test_a_csv_series_is_the_spline_of_its_columns(tmp_path):
    t, p = _series()
    path = tmp_path / "path.csv"
    # Columns in another order than the coordinates', a comment line and a blank one.
    path.write_text(
        "# joint angles\nq2,t,q1\n\n"
        + "\n".join(
            f"{b:.17g},{a:.17g},{c:.17g}" for a, c, b in zip(t, p[:, 0], p[:, 1], strict=True)
        )
    )
    ref = csv_reference(path, columns=["q1", "q2"])
    np.testing.assert_array_equal(ref.params, spline_reference(t, p).params)
    assert ref.name == "csv:path.csv"
    way = csv_reference(path, columns=["q1", "q2"], mode="waypoints")
    np.testing.assert_array_equal(way.params, waypoint_reference(t, p).params)


@pytest.mark.parametrize(
    ("text", "kwargs", "message"),
    [
        (
            "t,q1\n0,1\n1,2\n",
            {"columns": ["q1", "q2"]},
            "columns: .* has no column 'q2' "
            r"\(its columns: t, q1\)",
        ),
        ("time,q1\n0,1\n1,2\n", {}, "time_column: .* has no column 't'"),
        ("t,q1\n0,1\n2,2\n1,3\n", {}, r"line 4: time 1 s is not after the line before's 2 s"),
        ("t,q1\n0,1\n0,2\n", {}, r"line 3: time 0 s is not after"),
        ("t,q1\n0,1\n1,nan\n", {}, r"line 3, column 'q1': 'nan' is not finite"),
        ("t,q1\n0,1\n1,abc\n", {}, r"line 3, column 'q1': 'abc' is not a number"),
        ("t,q1\n0,1\n1\n", {}, r"line 3: has 1 cells, the header 2"),
        ("t,q1\n0,1\n", {}, "has 1 data rows, at least 2 needed"),
        ("", {}, "has no header row"),
        ("t,q1\n0,1\n1,2\n", {"mode": "bezier"}, "mode: 'bezier' is not one of"),
    ],
)
def test_a_malformed_csv_is_a_clear_error(tmp_path, text, kwargs, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        csv_reference(path, **kwargs)


def test_a_missing_csv_says_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"file: not found: nowhere.csv \(a relative path .*"):
        csv_reference("nowhere.csv")


# --- scenario tables --------------------------------------------------------------------------

REFERENCE_MODULE = """
import numpy as np


def wave(t, amplitude=0.5, rate=1.0):
    s, c = np.sin(rate * t), np.cos(rate * t)
    a = amplitude
    return (
        np.array([0.4 + a * s, 0.9 - a * c]),
        np.array([a * rate * c, a * rate * s]),
        np.array([-a * rate**2 * s, a * rate**2 * c]),
    )
"""


@pytest.fixture()
def restored_path(monkeypatch):
    # Loading a file puts its folder on sys.path; each test gets the path back as it was.
    monkeypatch.setattr(sys, "path", list(sys.path))


def test_scenario_tables_read_files_beside_them_and_take_overrides(tmp_path, restored_path):
    folder = tmp_path / "study"
    folder.mkdir()
    t, p = _series(m=9, horizon=8.0)
    _write(folder / "joints.csv", "t,q1,q2", np.column_stack([t, p]))
    (folder / "wave_ref.py").write_text(REFERENCE_MODULE)
    scenario = folder / "s.toml"
    scenario.write_text(
        '[plant]\nkind = "arm2"\n[reference]\nkind = "csv"\nfile = "joints.csv"\n'
        '[controller]\nkind = "pid"\n[simulation]\nhorizon = 8.0\n'
    )
    _, ref, _ = load_scenario(scenario).build()
    np.testing.assert_array_equal(ref.params, spline_reference(t, p).params)
    _, ref, _ = load_scenario(scenario, {"reference.mode": "waypoints"}).build()
    np.testing.assert_array_equal(ref.params, waypoint_reference(t, p).params)

    scenario.write_text(
        '[plant]\nkind = "arm2"\n[reference]\nkind = "python"\nmodule = "wave_ref.py"\n'
        'function = "wave"\noptions = {amplitude = 0.25}\n[controller]\nkind = "pid"\n'
    )
    sc = load_scenario(scenario, {"reference.options.rate": 2.0})
    _, ref, _ = sc.build()
    want = np.array([0.4 + 0.25 * np.sin(2.6), 0.9 - 0.25 * np.cos(2.6)])
    np.testing.assert_allclose(ref(1.3)[0], want, rtol=1e-15)
    # A dumped scenario reloads to the same reference (the module path is absolute by now).
    again = folder / "again.toml"
    again.write_text(sc.to_toml())
    np.testing.assert_array_equal(load_scenario(again).build()[1](1.3)[0], ref(1.3)[0])


def test_scenario_errors_name_the_reference_keys(tmp_path, restored_path):
    (tmp_path / "wrong_ref.py").write_text(
        REFERENCE_MODULE.replace("a * rate * s]", "-a * rate * s]")
    )
    (tmp_path / "short.csv").write_text("t,q1\n0,1\n1,2\n")
    cases = [
        ({"reference.kind": "csv", "reference.file": str(tmp_path / "short.csv")},
         "reference: has 1 coordinates, the plant has 2"),
        ({"reference.kind": "csv", "reference.file": str(tmp_path / "short.csv"),
          "reference.columns": ["q9"]}, "reference.columns: .* has no column 'q9'"),
        ({"reference.kind": "python", "reference.module": str(tmp_path / "wrong_ref.py"),
          "reference.function": "wave"},
         r"reference.function: the wave reference's p_d'\[1\] \(coordinate 1\) is not"),
        ({"reference.kind": "python", "reference.module": str(tmp_path / "wrong_ref.py")},
         "reference.function: .*wrong_ref.py has no function 'reference'"),
    ]  # fmt: skip
    for overrides, message in cases:
        with pytest.raises(ScenarioError, match=message):
            load_scenario("arm2", overrides).build()


def test_the_example_scenarios_build_their_references(restored_path):
    examples = Path(__file__).resolve().parents[1] / "examples"
    plant, ref, _ = load_scenario(examples / "reference_csv.toml").build()
    # The file's rows, reached at rest; the arm starts on the first.
    rows = np.loadtxt(examples / "reference_waypoints.csv", delimiter=",", skiprows=2)
    got = ref.sample(rows[:, 0])
    np.testing.assert_allclose(got[:, 0], rows[:, 1:], atol=1e-15)
    np.testing.assert_allclose(got[:, 1:], 0.0, atol=1e-13)
    np.testing.assert_array_equal(plant.initial_state[:2], rows[0, 1:])
    plain = load_scenario(examples / "reference_function.toml").build()[1]
    compiled = load_scenario(
        examples / "reference_function.toml", {"reference.function": "lissajous_jit"}
    ).build()[1]
    assert hasattr(compiled.kernel, "py_func") and compiled.params.tolist() == [0.3, 0.8]
    for t in (0.0, 1.7, 9.2):
        # Two evaluations of one formula, numpy's and numba's: to an ulp or so.
        np.testing.assert_allclose(np.stack(compiled(t)), np.stack(plain(t)), rtol=1e-14)
    np.testing.assert_array_equal(plain(0.0)[0], [0.4, 0.9])  # the arm's initial position


def test_a_campaign_names_the_reference_file_absolutely_and_fingerprints_it(tmp_path, monkeypatch):
    # [set] paths are the working directory's; the workers may run elsewhere, and an edited
    # file is another campaign.
    monkeypatch.chdir(tmp_path)
    t, p = _series(m=9, horizon=8.0)
    _write(tmp_path / "joints.csv", "t,q1,q2", np.column_stack([t, p]))
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'name = "refs"\nscenario = "arm2"\nruns = 4\nseed = 1\n[set]\n'
        '"reference.kind" = "csv"\n"reference.file" = "joints.csv"\n'
        '"simulation.horizon" = 8.0\n[[vary]]\nkey = "reference.mode"\n'
        'distribution = "choice"\nvalues = ["series", "waypoints"]\n'
    )
    campaign = load_campaign(spec)
    assert campaign.scenario.reference.file == str(tmp_path / "joints.csv")
    modes = {campaign.scenario_for(i).reference.mode for i in range(4)}
    assert modes <= {"series", "waypoints"}
    before = campaign.fingerprint()["files"]["reference.file"]
    _write(tmp_path / "joints.csv", "t,q1,q2", np.column_stack([t, 2 * p]))
    assert load_campaign(spec).fingerprint()["files"]["reference.file"] != before


# --- closed loops -------------------------------------------------------------------------

HORIZON = 1.5


@pytest.fixture(scope="module")
def arm():
    """The arm2 scenario's plant and sinusoid, under its PID baseline (the cheapest law to
    compile: the reference is the subject here)."""
    plant, sinusoid, _ = load_scenario("arm2").build()
    B = input_scale("nominal", plant.nominal_inverse_inertia, 2)
    controller = pid_controller(2, Kp=901.0, Ki=4010.0, Kd=60.0, B=B)
    built_in = simulate(plant, sinusoid, controller, dt=1e-3, horizon=HORIZON, record_every=10)
    assert built_in.attrs["status"] == "ok"
    return plant, sinusoid, controller, built_in


def test_a_python_function_reference_runs_the_loop_as_the_built_in_one(arm):
    # The arm2 scenario's sinusoid, written as a plain Python function and called back.
    plant, sinusoid, controller, built_in = arm
    offset, amplitude = np.array([0.4, 0.9]), np.array([0.6, 0.5])
    w, phase = np.array([0.8, 1.3]), np.array([0.0, 0.5])

    def sinusoid_py(t):
        s, c = np.sin(w * t + phase), np.cos(w * t + phase)
        return offset + amplitude * s, amplitude * w * c, -amplitude * w * w * s

    ref = python_reference(sinusoid_py, horizon=HORIZON)
    ds = simulate(plant, ref, controller, dt=1e-3, horizon=HORIZON, record_every=10)
    assert ds.attrs["status"] == "ok"
    # numpy's sin and eltrack's compiled one differ by an ulp: rounding (tests/rounding.py).
    for name in ("p_d", "p_d_ddot", "p", "tau"):
        assert_close(ds[name].values, built_in[name].values, err_msg=name)


def test_a_python_reference_that_raises_mid_run_stops_the_run_and_is_named(arm):
    plant, sinusoid, controller, _ = arm

    def failing(t):
        if t > 0.75:
            raise RuntimeError("out of table")
        return tuple(sinusoid(t))

    ref = python_reference(failing, horizon=0.5)  # checked where it works
    ds = simulate(plant, ref, controller, dt=1e-3, horizon=HORIZON, record_every=10)
    assert ds.attrs["status_code"] == MODEL_RAISED
    assert "RuntimeError: out of table" in ds.attrs["status"]
    # The last valid sample is the one before the step whose stages passed 0.75 s.
    assert 0.749 <= ds.attrs["stop_time"] <= 0.75


def test_the_loop_tracks_a_csv_reference_sampled_from_the_sinusoid(arm, tmp_path):
    # The sinusoid sampled every 20 ms from before the start to past the horizon, through a
    # natural quintic (its end conditions then act outside the run): the loop on it follows
    # the built-in run within what the spline itself differs from the sinusoid.
    plant, sinusoid, controller, built_in = arm
    t = np.arange(-0.5, HORIZON + 0.5, 0.02)
    samples = sinusoid.sample(t)[:, 0]
    path = tmp_path / "sinusoid.csv"
    _write(path, "t,q1,q2", np.column_stack([t, samples]))
    with pytest.warns(SmoothnessWarning, match="the last sample"):
        ref = csv_reference(path, ends="natural")  # moving at 2 s, held after: warned
    ds = simulate(plant, ref, controller, dt=1e-3, horizon=HORIZON, record_every=10)
    assert ds.attrs["status"] == "ok"
    times = ds.time.values
    exact = sinusoid.sample(times)
    spline = ref.sample(times)
    np.testing.assert_array_equal(ds.p_d.values, spline[:, 0])
    np.testing.assert_array_equal(ds.p_d_ddot.values, spline[:, 2])
    # The spline's error, largest in p_d'' (O(h^4) for a quintic, h = 20 ms); the PID loop
    # maps it into p with a gain below one (its error dynamics are well damped), so 10x of it
    # bounds the difference of the two runs.
    deviation = np.abs(spline - exact).max()
    assert 0 < deviation < 1e-8
    difference = np.abs(ds.p.values - built_in.p.values).max()
    assert difference <= 10 * deviation
    # And it tracks: the tracking error after the first 0.5 s is the built-in run's, to that.
    late = times >= 0.5
    z_csv = np.abs(ds.z1.values[late]).max()
    z_sin = np.abs(built_in.z1.values[late]).max()
    assert abs(z_csv - z_sin) <= 10 * deviation + 1e-12


def test_a_csv_reference_is_inlined_into_the_loop_as_a_built_in_one(arm, tmp_path):
    # It allocates nothing and calls only eltrack's code: no numba runtime in the right-hand
    # side (docs/design.md, "what the compiler is allowed to see"); a Python function keeps it.
    plant, sinusoid, controller, _ = arm
    t, p = _series()
    loops = [
        build_closed_loop(plant, spline_reference(t, p), controller),
        build_closed_loop(plant, python_reference(_lissajous, horizon=1.0), controller),
    ]
    assert [loop.rhs.targetoptions["_nrt"] for loop in loops] == [False, True]

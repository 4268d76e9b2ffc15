"""URDF robots as plants through Pinocchio; skipped when Pinocchio is missing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from free_motion import free_motion

pin = pytest.importorskip(
    "pinocchio", reason="URDF plants need Pinocchio: pip install 'eltrack[urdf]'"
)

from eltrack import arm2_plant, load_scenario, run_scenario, urdf_plant  # noqa: E402
from eltrack.plants.urdf import load_urdf_model, resolve_urdf  # noqa: E402

PANDA_FINGERS = ["panda_finger_joint1", "panda_finger_joint2"]
READY = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])


def _needs_robot_data():
    try:
        resolve_urdf("panda")
    except ValueError as exc:
        pytest.skip(f"example-robot-data is not installed: {exc}")


@pytest.fixture(scope="module")
def panda():
    _needs_robot_data()
    return urdf_plant("panda", READY, locked_joints=PANDA_FINGERS)


def test_shipped_urdf_is_the_builtin_arm(rng):
    urdf = urdf_plant("arm2", [0.1, 0.2])
    builtin = arm2_plant()
    assert urdf.n == 2 and urdf.coordinates == ("joint1", "joint2")
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 2)
        v = rng.normal(scale=2.0, size=2)
        for a, b in zip(urdf.el_matrices(q, v), builtin.el_matrices(q, v), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
        tau = rng.normal(scale=20, size=2)
        x = np.r_[q, v]
        np.testing.assert_allclose(urdf.derivative(0.0, x, tau), builtin.derivative(0.0, x, tau),
                                   rtol=0, atol=1e-10)  # fmt: skip


def test_forward_dynamics_inverts_pinocchio_rnea(panda, rng):
    # RNEA (inverse dynamics, one recursion) and the plant's D^-1 (tau - V v - G) (three
    # other algorithms and eltrack's Cholesky solve) must agree: a = f(q, v, rnea(q, v, a)).
    model = load_urdf_model("panda", PANDA_FINGERS)
    data = model.createData()
    for _ in range(10):
        q = READY + rng.uniform(-0.5, 0.5, 7)
        v = rng.normal(size=7)
        a = rng.normal(size=7)
        tau = pin.rnea(model, data, q, v, a)
        xdot = panda.derivative(0.0, np.r_[q, v], tau)
        np.testing.assert_allclose(xdot[:7], v, rtol=0, atol=0)
        np.testing.assert_allclose(xdot[7:], a, rtol=0, atol=1e-8)


def test_panda_inertia_spd_and_passivity(panda, rng):
    for _ in range(10):
        q = READY + rng.uniform(-1.0, 1.0, 7)
        v = rng.normal(size=7)
        D, V, G = panda.el_matrices(q, v)
        np.testing.assert_allclose(D, D.T, rtol=0, atol=0)
        assert np.linalg.eigvalsh(D)[0] > 0.0
        h = 1e-6
        D_dot = (panda.el_matrices(q + h * v, v)[0] - panda.el_matrices(q - h * v, v)[0]) / (2 * h)
        N = D_dot - 2.0 * V
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-7)


def test_panda_conserves_energy_with_fourth_order_error(panda):
    model = load_urdf_model("panda", PANDA_FINGERS)
    data = model.createData()
    n = 7

    def energy(x):
        # Pinocchio's own kinetic and potential energies: independent of D, V, G.
        kinetic = pin.computeKineticEnergy(model, data, x[:n], x[n:])
        return kinetic + pin.computePotentialEnergy(model, data, x[:n])

    x0 = np.r_[READY, np.zeros(n)]
    drifts = []
    for dt in (4e-3, 2e-3):
        states = free_motion(panda, x0, dt, round(0.4 / dt))
        travel = float(np.max(np.abs(states[:, :n] - x0[:n])))
        drift = max(abs(energy(x) - energy(x0)) for x in states)
        assert travel > 0.05  # the unpowered arm falls
        drifts.append(drift)
    order = math.log2(drifts[0] / drifts[1])
    assert 3.5 < order < 4.5, (drifts, order)


def test_bad_urdf_input_is_named(tmp_path):
    with pytest.raises(ValueError, match="URDF file not found"):
        urdf_plant(str(tmp_path / "missing.urdf"))
    garbage = tmp_path / "garbage.urdf"
    garbage.write_text("not a robot")
    with pytest.raises(ValueError, match=r"garbage.urdf does not load"):
        urdf_plant(str(garbage))
    no_limits = tmp_path / "no_limits.urdf"
    no_limits.write_text(
        '<robot name="r"><link name="a"/><link name="b"/>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/></joint></robot>'
    )
    with pytest.raises(ValueError, match=r"does not load: Joint \[j\] .* does not specify limits"):
        urdf_plant(str(no_limits))
    continuous = tmp_path / "continuous.urdf"
    continuous.write_text(
        '<robot name="r"><link name="a"/><link name="b"><inertial><mass value="1"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
        '<joint name="wheel" type="continuous"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/></joint></robot>'
    )
    with pytest.raises(ValueError, match="joint 'wheel' .* 2 position and 1 velocity"):
        urdf_plant(str(continuous))
    with pytest.raises(ValueError, match="unknown robot 'nao'"):
        urdf_plant("nao")
    with pytest.raises(ValueError, match="locked_joints: no joint 'elbow'"):
        urdf_plant("arm2", locked_joints=["elbow"])
    with pytest.raises(ValueError, match="initial_position: has 3 entries, the plant has 2"):
        urdf_plant("arm2", [0.0, 0.0, 0.0])


_LINK = (
    '<link name="{name}"><inertial><origin xyz="0 0 -0.5"/><mass value="{mass}"/>'
    '<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>'
)
_JOINT = (
    '<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
    '<axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="5"/>{extra}</joint>'
)


def _chain(tmp_path, name, masses, kinds, extras=None):
    """A URDF of a chain of links hanging from base, one joint each (y axes); a mass of None
    is a link without <inertial>."""
    links = ['<link name="base"/>'] + [
        _LINK.format(name=f"l{i}", mass=m) if m is not None else f'<link name="l{i}"/>'
        for i, m in enumerate(masses)
    ]
    extras = extras or [""] * len(kinds)
    joints = [
        _JOINT.format(
            name=f"j{i}", kind=k, parent="base" if i == 0 else f"l{i - 1}", child=f"l{i}", extra=e
        )  # fmt: skip
        for i, (k, e) in enumerate(zip(kinds, extras, strict=True))
    ]
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<robot name="{name}">' + "".join(links + joints) + "</robot>")
    return str(path)


def test_urdf_errors_urdfdom_steps_over_are_refused(tmp_path):
    # urdfdom reports a <mass> that is not a number and loads the link massless: refused,
    # with its reason, rather than run as another robot.
    bad = _chain(tmp_path, "badmass", ["abc", 1.0], ["revolute", "revolute"])
    with pytest.raises(ValueError, match=r"badmass.urdf does not load: Inertial: mass \[abc\]"):
        urdf_plant(bad)
    good = urdf_plant(_chain(tmp_path, "good", [1.0, 1.0], ["revolute", "revolute"]))
    assert good.n == 2


def test_mimic_continuous_and_massless_joints(tmp_path):
    mimic = _chain(tmp_path, "mimic", [1.0, 1.0], ["revolute", "revolute"],
                   ["", '<mimic joint="j0" multiplier="2"/>'])  # fmt: skip
    with pytest.raises(ValueError, match="joint 'j1' of mimic.urdf mimics 'j0'"):
        urdf_plant(mimic)
    assert urdf_plant(mimic, locked_joints=["j1"]).n == 1  # locked, it is no coordinate
    # A misspelt name is named as such, not taken for the mimic joint it failed to lock.
    with pytest.raises(ValueError, match="locked_joints: no joint 'j_1' in mimic.urdf"):
        urdf_plant(mimic, locked_joints=["j_1"])
    # A continuous joint can be locked at an angle: the chain below it is then rigid.
    wheel = _chain(tmp_path, "wheel", [1.0, 1.0], ["continuous", "revolute"])
    with pytest.raises(ValueError, match="joint 'j0' .* 2 position and 1 velocity"):
        urdf_plant(wheel)
    locked = urdf_plant(wheel, locked_joints=["j0"], locked_positions=[0.4])
    upright = urdf_plant(wheel, locked_joints=["j0"], locked_positions=[0.0])
    # The second link hangs 0.5 m below j1: its gravity torque m g l sin(θ0 + q1) turns with
    # the angle j0 is locked at, and vanishes hanging straight down.
    assert abs(locked.el_matrices([0.0], [0.0])[2][0] - 9.81 * 0.5 * math.sin(0.4)) < 1e-9
    assert abs(upright.el_matrices([0.0], [0.0])[2][0]) < 1e-12
    with pytest.raises(ValueError, match="locked_positions: given without locked_joints"):
        urdf_plant(wheel, locked_positions=[0.4])
    # A joint that moves only a massless link: no inertia, and the message says why.
    tip = _chain(tmp_path, "tip", [1.0, None], ["revolute", "revolute"])
    with pytest.raises(ValueError, match=r"URDF tip.urdf: .*not positive definite.*<inertial>"):
        urdf_plant(tip)


def test_urdf_panda_scenario_follows_a_feasible_reference():
    _needs_robot_data()
    scenario = load_scenario("urdf_panda")
    plant, reference, _ = scenario.build()
    model = load_urdf_model(scenario.plant.urdf, scenario.plant.locked_joints)
    # The reference stays inside the joint limits and rate limits of the URDF.
    times = np.linspace(0.0, scenario.simulation.horizon, 2001)
    samples = reference.sample(times)
    assert np.all(samples[:, 0] >= model.lowerPositionLimit)
    assert np.all(samples[:, 0] <= model.upperPositionLimit)
    assert np.all(np.abs(samples[:, 1]) <= model.velocityLimit)
    # A short closed-loop run: the law's torques stay within the URDF's effort limits.
    short = scenario.with_overrides({"simulation.horizon": 1.0, "simulation.late_start": 0.5})
    ds = run_scenario(short)
    assert ds.attrs["status"] == "ok"
    assert np.all(np.abs(ds.tau_actuator.values).max(axis=0) <= model.effortLimit)
    assert ds.sizes["coord"] == 7 and plant.name == "urdf"

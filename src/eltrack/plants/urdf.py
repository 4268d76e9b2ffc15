"""Any fixed-base robot described by a URDF, as an Euler-Lagrange plant (needs Pinocchio).

The terms of eq. (1) come from Pinocchio's rigid-body algorithms on the URDF's kinematic tree:

- ``D(q)``: the composite rigid-body algorithm (``crba``), which fills the upper triangle;
  the lower one is mirrored from it;
- ``V(q, v)``: ``computeCoriolisMatrix``, the Coriolis matrix with ``D' - 2V`` skew-symmetric;
  in the right-hand side only ``V v`` is needed, taken as ``nonLinearEffects - G`` (two O(n)
  recursions instead of the O(n^2) matrix);
- ``G(q)``: ``computeGeneralizedGravity``.

Joint damping and friction a URDF may declare are not part of this model (V is Pinocchio's
Coriolis matrix alone), nor are joint limits enforced: a reference must stay inside them.

Pinocchio is a C++ library with Python bindings, which numba cannot call: the plant is a
:class:`eltrack.plants.el.PythonModel`, called back from the compiled loop once per
right-hand-side evaluation (:mod:`eltrack._jit.bridge`), with the controller and the
integrator compiled.

Install with ``pip install 'eltrack[urdf]'`` (the ``pin`` package, and ``example-robot-data``
for the robots it ships).
"""

from __future__ import annotations

import importlib.metadata
import os
import sys
import tempfile
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .base import Plant, searched
from .el import model_plant
from .el_python import PythonModel

__all__ = [
    "ROBOTS",
    "PinocchioModel",
    "load_urdf_model",
    "pinocchio_available",
    "resolve_urdf",
    "urdf_plant",
]

ROBOTS = {
    "panda": "panda_description/urdf/panda.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
}
"""Short names of ``example-robot-data`` robots (paths inside its ``robots`` folder)."""

_ERD_PREFIX = "example-robot-data:"
_INSTALL_HINT = "install it with: pip install 'eltrack[urdf]'"


def _pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError:
        raise ValueError(f"a URDF plant needs Pinocchio (the 'pin' package); "
                         f"{_INSTALL_HINT}") from None  # fmt: skip
    return pinocchio


def pinocchio_available() -> bool:
    """Whether Pinocchio can be imported."""
    try:
        _pinocchio()
    except ValueError:
        return False
    return True


def _example_robot_data_root() -> Path:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise ValueError(f"robots of example-robot-data need that package; "
                         f"{_INSTALL_HINT}") from None  # fmt: skip
    # The wheel installs the robot files under its cmeel prefix, not as a Python package.
    root = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not root.is_dir():
        raise ValueError(f"example-robot-data is installed but its robots folder is missing: "
                         f"{root}")  # fmt: skip
    return root


def resolve_urdf(source: str | Path) -> Path:
    """The URDF file a plant's ``urdf`` setting names.

    Parameters
    ----------
    source : str or Path
        ``"arm2"``: the two-link arm shipped with eltrack (``plants/data/arm2.urdf``);
        ``"panda"``, ``"ur5"`` (:data:`ROBOTS`): robots of ``example-robot-data``;
        ``"example-robot-data:<path>"``: any file inside that package's ``robots`` folder;
        otherwise the path of a ``.urdf`` file.

    Raises
    ------
    ValueError
        An unknown name or a missing file.
    """
    text = str(source)
    if text.startswith(_ERD_PREFIX):
        path = _example_robot_data_root() / text[len(_ERD_PREFIX) :]
    elif text in ROBOTS:
        path = _example_robot_data_root() / ROBOTS[text]
    else:
        shipped = resources.files("eltrack.plants") / "data" / f"{text}.urdf"
        if "/" not in text and not text.endswith(".urdf") and shipped.is_file():
            return Path(str(shipped))
        path = Path(text)
        if path.suffix != ".urdf" and not path.exists():
            names = ", ".join(["arm2", *ROBOTS])
            raise ValueError(f"unknown robot {text!r} (built-in: {names}; or a .urdf file)")
    if not path.is_file():
        raise ValueError(f"URDF file not found: {searched(path)}")
    return path


def load_urdf_model(
    source: str | Path,
    locked_joints: Sequence[str] = (),
    locked_positions: Sequence[float] | None = None,
    gravity: Sequence[float] = (0.0, 0.0, -9.81),
) -> Any:
    """Parse a URDF into a Pinocchio model with a fixed base and one coordinate per joint.

    Parameters
    ----------
    source : str or Path
        See :func:`resolve_urdf`.
    locked_joints : sequence of str
        Joints held fixed (a gripper's fingers), removed from the coordinates.
    locked_positions : sequence of float, optional
        Their positions, one per locked joint (zero when omitted).
    gravity : sequence of float
        Gravity in the base frame, m/s^2.

    Raises
    ------
    ValueError
        The file does not parse, a locked joint does not exist, or a joint has more position
        than velocity coordinates (continuous, spherical, free: ``p' = v`` needs ``nq = nv``).
    """
    pin = _pinocchio()
    path = resolve_urdf(source)
    with _captured_stderr() as parser_output:
        try:
            full = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # the bindings raise ValueError or RuntimeError
            full = None
            error = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    # urdfdom says what is wrong on stderr; the exception only that the file is invalid. It
    # also reports errors it then steps over (a <mass> that is not a number: the link loads
    # massless), which would be a model other than the file's.
    reasons = [line.split(":", 1)[1].strip() for line in parser_output
               if line.startswith("Error:")]  # fmt: skip
    if full is None or reasons:
        raise ValueError(f"URDF {path} does not load: {reasons[0] if reasons else error}")
    if parser_output:
        sys.stderr.write("\n".join(parser_output) + "\n")
    locked = list(locked_joints)
    # The names first: a misspelt one would otherwise surface as the mimic joint it failed
    # to lock.
    for name in locked:
        if not full.existJointName(name):
            known = ", ".join(full.names[i] for i in range(1, full.njoints))
            raise ValueError(f"locked_joints: no joint {name!r} in {path.name} "
                             f"(joints: {known})")  # fmt: skip
    # Pinocchio reads a mimic joint as a coordinate of its own; locked, it is no coordinate.
    mimic = [(joint, leader) for joint, leader in _mimic_joints(path) if joint not in locked]
    if mimic:
        joint, leader = mimic[0]
        raise ValueError(
            f"joint {joint!r} of {path.name} mimics {leader!r}: mimic joints are not supported "
            "(each would become a coordinate of its own); lock it (plant.locked_joints) or "
            "remove its <mimic>"
        )
    if locked_positions is not None and not locked:
        raise ValueError("locked_positions: given without locked_joints (one per locked joint)")
    if locked:
        ids = [full.getJointId(name) for name in locked]
        q_ref = pin.neutral(full)
        values = (
            np.zeros(len(locked))
            if locked_positions is None
            else np.asarray(locked_positions, dtype=np.float64)
        )
        if values.shape != (len(locked),):
            raise ValueError(f"locked_positions: has {values.shape[0] if values.ndim else 1} "
                             f"entries, locked_joints has {len(locked)}")  # fmt: skip
        for jid, value in zip(ids, values, strict=True):
            joint = full.joints[jid]
            if joint.nq == 1:
                q_ref[joint.idx_q] = value
            elif joint.nq == 2 and joint.nv == 1:
                # A continuous joint: its angle is held as (cos, sin).
                q_ref[joint.idx_q : joint.idx_q + 2] = (np.cos(value), np.sin(value))
            else:
                raise ValueError(f"locked_joints: {full.names[jid]} is not a 1-DOF joint")
        model = pin.buildReducedModel(full, ids, q_ref)
    else:
        model = full
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.nq != joint.nv:
            raise ValueError(
                f"joint {model.names[jid]!r} of {path.name} has {joint.nq} position and "
                f"{joint.nv} velocity coordinates; eltrack's plants need p' = v (revolute or "
                "prismatic joints: lock it, or model the joint as revolute)"
            )
    if model.nv < 1:
        raise ValueError(f"URDF {path} has no movable joint")
    g = np.asarray(gravity, dtype=np.float64)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError("gravity: needs 3 finite entries (x, y, z in the base frame)")
    model.gravity.linear = g
    return model


def _mimic_joints(path: Path) -> list[tuple[str, str]]:
    """``(joint, the joint it mimics)`` for each ``<mimic>`` of a URDF (parsed already)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError:  # urdfdom read it; a quirk of the XML is not ours to judge
        return []
    return [
        (str(joint.get("name")), str(mimic.get("joint")))
        for joint in root.iter("joint")
        for mimic in joint.iter("mimic")
    ]


@contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Collect what native code writes to file descriptor 2 (urdfdom reports errors there)."""
    lines: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(tmp.read().decode(errors="replace").splitlines())


class PinocchioModel(PythonModel):
    """EL terms of a Pinocchio model (module docstring), for :func:`eltrack.plants.el.model_plant`.

    Parameters
    ----------
    model : pinocchio.Model
        A fixed-base model with ``nq == nv`` (see :func:`load_urdf_model`).
    name : str
        Kind recorded in results.
    """

    def __init__(self, model: Any, name: str = "urdf") -> None:
        self.pin = _pinocchio()
        self.model = model
        self.n = int(model.nv)
        self.name = name
        # One Data per thread: a batch may evaluate from several threads, and the interpreter
        # can switch threads between the calls that fill one Data.
        self._local = threading.local()
        lower = np.tril_indices(self.n, -1)
        self._lower = lower
        self._mirror = (lower[1], lower[0])

    def _data(self) -> Any:
        data = getattr(self._local, "data", None)
        if data is None:
            data = self.model.createData()
            self._local.data = data
        return data

    def _inertia(self, data: Any, q: np.ndarray) -> np.ndarray:
        D = np.array(self.pin.crba(self.model, data, q))
        D[self._lower] = D[self._mirror]
        return D

    def inertia(self, p: np.ndarray) -> np.ndarray:
        return self._inertia(self._data(), np.asarray(p, dtype=np.float64))

    def coriolis(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        q = np.asarray(p, dtype=np.float64)
        dq = np.asarray(v, dtype=np.float64)
        return np.array(self.pin.computeCoriolisMatrix(self.model, self._data(), q, dq))

    def gravity(self, p: np.ndarray) -> np.ndarray:
        q = np.asarray(p, dtype=np.float64)
        return np.array(self.pin.computeGeneralizedGravity(self.model, self._data(), q))

    def evaluate(self, t: float, x: np.ndarray, buf: np.ndarray) -> None:
        n = self.n
        nn = n * n
        q = np.array(x[:n])
        v = np.array(x[n : 2 * n])
        data = self._data()
        buf[:nn] = self._inertia(data, q).ravel()
        g = np.array(self.pin.computeGeneralizedGravity(self.model, data, q))
        buf[nn : nn + n] = self.pin.nonLinearEffects(self.model, data, q, v) - g
        buf[nn + n : nn + 2 * n] = g
        buf[nn + 2 * n :] = 0.0

    def kinetic_energy(self, p: np.ndarray, v: np.ndarray) -> float:
        """``v^T D(p) v / 2`` by Pinocchio's own recursion (an independent check)."""
        q = np.asarray(p, dtype=np.float64)
        dq = np.asarray(v, dtype=np.float64)
        return float(self.pin.computeKineticEnergy(self.model, self._data(), q, dq))

    def potential_energy(self, p: np.ndarray) -> float:
        """Gravitational potential energy of the links, zero at the base's origin."""
        q = np.asarray(p, dtype=np.float64)
        return float(self.pin.computePotentialEnergy(self.model, self._data(), q))


@lru_cache(maxsize=16)
def _shared_model(
    path: str,
    mtime_ns: int,
    source: str,
    locked_joints: tuple[str, ...],
    locked_positions: tuple[float, ...] | None,
    gravity: tuple[float, ...],
) -> PinocchioModel:
    # One model per file version and structure: the factors and the disturbance live in the
    # plant's parameters, so plants that differ only there share the compiled closed loop.
    model = load_urdf_model(source, locked_joints, locked_positions, gravity)
    return PinocchioModel(model, name="urdf")


def urdf_plant(
    source: str | Path = "arm2",
    initial_position: Sequence[float] | None = None,
    initial_velocity: Sequence[float] | None = None,
    *,
    locked_joints: Sequence[str] = (),
    locked_positions: Sequence[float] | None = None,
    gravity: Sequence[float] = (0.0, 0.0, -9.81),
    mass_factor: float = 1.0,
    coriolis_factor: float = 1.0,
    gravity_factor: float = 1.0,
    disturbance_offset: Sequence[float] | None = None,
    disturbance_sin: Sequence[float] | None = None,
    disturbance_cos: Sequence[float] | None = None,
    disturbance_frequency: Sequence[float] | None = None,
) -> Plant:
    """A URDF robot as a true plant, with its nominal model (module docstring).

    Parameters
    ----------
    source : str or Path
        The robot (see :func:`resolve_urdf`).
    initial_position, initial_velocity : sequence of float, optional
        ``q(0)`` (default: Pinocchio's neutral configuration) and ``q'(0)`` (default zero).
    locked_joints, locked_positions, gravity
        See :func:`load_urdf_model`.
    mass_factor, coriolis_factor, gravity_factor : float
        The true plant uses ``f_D D, f_V V, f_G G`` of the URDF model (the nominal one).
    disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency : sequence
        ``d_i = o_i + a_i sin(w_i t) + b_i cos(w_i t)`` entering as in eq. (1).

    Returns
    -------
    Plant
        Named ``"urdf"``; coordinates are the joint names, units rad (revolute) or m
        (prismatic), forces N m or N.
    """
    robot = resolve_urdf(source)
    locks = tuple(locked_joints)
    positions = None if locked_positions is None else tuple(float(x) for x in locked_positions)
    shared = _shared_model(str(robot), robot.stat().st_mtime_ns, str(source), locks, positions,
                           tuple(float(g) for g in gravity))  # fmt: skip
    model = shared.model
    pin = _pinocchio()
    n = int(model.nv)
    names, units, forces = [], [], []
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        prismatic = joint.shortname().startswith("JointModelP")
        names.append(model.names[jid])
        units.append("m" if prismatic else "rad")
        forces.append("N" if prismatic else "N m")
    q0 = pin.neutral(model) if initial_position is None else initial_position
    try:
        return model_plant(
            shared,
            q0,
            initial_velocity,
            disturbance_offset=disturbance_offset,
            disturbance_sin=disturbance_sin,
            disturbance_cos=disturbance_cos,
            disturbance_frequency=disturbance_frequency,
            mass_factor=mass_factor,
            coriolis_factor=coriolis_factor,
            gravity_factor=gravity_factor,
            coordinates=names,
            coordinate_units=units,
            actuator_units=forces,
            metadata={
                "urdf": str(source),
                "urdf_file": robot.name,
                "locked_joints": list(locks),
                "joints": n,
            },
        )
    except ValueError as exc:
        if "not positive definite" not in str(exc):
            raise
        # Pinocchio gives a link without <inertial> no mass: the joint that moves only it
        # has no inertia, which is how such a file shows.
        raise ValueError(
            f"URDF {robot.name}: {exc} (a joint that moves only links without <inertial> or "
            "of zero mass?)"
        ) from None

"""The plant protocol: what the simulator needs from an Euler-Lagrange model.

A plant is a set of compiled kernels over float64 arrays plus the parameter vector they read.
Its native state ``x`` may differ from the generalized coordinates the controller works in
(the ship integrates earth-frame pose and body-frame velocity, notes §2), so the protocol says
how to read ``(p, v)`` from ``x`` and how a generalized force becomes the force applied by the
actuators.

Kernels (all write into their last argument):

- ``rhs(t, x, tau, params, xdot)``: the plant's equations of motion under generalized force tau;
- ``output(x, params, p, v)``: generalized position and velocity (``p' = v``);
- ``actuator(x, tau, params, u)``: the actuator force that realizes tau (body-frame for a ship);
- optionally ``actuation(x, u, params, tau)``: the generalized force of actuator force u (the
  map ``actuator`` inverts), which actuator limits and a held force need (:mod:`eltrack.reality`);
- optionally ``guard(x, params) -> (outside, value)``: whether the state has left the domain
  in which the plant's model or its output holds, and the value measured; the closed loop
  stops there (``INTERNAL_DYNAMICS``), and ``guard_text`` says what the value is;
- optionally the EL view in generalized coordinates, ``inertia(p, params, D)`` (flat n*n),
  ``coriolis(p, v, params, V)`` (flat n*n, damping included) and ``gravity(p, params, G)``,
  used by model-based baselines and by the property tests.

A kernel declared with numba's ``inline="always"`` is inlined into the compiled closed loop
(the built-in ship, arm, references and controllers do this); the kernels that call a Python
model (user plants through numpy or Pinocchio, :mod:`eltrack._jit.bridge`) stay calls.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .._jit import bridge
from ..status import NONFINITE_PLANT, STATUS_MESSAGES

__all__ = [
    "ACTUATOR_LIMITS",
    "NONFINITE_PLANT",
    "NONFINITE_PLANT_MESSAGE",
    "ModelUnavailableError",
    "Plant",
    "StateGroup",
    "check_factors",
    "load_parameter_data",
    "real_array",
    "searched",
    "shipped_file",
    "vector",
]


# The code and message of a stop at a plant's value that is not finite, re-exported with the
# plant protocol that sets it (each code and its message is declared in eltrack.status).
NONFINITE_PLANT_MESSAGE = STATUS_MESSAGES[NONFINITE_PLANT]


def check_factors(mass_factor: float, **others: float) -> None:
    """Refuse uncertainty factors that are not finite or negative, and a mass factor <= 0.

    ``others`` by their names (``coriolis_factor``, ``damping_factor``, ...), for the messages.
    """
    for label, value in (("mass_factor", mass_factor), *others.items()):
        if not np.isfinite(value):
            raise ValueError(f"{label} must be finite, got {value}")
        # As the scenario files have it: a factor scales a physical term, it does not flip it.
        if value < 0.0:
            raise ValueError(f"{label} must be non-negative, got {value}")
    if not mass_factor > 0.0:
        raise ValueError(
            f"mass_factor must be positive (the inertia must stay positive definite), "
            f"got {mass_factor}"
        )


def load_parameter_data(source: str | Path, what: str) -> dict[str, Any]:
    """The TOML tables of a plant's parameter set: a shipped name or a file path.

    Parameters
    ----------
    source : str or Path
        The name of a file in ``eltrack/plants/data`` (without ``.toml``), or a TOML path.
    what : str
        What the parameters describe ("ship", "arm"), for the error messages.

    Raises
    ------
    FileNotFoundError
        No such file, or no such shipped set.
    """
    path = Path(source)
    ref = resources.files("eltrack.plants") / "data" / f"{source}.toml"
    if shipped_file(source, ref) is None and (path.suffix == ".toml" or path.exists()):
        if not path.is_file():
            raise FileNotFoundError(f"{what} parameter file not found: {searched(path)}")
        try:
            return tomllib.loads(path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(
                f"parameters: {path}: not a TOML file of {what} parameters ({exc})"
            ) from None
    if not ref.is_file():
        raise FileNotFoundError(f"unknown {what} parameter set {source!r}")
    return tomllib.loads(ref.read_text())


def searched(path: str | Path) -> str:
    """``path`` for a "not found" message, with the folder a relative path was read from
    (the working directory, not the scenario file's: a scenario run from elsewhere)."""
    path = Path(path).expanduser()
    if path.is_absolute():
        return str(path)
    return f"{path} (a relative path is read from the working directory, {Path.cwd()})"


def shipped_file(source: str | Path, entry: Any) -> Any:
    """``entry`` (a shipped file, a ``Traversable``) when ``source`` is a bare name (no folder,
    no suffix) and that file exists; else None, and ``source`` is a path.

    A bare shipped name is the shipped file whatever the working directory holds (a folder
    ``arm2`` is what ``--out arm2`` makes); a file of that name is read by its path, ``./arm2``.
    Scenario names and plant parameter sets follow this rule.
    """
    bare = isinstance(source, str) and source == Path(source).name and not Path(source).suffix
    return entry if bare and entry.is_file() else None


def real_array(value: Any) -> np.ndarray:
    """``value`` as float64; TypeError for complex values (numpy would drop the imaginary
    part with only a warning) and for anything that is not numbers."""
    raw = np.asarray(value)
    if raw.dtype.kind not in "biuf":
        raise TypeError(f"not real numbers (dtype {raw.dtype})")
    return raw.astype(np.float64, copy=False)


def vector(value: Any, size: int, label: str) -> np.ndarray:
    """``value`` as a contiguous float64 vector of ``size`` entries, or a ValueError naming
    ``label``: the compiled kernels index their arguments without bounds checks."""
    try:
        arr = np.ascontiguousarray(real_array(value))
    except (TypeError, ValueError):
        raise ValueError(f"{label}: expected {size} real numbers, got {value!r}") from None
    if arr.shape != (size,):
        raise ValueError(f"{label}: expected {size} entries, got shape {arr.shape}")
    return arr


ACTUATOR_LIMITS = "actuator_limits"
"""The metadata key of a plant's own actuator saturations (its data file's), in the order of
its ``actuators``: what ``actuators.saturation = "plant"`` takes."""


class ModelUnavailableError(ValueError):
    """The plant has no model of the kind asked for (an Euler-Lagrange view, a nominal
    model): a model-based controller does not apply to it. Not bad input: ``compare`` makes
    such a controller a row that says so."""


@dataclass(frozen=True)
class StateGroup:
    """A named block of the native state, e.g. ``eta`` with components ``x, y, psi``."""

    name: str
    components: tuple[str, ...]
    units: tuple[str, ...]
    long_name: str = ""


def _plant_from_fields(values: dict[str, Any]) -> Plant:
    return Plant(**values)


@dataclass(frozen=True)
class Plant:
    """A compiled Euler-Lagrange plant.

    Parameters
    ----------
    name : str
        Kind of the plant.
    n : int
        Number of generalized coordinates.
    params : ndarray
        Parameter vector read by the kernels.
    rhs, output, actuator : numba dispatchers
        The kernels described in the module docstring.
    initial_state : ndarray
        Native initial state ``x(0)``.
    state_groups : tuple of StateGroup
        Layout of the native state, in order.
    coordinates : tuple of str
        Names of the generalized coordinates.
    coordinate_units : tuple of str
        Units of the generalized coordinates.
    actuators : tuple of str
        Names of the actuator force components.
    actuator_units : tuple of str
        Units of the actuator force components.
    nominal_inverse_inertia : ndarray, shape (n, n)
        The designer's nominal guess of ``C2 = D0^-1``; the default ``Ĉ2(0)`` (notes §5).
    inertia, coriolis, gravity : numba dispatchers or None
        The EL view in generalized coordinates (see module docstring).
    actuation : numba dispatcher or None
        ``actuation(x, u, params, tau)``: the generalized force of actuator force ``u``; None
        for a plant that does not give it (then no actuator option applies to it).
    native : numba dispatcher or None
        ``native(p, v, params, x)``: the native state of generalized ``(p, v)`` (``output``
        inverted), for checks along a reference (:func:`eltrack.reality.required_force`).
    guard : numba dispatcher or None
        ``guard(x, params) -> (bool, float)``: True when ``x`` is outside the plant's domain
        (checked at every step's sample); None: every state is inside.
    guard_text : str or callable
        What a guard's stop reports: a text in which ``{value}`` stands for the value measured,
        or a function of the value giving the text (:meth:`guard_message`).
    min_reference_speed : float
        The least speed (m/s, of the first two coordinates) a reference must keep for this
        plant's output (0: none); :func:`eltrack.reality.check_forward_speed` checks it.
    disturbance : numba dispatcher or None
        ``disturbance(t, params, d)``: a user's own ``d(t)`` of eq. (1) (the parametric part
        is not in it), evaluated only to explain a stop (:meth:`explain_nonfinite`).
    nominal : Plant or None
        The same plant with its nominal (un-perturbed) parameters and no disturbance, for
        model-based baselines.
    metadata : dict
        Plain values describing the plant, stored with results.
    """

    name: str
    n: int
    params: np.ndarray
    rhs: Any
    output: Any
    actuator: Any
    initial_state: np.ndarray
    state_groups: tuple[StateGroup, ...]
    coordinates: tuple[str, ...]
    coordinate_units: tuple[str, ...]
    actuators: tuple[str, ...]
    actuator_units: tuple[str, ...]
    nominal_inverse_inertia: np.ndarray
    inertia: Any = None
    coriolis: Any = None
    gravity: Any = None
    disturbance: Any = None
    actuation: Any = None
    native: Any = None
    guard: Any = None
    guard_text: str | Callable[[float], str] = ""
    min_reference_speed: float = 0.0
    nominal: Plant | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        # The compiled driver reads every parameter vector through a float64 view of its
        # memory (eltrack._jit.borrow): an int, float32 or strided array would be misread.
        # Already such an array (every built-in plant's), it is kept as is, not copied.
        params = vector(self.params, np.size(self.params), f"the {self.name} plant's parameters")
        object.__setattr__(self, "params", params)
        # A factor or a parameter large enough to overflow float64 (a mass factor of 1e308)
        # makes an infinite model, which would run and stop for a reason that hides it.
        for label, values in (
            ("parameters", self.params),
            ("initial state", self.initial_state),
            ("nominal inverse inertia", self.nominal_inverse_inertia),
        ):
            values = np.asarray(values)
            if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
                raise ValueError(
                    f"the {self.name} plant's {label} are not finite (a factor or a parameter "
                    "too large for float64?)"
                )
        if bridge.is_caller(self.rhs):
            # Its model is found by the key its parameters end with: held while this plant
            # lives, whichever plant over it registered the model (a copy outlives its origin).
            bridge.hold(int(self.params[-1]), self)

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        # Copies and pickles go through the constructor: a copy then holds the Python model
        # as the plant does, and a plant read back is checked like a new one.
        return _plant_from_fields, ({f.name: getattr(self, f.name) for f in fields(self)},)

    def guard_message(self, value: float) -> str:
        """What a stop at the plant's guard says, from the value the guard measured."""
        if callable(self.guard_text):
            return str(self.guard_text(value))
        return self.guard_text.format(value=value)

    @property
    def state_size(self) -> int:
        """Length of the native state."""
        return int(self.initial_state.shape[0])

    @property
    def actuator_size(self) -> int:
        """Number of actuator force components."""
        return len(self.actuators)

    def derivative(self, t: float, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Evaluate the equations of motion once (convenience for tests and users)."""
        xdot = np.empty(self.state_size)
        x = vector(x, self.state_size, "x")
        tau = vector(tau, self.n, "tau")
        with bridge.reraised():
            self.rhs(float(t), x, tau, self.params, xdot)
        return xdot

    def generalized(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Generalized ``(p, v)`` of a native state."""
        p = np.empty(self.n)
        v = np.empty(self.n)
        self.output(vector(x, self.state_size, "x"), self.params, p, v)
        return p, v

    def native_state(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The native state whose generalized coordinates are ``(p, v)``."""
        if self.native is None:
            raise ModelUnavailableError(f"plant {self.name!r} gives no native state of (p, v)")
        x = np.empty(self.state_size)
        self.native(vector(p, self.n, "p"), vector(v, self.n, "v"), self.params, x)
        return x

    def explain_nonfinite(self, t: float, x: np.ndarray) -> str | None:
        """Which of the plant's functions gives a value that is not finite at ``(t, x)``.

        For the stop ``NONFINITE_PLANT``: evaluated once, after the run, at the stage the
        simulator kept. The EL view's ``D(p)``, ``V(p, v)``, ``G(p)`` and the user's ``d(t)``
        are evaluated and the first that is not finite is named with its value; an inertia
        that is not positive definite (no acceleration solves eq. 1) is named too.

        Returns
        -------
        str or None
            E.g. ``"gravity G(p) returned [nan, 0.0] at t = 1.234 s (p = [...], v = [...])"``;
            None when every function is finite there (a rate that overflowed on a diverging
            state, say; the simulator then reports the state as not finite) or the plant has
            no EL view.
        """
        if self.inertia is None:
            return None
        p, v = self.generalized(x)
        where = f"at t = {t:.10g} s (p = {p.tolist()}, v = {v.tolist()})"
        try:
            D, V, G = self.el_matrices(p, v)
        except Exception as exc:  # noqa: BLE001 - a user's model may raise anything
            return f"evaluating the model {where} raised {type(exc).__name__}: {exc}"
        terms = [("inertia D(p)", D), ("coriolis V(p, v)", V), ("gravity G(p)", G)]
        if self.disturbance is not None:
            d = np.empty(self.n)
            try:
                with bridge.reraised():
                    self.disturbance(float(t), self.params, d)
            except Exception as exc:  # noqa: BLE001 - a user's model may raise anything
                return f"evaluating the disturbance {where} raised {type(exc).__name__}: {exc}"
            terms.append(("disturbance d(t)", d))
        for label, value in terms:
            if not np.all(np.isfinite(value)):
                return f"{label} returned {value.tolist()} {where}"
        smallest = float(np.linalg.eigvalsh(0.5 * (D + D.T))[0])
        if not smallest > 0.0:
            return (
                f"inertia D(p) is not positive definite {where} (smallest eigenvalue "
                f"{smallest:.6g}): no acceleration solves eq. (1)"
            )
        return None

    def el_matrices(self, p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(D(p), V(p, v), G(p))`` of the EL view in generalized coordinates."""
        if self.inertia is None:
            raise ModelUnavailableError(f"plant {self.name!r} has no Euler-Lagrange view")
        n = self.n
        D = np.empty(n * n)
        V = np.empty(n * n)
        G = np.empty(n)
        p = vector(p, n, "p")
        v = vector(v, n, "v")
        with bridge.reraised():
            self.inertia(p, self.params, D)
            self.coriolis(p, v, self.params, V)
            self.gravity(p, self.params, G)
        return D.reshape(n, n), V.reshape(n, n), G

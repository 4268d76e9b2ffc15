"""A generic Euler-Lagrange plant from the user's D(p), V(p, v), G(p) (eqs. 1-2).

Native state ``x = [p; v]``; the dynamics are eq. (1) solved for the acceleration::

    p' = v,    v' = (f_D D(p))^-1 (tau - f_V V(p, v) v - f_G G(p) - f_d d(t))

The disturbance enters with the sign of eq. (1), ``D p'' + V v + G + d = tau`` (eq. 2 writes
``+D^-1 d``; the sign of an unknown bounded disturbance is a convention, and eq. (1) is the
model). The factors ``f_D, f_V, f_G`` turn the user's model into the true plant of an
uncertainty study, as ``mass_factor`` etc. do for the ship; ``f_d`` is 1 for the true plant and
0 for its ``nominal``. ``d = d_user(t) + d_s(t)``: the user's optional function plus a
parametric ``d_s,i = o_i + a_i sin(w_i t) + b_i cos(w_i t)`` held in the parameter vector.

The user writes three functions that return arrays (the disturbance is optional)::

    inertia(p) -> (n, n)        coriolis(p, v) -> (n, n)        gravity(p) -> (n,)
    disturbance(t) -> (n,)

or, for compiled plants at the speed of the hand-written ones, the same functions writing into
a last argument instead (``inertia(p, D)``, ``coriolis(p, v, V)``, ``gravity(p, G)``,
``disturbance(t, d)``, every entry written; :func:`function_form` tells the forms apart): a
jitted function that returns an array allocates it at every call, and at this problem size
the allocations cost more than the arithmetic (``benchmarks/bench_plants.py``).

Two ways to run them, one arithmetic:

- numba-compiled functions (``numba.njit``) are called from the plant's kernels, which are
  module-level templates bound to the user's functions as compile-time constants (the
  closed loop's :mod:`eltrack._jit.specialize`), so the whole closed loop stays one compiled
  kernel, cached on disk when the functions live in an importable module;
- plain Python/numpy functions are called back once per evaluation of the right-hand side,
  through a C callback (:mod:`eltrack._jit.bridge`): the controller and the integrator stay
  compiled, only the plant's terms are evaluated by the interpreter. The kernels are the same
  for every such model (its key is in the plant's parameters), so that closed loop too is
  cached on disk.

Either way the terms land in a small buffer ``[D | V v | G | d]`` and the same compiled code
(:func:`el_acceleration`) solves for the acceleration by Cholesky, so both forms give the
same trajectory to round-off.

Anything that computes ``D, V v, G, d`` in Python (e.g. a rigid-body library) plugs into the
second route by subclassing :class:`PythonModel`; :mod:`eltrack.plants.urdf` does so.

This module assembles the plant; the shared dynamics are in :mod:`.el_dynamics`, the kernels
over jitted functions in :mod:`.el_compiled`, the Python route in :mod:`.el_python`, and the
checks of the user's terms in :mod:`.el_checks`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .._jit import bridge
from .base import Plant, StateGroup, check_factors
from .el_checks import check_el_terms, coordinate_vector, first_line
from .el_compiled import compiled_kernels, function_form, is_compiled
from .el_dynamics import el_acceleration, el_actuator, el_native, el_output
from .el_python import PYTHON_MODEL_KERNELS, FunctionModel, PythonModel

__all__ = [
    "PythonModel",
    "FunctionModel",
    "check_el_terms",
    "el_acceleration",
    "el_actuator",
    "el_output",
    "el_plant",
    "function_form",
    "is_compiled",
    "model_plant",
    "sinusoidal_disturbance",
]


def sinusoidal_disturbance(
    n: int,
    offset: Sequence[float] | None = None,
    sin_amplitude: Sequence[float] | None = None,
    cos_amplitude: Sequence[float] | None = None,
    frequency: Sequence[float] | None = None,
) -> np.ndarray:
    """Pack ``d_i(t) = o_i + a_i sin(w_i t) + b_i cos(w_i t)`` for the plant's parameters.

    Omitted parts are zero (frequency: 1 rad/s). Returns ``[o, a, b, w]`` (4n values).
    """
    parts = []
    for label, value, default in (
        ("disturbance.offset", offset, 0.0),
        ("disturbance.sin_amplitude", sin_amplitude, 0.0),
        ("disturbance.cos_amplitude", cos_amplitude, 0.0),
        ("disturbance.frequency", frequency, 1.0),
    ):
        if value is None or len(value) == 0:
            parts.append(np.full(n, default))
        else:
            parts.append(coordinate_vector(value, label, n))
    return np.concatenate(parts)


def _assemble(
    name: str,
    n: int,
    kernels: tuple[Any, ...],
    p0: np.ndarray,
    v0: np.ndarray,
    D0_nominal: np.ndarray,
    factors: tuple[float, float, float],
    disturbance: np.ndarray,
    coordinates: Sequence[str] | None,
    coordinate_units: Sequence[str] | None,
    actuator_units: Sequence[str] | None,
    metadata: dict | None,
    model: PythonModel | None = None,
) -> Plant:
    """The plant and its nominal twin; ``model``: a Python model, called through the bridge."""
    rhs, inertia_kernel, coriolis_kernel, gravity_kernel, disturbance_kernel = kernels
    coords = tuple(coordinates) if coordinates else tuple(f"q{i + 1}" for i in range(n))
    units = tuple(coordinate_units) if coordinate_units else ("1",) * n
    forces = tuple(actuator_units) if actuator_units else ("1",) * n
    for label, seq in (("coordinates", coords), ("coordinate_units", units),
                       ("actuator_units", forces)):  # fmt: skip
        if len(seq) != n:
            raise ValueError(f"{label}: has {len(seq)} entries, the plant has {n} coordinates")
    if len(set(coords)) != n:
        raise ValueError(f"coordinates: names must be distinct, got {list(coords)}")
    common = dict(
        name=name,
        n=n,
        rhs=rhs,
        output=el_output,
        actuator=el_actuator,
        # The joints apply the force itself: the identity is its own inverse.
        actuation=el_actuator,
        native=el_native,
        initial_state=np.concatenate([p0, v0]),
        state_groups=(
            StateGroup("p", coords, units, "generalized position"),
            StateGroup("v", coords, tuple(f"{u}/s" for u in units), "generalized velocity"),
        ),
        coordinates=coords,
        coordinate_units=units,
        actuators=tuple(f"tau_{c}" for c in coords),
        actuator_units=forces,
        # The designer's guess of C2 = D^-1 (notes §5): the nominal inverse inertia at p(0).
        nominal_inverse_inertia=np.linalg.inv(D0_nominal),
        inertia=inertia_kernel,
        coriolis=coriolis_kernel,
        gravity=gravity_kernel,
        disturbance=disturbance_kernel,
    )
    meta = dict(metadata or {})
    no_disturbance = sinusoidal_disturbance(n)
    key = None if model is None else bridge.register(model)
    tail = [] if key is None else bridge.parameters(key)
    try:
        nominal = Plant(
            params=np.concatenate([[1.0, 1.0, 1.0, 0.0], no_disturbance, tail]),
            metadata={**meta, "factors": [1.0, 1.0, 1.0]},
            **common,
        )
        plant = Plant(
            params=np.concatenate([[*factors, 1.0], disturbance, tail]),
            nominal=nominal,
            metadata={**meta, "factors": list(factors)},
            **common,
        )
    except BaseException:
        if key is not None:
            bridge.unregister(key)
        raise
    # Evaluate the right-hand side once: compiles the kernel (numba errors surface here, not
    # deep inside the closed loop) and catches a model that fails on the way from D to v'.
    try:
        xdot = plant.derivative(0.0, plant.initial_state, np.zeros(n))
    except Exception as exc:  # numba typing errors have many classes; report the first line
        raise ValueError(
            f"plant {name!r}: evaluating the dynamics failed: {first_line(exc)}"
        ) from exc
    if not np.all(np.isfinite(xdot)):
        raise ValueError(f"plant {name!r}: the dynamics at the initial state are not finite")
    return plant


def el_plant(
    inertia: Callable,
    coriolis: Callable,
    gravity: Callable,
    initial_position: Sequence[float] | np.ndarray,
    initial_velocity: Sequence[float] | np.ndarray | None = None,
    *,
    disturbance: Callable | None = None,
    disturbance_offset: Sequence[float] | None = None,
    disturbance_sin: Sequence[float] | None = None,
    disturbance_cos: Sequence[float] | None = None,
    disturbance_frequency: Sequence[float] | None = None,
    mass_factor: float = 1.0,
    coriolis_factor: float = 1.0,
    gravity_factor: float = 1.0,
    name: str = "el",
    coordinates: Sequence[str] | None = None,
    coordinate_units: Sequence[str] | None = None,
    actuator_units: Sequence[str] | None = None,
    compiled: bool | None = None,
    metadata: dict | None = None,
) -> Plant:
    """An Euler-Lagrange plant from user functions (eq. 1), compiled or interpreted.

    Parameters
    ----------
    inertia : callable
        ``inertia(p) -> ndarray (n, n)``: the inertia matrix D(p), symmetric positive definite.
        Or ``inertia(p, D)`` writing it into ``D`` (the in-place form, all functions alike).
    coriolis : callable
        ``coriolis(p, v) -> ndarray (n, n)``: V(p, v), Coriolis/centripetal (and damping, if
        any) such that the force is ``V(p, v) v``; or ``coriolis(p, v, V)``.
    gravity : callable
        ``gravity(p) -> ndarray (n,)``: G(p); or ``gravity(p, G)``.
    initial_position, initial_velocity : array_like
        ``p(0)`` (its length fixes n) and ``v(0)`` (zero when omitted).
    disturbance : callable, optional
        ``disturbance(t) -> ndarray (n,)``: a user d(t) of eq. (1),
        ``D p'' + V v + G + d = tau``; or ``disturbance(t, d)``.
    disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency : sequence
        A parametric disturbance ``d_i = o_i + a_i sin(w_i t) + b_i cos(w_i t)`` added to the
        user's (n entries each; omitted: zero, frequency 1 rad/s).
    mass_factor, coriolis_factor, gravity_factor : float
        The true plant uses ``f_D D, f_V V, f_G G``; the functions are the nominal model,
        which ``plant.nominal`` runs (factors 1, no disturbance).
    name : str
        Kind recorded in results.
    coordinates, coordinate_units, actuator_units : sequence of str, optional
        Names and units of the n coordinates and of the generalized forces.
    compiled : bool, optional
        True: the functions must be ``numba.njit`` functions and run inside the compiled
        kernel. False: call them back from the compiled loop, in the interpreter (works for
        any Python callable). Default: compiled when every function is jitted.
    metadata : dict, optional
        Plain values stored with results.

    Returns
    -------
    Plant
        With the EL view (``inertia``, ``coriolis``, ``gravity`` kernels of the true plant) and
        ``nominal``.

    Raises
    ------
    ValueError
        A term of the wrong shape or not finite, D not symmetric positive definite at the
        initial state, a function that fails or does not compile; the message names it.
    """
    functions = {"inertia": inertia, "coriolis": coriolis, "gravity": gravity}
    if disturbance is not None:
        functions["disturbance"] = disturbance
    for label, fn in functions.items():
        if not callable(fn):
            raise ValueError(f"{label}: must be a function, got {type(fn).__name__}")
    p0 = coordinate_vector(initial_position, "initial_position")
    n = int(p0.shape[0])
    v0 = np.zeros(n) if initial_velocity is None else coordinate_vector(initial_velocity,
                                                              "initial_velocity", n)  # fmt: skip
    check_factors(mass_factor, coriolis_factor=coriolis_factor, gravity_factor=gravity_factor)
    dist = sinusoidal_disturbance(
        n, disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency
    )
    all_jitted = all(is_compiled(fn) for fn in functions.values())
    if compiled is None:
        compiled = all_jitted
    if compiled and not all_jitted:
        plain = [k for k, fn in functions.items() if not is_compiled(fn)]
        raise ValueError(
            f"compiled=True needs numba.njit functions; not compiled: {', '.join(plain)}"
        )
    form = function_form(functions)
    probe = FunctionModel(n, inertia, coriolis, gravity, disturbance, name, form)
    terms = []
    for label, fn, args in (
        ("inertia", probe.inertia, (p0.copy(),)),
        ("coriolis", probe.coriolis, (p0.copy(), v0.copy())),
        ("gravity", probe.gravity, (p0.copy(),)),
        ("disturbance", probe.disturbance if disturbance is not None else None, (0.0,)),
    ):
        if fn is None:
            terms.append(None)
            continue
        try:
            terms.append(fn(*args))
        except Exception as exc:  # a user function may raise anything; name it
            raise ValueError(
                f"{label}: calling it at the initial state failed: {first_line(exc)}"
            ) from exc
    D0, _, _ = check_el_terms(*terms, n, disturbance=disturbance is not None)
    if compiled:
        kernels = compiled_kernels(inertia, coriolis, gravity, disturbance, n, form)
        model = None
    else:
        kernels = PYTHON_MODEL_KERNELS
        model = FunctionModel(n, inertia, coriolis, gravity, disturbance, name, form)
    meta = {"compiled": bool(compiled), "form": form, **(metadata or {})}
    return _assemble(name, n, kernels, p0, v0, D0, (mass_factor, coriolis_factor, gravity_factor),
                     dist, coordinates, coordinate_units, actuator_units, meta, model)  # fmt: skip


def model_plant(
    model: PythonModel,
    initial_position: Sequence[float] | np.ndarray,
    initial_velocity: Sequence[float] | np.ndarray | None = None,
    *,
    disturbance_offset: Sequence[float] | None = None,
    disturbance_sin: Sequence[float] | None = None,
    disturbance_cos: Sequence[float] | None = None,
    disturbance_frequency: Sequence[float] | None = None,
    mass_factor: float = 1.0,
    coriolis_factor: float = 1.0,
    gravity_factor: float = 1.0,
    coordinates: Sequence[str] | None = None,
    coordinate_units: Sequence[str] | None = None,
    actuator_units: Sequence[str] | None = None,
    metadata: dict | None = None,
) -> Plant:
    """A plant from a :class:`PythonModel`, called back from the compiled loop (module doc).

    Parameters are those of :func:`el_plant`; the model provides n, the terms and its own
    disturbance (if any), to which the parametric one is added.
    """
    n = int(model.n)
    p0 = coordinate_vector(initial_position, "initial_position", n)
    v0 = np.zeros(n) if initial_velocity is None else coordinate_vector(initial_velocity,
                                                              "initial_velocity", n)  # fmt: skip
    check_factors(mass_factor, coriolis_factor=coriolis_factor, gravity_factor=gravity_factor)
    dist = sinusoidal_disturbance(
        n, disturbance_offset, disturbance_sin, disturbance_cos, disturbance_frequency
    )
    try:
        terms = (
            model.inertia(p0.copy()),
            model.coriolis(p0.copy(), v0.copy()),
            model.gravity(p0.copy()),
            model.disturbance(0.0) if model.has_disturbance else None,
        )
    except Exception as exc:  # a model may raise anything; report it
        raise ValueError(
            f"plant {model.name!r}: evaluating the model at the initial state failed: "
            f"{first_line(exc)}"
        ) from exc
    D0, _, _ = check_el_terms(*terms, n, disturbance=model.has_disturbance)
    meta = {"compiled": False, **(metadata or {})}
    return _assemble(model.name, n, PYTHON_MODEL_KERNELS, p0, v0, D0,
                     (mass_factor, coriolis_factor, gravity_factor), dist, coordinates,
                     coordinate_units, actuator_units, meta, model)  # fmt: skip

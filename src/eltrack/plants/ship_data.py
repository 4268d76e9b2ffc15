"""A ship's coefficients as data: the rigid body, added mass, damping, actuator limits and hull
of a 3-DOF model (notes §1), read from a shipped set or a TOML file, and the inputs every plant
built on them checks first (plants/usv.py, plants/usv_hand.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .base import ACTUATOR_LIMITS, check_factors, load_parameter_data
from .waves import Hull

__all__ = [
    "DAMPING_KEYS",
    "ShipCoefficients",
    "limits_metadata",
    "load_ship_coefficients",
    "ship_inputs",
]

DAMPING_KEYS = (
    "X_u",
    "X_absu_u",
    "X_uuu",
    "Y_v",
    "Y_absv_v",
    "Y_absr_v",
    "Y_r",
    "Y_absv_r",
    "Y_absr_r",
    "N_v",
    "N_absv_v",
    "N_absr_v",
    "N_r",
    "N_absv_r",
    "N_absr_r",
)


@dataclass(frozen=True)
class ShipCoefficients:
    """Raw hydrodynamic coefficients of a 3-DOF ship model (notes §1)."""

    name: str
    m: float
    I_z: float
    x_g: float
    X_udot: float
    Y_vdot: float
    Y_rdot: float
    N_vdot: float
    N_rdot: float
    damping: dict[str, float]
    actuator_limits: tuple[float, float, float] | None = None
    hull: Hull | None = None

    def mass_matrix(self) -> np.ndarray:
        """Nominal inertia ``M0`` including added mass (notes §1)."""
        m11 = self.m - self.X_udot
        m22 = self.m - self.Y_vdot
        m23 = self.m * self.x_g - self.Y_rdot
        m32 = self.m * self.x_g - self.N_vdot
        m33 = self.I_z - self.N_rdot
        return np.array([[m11, 0.0, 0.0], [0.0, m22, m23], [0.0, m32, m33]])

    def pivot_point(self) -> float:
        """``m23 / m22`` (m ahead of the body origin): the point a yaw moment turns the hull
        about without moving it sideways (docs/equations.md H4); a mass factor leaves it."""
        M0 = self.mass_matrix()
        return float(M0[1, 2] / M0[1, 1])

    def damping_vector(self) -> np.ndarray:
        """The 15 damping coefficients with the sign that makes ``D(nu)`` positive."""
        return -np.array([self.damping[k] for k in DAMPING_KEYS], dtype=np.float64)


def _limits(table: dict | None) -> tuple[float, float, float] | None:
    if table is None:
        return None
    values = tuple(float(v) for v in table["saturation"])
    if len(values) != 3 or not all(v > 0 for v in values):
        raise ValueError(f"actuator_limits.saturation: needs 3 positive values, got {values}")
    return values  # type: ignore[return-value]


def limits_metadata(coeffs: ShipCoefficients) -> dict:
    # Read by `actuators.saturation = "plant"` (eltrack.scenario.reality).
    limits = coeffs.actuator_limits
    return {} if limits is None else {ACTUATOR_LIMITS: list(limits)}


def load_ship_coefficients(source: str | Path = "cybership2") -> ShipCoefficients:
    """Load ship coefficients from a shipped data set name or a TOML file path.

    Parameters
    ----------
    source : str or Path
        ``"cybership2"`` (shipped) or the path of a TOML file with the same tables.
    """
    data = load_parameter_data(source, "ship")
    try:
        rb, am, dm = data["rigid_body"], data["added_mass"], data["damping"]
        missing = [k for k in DAMPING_KEYS if k not in dm]
        if missing:
            raise KeyError("damping." + missing[0])
        return ShipCoefficients(
            name=str(data.get("name", source)),
            m=float(rb["m"]),
            I_z=float(rb["I_z"]),
            x_g=float(rb["x_g"]),
            X_udot=float(am["X_udot"]),
            Y_vdot=float(am["Y_vdot"]),
            Y_rdot=float(am["Y_rdot"]),
            N_vdot=float(am["N_vdot"]),
            N_rdot=float(am["N_rdot"]),
            damping={k: float(dm[k]) for k in DAMPING_KEYS},
            actuator_limits=_limits(data.get("actuator_limits")),
            hull=_hull(data.get("hull"), float(rb["m"])),
        )
    except KeyError as exc:
        raise ValueError(f"ship parameter set {source!s}: missing {exc.args[0]}") from None
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"ship parameter set {source!s}: a coefficient is not a number ({exc})"
        ) from None


def _hull(table: dict | None, mass: float) -> Hull | None:
    """The ``[hull]`` table as a box (plants/waves.py); the draft, unless given, is the box's
    that displaces the ship's mass (block coefficient 1)."""
    if table is None:
        return None
    for key in ("length", "beam"):
        if key not in table:
            raise KeyError("hull." + key)
    length, beam = float(table["length"]), float(table["beam"])
    density = float(table.get("density", 1000.0))
    draft = float(table.get("draft", mass / (density * length * beam)))
    for key, value in (("length", length), ("beam", beam), ("draft", draft),
                       ("density", density)):  # fmt: skip
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"hull.{key} must be a positive number, got {value}")
    return Hull(length, beam, draft, density)


def ship_inputs(
    parameters: str | Path,
    factors: tuple[float, float, float],
    disturbance: tuple[tuple[float, float, float], ...],
    initial_eta: tuple[float, float, float],
    initial_nu: tuple[float, float, float],
) -> tuple[ShipCoefficients, np.ndarray, np.ndarray]:
    """What a plant built on the ship checks first: its coefficients (their inertia positive
    definite), its mass, Coriolis and damping factors, and its start and disturbance, each
    three finite numbers.

    Returns
    -------
    coeffs : ShipCoefficients
    x0 : ndarray
        ``[eta(0); nu(0)]``.
    dist : ndarray
        The disturbance's offset, sine and cosine amplitudes and frequencies (12 values).
    """
    coeffs = load_ship_coefficients(parameters)
    M0 = coeffs.mass_matrix()
    if not (np.all(np.isfinite(M0)) and np.min(np.linalg.eigvalsh(0.5 * (M0 + M0.T))) > 0.0):
        raise ValueError(
            f"parameters: the inertia M0 of {coeffs.name!r} (rigid body plus added mass) is not "
            "positive definite"
        )
    check_factors(factors[0], coriolis_factor=factors[1], damping_factor=factors[2])
    labels = ("offset", "sin", "cos", "frequency")
    named = [("initial_eta", initial_eta), ("initial_nu", initial_nu)]
    named += [(f"disturbance_{k}", v) for k, v in zip(labels, disturbance, strict=True)]
    for label, value in named:
        arr = np.asarray(value, float)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{label}: must be three finite numbers, got {value}")
    dist = np.concatenate([np.asarray(v, float) for v in disturbance])
    x0 = np.concatenate([np.asarray(initial_eta, float), np.asarray(initial_nu, float)])
    return coeffs, x0, dist

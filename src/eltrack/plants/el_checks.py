"""Checks of a user's Euler-Lagrange terms and inputs, with messages that name the term."""

from __future__ import annotations

from typing import Any

import numpy as np

from .base import real_array

__all__ = ["check_el_terms", "coordinate_vector", "first_line"]

# Relative asymmetry of D(p) accepted at the initial state: round-off of a symmetric formula or
# of a library that fills one triangle, never a modelling error.
_SYMMETRY_RTOL = 1e-9


def check_el_terms(
    D: Any,
    V: Any,
    G: Any,
    d: Any,
    n: int,
    where: str = "at the initial state",
    *,
    disturbance: bool | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check ``D, V, G`` (and ``d``, when the model has a disturbance) of an n-coordinate EL
    model. ``disturbance`` says whether it has one (default: whether ``d`` is not None); a
    term that is None where one is due is reported as a function that returned nothing.

    Shapes ``(n, n), (n, n), (n,), (n,)``, finite values, D symmetric positive definite.

    Returns
    -------
    tuple of ndarray
        ``(D, V, G)`` as float arrays.

    Raises
    ------
    ValueError
        Naming the term and the problem.
    """
    out = []
    for label, value, shape in (
        ("inertia D(p)", D, (n, n)),
        ("coriolis V(p, v)", V, (n, n)),
        ("gravity G(p)", G, (n,)),
        ("disturbance d(t)", d, (n,)),
    ):
        if label.startswith("disturbance") and not (
            d is not None if disturbance is None else disturbance
        ):
            continue
        if value is None:
            raise ValueError(f"{label} {where} returned None (a function without a return?)")
        try:
            arr = real_array(value)
        except (TypeError, ValueError):
            raise ValueError(
                f"{label} {where} is not an array of real numbers (got {type(value).__name__})"
            ) from None
        if arr.shape != shape:
            raise ValueError(f"{label} {where} has shape {arr.shape}, expected {shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{label} {where} is not finite: {arr.tolist()}")
        out.append(arr)
    Dm = out[0]
    scale = max(1.0, float(np.max(np.abs(Dm))))
    asym = float(np.max(np.abs(Dm - Dm.T)))
    if asym > _SYMMETRY_RTOL * scale:
        raise ValueError(f"inertia D(p) {where} is not symmetric (max |D - D^T| = {asym:.3g})")
    eig = np.linalg.eigvalsh(0.5 * (Dm + Dm.T))
    if not eig[0] > 0.0:
        raise ValueError(
            f"inertia D(p) {where} is not positive definite (smallest eigenvalue {eig[0]:.6g})"
        )
    return out[0], out[1], out[2]


def coordinate_vector(value: Any, label: str, n: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{label}: must be a list of numbers") from None
    # A number is the one entry of a one-coordinate plant; a nested list is a slip, not a
    # vector to flatten.
    if arr.ndim > 1:
        raise ValueError(f"{label}: must be a vector, got an array of shape {arr.shape}")
    arr = arr.reshape(-1)
    if arr.shape[0] < 1:
        raise ValueError(f"{label}: needs at least one entry")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{label}: has {arr.shape[0]} entries, the plant has {n} coordinates")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{label}: must be finite")
    return arr


def first_line(exc: BaseException) -> str:
    text = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    if not text:
        return type(exc).__name__
    # numba's errors open with the pipeline stage that failed; the reason is the next line.
    if text[0].startswith("Failed in ") and len(text) > 1:
        return f"{text[0]}: {text[1]}"
    return text[0]

"""The registry of controller kinds: what a scenario, ``compare`` and ``sweep`` know of each law.

A kind is declared once, in the file of its law, by a :class:`ControllerKind`: its scenario
table (a pydantic model whose ``build(plant)`` makes the :class:`~.base.Controller`), whether
``compare`` runs it as a baseline with a ``[baselines.<kind>]`` table, the rule that sets its
gains from the paper's K1, K2, and the named variants ``compare`` runs. The package's
``__init__`` registers the built-in kinds; a user's kind is one :func:`register` call
(docs/design.md shows one). Scenario validation, the comparison and its tables read the
registry; nothing else keeps a list of kinds.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

if TYPE_CHECKING:
    from ..plants.base import Plant
    from ..references import Reference
    from .base import Controller

__all__ = [
    "ConfigSection",
    "ControllerConfig",
    "ControllerKind",
    "Gain",
    "UnknownKindError",
    "Variant",
    "controller_kind",
    "controller_kinds",
    "did_you_mean",
    "positive_gain",
    "register",
    "unregister",
]

Gain = float | list[float] | list[list[float]]
"""A gain in a scenario: a scalar (times I), the diagonal, or the matrix."""


class ConfigSection(BaseModel):
    """A table of a scenario file: strict types, no unknown key, frozen once validated.

    ``PATH_KEYS`` names the keys whose value may be a file path: a relative one in a TOML file
    is taken relative to that file's folder (``eltrack.scenario``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)
    PATH_KEYS: ClassVar[tuple[str, ...]] = ()


class ControllerConfig(ConfigSection):
    """The ``[controller]`` table of one kind; ``kind`` is its tag (a ``Literal``)."""

    kind: str

    def build(self, plant: Plant) -> Controller:
        """The controller this table describes, for ``plant``."""
        raise NotImplementedError


def positive_gain(value: Any) -> Any:
    """Field validator of a :data:`Gain`: a positive scalar, positive diagonal entries, or a
    symmetric positive definite matrix."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 and not arr > 0:
        raise ValueError("must be positive")
    if arr.ndim == 1 and not np.all(arr > 0):
        raise ValueError("every diagonal entry must be positive")
    if arr.ndim == 2:
        if arr.shape[0] != arr.shape[1] or not np.allclose(arr, arr.T):
            raise ValueError("a matrix gain must be square and symmetric")
        if np.min(np.linalg.eigvalsh(arr)) <= 0:
            raise ValueError("must be positive definite")
    return value


@dataclass(frozen=True)
class Variant:
    """One row of ``eltrack compare``: a named configuration of a kind.

    ``make(table)`` returns the table to run from the kind's table in the comparison (the
    scenario's ``[controller]`` for the paper's law, the matched ``[baselines.<kind>]`` for a
    baseline).
    """

    name: str
    description: str
    make: Callable[[Any], Any] = lambda table: table


@dataclass(frozen=True)
class ControllerKind:
    """A controller kind: everything the scenario and the studies look up about it.

    Parameters
    ----------
    config : type
        Its scenario table, a :class:`ControllerConfig` whose ``kind`` field defaults to the
        kind's name; ``config.build(plant)`` makes the controller.
    description : str
        One line for listings.
    baseline : bool
        ``compare`` runs it with the scenario's ``[baselines.<kind>]`` table (filled by the
        rules below where the scenario states no value); the paper's law is not a baseline.
    variants : tuple of Variant
        The rows ``compare`` runs; empty: one row named for the kind, its table as it is.
    gain_rule : callable, optional
        ``gain_rule(k1, k2) -> {key: value}``: the gains that give the paper's nominal closed
        loop for one diagonal entry of K1, K2 (:mod:`eltrack.controllers.gain_rules`).
    plant_rule : callable, optional
        ``plant_rule(table, plant, reference, horizon) -> {key: value}``: gains set from the
        built plant and reference (the sliding mode's switching gain); keys it may set are
        ``plant_rule_keys``. It raises ValueError, naming the key, when it cannot be evaluated.
    """

    config: type[ControllerConfig]
    description: str
    baseline: bool = True
    variants: tuple[Variant, ...] = ()
    gain_rule: Callable[[float, float], dict[str, float]] | None = None
    plant_rule: Callable[[Any, Plant, Reference, float], dict[str, Any]] | None = None
    plant_rule_keys: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The kind's name: the default of its table's ``kind`` field."""
        return str(self.config.model_fields["kind"].default)

    @property
    def rows(self) -> tuple[Variant, ...]:
        """The variants ``compare`` runs (one named for the kind when none is declared)."""
        return self.variants or (Variant(self.name, self.description),)


_KINDS: dict[str, ControllerKind] = {}


def register(kind: ControllerKind) -> ControllerKind:
    """Add a controller kind; returns it.

    Raises
    ------
    ValueError
        The kind's name or one of its variants' names is taken already, or its table has no
        default ``kind``.
    """
    name = kind.name
    if not isinstance(kind.config.model_fields["kind"].default, str) or not name:
        raise ValueError(f"{kind.config.__name__}: its kind field needs a default, the name")
    if name in _KINDS:
        raise ValueError(f"controller kind {name!r} is registered already")
    taken = {v.name for k in _KINDS.values() for v in k.rows}
    clash = [v.name for v in kind.rows if v.name in taken]
    if clash:
        raise ValueError(f"controller kind {name!r}: comparison row {clash[0]!r} is taken")
    _KINDS[name] = kind
    return kind


def unregister(name: str) -> None:
    """Remove a registered kind (a test's or a notebook's own)."""
    _KINDS.pop(name, None)


def controller_kinds() -> tuple[ControllerKind, ...]:
    """The registered kinds, in the order of registration (the comparison's order)."""
    return tuple(_KINDS.values())


class UnknownKindError(ValueError):
    """A controller kind that is not registered; the message suggests the nearest one."""


def controller_kind(name: str) -> ControllerKind:
    """The registered kind ``name``.

    Raises
    ------
    UnknownKindError
        Not registered; the message lists the kinds and suggests the nearest.
    """
    try:
        return _KINDS[name]
    except (KeyError, TypeError):
        raise UnknownKindError(
            f"unknown kind {name!r}{did_you_mean(name, _KINDS)} "
            f"(the kinds: {', '.join(repr(k) for k in _KINDS)})"
        ) from None


def did_you_mean(word: Any, known: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the nearest of ``known`` to ``word`` (difflib's ratio at
    least 0.6), or ``""``."""
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, list(known), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""

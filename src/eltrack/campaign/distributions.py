"""The distributions a campaign spec draws its varied parameters from.

Each is a strict pydantic model of one ``[[vary]]`` entry: its dotted ``key`` and the
distribution's own settings, checked as the spec loads. A random one draws with the
:class:`numpy.random.Generator` it is given (run ``i``'s own, see
:meth:`eltrack.campaign.Campaign.parameters`); a grid has no draw, it is walked in turn.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = [
    "CONTINUOUS",
    "DISTRIBUTIONS",
    "Choice",
    "Grid",
    "Integer",
    "LogUniform",
    "Normal",
    "Parameter",
    "StrictModel",
    "Uniform",
]


class StrictModel(BaseModel):
    """A frozen model that refuses unknown keys, coercion and non-finite numbers."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


# An index without leading zeros: one entry has one spelling (`[1]`, not also `[01]`).
_KEY = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*(\[(0|[1-9]\d*)\])?$")


class _Parameter(StrictModel):
    key: str

    @model_validator(mode="after")
    def _check_key(self) -> _Parameter:
        if not _KEY.match(self.key):
            raise ValueError(
                f"key {self.key!r}: expected a dotted key like plant.mass_factor "
                "or plant.initial_position[0]"
            )
        return self


class Uniform(_Parameter):
    """Uniform on ``[low, high)``."""

    distribution: Literal["uniform"]
    low: float
    high: float

    @model_validator(mode="after")
    def _check(self) -> Uniform:
        if not self.low < self.high:
            raise ValueError(f"{self.key}: needs low < high")
        with np.errstate(over="ignore"):
            if not np.isfinite(self.high - self.low):
                raise ValueError(f"{self.key}: high - low must be a finite number")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


class Normal(_Parameter):
    """Normal with mean ``mean`` and standard deviation ``std``."""

    distribution: Literal["normal"]
    mean: float
    std: float = Field(gt=0)

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.normal(self.mean, self.std))


class LogUniform(_Parameter):
    """``exp(U(log low, log high))``: uniform in the logarithm, for scale parameters."""

    distribution: Literal["log-uniform"]
    low: float = Field(gt=0)
    high: float = Field(gt=0)

    @model_validator(mode="after")
    def _check(self) -> LogUniform:
        if not self.low < self.high:
            raise ValueError(f"{self.key}: needs low < high")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        return float(np.exp(rng.uniform(math.log(self.low), math.log(self.high))))


class Integer(_Parameter):
    """Uniform on the integers ``low, ..., high`` (both included), e.g. for seeds."""

    distribution: Literal["integer"]
    low: int
    high: int

    @model_validator(mode="after")
    def _check(self) -> Integer:
        if not self.low <= self.high:
            raise ValueError(f"{self.key}: needs low <= high")
        return self

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(self.low, self.high, endpoint=True))


class Choice(_Parameter):
    """One of ``values``, with probabilities proportional to ``weights`` (default: equal)."""

    distribution: Literal["choice"]
    values: list[Any] = Field(min_length=1)
    weights: list[float] | None = None

    @model_validator(mode="after")
    def _check(self) -> Choice:
        if self.weights is not None:
            w = np.asarray(self.weights, float)
            with np.errstate(over="ignore"):
                total = w.sum() if w.ndim == 1 else np.nan
            if w.shape != (len(self.values),) or np.any(w < 0) or not 0 < total < np.inf:
                raise ValueError(
                    f"{self.key}: weights need one non-negative entry per value and a positive sum"
                )
        return self

    def draw(self, rng: np.random.Generator) -> Any:
        if self.weights is None:
            return self.values[int(rng.integers(len(self.values)))]
        w = np.asarray(self.weights, float)
        return self.values[int(rng.choice(len(self.values), p=w / w.sum()))]


class Grid(_Parameter):
    """Every value in turn: the grid keys of a spec span their Cartesian product."""

    distribution: Literal["grid"]
    values: list[Any] = Field(min_length=1)


Parameter = Annotated[
    Uniform | Normal | LogUniform | Integer | Choice | Grid, Field(discriminator="distribution")
]
CONTINUOUS = (Uniform, Normal, LogUniform)
"""The distributions of real numbers (refused for an integer key)."""

DISTRIBUTIONS = ("uniform", "normal", "log-uniform", "integer", "choice", "grid")

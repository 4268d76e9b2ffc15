"""The errors of scenario files, and pydantic's failures turned into one line that names the
key, says what is wrong and, for a misspelt key or kind, suggests the nearest one."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from pydantic import ValidationError

from ..controllers.registry import did_you_mean
from ..plants.base import ModelUnavailableError

__all__ = ["NotApplicableError", "ScenarioError", "format_error", "in_section"]


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file or key and the problem."""


class NotApplicableError(ScenarioError):
    """A section that cannot be built for this plant (a model-based controller on a plant
    without the model it needs), as opposed to a value that is wrong."""


def in_section(section: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, its errors as :class:`ScenarioError` under ``section``'s name."""
    try:
        return fn(*args)
    except ScenarioError:
        raise
    except ModelUnavailableError as exc:
        raise NotApplicableError(f"{section}: {exc}") from None
    except (ValueError, FileNotFoundError, ArithmeticError) as exc:
        # ArithmeticError: a value within its type's range whose arithmetic overflows (a box
        # of 1e308 on each side) is bad input like any other.
        msg = str(exc)
        raise ScenarioError(
            f"{section}.{msg}" if ":" in msg.split()[0] else f"{section}: {msg}"
        ) from None


def _branch_at(loc: tuple[Any, ...]) -> int | None:
    """Index of the first union branch in an error's location (``float``, ``list[float]``,
    ``literal['nominal']``: pydantic's names of the alternatives of a union), or None."""
    for i, part in enumerate(loc):
        if isinstance(part, str) and ("[" in part or part in ("float", "int", "str", "bool")):
            return i
    return None


def format_error(
    err: ValidationError,
    source: str,
    tags: Callable[[tuple[Any, ...]], bool],
    keys_at: Callable[[tuple[Any, ...]], Iterable[str]],
) -> str:
    """One line for pydantic's ``err``: ``"<source>: <dotted key>: <problem>"``.

    Parameters
    ----------
    err : ValidationError
        What pydantic raised.
    source : str
        The file or built-in the values came from.
    tags : callable
        ``tags(loc[:i + 1])``: whether part ``i`` of a location is the tag of a tagged union
        (``plant.usv.mass_factor`` is shown as ``plant.mass_factor``).
    keys_at : callable
        ``keys_at(loc)``: the keys the table at ``loc`` accepts, for the suggestion after an
        unknown key.
    """
    errors = err.errors()
    first = errors[0]
    group = [first]
    at = _branch_at(first["loc"])
    if at is not None:
        # A value that several types accept (a gain: a number, a vector or a matrix) fails
        # once per alternative; the deepest failure is the one that looked inside the value
        # (a NaN entry of a matrix), the others only say it is not of their type.
        prefix = first["loc"][:at]
        group = [e for e in errors if e["loc"][:at] == prefix and _branch_at(e["loc"]) == at]
        first = max(group, key=lambda e: len(e["loc"]))
        if len({len(e["loc"]) for e in group}) == 1:
            # No alternative looked inside the value: each says what it would have taken
            # ("'nominal' or a valid list" rather than only the first).
            said = list(dict.fromkeys(e["msg"] for e in group))
            first = {
                **first,
                "msg": " or ".join(
                    [said[0], *(m.removeprefix("Input should be ") for m in said[1:])]
                ),
            }
    parts = tuple(p for i, p in enumerate(first["loc"]) if i != at)
    loc = ".".join(str(p) for i, p in enumerate(parts) if not tags(parts[: i + 1]))
    if first["type"] == "extra_forbidden":
        key = parts[-1]
        table = tuple(p for i, p in enumerate(parts[:-1]) if not tags(parts[: i + 1]))
        what = "unknown key" + did_you_mean(key, keys_at(table))
    elif first["type"] == "union_tag_invalid":
        expected = first.get("ctx", {}).get("expected_tags")
        kind = first["input"].get("kind")
        known = [k.strip(" '") for k in expected.split(",")] if expected else []
        what = f"unknown kind {kind!r}" + did_you_mean(kind, known)
        what += f" (the kinds: {expected})" if expected else ""
        loc = loc or "kind"
    else:
        what = first["msg"].removeprefix("Value error, ")
        if "input" in first and not isinstance(first["input"], dict):
            what += f" (got {first['input']!r})"
    extra = len(errors) - len(group)
    more = f" (and {extra} more problem{'s' if extra > 1 else ''})" if extra else ""
    return f"{source}: {loc}: {what}{more}"

"""Dotted-key overrides of a scenario (``--set controller.sigma=0.1``, a campaign's ``[set]``).

A value is read as TOML; a key names a table by its path. Setting a section's ``kind`` starts
that section afresh (from the scenario's ``[baselines.<kind>]`` table for a controller), so its
other keys apply afterwards.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Mapping
from typing import Any

import numpy as np

from .errors import ScenarioError

__all__ = ["apply_overrides", "parse_overrides", "python_value", "restore_kinds"]


def _set_dotted(
    data: dict[str, Any], key: str, value: Any, label: str, kinds: Mapping[str, str | None]
) -> None:
    parts = key.split(".")
    if not all(parts):
        raise ScenarioError(f"{label} {key}: malformed key")
    if "[" in key:
        name = key.split("[")[0]
        raise ScenarioError(
            f"{label} {key}: a list is set whole ({label} '{name}=[...]'); an [index] is for "
            "a campaign's [[vary]] keys"
        )
    node = data
    for depth, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = {}
            # A section the scenario leaves out has its defaults, kind included: the tag
            # of its union must come with the first key set in it.
            kind = kinds.get(part) if depth == 0 else None
            if kind is not None:
                child["kind"] = kind
            node[part] = child
        if not isinstance(child, dict):
            raise ScenarioError(f"{label} {key}: {part} is a value, not a table")
        node = child
    switched = parts[-1] == "kind" and len(parts) == 2 and parts[0] in kinds
    if switched and node.get("kind", kinds[parts[0]]) != value:
        # A new kind keeps none of the old kind's keys: it starts from the scenario's
        # [baselines.<kind>] table when there is one (controllers), else its defaults.
        template = data.get("baselines", {}).get(value, {}) if parts[0] == "controller" else {}
        node.clear()
        node.update(copy.deepcopy(template))
    if len(parts) == 1 and isinstance(value, dict) and "kind" not in value:
        # A section set whole as a table (`--set 'controller={sigma=0.1}'`) replaces it, as
        # any table value does, and keeps the section's kind: the tag of its union, which a
        # table without one would lose.
        current = node.get(parts[0])
        kind = current.get("kind") if isinstance(current, dict) else None
        kind = kind or kinds.get(parts[0])
        if kind is not None:
            value = {"kind": kind, **value}
    node[parts[-1]] = value


def restore_kinds(data: dict[str, Any], full: dict[str, Any]) -> None:
    """Put back in ``data`` (a dump of the keys set) every table's kind from ``full``."""
    if "kind" in full:
        data.setdefault("kind", full["kind"])
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(full.get(key), dict):
            restore_kinds(value, full[key])


def python_value(value: Any) -> Any:
    """numpy scalars and arrays as the Python numbers and lists a scenario holds (a value from
    ``np.linspace`` in a user's loop), elsewhere unchanged."""
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [python_value(v) for v in value]
    if isinstance(value, dict):
        return {k: python_value(v) for k, v in value.items()}
    return value


def apply_overrides(
    data: dict[str, Any],
    overrides: dict[str, Any],
    kinds: Mapping[str, str | None],
    label: str | Mapping[str, str] = "--set",
) -> None:
    """Set dotted keys of a scenario's data in place (a kind's switch first: it resets its
    table); ``kinds`` maps each section to its default's kind (None for one without a kind),
    ``label`` names where each key came from."""
    # Kinds first: switching a section's kind resets it, so its other keys apply afterwards.
    for key in sorted(overrides, key=lambda k: not k.endswith(".kind")):
        where = label if isinstance(label, str) else label.get(key, "--set")
        _set_dotted(data, key, python_value(overrides[key]), where, kinds)


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings; VALUE is read as TOML (``0.1``, ``[1, 2]``, ``true``),
    falling back to a plain string."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE")
        raw = raw.strip()
        try:
            parsed = tomllib.loads(f"v = {raw}")
        except tomllib.TOMLDecodeError as exc:
            # A bare word is a string (`--set reference.kind=circle`); what starts like a
            # list, a table or a quoted string and does not parse is a typo, not a word.
            if raw[:1] in ("[", "{", '"', "'"):
                raise ScenarioError(f"--set {key}: {raw!r} is not a TOML value ({exc})") from None
            parsed = {"v": raw}
        if len(parsed) != 1:
            raise ScenarioError(f"--set {key}: {raw!r} holds more than one value")
        out[key] = parsed["v"]
    return out

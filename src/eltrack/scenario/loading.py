"""Reading scenario files and the built-in scenarios.

Relative paths. A path inside a scenario file (a plant's parameter file, a URDF, a user's
module: each table's ``PATH_KEYS``) that is relative is taken relative to the folder of that
file, wherever eltrack runs from; the loaded scenario holds it as an absolute path. A value
that is a name (``cybership2``, ``panda``, ``package.module``) is not a path. Paths given on
the command line (``--set plant.module=my_plant.py``) are relative to the working directory,
as any command-line path is.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from ..controllers.registry import UnknownKindError, controller_kind, did_you_mean
from ..plants.base import shipped_file
from .errors import ScenarioError
from .model import Scenario, section_kinds, validate
from .overrides import apply_overrides
from .sections import PLANT_KINDS, REFERENCE_KINDS

__all__ = [
    "MAX_TOML_BYTES",
    "builtin_scenarios",
    "load_scenario",
    "parse_toml",
    "read_text",
    "resolve_paths",
]

# Suffixes of the files a table's path keys name; a value with none of them and no folder in
# it is a name (a shipped parameter set, a robot, an importable module).
_FILE_SUFFIXES = (".py", ".toml", ".urdf", ".csv")


def _is_relative_path(value: Any) -> bool:
    if not isinstance(value, str) or not value:
        return False
    first = value.replace("\\", "/").split("/")[0]
    if ":" in first and len(first.partition(":")[0]) > 1:
        return False  # a source such as "example-robot-data:robots/x.urdf"
    is_path = "/" in value or "\\" in value or value.endswith(_FILE_SUFFIXES)
    return is_path and not Path(value).expanduser().is_absolute()


def _table_model(section: str, kind: Any) -> Any:
    try:
        if section == "plant":
            return PLANT_KINDS.get(kind)
        if section == "reference":
            return REFERENCE_KINDS.get(kind)
        return controller_kind(kind).config
    except UnknownKindError:
        return None  # reported by the validation


def resolve_paths(data: dict[str, Any], folder: Path) -> None:
    """Make the relative paths of a scenario file's tables (their ``PATH_KEYS``) relative to
    ``folder``, the file's own, in place (see the module docstring)."""
    tables = [
        (section, data[section].get("kind"), data[section])
        for section in ("plant", "reference", "controller")
        if isinstance(data.get(section), dict)
    ]
    baselines = data.get("baselines")
    if isinstance(baselines, dict):
        tables += [
            ("controller", name, table)
            for name, table in baselines.items()
            if isinstance(table, dict)
        ]
    for section, kind, table in tables:
        for key in getattr(_table_model(section, kind), "PATH_KEYS", ()):
            value = table.get(key)
            if _is_relative_path(value):
                table[key] = os.path.normpath(os.path.join(folder, value))


# Scenario and campaign files are a few kilobytes; a path that reads on past this (/dev/zero,
# a wrong file) is refused rather than read into memory for ever.
MAX_TOML_BYTES = 16 << 20


def read_text(path: Path, label: str) -> str:
    """A TOML file's text: UTF-8, as TOML requires; :class:`ScenarioError` naming ``label``
    and the first byte that is not, or saying that the file is too large."""
    with path.open("rb") as fh:
        data = fh.read(MAX_TOML_BYTES + 1)
    if len(data) > MAX_TOML_BYTES:
        raise ScenarioError(f"{label}: over {MAX_TOML_BYTES >> 20} MB, not a TOML file of eltrack")
    try:
        # Line ends as text mode reads them (a campaign is told apart by its file's text).
        return data.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{label}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at position "
            f"{exc.start}); TOML files are UTF-8"
        ) from None


def parse_toml(text: str, label: str) -> dict[str, Any]:
    """TOML text as a dict; :class:`ScenarioError` naming ``label`` when it is malformed."""
    try:
        # An editor's byte-order mark is not TOML, and carries nothing.
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: malformed TOML: {exc}") from None


def builtin_scenarios() -> dict[str, str]:
    """Names of the shipped scenarios and their one-line descriptions."""
    out = {}
    folder = resources.files("eltrack") / "scenarios"
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name[:-5]] = str(data.get("description", ""))
    return out


def load_scenario(
    source: str | Path,
    overrides: dict[str, Any] | None = None,
    *,
    labels: Mapping[str, str] | None = None,
) -> Scenario:
    """Load a scenario from a TOML file or a built-in name, apply overrides, validate.

    Parameters
    ----------
    source : str or Path
        A path to a TOML file, or the name of a built-in scenario (``eltrack scenarios``).
    overrides : dict, optional
        Dotted keys to values, e.g. ``{"controller.sigma": 0.1}``.
    labels : mapping, optional
        Where an override came from, by key, for the error of a malformed key (default
        ``--set``; a campaign spec's ``[set]`` table names itself).

    Raises
    ------
    ScenarioError
        Missing file, malformed TOML, unknown key, wrong type, out-of-range value.
    """
    path = Path(source)
    entry = resources.files("eltrack") / "scenarios" / f"{source}.toml"
    # A bare built-in name is the built-in, whatever the working directory holds.
    if shipped_file(source, entry) is None and (path.suffix == ".toml" or path.exists()):
        if path.is_dir():
            raise ScenarioError(f"{path}: is a folder, not a scenario file")
        # Read whatever exists and is not a folder: a pipe too (`eltrack run <(...)`).
        if not path.exists():
            raise ScenarioError(f"{path}: file not found")
        label = str(path)
        text = read_text(path, label)
        default_name = path.stem
        # A file read through a pipe (`eltrack run <(...)`) has no folder of its own.
        folder = path.absolute().parent if path.is_file() else Path.cwd()
    else:
        if not entry.is_file():
            known = builtin_scenarios()
            hint = did_you_mean(str(source), known)
            raise ScenarioError(
                f"{source}: no such file or built-in scenario{hint} (built-in: {', '.join(known)})"
            )
        text = entry.read_text()
        label = f"{source} (built-in)"
        default_name = source
        folder = None
    data = parse_toml(text, label)
    # A file without a name is named for itself (its default output folder, its titles).
    data.setdefault("name", default_name)
    # A section without a kind is of its default's kind, as a section left out is.
    kinds = section_kinds()
    for section, table in data.items():
        kind = kinds.get(section) if isinstance(table, dict) else None
        if kind is not None:
            table.setdefault("kind", kind)
    if folder is not None:
        resolve_paths(data, folder)
    apply_overrides(data, overrides or {}, kinds, labels or "--set")
    return validate(data, label)

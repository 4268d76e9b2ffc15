"""Plants written by the user in a Python module, named by a scenario (``plant.kind = "python"``).

A scenario names a module, as the path of a ``.py`` file (in a scenario file, relative to
that file's folder) or as an importable module name, and then either

- a ``factory``: a function returning an :class:`eltrack.Plant`, called with the scenario's
  ``options`` as keyword arguments (full control: any native state, any kernels); or
- the functions ``inertia(p)``, ``coriolis(p, v)``, ``gravity(p)`` and optionally
  ``disturbance(t)``, which :func:`eltrack.plants.el.el_plant` turns into a plant with the
  scenario's initial state, uncertainty factors and disturbance.

A file is imported once per process and modification time, so building the same scenario
again reuses the same functions, and with them the compiled closed loop. Its folder is put on
``sys.path`` first, as Python does for a script, so the file imports the modules beside it.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

from .base import Plant, searched

__all__ = ["call_factory", "load_user_module", "user_function"]

_LOADED: dict[tuple[str, int], ModuleType] = {}


def load_user_module(spec: str) -> ModuleType:
    """Import a user's module from a ``.py`` path or an importable name.

    A file is imported with its folder first on ``sys.path`` (and left there, for the
    imports its functions make when called), so ``import helpers`` in it finds
    ``helpers.py`` beside it, as when Python runs it as a script.

    Parameters
    ----------
    spec : str
        ``"path/to/plant.py"`` (relative to the working directory, or absolute) or
        ``"package.module"``.

    Raises
    ------
    ValueError
        The file does not exist, the module is not importable, or importing it raised; the
        message says which, and for a name not found, the folders searched.
    """
    if spec.endswith(".py") or "/" in spec or "\\" in spec:
        return _load_file(spec)
    try:
        return importlib.import_module(spec)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (spec == exc.name or spec.startswith(f"{exc.name}.")):
            raise ValueError(
                f"module: cannot import {spec!r}: no module of that name; searched "
                f"{_search_path()} (a file is named by its path, ending in .py)"
            ) from None
        raise ValueError(f"module: cannot import {spec!r}: importing it failed: {exc}") from None
    except Exception as exc:  # the user's module may raise anything while importing
        raise ValueError(f"module: cannot import {spec!r}: importing it failed: "
                         f"{type(exc).__name__}: {exc}") from exc  # fmt: skip


def _search_path() -> str:
    # sys.path as Python reads it: "" is the working directory.
    folders = [entry or f"the working directory ({Path.cwd()})" for entry in sys.path]
    return ", ".join(folders)


def _load_file(spec: str) -> ModuleType:
    path = Path(spec).expanduser().resolve()
    if not path.is_file():
        raise ValueError(f"module: file not found: {searched(spec)}")
    key = (str(path), path.stat().st_mtime_ns)
    module = _LOADED.get(key)
    if module is not None:
        return module
    # A stable name per file: numba's on-disk cache keys compiled kernels on the module
    # and the source, so the same file must import under the same name in every process.
    digest = hashlib.sha256(str(path).encode()).hexdigest()[:12]
    name = f"eltrack_user_{path.stem}_{digest}"
    loader_spec = importlib.util.spec_from_file_location(name, path)
    if loader_spec is None or loader_spec.loader is None:
        raise ValueError(f"module: cannot import {spec} as Python")
    module = importlib.util.module_from_spec(loader_spec)
    folder = str(path.parent)
    if folder not in sys.path:
        sys.path.insert(0, folder)
    sys.modules[name] = module
    try:
        loader_spec.loader.exec_module(module)
    except Exception as exc:  # the user's module may raise anything while importing
        sys.modules.pop(name, None)
        raise ValueError(f"module: importing {spec} failed: "
                         f"{type(exc).__name__}: {exc}") from exc  # fmt: skip
    _LOADED[key] = module
    return module


def user_function(module: ModuleType, name: str, key: str) -> Any:
    """The callable ``name`` of ``module``; ``key`` is the scenario key naming it."""
    fn = getattr(module, name, None)
    where = getattr(module, "__file__", None) or module.__name__
    if fn is None:
        raise ValueError(f"{key}: {where} has no function {name!r}")
    if not callable(fn):
        raise ValueError(f"{key}: {name!r} in {where} is not a function")
    return fn


def call_factory(module: ModuleType, name: str, options: dict[str, Any]) -> Plant:
    """Call a user's plant factory with ``options`` and check that it returned a Plant."""
    factory = user_function(module, name, "factory")
    try:
        plant = factory(**options)
    except ValueError:
        raise
    except Exception as exc:  # the user's factory may raise anything; name it
        raise ValueError(f"factory: {name}(**options) raised {type(exc).__name__}: "
                         f"{exc}") from exc  # fmt: skip
    if not isinstance(plant, Plant):
        raise ValueError(f"factory: {name} returned {type(plant).__name__}, not an eltrack Plant")
    return plant

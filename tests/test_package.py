"""The package: its public names, loaded on first use, and a command line that starts light."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import eltrack

INIT = Path(eltrack.__file__)


def _type_checking_imports() -> dict[str, tuple[str, str]]:
    tree = ast.parse(INIT.read_text())
    block = next(
        node
        for node in tree.body
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING"
    )
    found = {}
    for node in block.body:
        assert isinstance(node, ast.ImportFrom) and node.level == 1
        for alias in node.names:
            found[alias.asname or alias.name] = ("." + node.module, alias.name)
    return found


def test_every_public_name_is_listed_three_times_alike_and_resolves():
    assert sorted(eltrack.__all__) == sorted(eltrack._EXPORTS)
    assert _type_checking_imports() == eltrack._EXPORTS
    for name, (module, attribute) in eltrack._EXPORTS.items():
        value = getattr(eltrack, name)
        assert value is getattr(importlib.import_module(module, "eltrack"), attribute), name
    assert set(eltrack.__all__) <= set(dir(eltrack))


def test_a_submodule_is_an_attribute_after_a_plain_import():
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            "import eltrack; print(sorted(eltrack.campaign.LOCAL_CLUSTER_CONFIG)[0]); "
            "print(hasattr(eltrack, 'no_such_module'))",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.split() == ["distributed.admin.system-monitor.interval", "False"]


def test_an_unknown_name_is_an_attribute_error():
    try:
        eltrack.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("eltrack.no_such_name did not raise")


def _imported_after(statement: str) -> set[str]:
    code = f"import sys\n{statement}\nprint(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_the_package_and_the_command_line_import_no_simulation_module():
    # What lets `eltrack campaign` start its workers' fork server before its own imports.
    heavy = {"numba", "xarray", "distributed", "matplotlib", "scipy", "pandas"}
    assert not heavy & _imported_after("import eltrack")
    assert not heavy & _imported_after("import eltrack.cli, eltrack.campaign.forkserver")
    # And a name, once asked for, brings its module.
    assert "eltrack.sim.simulate" in _imported_after("import eltrack; eltrack.simulate")

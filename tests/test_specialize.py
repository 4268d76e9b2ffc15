"""Cache keys of specialized templates: what a composition's machine code depends on."""

from __future__ import annotations

import importlib
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from numba import njit

from eltrack._jit.compile_lock import _lock_path, compiling, fcntl
from eltrack._jit.specialize import UNBOUND, _Reach, specialize
from eltrack.controllers import ranb

KERNEL = """
from numba import njit

@njit
def kernel(x):
    return {body}
"""

TEMPLATE = """
from eltrack._jit.specialize import UNBOUND
from {kernel_module} import kernel

SIZE = UNBOUND
other = UNBOUND

def template(x):
    return kernel(x) + SIZE
"""


def _write_modules(tmp_path: Path, tag: str) -> tuple[object, Path, Path]:
    kernel_file = tmp_path / f"kernel_{tag}.py"
    kernel_file.write_text(textwrap.dedent(KERNEL.format(body="x + 1.0")))
    template_file = tmp_path / f"template_{tag}.py"
    template_file.write_text(TEMPLATE.format(kernel_module=f"kernel_{tag}"))
    (tmp_path / f"unrelated_{tag}.py").write_text("VALUE = 1\n")
    sys.path.insert(0, str(tmp_path))
    try:
        module = importlib.import_module(f"template_{tag}")
    finally:
        sys.path.remove(str(tmp_path))
    return module, kernel_file, tmp_path / f"unrelated_{tag}.py"


def test_key_follows_the_sources_the_template_reaches(tmp_path: Path) -> None:
    module, kernel_file, unrelated = _write_modules(tmp_path, "reach")
    name = specialize(module.template, {"SIZE": 3}).__qualname__
    assert specialize(module.template, {"SIZE": 3}).__qualname__ == name
    assert specialize(module.template, {"SIZE": 4}).__qualname__ != name

    unrelated.write_text("VALUE = 2  # an edit of a file the template does not reach\n")
    assert specialize(module.template, {"SIZE": 3}).__qualname__ == name

    # The kernel's file, reached through the template's globals: its edit is a new key (the
    # size changes too, so the key cannot hang on the file's time stamp alone).
    kernel_file.write_text(textwrap.dedent(KERNEL.format(body="x + 2.00")))
    assert specialize(module.template, {"SIZE": 3}).__qualname__ != name


def test_unbound_placeholder_is_named(tmp_path: Path) -> None:
    module, _, _ = _write_modules(tmp_path, "unbound")
    with pytest.raises(TypeError, match=r"template_unbound\.template.*SIZE"):
        specialize(module.template, {})
    # A placeholder the template does not read needs no binding.
    assert module.other is UNBOUND
    specialize(module.template, {"SIZE": 1})


def test_law_key_reads_its_own_sources_only() -> None:
    # The paper law's template reaches the law, its network and linear algebra; an edit of the
    # command line or of the campaign code must leave its cache entry valid.
    glb = dict(ranb._ranb_template.__globals__, N=3, Q=5)
    reach = _Reach()
    reach.function(ranb._ranb_template, glb)
    names = {Path(f).name for f in reach.files}
    assert {"ranb.py", "linalg.py", "rbf.py"} <= names
    assert not names & {"cli.py", "campaign.py", "scenario.py", "plots.py"}


def test_every_binding_is_in_the_key(tmp_path: Path) -> None:
    # A binding the template does not read still keys the entry: numba's index does not
    # record compile options (`parallel`, `fastmath`), so a composition whose bindings select
    # them needs an entry of its own (a parallel kernel once loaded a serial one's code).
    module, _, _ = _write_modules(tmp_path, "binding")
    serial = specialize(module.template, {"SIZE": 3, "PARALLEL": False}).__qualname__
    parallel = specialize(module.template, {"SIZE": 3, "PARALLEL": True}).__qualname__
    assert serial != parallel


@njit(cache=True)
def _cached_kernel(x):
    return x + 1.0


@njit
def _uncached_kernel(x):
    return x + 1.0


def _enter_while_held(kernel) -> list[str]:
    # The lock is an flock on a file of the kernel's cache folder; two open files conflict
    # even in one process, so a thread holding it stands in for a compiling process.
    order: list[str] = []
    held = threading.Event()

    def first() -> None:
        with open(_lock_path(_cached_kernel), "a+b") as handle:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
            held.set()
            time.sleep(0.3)
            order.append("first done")

    thread = threading.Thread(target=first)
    thread.start()
    assert held.wait(5)
    with compiling(kernel):
        order.append("second in")
    thread.join(5)
    return order


@pytest.mark.skipif(fcntl is None, reason="no fcntl: each process compiles for itself")
def test_one_process_compiles_a_cached_kernel_while_the_others_wait() -> None:
    assert _enter_while_held(_cached_kernel) == ["first done", "second in"]
    # No lock where no cache entry is shared, nor once the kernel is compiled here.
    assert _lock_path(_uncached_kernel) is None
    assert _enter_while_held(_uncached_kernel) == ["second in", "first done"]
    assert _cached_kernel(1.0) == 2.0
    assert _enter_while_held(_cached_kernel) == ["second in", "first done"]


@njit(inline="always")
def _branchy(x):
    # Several blocks, so the inliner copies several with one scope.
    if x > 1.0:
        y = x * x
    elif x < -1.0:
        y = -x
    else:
        y = 0.5 * x
    for _ in range(2):
        y += 1.0
    return y


@njit
def _calls_branchy_twice(a, b):
    return _branchy(a) + 10.0 * _branchy(b)


def test_the_inliner_copies_one_scope_and_inlines_right() -> None:
    from numba.core import inline_closurecall, ir

    from eltrack._jit.inline_copies import install

    assert install()  # installed by eltrack._jit.specialize, and again a no-op
    assert getattr(inline_closurecall.InlineWorker.inline_ir, "_eltrack_shared_scope", False)
    for a, b in ((2.0, -3.0), (0.4, 1.5), (-2.0, 0.0)):
        expected = _branchy.py_func(a) + 10.0 * _branchy.py_func(b)
        assert _calls_branchy_twice(a, b) == expected
    # Outside an inlining numba's own copy of a scope is back.
    assert "__deepcopy__" not in vars(ir.Scope)

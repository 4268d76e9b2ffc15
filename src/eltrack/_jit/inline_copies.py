"""Numba's inliner copies a function's whole scope once per block it inlines; copy it once.

Each ``inline="always"`` call site is inlined by ``numba.core.inline_closurecall.InlineWorker
.inline_ir``, which deep-copies the callee's IR block by block, each block with a fresh memo.
Every variable holds the function's scope, so each block's copy copies the whole scope again,
every variable of the function with it: a cost of blocks × variables per call site, twice (a
working copy and an untouched one). The paper's law inlined into a closed loop spent 40 % of
its compile there (numba issue 8989, "Spurious deep copies in inlining"). The copies of one
inlining share one scope by design (``inline_ir`` asserts that the callee's blocks have a
single scope, then renames its variables in it), so while ``inline_ir`` runs a scope's deep
copy is the scope itself.

Measured on the paper's closed loop from an empty cache: 21.3 s to 14.6 s, the run bit for bit
the same (docs/performance.md). Installed once, at import, only where numba's classes are as
this module expects (a ``Scope`` without a ``__deepcopy__`` of its own, an ``inline_ir``
method): otherwise numba runs unchanged. :mod:`eltrack._jit.specialize`, through which every
closed loop is composed, installs it.
"""

from __future__ import annotations

import functools
from typing import Any

from numba.core import inline_closurecall, ir

__all__ = ["install"]

_depth = [0]


def _shared(self: ir.Scope, memo: dict) -> ir.Scope:
    return self


def install() -> bool:
    """Share the scope between the copies ``inline_ir`` makes; True when installed."""
    worker = getattr(inline_closurecall, "InlineWorker", None)
    original = getattr(worker, "inline_ir", None)
    if original is None or "__deepcopy__" in vars(ir.Scope):
        return False
    if getattr(original, "_eltrack_shared_scope", False):
        return True

    @functools.wraps(original)
    def inline_ir(self: Any, *args: Any, **kwargs: Any) -> Any:
        # Compiles run under numba's global compiler lock: one inlining at a time per
        # process, nested ones inside it (the depth keeps the outer one's setting).
        if _depth[0] == 0:
            ir.Scope.__deepcopy__ = _shared
        _depth[0] += 1
        try:
            return original(self, *args, **kwargs)
        finally:
            _depth[0] -= 1
            if _depth[0] == 0:
                del ir.Scope.__deepcopy__

    inline_ir._eltrack_shared_scope = True  # type: ignore[attr-defined]
    worker.inline_ir = inline_ir
    return True

"""Arrays on the stack of a compiled function, for the hot loop's temporaries."""

from __future__ import annotations

from functools import cache
from typing import Any

from llvmlite import ir as llvm_ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import populate_array

__all__ = ["stack_array"]


@cache
def stack_array(n: int) -> Any:
    """A compiled function of no argument that returns a float64 array on the stack.

    Parameters
    ----------
    n : int
        Number of entries (a compile-time constant of the returned function).

    Returns
    -------
    intrinsic
        ``stack()`` for compiled code: a C-contiguous array of ``n`` float64 entries in the
        frame of the function it is called (or inlined) in, one per frame however often the
        call runs. The array has no runtime owner and must not be returned or kept beyond that
        frame; its entries start undefined. Because it cannot alias anything passed in, the
        compiler may keep what is read from it in registers across stores to other arrays.
    """

    @intrinsic
    def _stack_array(typingctx):
        aryty = types.Array(types.float64, 1, "C")
        sig = aryty()

        def codegen(context, builder, signature, args):
            # In the entry block: one slot per frame, however often the call runs.
            data = cgutils.alloca_once(builder, llvm_ir.DoubleType(), size=max(n, 1))
            ary = context.make_array(aryty)(context, builder)
            intp = context.get_value_type(types.intp)
            populate_array(
                ary,
                data=data,
                shape=[llvm_ir.Constant(intp, n)],
                strides=[llvm_ir.Constant(intp, 8)],
                itemsize=llvm_ir.Constant(intp, 8),
                meminfo=None,
            )
            return ary._getvalue()

        return sig, codegen

    return _stack_array

"""Reference-count-free views of arrays for the compiled hot loop.

Numba's runtime counts references to every array it passes between compiled functions: an
atomic increment and decrement per array argument per call. The closed-loop right-hand side
calls five component kernels with ten array arguments at each of four RK4 stages, and those
atomics cost more than the arithmetic. A driver therefore takes, once per call, views that
carry no runtime owner (``meminfo`` NULL); the runtime skips counting for them.

Only the driver that created a view may use it, and only while its caller holds the
original arrays, which is always the case for arguments of that driver.
"""

from __future__ import annotations

from numba import carray, njit, types
from numba.extending import intrinsic

__all__ = ["borrow"]


@intrinsic
def _float64_pointer(typingctx, address):
    sig = types.CPointer(types.float64)(address)

    def codegen(context, builder, signature, args):
        ptr_type = context.get_value_type(types.CPointer(types.float64))
        return builder.inttoptr(args[0], ptr_type)

    return sig, codegen


@njit(cache=True)
def borrow(a):
    """A view of the C-contiguous float64 array ``a`` without a runtime owner."""
    return carray(_float64_pointer(a.ctypes.data), a.shape)

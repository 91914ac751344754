"""``sincos(x)``: sin and cos of one angle (rad) in one C library call, for numba kernels.

glibc's ``sincos`` reduces the argument once and shares the code of its ``sin`` and ``cos``,
so its results are those of ``math.sin`` and ``math.cos`` to the last bit (checked by
test/core/test_batch_threads.py on random and large arguments) at about half the cost of the
two calls. The plant's RK4 start and the controllers' measurement take their pairs here.
"""

from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

# numba's own LLVM IR builder (llvmlite.ir, as numba's cgutils uses it): quad_common depends
# on numba only. The symbol resolves in libm, already loaded for numba's math.sin/math.cos.
ir = cgutils.ir


@intrinsic
def sincos(typingctx, x):
    """(sin(x), cos(x)) of a float64 x (rad) from the C library's sincos()."""
    if x != types.float64:
        return None
    sig = types.UniTuple(types.float64, 2)(types.float64)

    def codegen(context, builder, signature, args):
        dbl = ir.DoubleType()
        fnty = ir.FunctionType(ir.VoidType(), [dbl, dbl.as_pointer(), dbl.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "sincos")
        s_ptr = cgutils.alloca_once(builder, dbl)
        c_ptr = cgutils.alloca_once(builder, dbl)
        builder.call(fn, [args[0], s_ptr, c_ptr])
        return context.make_tuple(
            builder, signature.return_type, [builder.load(s_ptr), builder.load(c_ptr)]
        )

    return sig, codegen

"""``sincos(x)``: sin and cos of one angle (rad) in one C library call, for numba kernels.

glibc's ``sincos`` reduces the argument once and shares the code of its ``sin`` and ``cos``,
so its results are those of ``math.sin`` and ``math.cos`` to the last bit (checked by
test/core/test_batch_threads.py on random and large arguments) at about half the cost of the
two calls. The plant's RK4 start and the controllers' measurement take their pairs here.

``sincos_memo`` reuses a pair that is already known: an attitude table trig [N, TRIG_SIZE]
holds, per vehicle, each of phi, theta, psi with its sine and cosine (columns TRIG_PHI,
TRIG_THETA, TRIG_PSI: angle, sin, cos). The plant keeps the table of its current state
(``Plant.attitude_trig``), so a controller measuring that very state (the in-process loop,
no sensor noise) takes its pairs from there instead of calling the library again. A row is
used only where its angle equals the one asked for bit for bit (sign of zero included; a NaN
never matches), and sin/cos are functions of the angle alone: the result is the library's
whatever the table holds, only cheaper (docs/performance.md, batch core).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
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


#: Columns of an attitude table row: angle, sin, cos of phi, theta and psi (rad).
TRIG_PHI, TRIG_THETA, TRIG_PSI = 0, 3, 6
TRIG_SIZE = 9
#: An empty attitude table: every pair from the library (writable, zero rows: the same
#: numba type as a real table, so no kernel is compiled twice).
NO_TRIG = np.empty((0, TRIG_SIZE))


@njit(cache=True, inline="always")
def same_bits(a: float, b: float) -> bool:
    """a and b are the same float64 (0.0 and -0.0 differ; NaN is never the same)."""
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


@njit(cache=True, inline="always")
def sincos_memo(angle: float, trig, i: int, col: int):
    """(sin, cos) of ``angle`` (rad): from row i of the attitude table ``trig`` [N or 0,
    TRIG_SIZE] when its column ``col`` holds this very angle, else :func:`sincos`."""
    if i < trig.shape[0] and same_bits(angle, trig[i, col]):
        return trig[i, col + 1], trig[i, col + 2]
    return sincos(angle)

"""The scalar operations of :mod:`f1_env.accel.jaxpr_numba`'s generated code whose XLA meaning
is not Python's or NumPy's: NaN-propagating max and min, sign, XLA's integer division, the
saturating float-to-int cast, and bit casts."""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_NAN32 = np.float32(np.nan)
_INF32 = np.float32(np.inf)
_I32_MIN, _I32_MAX = -(2**31), 2**31 - 1


@intrinsic
def _bits_f2i(typingctx, x):
    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(32))

    return types.int32(types.float32), codegen


@intrinsic
def _bits_i2f(typingctx, x):
    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.FloatType())

    return types.float32(types.int32), codegen


@njit
def _sel(p, a, b):
    """``a`` where ``p``, else ``b``: a call, so that the generated code has no branches."""
    return a if p else b


@njit
def _fmax(a, b):
    """XLA's float max (IEEE 754-2019 ``maximum``): NaN propagates, and -0 < +0."""
    if a != a or a > b:
        return a
    if b != b or b > a:
        return b
    return b if _bits_f2i(a) < 0 else a  # equal: +0 over -0


@njit
def _fmin(a, b):
    """XLA's float min (IEEE 754-2019 ``minimum``): NaN propagates, and -0 < +0."""
    if a != a or a < b:
        return a
    if b != b or b < a:
        return b
    return a if _bits_f2i(a) < 0 else b  # equal: -0 over +0


@njit
def _fsign(a):
    """-1, 1, or ``a`` itself for zeros and NaN (as ``lax.sign``)."""
    if a > 0:
        return np.float32(1.0)
    if a < 0:
        return np.float32(-1.0)
    return a


@njit
def _isign(a):
    return np.int32(1) if a > 0 else (np.int32(-1) if a < 0 else np.int32(0))


@njit
def _idiv(a, b):
    """XLA's signed division: toward zero; x / 0 = -1; INT_MIN / -1 = INT_MIN."""
    if b == 0:
        return np.int32(-1)
    if a == _I32_MIN and b == -1:
        return np.int32(_I32_MIN)
    q = abs(np.int64(a)) // abs(np.int64(b))
    return np.int32(q if (a < 0) == (b < 0) else -q)


@njit
def _irem(a, b):
    """XLA's signed remainder: the sign of ``a``; x % 0 = x."""
    if b == 0:
        return np.int32(a)
    r = abs(np.int64(a)) % abs(np.int64(b))
    return np.int32(-r if a < 0 else r)


@njit
def _f2i_int32(a):
    """XLA's float -> int32: toward zero, saturating, NaN -> 0."""
    if a != a:
        return np.int32(0)
    if a >= np.float32(2147483648.0):
        return np.int32(_I32_MAX)
    if a <= np.float32(-2147483648.0):
        return np.int32(_I32_MIN)
    return np.int32(a)

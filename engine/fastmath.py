"""float32 math that numba's loops can vectorise: ``log2``, ``exp2`` and ``power`` by Cephes'
single-precision polynomials (S. Moshier), on the float's bits through two bit-cast intrinsics.

libm's ``exp2f``/``log2f`` are calls, and a loop holding a call runs one element at a time;
these are straight-line float and integer arithmetic with no division (numba tests each
division for a zero divisor, an exit that also keeps the vectoriser out: see
:data:`relief.engine.jit.vector_kernel`). Accuracy: ``log2`` and ``exp2`` to a few float32
ulps; ``power`` within 3e-6 of libm's ``exp2(n * log2(x))`` (``tests/engine/test_fastmath.py``).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from relief.engine.jit import inline_kernel


@intrinsic
def float_bits(typingctx, x):
    """The bits of a float32 as an int32 (a reinterpretation, no conversion): a plain LLVM
    bitcast, so that a loop using it still vectorises (numba has no such operation on scalars)."""
    if x != types.float32:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))

    return types.int32(x), codegen


@intrinsic
def bits_float(typingctx, bits):
    """The float32 whose bits are the integer ``bits`` (taken as an int32): :func:`float_bits`
    the other way."""
    if not isinstance(bits, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        value = context.cast(builder, args[0], signature.args[0], types.int32)
        return builder.bitcast(value, ir.FloatType())

    return types.float32(bits), codegen


@inline_kernel
def log2(x):
    """log2 of a float32 x > 0, a normal number (Cephes' ``logf``: x = m 2^e with m in
    [sqrt(1/2), sqrt(2)), ln m by a degree-9 polynomial in m - 1)."""
    one = np.float32(1.0)
    half = np.float32(0.5)
    b = float_bits(x)
    e = (b >> 23) & 255  # the biased exponent
    m = bits_float((b & 0x7FFFFF) | 0x3F800000)  # the mantissa, in [1, 2)
    big = m > np.float32(1.4142135623730951)
    m = m * half if big else m
    u = m - one
    z = u * u
    p = np.float32(7.0376836292e-2)
    p = p * u + np.float32(-1.1514610310e-1)
    p = p * u + np.float32(1.1676998740e-1)
    p = p * u + np.float32(-1.2420140846e-1)
    p = p * u + np.float32(1.4249322787e-1)
    p = p * u + np.float32(-1.6668057665e-1)
    p = p * u + np.float32(2.0000714765e-1)
    p = p * u + np.float32(-2.4999993993e-1)
    p = p * u + np.float32(3.3333331174e-1)
    return (u - half * z + p * u * z) * np.float32(1.4426950408889634) + np.float32(e - 127 + np.int32(big))


@inline_kernel
def exp2(y):
    """2 ** y for a float32 y, clamped to [-126, 127] (Cephes' ``exp2f``: 2^k 2^f with k =
    round(y), f in [-1/2, 1/2], 2^f by a degree-6 polynomial, 2^k put straight into a float's
    exponent bits)."""
    y = min(max(y, np.float32(-126.0)), np.float32(127.0))
    k = np.floor(y + np.float32(0.5))
    f = y - k
    q = np.float32(1.535336188319500e-4)
    q = q * f + np.float32(1.339887440266574e-3)
    q = q * f + np.float32(9.618437357674640e-3)
    q = q * f + np.float32(5.550332471162809e-2)
    q = q * f + np.float32(2.402264791363012e-1)
    q = q * f + np.float32(6.931472028550421e-1)
    return (np.float32(1.0) + q * f) * bits_float((np.int32(k) + 127) << 23)


@inline_kernel
def power(x, n):
    """``x ** n`` for float32 x in [0, 1] (a little beyond 1 is fine) and n > 0, as
    ``exp2(n log2 x)``, within 3e-6 of libm's (relative; results under 2^-126 are 0 or about
    1e-38): the specular power was 1.6 ms of the 8193² flight's 5.4 ms of shading, and libm's
    calls made the loop around it run one vertex at a time."""
    r = exp2(n * log2(x))
    return r if x > np.float32(0.0) else np.float32(0.0)

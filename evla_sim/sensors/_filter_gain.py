"""The step gain of the DVS photoreceptor's low-pass, 1 - exp(-2 pi fc dt), through a float32
``expm1`` that is bit for bit fdlibm's ``expm1f``, in a form the compiler vectorises.

The filter needs the gain for every pixel and frame interval. Computed by ``numpy.expm1`` it
cost ~12 ns per pixel on an AVX2 machine (numpy calls the C library's scalar ``expm1f`` there)
and gave other bits on an AVX-512 one (numpy calls Intel's SVML there), so the events of one
scene depended on the CPU. The expm1 here is fdlibm's algorithm (Sun Microsystems, 1993; the
``s_expm1f.c`` that glibc ships, from which these constants are taken), restricted to x <= 0
and written without branches, so that one loop over all pixels compiles to vector code:
argument reduction x = k ln2 + r with ln2 split into a high and a low part, a rational
approximation of expm1(r), and the reconstruction 2^k (1 + expm1(r)) - 1. fdlibm adds k to
the exponent field; here the product with 2^k, built from its bits, does the same exactly (the
products are normal numbers).

The kernels are compiled without ``fastmath``: every operation is the IEEE float32 operation
fdlibm performs, in the same order, with no fused multiply-add, so the result is the same on
every x86-64 CPU and vector width. ``tests/sensors/test_filter_gain.py`` checks it against
``numpy.expm1`` on a glibc machine.

The gain kernel lives beside the expm1 it inlines: numba's on-disk cache of a function does
not notice edits to a jitted function of another module that it calls.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

_F = np.float32
LN2_HI = _F(6.9313812256e-01)  # 0x3f317180
LN2_LO = _F(9.0580006145e-06)  # 0x3717f7d1
INV_LN2 = _F(1.4426950216e00)  # 0x3fb8aa3b
Q1 = _F(-3.3333335072e-02)  # 0xbd088889
Q2 = _F(1.5873016091e-03)  # 0x3ad00d01
Q3 = _F(-7.9365076090e-05)  # 0xb8a670cd
Q4 = _F(4.0082177293e-06)  # 0x36867e54
Q5 = _F(-2.0109921195e-07)  # 0xb457edbb
# fdlibm's thresholds on |x| (its bit patterns as floats)
HALF_LN2 = _F(0.34657359)  # 0x3eb17218: below it, no argument reduction
THREE_HALVES_LN2 = _F(1.0397208)  # 0x3f851592: below it, k = -1 directly
SATURATION = _F(18.714973)  # 0x4195b844, 27 ln2: at and beyond it, expm1 = -1 in float32
TINY = _F(2.0**-25)  # 0x33000000: below it, expm1(x) = x


@intrinsic
def _float32_from_bits(typingctx, bits):
    """The float32 whose IEEE bit pattern is the int32 ``bits`` (a no-op reinterpretation)."""
    if bits != types.int32:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.FloatType())

    return types.float32(types.int32), codegen


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def expm1_nonpositive(x):
    """expm1(x) for a float32 x <= 0 (NaN not handled), equal to fdlibm's ``expm1f(x)``.

    Every quantity stays float32 or int32 and every branch is a select, so that a loop over
    an array compiles to AVX2 code (int64 would not: AVX2 cannot convert it to float)."""
    ax = -x
    # argument reduction, x = k ln2 + (hi - lo), for |x| > ln2 / 2
    near = ax < THREE_HALVES_LN2
    t = _F(np.int32(INV_LN2 * x - _F(0.5)))  # C's float -> int conversion truncates
    hi = (x + LN2_HI) if near else (x - t * LN2_HI)
    lo = -LN2_LO if near else t * LN2_LO
    k = _F(-1.0) if near else t
    reduced = ax > HALF_LN2
    r_reduced = hi - lo
    c_reduced = (hi - r_reduced) - lo
    r = r_reduced if reduced else x
    c = c_reduced if reduced else _F(0.0)
    k = k if reduced else _F(0.0)
    # expm1 of the reduced argument r, |r| <= ln2 / 2, with the correction c
    hfx = _F(0.5) * r
    hxs = r * hfx
    r1 = _F(1.0) + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))))
    t3 = _F(3.0) - r1 * hfx
    e = hxs * ((r1 - t3) / (_F(6.0) - r * t3))
    # the three reconstructions, all computed and one selected
    at_k0 = r - (r * e - hxs)
    e = r * (e - c) - c
    e -= hxs
    at_k1 = _F(0.5) * (r - e) - _F(0.5)
    # k <= -2: 2^k (1 + expm1(r)) - 1, with 2^k built from its exponent bits (exact)
    scale = _float32_from_bits(np.int32((max(k, _F(-126.0)) + _F(127.0)) * _F(8388608.0)))
    at_k = (_F(1.0) - (e - r)) * scale - _F(1.0)
    result = at_k0 if k == _F(0.0) else (at_k1 if k == _F(-1.0) else at_k)
    if ax >= SATURATION:
        result = _F(-1.0)
    if ax < TINY:
        result = x
    return result


@numba.njit(cache=True, nogil=True, error_model="numpy")
def filter_gain(cutoff_hz, minus_two_pi_dt, out):
    """out = 1 - exp(-2 pi fc dt) per pixel: the step gain of a first-order low-pass of cutoff
    fc = ``cutoff_hz`` (Hz, float32) over an interval dt with its input held, given
    ``minus_two_pi_dt`` = -2 pi dt (s). Bit for bit ``-numpy.expm1(cutoff_hz *
    numpy.float32(minus_two_pi_dt))`` on a glibc machine, on every CPU."""
    factor = np.float32(minus_two_pi_dt)
    for i in range(cutoff_hz.size):
        out[i] = -expm1_nonpositive(cutoff_hz[i] * factor)

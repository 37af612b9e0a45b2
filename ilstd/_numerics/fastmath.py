"""Cheap float32 ``log2`` and ``exp2`` for the hot STD kernels.

STD's D and Λ each need one non-integer power (``x^(γ−2)``, ``w^(γ−1)``;
docs/theory/std.md#overflow-free-evaluation, #cancellation-free-form).  Dr.Jit's ``exp``/``log`` handle every special case (NaN, ±∞, negative and subnormal
arguments) and cost as much as all the rest of a GGX kernel (``benchmarks/bench_pow_floor.py``).
The kernels here handle only what the callers pass, positive finite numbers, and do it with
integer bit operations and one polynomial each:

- :func:`log2`: ``x = 2^e · m`` with ``m ∈ [√½, √2)`` split off by bit operations, then
  ``log2 m = f · P8(f)``, ``f = m − 1`` (exact by Sterbenz), ``P8`` the degree-8 minimax
  polynomial of ``log2(1 + f)/f`` in relative error (2.2e-8 before rounding).
- :func:`log2_1m`: ``log2 x`` for ``x = 1 − y`` given both; where the split's exponent is 0
  (``x ∈ [√½, √2)``) it uses ``f = −y`` directly, so the rounding of ``x`` (which an exponent
  ``γ − 1`` up to 1000 would amplify) never enters.  The ``log u + δ/u`` correction of the reference forms is not needed.
- :func:`log`, :func:`exp`: the natural-base versions (one extra multiplication); :func:`log1p`
  and :func:`asinh` built on :func:`log2_1m`.
- :func:`exp2`: ``2^p = 2^n · (1 + g Q5(g))``, ``n = round(p)`` (by adding 1.5·2²³, which
  leaves ``n`` in the low mantissa bits), ``g = p − n ∈ [−½, ½]``, ``Q5``
  the degree-5 minimax polynomial of ``(2^g − 1)/g`` in relative error, so ``exp2(0) = 1``
  exactly; ``2^n`` is built from the exponent bits.

Dr.Jit's LLVM kernels flush subnormal numbers to zero (inputs and results; measured), as its
CUDA kernels do, so nothing here handles them: ``exp2`` returns 0 below ``p ≈ −126.5`` and
``log2`` returns about −127 for arguments below ``2^−126``.

Measured in float32 against float64 NumPy (tests/test_fastmath.py): ``log2`` within 1.4e-7
relative (within 3e-8 absolute where ``|log2 x| < 1``), ``exp2`` within 1.2e-7 relative, both
≈ 1–2 ulp, the accuracy of Dr.Jit's own functions.

Only float32 JIT arrays take the fast path; float64 and Python floats get Dr.Jit's (or
``math``'s) functions, so every kernel stays generic.  Derivatives are exact: where an input
carries a gradient, the fast value is given the derivative of the plain formula
(``1/(x ln 2)``, ``2^p ln 2``).  The coefficients are reproduced by ``python -m
ilstd._numerics.fastmath`` (a linear-programming minimax fit; needs SciPy).
"""
from __future__ import annotations

import math

import drjit as dr

from .arrays import float_t, is_double, log1p as _log1p, replace_grad

__all__ = ["log2", "log2_1m", "exp2", "log", "exp", "log1p", "asinh", "fast_path"]

_LN2 = math.log(2.0)

#: ``log2(1 + f)/f ≈ Σ c_k f^k`` on ``f ∈ [√½ − 1, √2 − 1]`` (minimax, relative error 2.2e-8).
_LOG2_POLY = (1.4426950216293335, -0.7213472723960876, 0.48091036081314087, -0.36070516705513,
              0.2879178822040558, -0.23896697163581848, 0.2157958298921585, -0.20695938169956207,
              0.12500272691249847)

#: ``(2^g − 1)/g ≈ Σ c_k g^k`` on ``g ∈ [−½, ½]`` (minimax, relative error of ``2^g`` 1e-9).
_EXP2_POLY = (0.6931471824645996, 0.24022646248340607, 0.05550353601574898, 0.00961850956082344,
              0.0013394553679972887, 0.00015353277558460832)

_SQRT_HALF_BITS = 0x3F3504F3           # bits of √½ (rounded down) in float32


def fast_path(*args) -> bool:
    """True when the arguments are float32 JIT arrays, where the bit-split kernels apply."""
    t = float_t(*args)
    return t is not float and not is_double(t) and dr.is_jit_v(t)


def _horner(x, coefs):
    p = coefs[-1]
    for c in coefs[-2::-1]:
        p = dr.fma(p, x, c)
    return p


def _split(x, shift=0):
    """``(e, f)`` with ``x = 2^(e + shift) (1 + f)``, ``1 + f ∈ [√½, √2)``, for a positive normal
    float32 ``x``; ``e`` an int32 array.  The shift (a Python int, a multiple of 2²³ in the
    bits) is folded into the one subtraction, which leaves the mantissa bits unchanged."""
    t = type(x)
    i32 = dr.int32_array_t(t)
    d = dr.reinterpret_array(i32, x) - (_SQRT_HALF_BITS + (shift << 23))
    e = d >> 23                                             # arithmetic shift: floor
    m = dr.reinterpret_array(t, (d & 0x7FFFFF) + _SQRT_HALF_BITS)
    return e, m - 1


def _dlog2(x):
    """``d log2 x/dx = 1/(x ln 2)``, finite at ``x = 0`` (a flushed subnormal): an infinite
    factor would put ``0 · ∞ = NaN`` into the value through :func:`~ilstd._numerics.arrays.replace_grad`."""
    return (1 / _LN2) / dr.maximum(x, 1.1754944e-38)


def log2(x):
    """``log2 x`` for positive finite ``x``; below ``2^−126`` (0 included) a number near −127
    instead of −∞ (callers select such lanes away)."""
    if not fast_path(x):
        return dr.log2(x)
    e, f = _split(dr.detach(x))
    return replace_grad(dr.fma(f, _horner(f, _LOG2_POLY), type(x)(e)), x, _dlog2(x))


def log2_1m(x, y, shift=0):
    """``log2 x`` for ``x = 1 − y > 0``, given both ``x`` and ``y`` (each with its own
    full relative precision, e.g. ``w`` and ``v = 1 − w`` formed as two ratios).

    Where ``1 − y ∈ [√½, √2)`` (the exponent of the split is 0) the reduced argument is
    ``f = −y`` itself, so ``log2 x`` keeps the full relative precision of ``y`` however close
    ``x`` is to 1; elsewhere ``f`` comes from the bits of ``x``.  The derivative is taken from
    ``x``.  ``shift``: ``x`` is passed as ``2^shift (1 − y)`` (a Python int ≥ 0; scaling keeps a
    tiny ``x`` a normal number), and ``log2(1 − y)`` is returned; the shift is folded into the
    exponent bits.
    """
    if not fast_path(x, y):
        ln = dr.select(dr.abs(y) < 0.5, _log1p(-y), dr.log(x) - shift * _LN2)
        return ln * (1 / _LN2)
    xd, yd = dr.detach(x), dr.detach(y)
    e, f = _split(xd, shift)
    f = dr.select(e == 0, -yd, f)
    val = dr.fma(f, _horner(f, _LOG2_POLY), type(xd)(e))
    return replace_grad(val, x, _dlog2(x))


def exp2(p, clip_high=True):
    """``2^p`` for finite ``p``: 0 below ``p ≈ −126.5``, saturating at ``2^127`` above 127.

    ``clip_high=False``: the caller guarantees ``p ≤ 127`` (e.g. a power ``x^k`` with ``x ≤ 1``,
    ``k > 0``), and the upper clamp is left out (one operation less)."""
    if not fast_path(p):
        return dr.exp2(p)
    t = type(p)
    i32 = dr.int32_array_t(t)
    pd = dr.detach(p)
    pd = dr.clip(pd, -127.0, 127.0) if clip_high else dr.maximum(pd, -127.0)
    # round to nearest by adding 1.5·2²³: n = round(pd) lands in the low mantissa bits
    shifted = pd + 12582912.0
    g = pd - (shifted - 12582912.0)
    n_bits = dr.reinterpret_array(i32, shifted) - (0x4B400000 - 127)           # n + 127
    scale = dr.reinterpret_array(t, n_bits << 23)                              # 2^n; 0 at n = −127
    val = dr.fma(g, _horner(g, _EXP2_POLY), 1.0) * scale
    return replace_grad(val, p, val * _LN2)


def log(x):
    """Natural ``log x = ln 2 · log2 x`` (:func:`log2`; positive finite ``x``)."""
    return dr.log(x) if not fast_path(x) else log2(x) * _LN2


def exp(p):
    """Natural ``e^p = 2^(p/ln 2)`` (:func:`exp2`; finite ``p``, or −∞)."""
    return dr.exp(p) if not fast_path(p) else exp2(p * (1 / _LN2))


def log1p(v):
    """``log(1 + v)`` for ``v > −1``, with the full relative precision of small ``v``."""
    if not fast_path(v):
        return _log1p(v)
    return log2_1m(1 + v, -v) * _LN2


def asinh(x):
    """``asinh x = sign(x) log(|x| + √(1 + x²))``, as ``log1p(|x| + x²/(1 + √(1 + x²)))``
    (full relative precision near 0) and ``log 2|x|`` above ``|x|`` = 1e18 (no overflow)."""
    if not fast_path(x):
        return dr.asinh(x)
    xd = dr.detach(x)
    a = dr.abs(xd)
    big = a > 1e18
    ac = dr.minimum(a, 1e18)
    v = ac + ac * ac / (1 + dr.sqrt(dr.fma(ac, ac, 1)))
    l2 = log2_1m(dr.select(big, a, 1 + v), dr.select(big, 1.0, -v)) + dr.select(big, 1.0, 0.0)
    val = dr.mulsign(l2 * _LN2, xd)
    return replace_grad(val, x, dr.rsqrt(dr.fma(x, x, 1)))


def _fit():                                                    # pragma: no cover - dev tool
    """Recompute the coefficients: minimax in relative error by linear programming."""
    import numpy as np
    from scipy.optimize import linprog

    def minimax(func, weight, lo, hi, deg, n=3000):
        x = 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.cos(np.pi * (np.arange(n) + 0.5) / n)
        v = np.vander(x, deg + 1, increasing=True) * weight(x)[:, None]
        b = func(x) * weight(x)
        a = np.block([[v, -np.ones((n, 1))], [-v, -np.ones((n, 1))]])
        cost = np.zeros(deg + 2)
        cost[-1] = 1
        r = linprog(cost, A_ub=a, b_ub=np.concatenate([b, -b]),
                    bounds=[(None, None)] * (deg + 1) + [(0, None)], method="highs")
        return [float(c) for c in r.x[:-1].astype(np.float32)], r.x[-1]

    lo, hi = math.sqrt(0.5) - 1, math.sqrt(2) - 1
    g = lambda f: np.log2(1 + f) / f
    print("log2:", minimax(g, lambda f: 1 / g(f), lo, hi, 8))
    q = lambda f: np.expm1(f * _LN2) / f
    print("exp2:", minimax(q, lambda f: np.abs(f) / 2 ** f, -0.5, 0.5, 5))


if __name__ == "__main__":                                     # pragma: no cover
    _fit()

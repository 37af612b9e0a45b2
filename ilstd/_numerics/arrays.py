"""Helpers that keep every kernel generic over Dr.Jit array types.

The kernels of ilstd take Dr.Jit arrays (LLVM or CUDA, float32 or float64, with
or without AD) or Python floats (Mitsuba's ``scalar_*`` variants).  The helpers
here derive the right types from the arguments and provide the few numerically
stable elementary functions that Dr.Jit lacks (``log1p``, ``expm1``), each with
an exact derivative.
"""
from __future__ import annotations

import math
from typing import Any

import drjit as dr

__all__ = ["ArrayLike", "tangent", "float_t", "float64_t", "to_float", "to_float64", "as_type", "log1p",
           "expm1", "replace_grad", "safe_sqrt", "tiny", "is_double", "lgamma64", "log1p_sq",
           "hypot", "interleaved", "pick"]

#: The annotation of a kernel argument or result: a Python float or a Dr.Jit array of any
#: backend, precision and depth (a scalar, or a 3-vector such as ``mi.Vector3f``).  Dr.Jit's
#: types share no useful static base, so this is deliberately loose.
ArrayLike = Any


def float_t(*args):
    """Return the scalar floating-point array type shared by ``args``.

    Vectors (e.g. ``Array3f``) map to their component type (``Float``).  Python
    floats, and the non-JIT arrays of Mitsuba's scalar variants (``ScalarVector3f``),
    map to ``float``.  The first Dr.Jit argument decides.
    """
    for a in args:
        t = type(a)
        if dr.is_array_v(t) and not dr.is_jit_v(t):
            return float      # Mitsuba's scalar variants: ScalarVector3f etc. hold Python floats
        if dr.is_array_v(t):
            while dr.depth_v(t) > 1:
                t = dr.value_t(t)
            if not dr.is_float_v(t):
                t = dr.float32_array_t(t)
            return t
    return float


def is_double(t) -> bool:
    """True for float64 array types (and for Python floats)."""
    return t is float or dr.type_v(t) == dr.VarType.Float64


def float64_t(t):
    """The float64 array type on the same backend as ``t``."""
    return float if t is float else dr.float64_array_t(t)


def to_float(t, value):
    """Convert ``value`` to type ``t`` (keeping AD edges)."""
    if t is float:
        return float(value) if not dr.is_array_v(value) else float(value[0])
    return value if type(value) is t else t(value)


def as_type(t, value):
    """``value`` as an array of type ``t`` unless it already is a Dr.Jit array.

    ``dr.select(mask, a, b)`` with two Python floats yields a float32 array even
    in float64 kernels, so parameters given as Python floats are lifted first.
    """
    if t is float or dr.is_array_v(value):
        return value
    return t(value)


def to_float64(t, value):
    """Convert ``value`` to the float64 type of the same backend as ``t``."""
    t64 = float64_t(t)
    return to_float(t64, value)


def tiny(t) -> float:
    """A small positive number that is still a normal float of type ``t``."""
    return 1e-300 if is_double(t) else 1e-37


def tangent(p):
    """``p − detach(p)``: a zero that carries the derivative of ``p``, and 0 where ``p`` is not
    finite (``∞ − ∞`` would make the primal NaN; γ = ∞ is the Beckmann limit)."""
    return dr.select(dr.isfinite(dr.detach(p)), p - dr.detach(p), 0)


def replace_grad(value, x, dvalue_dx, *more):
    """Return ``value`` with its derivative replaced by ``dvalue_dx * dx``.

    Used where the value is computed by a numerically excellent formula whose
    automatic derivative is poor (e.g. the Goldberg ``log1p`` trick).  ``more``: further
    ``x_i, dvalue_dx_i`` pairs, whose terms are added (a derivative taken through several
    inputs, e.g. where one scaled input would make its adjoint underflow).
    """
    if not dr.is_array_v(value) or not dr.is_diff_v(value):
        return value
    pairs = [(x, dvalue_dx)] + list(zip(more[::2], more[1::2]))
    pairs = [(xi, di) for xi, di in pairs if dr.grad_enabled(xi)]
    if not pairs:
        return value
    out = dr.detach(value)
    for xi, di in pairs:
        out = out + (xi - dr.detach(xi)) * dr.detach(di)
    return out


def log1p(x):
    """``log(1 + x)`` accurate for small ``x`` (Goldberg's trick), exact derivative."""
    u = 1 + x
    d = u - 1
    exact = d == 0
    y = dr.select(exact, x, dr.log(u) * (x / dr.select(exact, 1, d)))
    return replace_grad(y, x, 1 / u)


def expm1(x):
    """``exp(x) - 1`` accurate for small ``x`` (Kahan's trick), exact derivative."""
    u = dr.exp(x)
    lu = dr.log(u)
    small = (u == 1) | (lu == 0)
    big = u > 1e30 if not dr.is_array_v(u) else u > 1e30
    y = dr.select(small, x, (u - 1) * (x / dr.select(small, 1, lu)))
    y = dr.select(big, u, y)
    return replace_grad(y, x, u)


def safe_sqrt(x):
    """``sqrt(max(x, 0))`` whose derivative stays finite at 0."""
    t = float_t(x)
    return dr.sqrt(dr.maximum(x, tiny(t)))


def lgamma64(t, x):
    """``log Γ(x)`` evaluated in float64 and cast back to ``t`` (with AD).

    Γ-function constants (docs/theory/std.md#continued-fractions) lose all precision in
    float32 for large arguments, so they are always computed in double precision.
    """
    if t is float:
        return math.lgamma(float(x))
    return to_float(t, dr.lgamma(to_float64(t, x)))


def log1p_sq(x, s=1.0):
    """``log(1 + (x/s)²)`` for ``s > 0``, without overflow for huge ``|x|/s``.

    For ``|x| > s`` it uses ``2 log(|x|/s) + log1p((s/x)²)``.
    """
    z = dr.abs(x) / s
    big = z > 1
    iz = 1 / dr.select(big, z, 1)
    return dr.select(big, 2 * dr.log(dr.select(big, z, 1)) + log1p(iz * iz), log1p(z * z))


def hypot(a, b):
    """``sqrt(a² + b²)`` without overflow or underflow of the squares."""
    t = float_t(a, b)
    aa, ab = dr.abs(a), dr.abs(b)
    k = dr.maximum(dr.maximum(aa, ab), tiny(t))
    ra, rb = aa / k, ab / k
    return k * dr.sqrt(ra * ra + rb * rb)


def interleaved(arrays):
    """The arrays ``a_0 … a_{S−1}`` (Dr.Jit, one length) interleaved entry-major:
    ``out[e · S + s] = a_s[e]``, so that the ``S`` values of one entry are adjacent."""
    n = len(arrays)
    stacked = dr.concat(list(arrays)) if n > 1 else arrays[0]
    if n > 1:
        u_t = dr.uint32_array_t(type(stacked))
        idx = dr.arange(u_t, dr.width(stacked))
        entry = idx // n
        stacked = dr.gather(type(stacked), stacked, (idx - entry * n) * (dr.width(stacked) // n) + entry)
    return stacked


def pick(i, values):
    """``values[i]`` for an index ``i`` that varies per lane or per iteration of a symbolic
    loop (a chain of ``dr.select``)."""
    out = values[-1]
    for k in range(len(values) - 2, -1, -1):
        out = dr.select(i == k, values[k], out)
    return out

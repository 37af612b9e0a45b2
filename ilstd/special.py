"""Special functions for the STD kernels: the incomplete beta function.

Dr.Jit has no incomplete beta or hypergeometric function, and the closed forms
of the Student-t Smith Λ (formulas.md §3.4, §3.6), of the t-distribution CDF and
of the visible-slope CDF (§5.2) all reduce to one continued fraction,

    H(A, B, x) = ₂F₁(A + B, 1; A + 1; x),

evaluated with the modified Lentz algorithm of Numerical Recipes' ``betacf``
(formulas.md §3.6).  The loop is unrolled in Python with a fixed number of
steps, so it vectorises, is differentiable in every argument and contains no
per-lane branching.
"""
from __future__ import annotations

import drjit as dr

from ._array import as_type, float_t, is_double, lgamma64, tiny

__all__ = ["betacf", "betainc", "log_beta", "DEFAULT_CF_STEPS"]

#: Continued-fraction steps.  formulas.md §3.6: 20 steps give ≤ 1.2e-5 relative
#: error in float32 up to γ = 100; float64 uses 30 (≤ 1e-7 at γ = 100).
DEFAULT_CF_STEPS = {False: 20, True: 30}


def _guard(y, eps):
    # Lentz's algorithm: replace |y| < eps by eps (keeps the sign irrelevant).
    return dr.select(dr.abs(y) < eps, eps, y)


def cf_steps(t, steps=None):
    """Number of continued-fraction steps for array type ``t``."""
    return steps if steps is not None else DEFAULT_CF_STEPS[is_double(t)]


def betacf(A, B, x, steps=None):
    """Continued fraction ``H(A, B, x) = ₂F₁(A+B, 1; A+1; x)`` (formulas.md §3.6).

    Converges fast for ``x < (A + 1) / (A + B + 2)``; also valid for B = −½.
    """
    t = float_t(x, A, B)
    eps = tiny(t) * 1e8
    qab = A + B
    qap = A + 1
    qam = A - 1
    c = 1.0
    d = 1 / _guard(1 - qab * x / qap, eps)
    h = d
    for k in range(1, cf_steps(t, steps) + 1):
        k2 = 2 * k
        e = k * (B - k) * x / ((qam + k2) * (A + k2))
        d = 1 / _guard(1 + e * d, eps)
        c = _guard(1 + e / c, eps)
        h = h * d * c
        e = -(A + k) * (qab + k) * x / ((A + k2) * (qap + k2))
        d = 1 / _guard(1 + e * d, eps)
        c = _guard(1 + e / c, eps)
        h = h * d * c
    return h


def log_beta(t, a, b):
    """``log B(a, b)`` in float64, cast to ``t`` (keeps AD)."""
    return lgamma64(t, a) + lgamma64(t, b) - lgamma64(t, a + b)


def betainc(a, b, x, y=None, steps=None, log_beta_ab=None, log_x=None, log_y=None):
    """Regularised incomplete beta function ``I_x(a, b)`` for ``x ∈ [0, 1]``.

    ``y = 1 − x`` may be passed when it is known more precisely than ``1 − x``.
    Uses one continued fraction per lane: ``H(a, b, x)`` below the convergence
    threshold ``(a + 1)/(a + b + 2)`` and the symmetry ``1 − I_{1−x}(b, a)``
    above it (Numerical Recipes ``betai``).  ``log_beta_ab`` may pass a
    precomputed ``log B(a, b)``, and ``log_x``, ``log_y`` precise logarithms of
    ``x`` and ``1 − x`` (their float32 rounding is amplified by large ``a``, ``b``).
    """
    t = float_t(x, a, b)
    if y is None:
        y = 1 - x
    if log_beta_ab is None:
        log_beta_ab = log_beta(t, a, b)
    a, b = as_type(t, a), as_type(t, b)
    lo = x < (a + 1) / (a + b + 2)
    xs = dr.select(lo, x, y)
    A = dr.select(lo, a, b)
    B = dr.select(lo, b, a)
    eps = tiny(t)
    if log_x is None:
        log_x = dr.log(dr.maximum(x, eps))
    if log_y is None:
        log_y = dr.log(dr.maximum(y, eps))
    front = dr.exp(a * log_x + b * log_y - log_beta_ab) / A
    val = front * betacf(A, B, xs, steps)
    res = dr.select(lo, val, 1 - val)
    res = dr.select(x <= 0, 0, res)
    return dr.select(y <= 0, 1, res)

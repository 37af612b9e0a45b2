"""Special functions for the STD kernels: the incomplete beta function.

Dr.Jit has no incomplete beta or hypergeometric function, and the closed forms
of the Student-t Smith Λ (docs/theory/std.md#cancellation-free-form), of the
t-distribution CDF and of the visible-slope CDF (docs/theory/sampling.md#first-slope) all
reduce to one continued fraction,

    H(A, B, x) = ₂F₁(A + B, 1; A + 1; x),

evaluated with the modified Lentz algorithm of Numerical Recipes' ``betacf``
(docs/theory/std.md#continued-fractions).  The loop is unrolled in Python with a fixed number of
steps, so it vectorises, is differentiable in every argument and contains no
per-lane branching.
"""
from __future__ import annotations

import drjit as dr

from .arrays import as_type, float_t, is_double, lgamma64, tiny

__all__ = ["betacf", "betainc", "log_beta", "DEFAULT_CF_STEPS", "cf_steps", "betacf_coefficients",
           "betacf_wallis", "betacf_select"]

#: Continued-fraction steps (docs/theory/std.md#continued-fractions): 20 steps give ≤ 1.2e-5 relative
#: error in float32 up to γ = 100; float64 uses 30 (≤ 1e-7 at γ = 100).
DEFAULT_CF_STEPS = {False: 20, True: 30}


def _guard(y, eps):
    # Lentz's algorithm: replace |y| < eps by eps (keeps the sign irrelevant).
    return dr.select(dr.abs(y) < eps, eps, y)


def cf_steps(t, steps=None):
    """Number of continued-fraction steps for array type ``t``."""
    return steps if steps is not None else DEFAULT_CF_STEPS[is_double(t)]


def betacf(A, B, x, steps=None):
    """Continued fraction ``H(A, B, x) = ₂F₁(A+B, 1; A+1; x)`` (docs/theory/std.md#continued-fractions).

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


def betainc(a, b, x, y=None, steps=None, log_beta_ab=None, log_x=None, log_y=None, fast_terms=None):
    """Regularised incomplete beta function ``I_x(a, b)`` for ``x ∈ [0, 1]``.

    ``y = 1 − x`` may be passed when it is known more precisely than ``1 − x``.
    Uses one continued fraction per lane: ``H(a, b, x)`` below the convergence
    threshold ``(a + 1)/(a + b + 2)`` and the symmetry ``1 − I_{1−x}(b, a)``
    above it (Numerical Recipes ``betai``).  ``log_beta_ab`` may pass a
    precomputed ``log B(a, b)``, and ``log_x``, ``log_y`` precise logarithms of
    ``x`` and ``1 − x`` (their float32 rounding is amplified by large ``a``, ``b``).
    ``fast_terms``: evaluate the fraction by :func:`betacf_select` with that many
    terms (for lane-independent ``a``, ``b``; the float32 kernels) instead of the
    modified Lentz algorithm.
    """
    t = float_t(x, a, b)
    if y is None:
        y = 1 - x
    if log_beta_ab is None:
        log_beta_ab = log_beta(t, a, b)
    a0, b0 = a, b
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
    if fast_terms:
        val = front * betacf_select(lo, a0, b0, b0, a0, xs, fast_terms)
    else:
        val = front * betacf(A, B, xs, steps)
    res = dr.select(lo, val, 1 - val)
    res = dr.select(x <= 0, 0, res)
    return dr.select(y <= 0, 1, res)


# ---------------------------------------------------------------------------------
# Fast float32 form: the same continued fraction by the forward (Wallis) recurrence


def betacf_coefficients(A, B, terms):
    """The partial numerators ``d_m`` of ``H(A, B, x) = 1/(1 + d_1 x/(1 + d_2 x/(1 + …)))``.

    ``d_1 = −(A+B)/(A+1)``, ``d_2k = k(B−k)/((A+2k−1)(A+2k))``,
    ``d_2k+1 = −(A+k)(A+B+k)/((A+2k)(A+2k+1))`` (the coefficients of Numerical
    Recipes' ``betacf``; docs/theory/std.md#continued-fractions); ``terms`` of them.  They depend on ``A``
    and ``B`` only: for width-1 (opaque) parameters LLVM computes them once per
    kernel, not per lane (measured: 40 of them cost what 40 literals do).
    """
    out = [-(A + B) / (A + 1)]
    k = 1
    while len(out) < terms:
        k2 = 2 * k
        out.append(k * (B - k) / ((A + k2 - 1) * (A + k2)))
        if len(out) < terms:
            out.append(-(A + k) * (A + B + k) / ((A + k2) * (A + k2 + 1)))
        k += 1
    return out


def betacf_wallis(coefs, x, tail=None):
    """``H ≈ P_n/Q_n`` from the forward recurrence of the convergents
    (docs/theory/std.md#continued-fractions).

    ``P_j = P_{j−1} + d_{j−1} x P_{j−2}`` (same for ``Q``), started at
    ``P = (0, 1)``, ``Q = (1, 1)``: two fused multiply-adds per level and a single
    division at the end, instead of the three divisions per level of the modified
    Lentz algorithm (:func:`betacf`, the reference).  ``coefs`` is a list of the
    ``d_m`` (Python floats or arrays, e.g. selected per lane between two
    parameter sets).  No renormalisation is needed: for γ ≤ 1000, 13 terms and the
    arguments used by the kernels (below the convergence thresholds), the
    convergents stay within ``[7e-17, 1.5]`` (measured in float64).

    ``tail = (d_{n+1}, d_{n+2})``, the next two coefficients, replaces the
    truncated remainder ``w = a₁/(1 + a₂/(1 + …))`` (``a_i = d_{n+i} x``) by the
    fixed point of its 2-periodic approximation, ``w² + (1 + a₂ − a₁) w − a₁ = 0``
    (a modified approximant, ``H = (P_n + w P_{n−1})/(Q_n + w Q_{n−1})``): the
    coefficients alternate between ≈ 0 and ≈ −1 for ``k ≪ A``, which is what
    makes the plain convergents slow at large ``A``.
    """
    e = coefs[0] * x
    p_prev, p = 1.0, 1.0                  # P_1, P_2 (P_0 = 0)
    q_prev, q = 1.0, 1 + e                # Q_1, Q_2
    for d in coefs[1:]:
        e = d * x
        p, p_prev = dr.fma(e, p_prev, p), p
        q, q_prev = dr.fma(e, q_prev, q), q
    if tail is not None:
        a1, a2 = tail[0] * x, tail[1] * x
        b = 1 + a2 - a1
        disc = dr.maximum(dr.fma(b, b, 4 * a1), 0)
        # w = (−b + √disc)/2 = 2 a₁/(b + √disc): no cancellation for small a₁
        w = 2 * a1 / (b + dr.sqrt(disc))
        return dr.fma(w, p_prev, p) / dr.fma(w, q_prev, q)
    return p / q


def betacf_select(mask, A1, B1, A2, B2, x, terms):
    """``H(A1, B1, x)`` where ``mask``, else ``H(A2, B2, x)``, by :func:`betacf_wallis`
    with ``terms`` coefficients and the 2-periodic tail.  The parameters should be
    lane-independent (floats or width-1 arrays), so that the coefficients are
    computed once per kernel; only the selection runs per lane."""
    c1 = betacf_coefficients(A1, B1, terms + 2)
    c2 = betacf_coefficients(A2, B2, terms + 2)
    coefs = [dr.select(mask, p, q) for p, q in zip(c1, c2)]
    return betacf_wallis(coefs[:terms], x, tail=coefs[terms:])

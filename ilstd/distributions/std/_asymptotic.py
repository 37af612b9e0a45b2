"""STD for float32 at γ > GAMMA_ASYMPTOTIC: the first-order expansion in 1/(γ − 1) around Beckmann.

The 1-D slope marginal is ``P2(x) ≈ e^{−x²}/√π · [1 + (x⁴ − x² − ¼)/(2(γ − 1))]``, whose
integrals are closed forms in ``erfc`` and ``exp`` (the moments ``M_k`` of
:func:`_gauss_moments`).  Its error is O(1/γ²) near the peak and grows in the far tails,
where Λ is tiny (docs/theory/std.md).
"""
from __future__ import annotations

import math

import drjit as dr

from ..._numerics.arrays import float_t, is_double, tiny

__all__ = ["excess", "marginal"]

_SQRT_PI = math.sqrt(math.pi)


def excess(k, c, s):
    """``A = cos θ · Λ = s (M1 + X/(2a)) − c M0`` at ``μ = c/s``, with
    ``X = M5 − μ M4 − M3 + μ M2 − ¼ M1 + ¼ μ M0``."""
    t = float_t(c, s)
    big = 1e150 if is_double(t) else 1e7
    mu = dr.minimum(c / dr.maximum(s, tiny(t)), big)
    m0, m1, m2, m3, m4, m5 = _gauss_moments(mu)
    x = m5 - mu * m4 - m3 + mu * m2 - 0.25 * m1 + 0.25 * mu * m0
    res = s * (m1 + x / (2 * k.a)) - c * m0
    return dr.select(s > 0, dr.maximum(res, 0), 0)


def marginal(k, x):
    """``(F2, J, P2)`` of the expanded marginal: ``1 − F2 = M0 + (M4 − M2 − ¼ M0)/(2a)``,
    ``J = −(M1 + (M5 − M3 − ¼ M1)/(2a))``."""
    m0, m1, m2, m3, m4, m5 = _gauss_moments(x)
    inv_2a = 1 / (2 * k.a)
    tail = m0 + (m4 - m2 - 0.25 * m0) * inv_2a
    j = -(m1 + (m5 - m3 - 0.25 * m1) * inv_2a)
    x2 = x * x
    p2 = dr.exp(-x2) / _SQRT_PI * (1 + (x2 * x2 - x2 - 0.25) * inv_2a)
    return 1 - tail, j, p2


def _gauss_moments(x):
    """``M_k(x) = ∫_x^∞ s^k e^{−s²} ds / √π`` for k = 0..5 (closed-form recurrence)."""
    e = dr.exp(-x * x) / (2 * _SQRT_PI)
    m0 = 0.5 * (1 - dr.erf(x))
    m1 = e
    m2 = 0.5 * m0 + x * e
    m3 = e * (1 + x * x)
    m4 = 1.5 * m2 + x * x * x * e
    m5 = 2 * m3 + x * x * x * x * e
    return m0, m1, m2, m3, m4, m5

"""STD at γ > ``gamma_asymptotic``: the first-order expansion in 1/(γ − 1) around Beckmann.

The 1-D slope marginal is ``P2(x) ≈ e^{−x²}/√π · [1 + (x⁴ − x² − ¼)/(2(γ − 1))]``, whose
integrals are closed forms in ``erfc`` and ``exp`` (docs/theory/std.md#the-beckmann-limit):
with ``M_k(x) = ∫_x^∞ s^k e^{−s²} ds/√π`` and ``e = e^{−x²}/(2√π)``, the combinations the
kernels need reduce to one ``M0`` and ``e`` (no cancellation between the moments):

- ``1 − F2(x) = M0 + (M4 − M2 − ¼M0)/(2a) = M0 + x e (½ + x²)/(2a)``,
- ``J(x) = −(M1 + (M5 − M3 − ¼M1)/(2a)) = −e (1 + (¾ + x² + x⁴)/(2a))``,
- ``A = cos θ · Λ = s (M1 + X/(2a)) − c M0`` at ``μ = c/s``, with
  ``X = M5 − μM4 − M3 + μM2 − ¼M1 + ¼μM0 = e (¾ + ½μ²)``: ``A = A_Beckmann + s e (¾ + ½μ²)/(2a)``,
  the Beckmann part free of cancellation (:func:`ilstd.distributions.beckmann.excess`).

Its error is O(1/γ²) near the peak and grows like ``μ⁸/γ²`` in the far tails, where Λ is
tiny (docs/accuracy.md).  At ``a = ∞`` (γ clamped to ``gamma_beckmann``: a finite ``a``)
these are Beckmann's forms.
"""
from __future__ import annotations

import math

import drjit as dr

from ..._numerics.arrays import float_t, is_double, tiny
from ..beckmann import excess as beckmann_excess

__all__ = ["excess", "marginal"]

_SQRT_PI = math.sqrt(math.pi)


def excess(k, c, s):
    """``A = cos θ · Λ = A_Beckmann(c, s) + s e^{−μ²} (3 + 2μ²)/(16√π a)``, ``μ = c/s``."""
    t = float_t(c, s)
    big = 1e150 if is_double(t) else 1e7
    mu = dr.minimum(c / dr.maximum(s, tiny(t)), big)
    mu2 = mu * mu
    corr = s * dr.exp(-mu2) * (3 + 2 * mu2) * (k.inv_a / (16 * _SQRT_PI))
    return dr.select(s > 0, beckmann_excess(c, s) + corr, 0)


def marginal(k, x):
    """``(F2, J, P2)`` of the expanded marginal: ``1 − F2 = M0 + x e (½ + x²)/(2a)``,
    ``J = −e (1 + (¾ + x² + x⁴)/(2a))``, ``P2 = 2e (1 + (x⁴ − x² − ¼)/(2a))``."""
    x2 = x * x
    e = dr.exp(-x2) / (2 * _SQRT_PI)
    inv_2a = 0.5 * k.inv_a
    f2 = 0.5 * (1 + dr.erf(x)) - x * e * (0.5 + x2) * inv_2a
    j = -e * (1 + (0.75 + x2 + x2 * x2) * inv_2a)
    p2 = 2 * e * (1 + (x2 * x2 - x2 - 0.25) * inv_2a)
    return f2, j, p2

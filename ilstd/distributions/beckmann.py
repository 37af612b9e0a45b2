"""The Beckmann distribution: the γ → ∞ limit of STD with α = σ (formulas.md §2.4).

Kept beside STD to validate its large-γ limit and to compare with Mitsuba's C++
``MicrofacetDistribution``.  Note that Mitsuba's Beckmann ``smith_g1`` is a
rational approximation (Walter et al. 2007, < 0.35 % error); this one is exact.
"""
from __future__ import annotations

import math

import drjit as dr

from .._array import float_t, is_double, tiny
from .base import MicrofacetDistribution

__all__ = ["Beckmann"]

_INV_SQRT_PI = 1 / math.sqrt(math.pi)


class Beckmann(MicrofacetDistribution):
    """Beckmann with roughness ``sigma`` (= Mitsuba's α), isotropic or ``(σu, σv)``.

    ``P22(r²) = exp(−r²)/π``; ``Λ = (erf(μ) − 1)/2 + exp(−μ²)/(2√π μ)`` with
    ``μ = 1/(σ tan θ)`` (formulas.md §2.4).
    """

    name = "beckmann"

    def _log_p22(self, r2):
        return -math.log(math.pi) - r2

    def _excess(self, c, s):
        t = float_t(c, s)
        big = 1e150 if is_double(t) else 1e7
        mu = dr.minimum(c / dr.maximum(s, tiny(t)), big)
        # cos θ · Λ = (s e^{−μ²}/√π − c erfc(μ)) / 2
        a = 0.5 * (s * dr.exp(-mu * mu) * _INV_SQRT_PI - c * (1 - dr.erf(mu)))
        return dr.select(s > 0, dr.maximum(a, 0), 0)

    def _sample_r2(self, u):
        return -dr.log(u)

    def _marginal(self, x):
        e = dr.exp(-x * x) * _INV_SQRT_PI
        return 0.5 * (1 + dr.erf(x)), -0.5 * e, e

    def _visible_guess(self, x_ggx):
        # GGX lower tail: C ∝ x⁻²; Beckmann: C ∝ exp(−x²).  Map one onto the other.
        return dr.select(dr.abs(x_ggx) > 1, dr.sign(x_ggx) * dr.sqrt(1 + dr.log(x_ggx * x_ggx)), x_ggx)

    def _conditional_slope(self, x, u):
        t = float_t(x, u)
        eps = 1e-15 if is_double(t) else 1e-7
        return dr.erfinv(dr.clip(2 * u - 1, -1 + eps, 1 - eps))

"""The Beckmann distribution: the γ → ∞ limit of STD with α = σ (docs/theory/std.md#limits).

Kept beside STD to validate its large-γ limit and to compare with Mitsuba's C++
``MicrofacetDistribution``.  Note that Mitsuba's Beckmann ``smith_g1`` is a
rational approximation (Walter et al. 2007, < 0.35 % error); this one is exact.
"""
from __future__ import annotations

import math

import drjit as dr

from .._numerics.arrays import ArrayLike, float_t, is_double, tiny
from .base import MicrofacetDistribution

__all__ = ["Beckmann", "excess"]

_INV_SQRT_PI = 1 / math.sqrt(math.pi)

#: Depth of the erfc continued fraction at μ ≥ 2 (float32, float64): relative
#: error ≤ 1e-7 / 1e-14 at μ = 2, better above.
_ERFC_CF_STEPS = {False: 16, True: 40}


class Beckmann(MicrofacetDistribution):
    """Beckmann with roughness ``sigma`` (= Mitsuba's α), isotropic or ``(σu, σv)``.

    ``P22(r²) = exp(−r²)/π``; ``Λ = (erf(μ) − 1)/2 + exp(−μ²)/(2√π μ)`` with
    ``μ = 1/(σ tan θ)`` (docs/theory/std.md#limits).
    """

    name: str = "beckmann"

    @property
    def tail_shape(self) -> float:
        """``math.inf``: Beckmann's Gaussian slopes are STD's γ → ∞ limit."""
        return math.inf

    def _log_p22(self, r2):
        return -math.log(math.pi) - r2

    def eval(self, m: ArrayLike) -> ArrayLike:
        """``D(m) = exp(−r²)/(π σu σv m_z⁴)``, ``r² = ((m_x/σu)² + (m_y/σv)²)/m_z²``
        (docs/theory/std.md#limits).

        The operations follow Mitsuba's C++ Beckmann ``eval`` (one division by
        ``m_z²``, no logarithms): float32 rounding of ``e^{−r²}`` grows like
        ``r² ε``, and the same sequence of roundings keeps both within 1e-5.
        """
        t = float_t(m)
        cz = dr.maximum(m.z, 1e-100 if is_double(t) else 1e-9)
        cz2 = cz * cz
        r2 = (dr.square(m.x / self.sigma_u) + dr.square(m.y / self.sigma_v)) / cz2
        ok = (m.z > 0) & (r2 < 1e4)
        d = dr.exp(-dr.minimum(r2, 1e4)) / (math.pi * (self.sigma_u * self.sigma_v) * dr.square(cz2))
        return dr.select(ok, d, 0)

    def _log_eval(self, m):
        """``log D = −log π − r² − log(σu σv) − 4 log m_z`` with ``r²`` formed directly.

        The generic log-r² route loses ~1e-5 of float32 precision in ``e^{−r²}``;
        Beckmann's D is 0 long before ``m_z`` = 1e-12 (float32), so ``m_z`` is floored
        there and ``r²`` clamped at 1e4, which keeps every derivative finite.
        """
        t = float_t(m)
        cz = dr.maximum(m.z, 1e-100 if is_double(t) else 1e-12)
        ic = 1 / cz
        r2 = (dr.square(m.x / self.sigma_u) + dr.square(m.y / self.sigma_v)) * (ic * ic)
        return (-math.log(math.pi) - dr.minimum(r2, 1e4) - dr.log(self.sigma_u * self.sigma_v)
                - 4 * dr.log(cz))

    def _excess(self, c, s):
        return excess(c, s)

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


def excess(c: ArrayLike, s: ArrayLike) -> ArrayLike:
    """Beckmann's projected-area excess ``A = cos θ · Λ = (s e^{−μ²}/√π − c erfc μ)/2`` at
    unit roughness, ``μ = c/s`` (docs/theory/std.md#limits), free of cancellation.

    For μ ≥ 2 the two terms cancel (relative precision lost like μ²): with
    ``erfc μ = e^{−μ²}/(√π K)``, ``K = μ + r``, ``r = ½/(μ + 1/(μ + (3/2)/(μ + …)))``
    (Laplace's continued fraction, 16 / 40 terms in float32 / float64, evaluated by its forward
    recurrence in ``1/μ``), ``A = s e^{−μ²}/(2√π) · r/K``."""
    t = float_t(c, s)
    big = 1e150 if is_double(t) else 1e7
    mu = dr.minimum(c / dr.maximum(s, tiny(t)), big)
    e = dr.exp(-mu * mu) * _INV_SQRT_PI
    direct = 0.5 * (s * e - c * (1 - dr.erf(mu)))
    # the continued fraction tail = μ T, T = 1 + (k/2) x²/(1 + ((k+1)/2) x²/(…)), x = 1/μ ≤ ½,
    # by the forward recurrence of T = N/D (N ← N + (k/2) x² D, D ← N): one division; every
    # term is positive (no cancellation) and N stays below ~1e7 at x = ½
    x = 1 / dr.maximum(mu, 2)
    x2 = x * x
    num, den = 1.0, 1.0
    for k in range(_ERFC_CF_STEPS[is_double(t)], 1, -1):
        num, den = dr.fma(0.5 * k * x2, den, num), num
    r = 0.5 * x * den / num                            # ½/(μ T)
    cf = 0.5 * s * e * r / (1 / x + r)
    a = dr.select(mu >= 2, cf, direct)
    return dr.select(s > 0, dr.maximum(a, 0), 0)

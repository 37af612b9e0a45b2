"""The GGX (Trowbridge–Reitz) distribution: STD at γ = 2 (docs/theory/std.md#limits).

Kept beside STD to validate its γ = 2 limit and to compare with Mitsuba's C++
``MicrofacetDistribution`` (α = σ).
"""
from __future__ import annotations

import math

import drjit as dr

from .._numerics.arrays import ArrayLike, float_t, is_double, log1p, log1p_sq, tiny
from .base import MicrofacetDistribution, _log_x, _softplus

__all__ = ["GGX"]


class GGX(MicrofacetDistribution):
    """GGX with roughness ``sigma`` (= Mitsuba's α), isotropic or ``(σu, σv)``.

    ``P22(r²) = 1/(π (1 + r²)²)``; ``Λ = (−1 + sqrt(1 + σ² tan²θ))/2``
    (docs/theory/std.md#limits); visible normals by Heitz's exact method (JCGT 2018).
    """

    name: str = "ggx"

    @property
    def tail_shape(self) -> float:
        """1: GGX's slopes have the radial tail of a Student-t with 3 degrees of freedom
        (STD at γ = 2)."""
        return 1.0

    def eval(self, m: ArrayLike) -> ArrayLike:
        """``D(m) = 1/(π σu σv b²)``, ``b = (m_x/σu)² + (m_y/σv)² + m_z²`` (docs/theory/std.md#limits;
        Mitsuba's rational form: no transcendental).  ``m_z`` is floored at 1e-30 / 1e-200
        as in the log-space reference (:meth:`MicrofacetDistribution._log_eval`)."""
        _, inv_b = _log_x(m, self.sigma_u, self.sigma_v, 1.0, need_log=False)
        return dr.select(m.z > 0, dr.square(inv_b) / (math.pi * self.sigma_u * self.sigma_v), 0)

    def _log_eval(self, m):
        _, inv_b = _log_x(m, self.sigma_u, self.sigma_v, 1.0, need_log=False)
        return 2 * dr.log(inv_b) - dr.log(math.pi * self.sigma_u * self.sigma_v)

    def _log_p22(self, r2):
        return -math.log(math.pi) - 2 * log1p(r2)

    def _log_p22_log(self, log_r2):
        return -math.log(math.pi) - 2 * _softplus(log_r2)

    def _log_p22_r(self, r):
        return -math.log(math.pi) - 2 * log1p_sq(r)

    def _excess(self, c, s):
        return self._excess_sq(c, s * s)

    def _excess_sq(self, c, s2):
        t = float_t(c, s2)
        # cos θ · Λ = (sqrt(c² + s²) − c)/2, written without cancellation.
        return s2 / dr.maximum(2 * (c + dr.sqrt(c * c + s2)), tiny(t))

    def _sample_r2(self, u):
        return (1 - u) / u

    def _sample_visible_slopes(self, cos_s, sin_s, u1, u2):
        """Heitz (2018), 'Sampling the GGX distribution of visible normals' (no area:
        :meth:`sample` computes the pdf from scratch).

        In the standard configuration ``V = (sin θ, 0, cos θ)``, with the tangent
        frame ``T1 = (0, 1, 0)``, ``T2 = V × T1 = (−cos θ, 0, sin θ)``.
        """
        t = float_t(cos_s, u1)
        r = dr.sqrt(u1)
        sp, cp = dr.sincos(2 * math.pi * u2)
        t1, t2 = r * cp, r * sp
        blend = 0.5 * (1 + cos_s)
        t2 = (1 - blend) * dr.sqrt(dr.maximum(1 - t1 * t1, 0)) + blend * t2
        n3 = dr.sqrt(dr.maximum(1 - t1 * t1 - t2 * t2, 0))
        nx = -cos_s * t2 + n3 * sin_s
        ny = t1
        nz = dr.maximum(sin_s * t2 + n3 * cos_s, 1e-150 if is_double(t) else 1e-18)
        return -nx / nz, -ny / nz, None

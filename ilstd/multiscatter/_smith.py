"""The stochastic Smith random walk on an IL microsurface.

See docs/theory/multiple-scattering.md#smith-random-walk.

The walk of Heitz, Hanika, d'Eon and Dachsbacher (2016) on an STD (or any
:class:`~ilstd.distributions.MicrofacetDistribution`) microsurface with uniform
heights ``C1(h) = clamp((h + 1)/2, 0, 1)`` and the IL microfacet phase function:

- at a collision with incident direction ``ω = −w_r`` a facet ``m ~ D_ω`` is drawn
  and scattered (:mod:`ilstd.multiscatter._facet`);
- ``sample(wi, key)`` follows one walk and returns the escape direction and the
  throughput (exactly 1 for ``Kd = 1``, any ``ni``);
- ``eval(wi, wo, key)`` is an unbiased estimate of ``f(wi, wo) cos θo`` by
  next-event estimation at every collision: ``weight · p(ω, wo) · G1(wo, h)`` with
  ``p(ω, o) = F(ω·h) D_ω(h)/(4 ω·h) + f_b^μ(ω, o, m) ⟨o, m⟩⁺`` evaluated with the
  facet ``m`` drawn for that collision (the same ``m`` then continues the walk, which
  keeps both estimators unbiased and saves one visible-normal inversion).
  ``min_order=2`` drops the first collision, so that ``single + multiple`` can use
  ilstd's deterministic single-scattering IL BSDF for order 1.

The random numbers come from a counter-based hash (:mod:`ilstd.multiscatter._rng`)
keyed from the sample numbers or from the bits of ``(wi, wo)``.
"""
from __future__ import annotations

from typing import Any

import drjit as dr

from .._numerics.arrays import tiny
from ..fresnel import fresnel_dielectric
from ._facet import array2_t, facet_body, scatter
from ._rng import uniform_at
from ._walk import Walk

__all__ = ["RandomWalkIL", "C1", "invC1"]

#: A Dr.Jit array (any backend and precision, with or without AD) or a Python float.
_Array = Any


def C1(h: _Array) -> _Array:
    """Uniform height CDF of Heitz et al. (2016): ``clamp((h + 1)/2, 0, 1)``."""
    return dr.clip(0.5 * (h + 1), 0, 1)


def invC1(u: _Array) -> _Array:
    """Its inverse ``clamp(2u − 1, −1, 1)``."""
    return dr.clip(2 * u - 1, -1, 1)


_H_START = 1.0 + (2 * 0.999 - 1)     # 1 + invC1(0.999), as in Heitz's code


class RandomWalkIL(Walk):
    """Smith random walk on an IL microsurface (module docstring); arguments as for
    :class:`~ilstd.multiscatter._walk.Walk`."""

    # ------------------------------------------------------------ pieces
    def _height(self, wr, hr, u):
        """One free flight: ``(new height, escaped)`` (docs/theory/multiple-scattering.md#heights)."""
        dist = self.model.distribution
        t = type(hr)
        lam = dist.smith_lambda(wr)
        c1h = C1(hr)
        up = wr.z > 0.9999
        down = wr.z < -0.9999
        flat = dr.abs(wr.z) < 1e-4
        g = dr.select(wr.z > 0, dr.power(c1h, dr.select(wr.z > 0, lam, 1)), 0)
        escape = up | (~down & ~flat & (u > 1 - g))
        safe_lam = dr.select(dr.abs(lam) > tiny(t), lam, tiny(t))
        h_gen = invC1(c1h / dr.power(1 - u, 1 / safe_lam))
        h_new = dr.select(down, invC1(u * c1h), dr.select(flat, hr, h_gen))
        return h_new, escape

    def _masking_at(self, wo, hr, lam_o):
        """``G1(wo, h) = C1(h)^Λ(wo)`` for ``wo.z > 0``, else 0."""
        return dr.select(wo.z > 0, dr.power(C1(hr), dr.select(wo.z > 0, lam_o, 1)), 0)

    def _sample_facet(self, omega, key, ctr, t):
        """A visible facet ``m ~ D_ω`` from two draws at ``ctr``: ``(m, ctr)``."""
        u1, ctr = uniform_at(key, ctr, t)
        u2, ctr = uniform_at(key, ctr, t)
        arr2 = array2_t(type(omega))
        m, _ = self.model.distribution.sample(omega, arr2(u1, u2), True)
        return m, ctr

    def _phase_eval(self, omega, wo, m):
        """``p(ω, wo)`` of the IL facet phase function with the drawn facet ``m``."""
        model = self.model
        dist = model.distribution
        t = type(omega.x)
        eps = tiny(t)
        h = dr.normalize(omega + wo)
        c_wh = dr.dot(omega, h)
        area = dist.projected_area(omega)
        spec = fresnel_dielectric(c_wh, model.ni) * dist.eval(h) / dr.maximum(4 * area, eps)
        spec = dr.select((c_wh > 0) & (area > 0), spec, 0)
        return spec + facet_body(model, omega, wo, m)

    # ------------------------------------------------------------ walks
    def _walk_sample(self, wi, key):
        """One walk from the detached ``wi`` (AD suspended): ``(wo, weight, order)``."""
        t, spec_t, u_t = self._types(wi)
        n = dr.width(wi)
        kmax = u_t(self.max_bounces)
        model = self.model
        wr = -wi
        hr = dr.full(t, _H_START, n)
        weight = dr.full(spec_t, 1, n)
        alive = wi.z > 0
        out_w = dr.zeros(spec_t, n)
        out_o = type(wi)(0, 0, 1) + 0 * wi
        order = dr.zeros(u_t, n)
        ctr = dr.zeros(u_t, n)
        k = dr.zeros(u_t, n)

        def cond(wr, hr, weight, alive, out_w, out_o, order, ctr, k):
            return alive & (k <= kmax)

        def body(wr, hr, weight, alive, out_w, out_o, order, ctr, k):
            u, ctr = uniform_at(key, ctr, t)
            hr, escape = self._height(wr, hr, u)
            esc = alive & escape
            out_w = dr.select(esc, weight, out_w)
            out_o = dr.select(esc, wr, out_o)
            order = dr.select(esc, k, order)
            alive = alive & ~escape
            omega = -wr
            m, ctr = self._sample_facet(omega, key, ctr, t)
            o, _, weight, ctr = scatter(model, omega, m, weight, key, ctr, t)
            wr = dr.select(alive, o, wr)
            alive = alive & dr.isfinite(hr) & dr.isfinite(wr.z)
            return wr, hr, weight, alive, out_w, out_o, order, ctr, k + 1

        state = self._loop((wr, hr, weight, alive, out_w, out_o, order, ctr, k), cond, body, "walk_sample")
        return state[5], state[4], state[6]

    def _walk_eval(self, wi, wo, key, kmin, kmax):
        """NEE at every collision for the detached ``wi``, ``wo`` (AD suspended): the sum
        ``Σ weight · p(ω, wo) · G1(wo, h)`` over the orders in ``[kmin, kmax]``."""
        t, spec_t, u_t = self._types(wi)
        model = self.model
        n = max(dr.width(wi), dr.width(wo))
        lam_o = model.distribution.smith_lambda(wo)
        wr = -wi + 0 * wo
        hr = dr.full(t, _H_START, n)
        weight = dr.full(spec_t, 1, n)
        alive = (wi.z > 0) & (wo.z > 0)
        total = dr.zeros(spec_t, n)
        ctr = dr.zeros(u_t, n)
        k = dr.zeros(u_t, n)

        def cond(wr, hr, weight, alive, total, ctr, k):
            return alive & (k < kmax)

        def body(wr, hr, weight, alive, total, ctr, k):
            u, ctr = uniform_at(key, ctr, t)
            hr, escape = self._height(wr, hr, u)
            alive = alive & ~escape
            omega = -wr
            m, ctr = self._sample_facet(omega, key, ctr, t)
            nee = weight * self._phase_eval(omega, wo, m) * self._masking_at(wo, hr, lam_o)
            total = total + dr.select(alive & (k + 1 >= kmin) & dr.isfinite(nee), nee, 0)
            o, _, weight, ctr = scatter(model, omega, m, weight, key, ctr, t)
            wr = dr.select(alive, o, wr)
            alive = alive & dr.isfinite(hr) & dr.isfinite(wr.z)
            return wr, hr, weight, alive, total, ctr, k + 1

        state = self._loop((wr, hr, weight, alive, total, ctr, k), cond, body, "walk_eval")
        return state[4]

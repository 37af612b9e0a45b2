"""Sampling the IL BRDF: lobe selection, the two lobes, and the mixture pdf
(docs/theory/sampling.md#lobe-selection).

1. The lobe is chosen with probability proportional to cheap, smooth estimates
   of the directional specular and body reflectances (docs/theory/sampling.md#lobe-selection, the
   direction-dependent variant):

       R_s(θi) = F(cos θi),   R_b(θi) = (1 − F(cos θi)) K̄d (1 − r_i)/(1 − K̄d r_i),

   where K̄d is the mean albedo.  R_s > 0 wherever f_s ≠ 0 (ni > 1) and
   R_b > 0 wherever f_b ≠ 0 (Kd > 0).
2. The specular lobe reflects ``wi`` about a visible normal of the STD
   (``distribution.sample(wi, u, visible=True)``), with density
   ``D_wi(h) / (4 |wo·h|) = D(h) / (4 σ_t(wi))``.
3. The body lobe is the cosine-weighted hemisphere, density ``cos θo / π``.

``pdf`` is the exact mixture ``P_s p_s + (1 − P_s) p_b``, zero below the horizon.
"""
from __future__ import annotations

import math
from typing import Any

import drjit as dr

from ._numerics.arrays import float_t, tiny
from .distributions import MicrofacetDistribution
from .fresnel import fresnel_dielectric
from .il import InterfacedLambertian

__all__ = ["specular_probability", "sample_cosine_hemisphere", "reflect", "specular_pdf",
           "body_pdf", "mixture_pdf", "sample_direction"]

#: A Dr.Jit array (any backend and precision, with or without AD) or a Python float.
_Array = Any


def specular_probability(model: InterfacedLambertian, wi: _Array, kd_mean: _Array,
                         has_specular: bool = True, has_body: bool = True) -> _Array:
    """``P_s = R_s / (R_s + R_b)`` of the lobe-selection step (module docstring)."""
    if not has_body:
        return 1.0
    if not has_specular:
        return 0.0
    t = float_t(wi)
    # F(max(cos θi, 0)): the same expression as the body table's T(cos θi), which Dr.Jit's
    # value numbering then evaluates once (only wi above the surface is ever used)
    f = fresnel_dielectric(dr.maximum(wi.z, 0), model.ni)
    r_s = f
    r_b = (1 - f) * kd_mean * (1 - model.r_i) / (1 - kd_mean * model.r_i)
    total = r_s + r_b
    return dr.select(total > 0, r_s / dr.maximum(total, tiny(t)), 0.5)


def reflect(wi: _Array, m: _Array) -> _Array:
    """Mirror ``wi`` about ``m``: ``2 (wi·m) m − wi``."""
    return 2 * dr.dot(wi, m) * m - wi


def sample_cosine_hemisphere(sample2: _Array, vec_t: type) -> _Array:
    """Malley's method: ``r = √u1``, ``φ = 2π u2``; density ``cos θ / π``."""
    r = dr.sqrt(sample2.x)
    s, c = dr.sincos(2 * math.pi * sample2.y)
    return vec_t(r * c, r * s, dr.sqrt(dr.maximum(1 - sample2.x, 0)))


def specular_pdf(distribution: MicrofacetDistribution, wi: _Array, wo: _Array) -> _Array:
    """Solid-angle density of ``wo`` for the specular lobe: ``D(h) / (4 σ_t(wi))``."""
    t = float_t(wi)
    h = dr.normalize(wi + wo)
    area = distribution.projected_area(wi)
    val = distribution.eval(h) / dr.maximum(4 * area, tiny(t))
    return dr.select((dr.dot(wi, h) > 0) & (wo.z > 0) & (wi.z > 0), val, 0)


def body_pdf(wo: _Array) -> _Array:
    """Cosine-weighted hemisphere density ``cos θo / π``."""
    return dr.maximum(wo.z, 0) / math.pi


def mixture_pdf(model: InterfacedLambertian, wi: _Array, wo: _Array, p_spec: _Array) -> _Array:
    """The exact pdf of :func:`sample_direction`, zero below the horizon."""
    pdf = (1 - p_spec) * body_pdf(wo) if not _is_one(p_spec) else 0.0
    if not _is_zero(p_spec):
        pdf = pdf + p_spec * specular_pdf(model.distribution, wi, wo)
    return dr.select((wo.z > 0) & (wi.z > 0), pdf, 0)


def sample_direction(model: InterfacedLambertian, wi: _Array, sample1: _Array, sample2: _Array,
                     p_spec: _Array) -> _Array:
    """Draw ``wo``; returns ``(wo, is_specular)``."""
    vec_t = type(wi)
    pick_s = sample1 < p_spec
    wo_b = sample_cosine_hemisphere(sample2, vec_t)
    if _is_zero(p_spec):
        return wo_b, pick_s
    m, _ = model.distribution.sample(wi, sample2, visible=True)
    wo_s = reflect(wi, m)
    if _is_one(p_spec):
        return wo_s, pick_s
    return dr.select(pick_s, wo_s, wo_b), pick_s


def _is_zero(p):
    return isinstance(p, float) and p == 0.0


def _is_one(p):
    return isinstance(p, float) and p == 1.0

"""The interfaced Lambertian (IL) microfacet BRDF, ``f = f_s + f_b``
(Ribardière et al. 2017, MAM; docs/theory/interfaced-lambertian.md).

Each microfacet is a Lambertian substrate of albedo ``Kd`` under a flat
dielectric interface of relative index ``ni`` (Ribardière et al. 2017, MAM, Eq. 3–4;
docs/theory/interfaced-lambertian.md#microfacet-brdf):

    f_s(i, o) = F(i·h) D(h) G(i, o, h) / (4 |i·n| |o·n|)                       (Eq. 2)
    f_b^μ(i, o, m) = Kd T(i·m) T(o·m) / (π ni² (1 − Kd r_i)),  T = 1 − F       (Eq. 4)
    f_b(i, o) = ∫ (i·m)⁺/|i·n| f_b^μ (o·m)⁺/|o·n| D(m) G(i, o, m) dω_m          (Eq. 1)

so that ``f_b = body_factor · B(i, o)`` with ``body_factor = Kd/(π ni² (1 − Kd r_i))``
and the integral ``B`` (:meth:`InterfacedLambertian.body_integral`).  ``B`` has no
closed form; the model hands it to its *body evaluator*, by default the polar
product rule :class:`~ilstd.il._body_quadrature.PolarBodyRule`.
"""
from __future__ import annotations

import math
from typing import Any

import drjit as dr

from .._numerics.arrays import float_t, tiny
from .._validate import check_range
from ..distributions import MicrofacetDistribution, vcavity_G
from ..fresnel import diffuse_reflectance_internal, fresnel_dielectric
from ._body_quadrature import PolarBodyRule

__all__ = ["InterfacedLambertian", "GAF_OPTIONS", "DEFAULT_BODY_SAMPLES", "flat_body"]

#: A Dr.Jit array (any backend and precision, with or without AD) or a Python float.
_Array = Any

#: Masking-shadowing options: Smith height-correlated, Smith separable, V-cavity.
GAF_OPTIONS = ("smith", "smith_separable", "vcavity")

#: Default quadrature node count of the body term: the rule that meets 0.5 % against a
#: brute force on the whole test grid (docs/accuracy.md#body-quadrature).
DEFAULT_BODY_SAMPLES = 480


def flat_body(cos_i: _Array, cos_o: _Array, ni: _Array, kd: _Array,
              r_i: _Array | None = None) -> _Array:
    """Body BRDF of a flat IL surface (σ → 0,
    docs/theory/interfaced-lambertian.md#limits):

        Kd (1 − F(θi)) (1 − F(θo)) / (π ni² (1 − Kd r_i)).
    """
    if r_i is None:
        r_i = diffuse_reflectance_internal(ni)
    t_i = 1 - fresnel_dielectric(cos_i, ni)
    t_o = 1 - fresnel_dielectric(cos_o, ni)
    return kd / (1 - kd * r_i) * (t_i * t_o / (math.pi * ni * ni))


class InterfacedLambertian:
    """Single-scattering IL microfacet BRDF on Dr.Jit arrays (local frame).

    **Arguments:**

    - ``distribution``: a :class:`~ilstd.distributions.MicrofacetDistribution`
      (normally :class:`~ilstd.distributions.STD`).
    - ``ni``: relative index ≥ 1 of the interface.
    - ``kd``: substrate albedo in [0, 1]; a float, a Dr.Jit array or an RGB array.
    - ``gaf``: ``"smith"`` (height-correlated, default), ``"smith_separable"`` or
      ``"vcavity"`` (Torrance–Sparrow).
    - ``body_samples``: quadrature nodes of the default body evaluator.
    - ``body``: the body evaluator, an object whose ``integral(model, wi, wo)``
      returns ``B(i, o)`` (:meth:`body_integral`); default
      ``PolarBodyRule(body_samples)``.  An evaluator built for fixed parameters
      (the plugin's tabulated body term) may ignore ``model``.
    - ``r_i``: precomputed internal diffuse reflectance (else computed from ``ni``).

    Methods return the BRDF *without* the cosine; the Mitsuba plugin multiplies
    by ``cos θo``.
    """

    def __init__(self, distribution: MicrofacetDistribution, ni: _Array = 1.5, kd: _Array = 0.5, *,
                 gaf: str = "smith", body_samples: int = DEFAULT_BODY_SAMPLES, body: Any = None,
                 r_i: _Array | None = None, validate: bool = True) -> None:
        if gaf not in GAF_OPTIONS:
            raise ValueError(f"'gaf' must be one of {GAF_OPTIONS}, got {gaf!r}")
        if not isinstance(body_samples, int) or isinstance(body_samples, bool) or body_samples < 1:
            raise ValueError(f"'body_samples' must be a positive integer, got {body_samples!r}")
        if validate:
            check_range("ni", ni, ge=1)
            if not dr.is_array_v(kd) or dr.depth_v(kd) == 1:
                check_range("kd", kd, ge=0, le=1)
            else:
                for ch in range(len(kd)):
                    check_range("kd", kd[ch], ge=0, le=1)
        self.distribution = distribution
        self.ni = ni
        self.kd = kd
        self.gaf = gaf
        self.body_samples = body_samples
        self.r_i = diffuse_reflectance_internal(ni) if r_i is None else r_i
        self.body_evaluator = PolarBodyRule(body_samples) if body is None else body

    def __repr__(self):
        return (f"InterfacedLambertian({self.distribution!r}, ni={self.ni}, kd={self.kd}, "
                f"gaf={self.gaf!r}, body_samples={self.body_samples})")

    # ------------------------------------------------------------ pieces
    def masking(self, wi: _Array, wo: _Array, m: _Array) -> _Array:
        """``G(i, o, m)`` of the ``gaf`` option: Smith (height-correlated or separable,
        of the distribution) or the V-cavity masking."""
        if self.gaf == "vcavity":
            return vcavity_G(wi, wo, m)
        return self.distribution.G(wi, wo, m, correlated=(self.gaf == "smith"))

    def body_factor(self) -> _Array:
        """``Kd / (π ni² (1 − Kd r_i))``: the substrate and its internal bounces
        (Ribardière et al. 2017, MAM, Eq. 4)."""
        return self.kd / (1 - self.kd * self.r_i) / (math.pi * self.ni * self.ni)

    def specular(self, wi: _Array, wo: _Array) -> _Array:
        """``f_s``: ``F(i·h) D(h) G(i, o, h) / (4 cos θi cos θo)`` (Ribardière et al. 2017, MAM,
        Eq. 2)."""
        t = float_t(wi)
        ci, co = wi.z, wo.z
        h = dr.normalize(wi + wo)
        f = fresnel_dielectric(dr.dot(wi, h), self.ni)
        val = f * self.distribution.eval(h) * self.masking(wi, wo, h) / \
            dr.maximum(4 * ci * co, tiny(t))
        return dr.select((ci > 0) & (co > 0), val, 0)

    def body_integral(self, wi: _Array, wo: _Array) -> _Array:
        """``B(i, o) = (1/(cos θi cos θo)) ∫ T(i·m) T(o·m) ⟨i, m⟩⁺ ⟨o, m⟩⁺ D(m) G(i, o, m) dω_m``
        (Ribardière et al. 2017, MAM, Eq. 1 and 4), ``T = 1 − F``, by the body evaluator.

        ``f_b = body_factor() · body_integral()``.  The default evaluator,
        :class:`~ilstd.il._body_quadrature.PolarBodyRule`, is a fixed product rule in
        polar coordinates of the slope plane: deterministic, differentiable in σ, γ and
        ni, reciprocal, exact for σ → 0 and finite in float32 for γ → 3/2.
        """
        return self.body_evaluator.integral(self, wi, wo)

    def body(self, wi: _Array, wo: _Array) -> _Array:
        """``f_b``: the body term, an RGB (or scalar) value like ``kd``."""
        return self.body_factor() * self.body_integral(wi, wo)

    def eval(self, wi: _Array, wo: _Array) -> _Array:
        """``f = f_s + f_b`` (without the cosine)."""
        return self.body(wi, wo) + self.specular(wi, wo)

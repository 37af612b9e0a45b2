"""The interfaced Lambertian (IL) microfacet BRDF, ``f = f_s + f_b`` (seed §2.1).

Each microfacet is a Lambertian substrate of albedo ``Kd`` under a flat
dielectric interface of relative index ``ni`` (seed Eq. 3–4, formulas.md §7):

    f_s(i, o) = F(i·h) D(h) G(i, o, h) / (4 |i·n| |o·n|)                       (seed Eq. 2)
    f_b^μ(i, o, m) = Kd T(i·m) T(o·m) / (π ni² (1 − Kd r_i)),  T = 1 − F       (seed Eq. 4)
    f_b(i, o) = ∫ (i·m)⁺/|i·n| f_b^μ (o·m)⁺/|o·n| D(m) G(i, o, m) dω_m          (seed Eq. 1)

``f_b`` has no closed form.  It is evaluated by a fixed, deterministic,
importance-sampled quadrature over ``m`` (formulas.md §7.2):

* the nodes are a Fibonacci lattice of ``body_samples`` points mapped through the
  GGX visible-normal warp of the half vector ``h`` (Heitz 2018, closed form, with
  α = σ), so they move smoothly with σ and gradients flow through them;
* each node is weighted by ``D(m)/D_GGX(m)`` and the weights are normalised
  (self-normalised importance sampling of the visible normals of ``h``, whose
  total ``∫ ⟨h, m⟩⁺ D dω = σ_t(h)`` is known in closed form).

The result is reciprocal by construction (the nodes depend on ``i + o`` only),
exact in the flat limit σ → 0 and for ``Kd = 0``, differentiable in σ, γ, ni and
Kd, and deterministic.
"""
from __future__ import annotations

import math

import drjit as dr

from ._array import float_t, tiny
from ._validate import check_range
from .distributions import GGX, vcavity_G
from .fresnel import diffuse_reflectance_internal, fresnel_dielectric

__all__ = ["InterfacedLambertian", "GAF_OPTIONS", "DEFAULT_BODY_SAMPLES", "fibonacci_nodes",
           "flat_body"]

#: Masking-shadowing options: Smith height-correlated, Smith separable, V-cavity.
GAF_OPTIONS = ("smith", "smith_separable", "vcavity")

#: Default quadrature node count of the body term (see the README's accuracy table).
DEFAULT_BODY_SAMPLES = 64

_GOLDEN = (math.sqrt(5) - 1) / 2


def fibonacci_nodes(n):
    """``n`` points of the rank-1 Fibonacci lattice ``((k + ½)/n, frac(k φ))``."""
    return [((k + 0.5) / n, (k * _GOLDEN) % 1.0) for k in range(n)]


def flat_body(cos_i, cos_o, ni, kd, r_i=None):
    """Body BRDF of a flat IL surface (σ → 0, formulas.md §7.1):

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
    - ``body_samples``: quadrature nodes of the body term.
    - ``r_i``: precomputed internal diffuse reflectance (else computed from ``ni``).

    Methods return the BRDF *without* the cosine; the Mitsuba plugin multiplies
    by ``cos θo``.
    """

    def __init__(self, distribution, ni=1.5, kd=0.5, *, gaf="smith",
                 body_samples=DEFAULT_BODY_SAMPLES, r_i=None, validate=True):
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
        self._nodes = fibonacci_nodes(body_samples)

    def __repr__(self):
        return (f"InterfacedLambertian({self.distribution!r}, ni={self.ni}, kd={self.kd}, "
                f"gaf={self.gaf!r}, body_samples={self.body_samples})")

    # ------------------------------------------------------------ pieces
    def _masking(self, wi, wo, m):
        if self.gaf == "vcavity":
            return vcavity_G(wi, wo, m)
        return self.distribution.G(wi, wo, m, correlated=(self.gaf == "smith"))

    def body_factor(self):
        """``Kd / (π ni² (1 − Kd r_i))``: the substrate and its internal bounces."""
        return self.kd / (1 - self.kd * self.r_i) / (math.pi * self.ni * self.ni)

    def specular(self, wi, wo):
        """``f_s`` (seed Eq. 2): ``F(i·h) D(h) G(i, o, h) / (4 cos θi cos θo)``."""
        t = float_t(wi)
        ci, co = wi.z, wo.z
        h = dr.normalize(wi + wo)
        f = fresnel_dielectric(dr.dot(wi, h), self.ni)
        val = f * self.distribution.eval(h) * self._masking(wi, wo, h) / \
            dr.maximum(4 * ci * co, tiny(t))
        return dr.select((ci > 0) & (co > 0), val, 0)

    def body_integral(self, wi, wo):
        """``(1/(cos θi cos θo)) ∫ T(i·m) T(o·m) ⟨i, m⟩⁺ ⟨o, m⟩⁺ D(m) G(i, o, m) dω_m``.

        ``f_b = body_factor() · body_integral()``.  With ``h = (i + o)/|i + o|``
        and the visible-normal density ``p(m) = ⟨h, m⟩⁺ D(m)/σ_t(h)``,

            ∫ … dω_m = σ_t(h) · E_p[T_i T_o ⟨i, m⟩⁺ ⟨o, m⟩⁺ G / ⟨h, m⟩],

        and ``E_p`` is estimated on nodes drawn from the GGX visible normals of
        ``h`` with the normalised weights ``D(m)/D_GGX(m)`` (the ``⟨h, m⟩`` and
        ``m_z⁴`` factors cancel).  The integrand is bounded, and the estimate is
        exact as σ → 0.
        """
        t = float_t(wi)
        eps = tiny(t)
        dist = self.distribution
        ci, co = wi.z, wo.z
        h = dr.normalize(wi + wo)
        ggx = GGX((dist.sigma_u, dist.sigma_v), validate=False)
        per_node_g = self.gaf == "vcavity"
        num, den = 0.0, 0.0
        for u1, u2 in self._nodes:
            m, _ = ggx.sample(h, _Node(u1, u2), True)
            cz2 = dr.maximum(m.z * m.z, eps)
            r2 = (dr.square(m.x / dist.sigma_u) + dr.square(m.y / dist.sigma_v)) / cz2
            rho = dr.exp(dist._log_p22(r2) - ggx._log_p22(r2))       # D / D_GGX
            c_im, c_om = dr.dot(wi, m), dr.dot(wo, m)
            trans = (1 - fresnel_dielectric(c_im, self.ni)) * (1 - fresnel_dielectric(c_om, self.ni))
            val = trans * dr.maximum(c_im, 0) * dr.maximum(c_om, 0) / dr.maximum(dr.dot(h, m), eps)
            if per_node_g:
                val = val * self._masking(wi, wo, m)
            num = num + rho * val
            den = den + rho
        res = dist.projected_area(h) * num / dr.maximum(den, eps) / dr.maximum(ci * co, eps)
        if not per_node_g:   # Smith: G depends on m only through χ⁺(i·m) χ⁺(o·m)
            res = res * self._masking(wi, wo, type(wi)(0, 0, 1))
        return dr.select((ci > 0) & (co > 0), res, 0)

    def body(self, wi, wo):
        """``f_b``: the body term, an RGB (or scalar) value like ``kd``."""
        return self.body_factor() * self.body_integral(wi, wo)

    def eval(self, wi, wo):
        """``f = f_s + f_b`` (without the cosine)."""
        return self.body(wi, wo) + self.specular(wi, wo)


class _Node:
    """A constant 2-D sample (``.x``, ``.y``): the kernels accept Python floats."""
    __slots__ = ("x", "y")

    def __init__(self, x, y):
        self.x, self.y = x, y

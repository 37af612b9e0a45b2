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

from ._array import float_t, is_double, tiny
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
        n_s, n_phi = body_rule(body_samples)
        self._s_rule = _gauss_legendre(n_s)
        self._phi_rule = _gauss_legendre(n_phi)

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

        ``f_b = body_factor() · body_integral()``.  A fixed product rule over the
        unit-roughness slope plane in polar coordinates (ρ, φ):

        * ``D(m) dω_m = P22 ρ dρ dφ / m_z = −d(1 − CDF(ρ)) dφ / (2π m_z)``: the radius
          is parameterised by ``s ∈ [0, 1]`` with tail probability
          ``1 − CDF(ρ) = (1 − s)^p`` (closed-form inverse), ``p`` chosen from the
          tail index so that the ``1/m_z ~ ρ`` growth of the heavy STD tails
          becomes a smooth ``(1 − s)^½`` (formulas.md §2.2, §5.1);
        * on each circle the integrand is non-zero on the intersection of the arcs
          where ``i·m > 0`` and ``o·m > 0``, known in closed form; its (up to two)
          pieces get Gauss–Legendre nodes, so the masks create no kinks;
        * the radius panels break where those arcs appear (``ρ = cot θ`` of ``i``
          and ``o`` after stretching).

        Nodes move smoothly with σ, γ and the directions: the result is
        deterministic, differentiable, reciprocal and exact for σ → 0.
        """
        t = float_t(wi)
        eps = tiny(t)
        dist = self.distribution
        su, sv = dist.sigma_u, dist.sigma_v
        ci, co = wi.z, wo.z
        vec_t = type(wi)

        def stretched(v):      # i·m > 0  ⇔  ρ s_v cos(φ − φ_v) < c_v
            x, y = su * v.x, sv * v.y
            return dr.atan2(y, x), dr.sqrt(x * x + y * y), dr.maximum(v.z, 0)

        phi_i, s_i, c_i = stretched(wi)
        phi_o, s_o, c_o = stretched(wo)
        nu = dist._tail_index
        p = 1.5 if nu == math.inf else dr.clip(1.5 / (1 - 1 / nu), 1.5, 20.0)
        inv_p = 1 / p

        def s_break(s_v, c_v):  # s where the forbidden arc of v appears
            rho = c_v / dr.maximum(s_v, eps)
            return dr.select(s_v > 0, 1 - dr.exp(dist._log_radial_tail(rho) * inv_p), 1.0)

        k_i, k_o = s_break(s_i, c_i), s_break(s_o, c_o)
        b1, b2 = dr.minimum(k_i, k_o), dr.maximum(k_i, k_o)
        per_node_g = self.gaf == "vcavity"
        s_max = 1 - (1e-12 if is_double(t) else 1e-6)
        total = 0.0
        for lo, hi in ((0.0, b1), (b1, b2), (b2, 1.0)):
            for x_k, w_k in self._s_rule:
                sk = dr.minimum(lo + (hi - lo) * x_k, s_max)     # empty panels: weight 0
                log_q = p * dr.log(1 - sk)                  # tail probability (1 − s)^p
                rho = dr.maximum(dist._sample_r(dr.exp(log_q)), eps)
                w_rad = (hi - lo) * w_k * p * dr.exp(log_q - dr.log(1 - sk)) / (2 * math.pi)
                a0, la = _allowed_arc(phi_i, s_i * rho, c_i)
                b0, lb = _allowed_arc(phi_o, s_o * rho, c_o)
                d = _wrap(b0 - a0)
                len1 = dr.maximum(dr.minimum(la, d + lb) - d, 0)
                len2 = dr.maximum(dr.minimum(la, d + lb - 2 * math.pi), 0)
                inv_rho = 1 / rho
                for start, length in ((a0 + d, len1), (a0, len2)):
                    for x_j, w_j in self._phi_rule:
                        sp, cp = dr.sincos(start + length * x_j)
                        v = vec_t(su * cp, sv * sp, inv_rho)     # slope direction, 1/ρ
                        nv = dr.norm(v)
                        m = vec_t(-v.x, -v.y, v.z) / nv          # 1/m_z = ρ |v|
                        c_im = dr.maximum(dr.dot(wi, m), 0)
                        c_om = dr.maximum(dr.dot(wo, m), 0)
                        trans = (1 - fresnel_dielectric(c_im, self.ni)) * \
                            (1 - fresnel_dielectric(c_om, self.ni))
                        val = trans * c_im * c_om * (rho * nv) * (w_rad * w_j * length)
                        if per_node_g:
                            val = val * self._masking(wi, wo, m)
                        total = total + val
        res = total / dr.maximum(ci * co, eps)
        if not per_node_g:   # Smith: G depends on m only through χ⁺(i·m) χ⁺(o·m)
            res = res * self._masking(wi, wo, vec_t(0, 0, 1))
        return dr.select((ci > 0) & (co > 0), res, 0)

    def body(self, wi, wo):
        """``f_b``: the body term, an RGB (or scalar) value like ``kd``."""
        return self.body_factor() * self.body_integral(wi, wo)

    def eval(self, wi, wo):
        """``f = f_s + f_b`` (without the cosine)."""
        return self.body(wi, wo) + self.specular(wi, wo)


def _gauss_legendre(n):
    """Gauss–Legendre nodes and weights on [0, 1]."""
    import numpy as np
    x, w = np.polynomial.legendre.leggauss(n)
    return [(0.5 * (xi + 1), 0.5 * wi) for xi, wi in zip(x.tolist(), w.tolist())]


def _asinh(x):
    return dr.log(x + dr.sqrt(x * x + 1))


def _wrap(x):
    """Reduce an angle to [0, 2π)."""
    two_pi = 2 * math.pi
    return x - two_pi * dr.floor(x / two_pi)


def _allowed_arc(phi_v, k, c):
    """Arc of φ where ``k cos(φ − φ_v) < c`` (k, c ≥ 0), as (start, length).

    Full circle when ``k ≤ c``; else the complement of the arc of half-width
    ``acos(c/k)`` centred on ``φ_v``.
    """
    t = float_t(k)
    ratio = c / dr.maximum(k, tiny(t))
    half = dr.acos(dr.clip(ratio, -1, 1))
    full = ratio >= 1
    start = dr.select(full, 0.0, _wrap(phi_v + half))
    length = dr.select(full, 2 * math.pi, 2 * math.pi - 2 * half)
    return start, length


def body_rule(n):
    """``(n_s, n_φ)`` for a nominal ``body_samples = n``: the rule evaluates
    ``3 n_s`` radii (three panels) times ``2 n_φ`` angles (two arc pieces)."""
    n_s = max(1, round((n / 6) ** 0.5 * 0.9))
    n_phi = max(1, round(n / (6 * n_s)))
    return n_s, n_phi


class _Node:
    """A constant 2-D sample (``.x``, ``.y``): the kernels accept Python floats."""
    __slots__ = ("x", "y")

    def __init__(self, x, y):
        self.x, self.y = x, y

"""The interfaced Lambertian (IL) microfacet BRDF, ``f = f_s + f_b`` (seed §2.1).

Each microfacet is a Lambertian substrate of albedo ``Kd`` under a flat
dielectric interface of relative index ``ni`` (seed Eq. 3–4, formulas.md §7):

    f_s(i, o) = F(i·h) D(h) G(i, o, h) / (4 |i·n| |o·n|)                       (seed Eq. 2)
    f_b^μ(i, o, m) = Kd T(i·m) T(o·m) / (π ni² (1 − Kd r_i)),  T = 1 − F       (seed Eq. 4)
    f_b(i, o) = ∫ (i·m)⁺/|i·n| f_b^μ (o·m)⁺/|o·n| D(m) G(i, o, m) dω_m          (seed Eq. 1)

``f_b`` has no closed form.  It is evaluated by a fixed, deterministic product
rule over ``m`` in polar coordinates of the slope plane (formulas.md §7.2, see
:meth:`InterfacedLambertian.body_integral`):

* the radius is mapped through the closed-form STD radial CDF with tail
  probability ``(1 − t²)^k``, ``k = (γ − 1)/(γ − 3/2)``, so the heavy STD tails
  (γ → 3/2) are integrated exactly as they decay;
* on each circle the masks ``χ⁺(i·m) χ⁺(o·m)`` are exact arcs, each with its own
  Gauss–Legendre rule;
* the radial range is split at two quantiles and where the masks start to cut.

The nodes move smoothly with σ, γ and the directions, so the result is
differentiable in σ, γ, ni and Kd; it is deterministic, reciprocal, exact in
the flat limit σ → 0 and for ``Kd = 0``, and finite in float32 for γ → 3/2.
"""
from __future__ import annotations

import math

import drjit as dr

from .._numerics.arrays import expm1, float_t, is_double, log1p, log1p_sq, tiny
from .._validate import check_range
from ..distributions import GGX, Beckmann, vcavity_G
from ..fresnel import diffuse_reflectance_internal, fresnel_dielectric

__all__ = ["InterfacedLambertian", "GAF_OPTIONS", "DEFAULT_BODY_SAMPLES", "fibonacci_nodes",
           "flat_body"]

#: Masking-shadowing options: Smith height-correlated, Smith separable, V-cavity.
GAF_OPTIONS = ("smith", "smith_separable", "vcavity")

#: Default quadrature node count of the body term (see the README's accuracy table).
DEFAULT_BODY_SAMPLES = 180

_GOLDEN = (math.sqrt(5) - 1) / 2

#: Tail probabilities at which the radial range is split into panels (besides the
#: radii where the masks start to cut the circles).
_RADIAL_QUANTILES = (0.5, 1 / 16)


def fibonacci_nodes(n):
    """``n`` points of the rank-1 Fibonacci lattice ``((k + ½)/n, frac(k φ))``."""
    return [((k + 0.5) / n, (k * _GOLDEN) % 1.0) for k in range(n)]


def body_rule(n):
    """``(n_t, n_φ)`` of the body rule for ``body_samples = n``.

    The rule evaluates ``5 n_t`` radii (five panels) times ``2 n_φ`` angles (two
    arc pieces), i.e. ``10 n_t n_φ ≤ max(n, 10)`` nodes.  The angular count
    matters most at grazing angles, so ``n_t`` stays small (README table).
    """
    n = max(int(n), 10)
    n_t = 1 if n < 60 else 2 if n < 120 else 3 if n < 480 else 4
    return n_t, max(1, n // (10 * n_t))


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

        ``f_b = body_factor() · body_integral()``.  A fixed product rule in polar
        coordinates ``(r, φ)`` of the unit-roughness slope plane (formulas.md §7.2):

        * with slopes ``s = (σu r cos φ, σv r sin φ)``, ``D(m) dω_m = P22 r dr dφ / m_z``
          and ``(i·m)(o·m) D dω_m = P22(r) r dr dφ · (i·m)(o·m)/m_z``; the radius is
          parameterised by ``t ∈ [0, 1)`` through the closed-form STD radial CDF
          (§2.2, §5.1), with tail probability ``1 − CDF(r) = (1 − t²)^k``,
          ``k = (γ − 1)/(γ − 3/2)``:

              r² = (γ − 1) ((1 − t²)^(−1/(γ − 3/2)) − 1),
              dCDF = 2 k t (1 − t²)^(k − 1) dt.

          ``r ∝ t`` at the centre (the integrand is smooth in ``t`` there) and the
          ``1/m_z ∝ r`` growth of the heavy tails is cancelled exactly by
          ``(1 − t²)^(k − 1)``: the integrand tends to a finite constant as
          ``t → 1`` for every γ > 3/2 (proposal with the exact STD tails);
        * the masks are exact: ``i·m > 0 ⇔ r |ĩ| cos(φ − φ_ĩ) < cos θi`` (ĩ the
          stretched tangential part of ``i``), so each circle carries the (up to
          two) arcs of the intersection of the allowed arcs of ``i`` and ``o``,
          each with a Gauss–Legendre rule; the integrand vanishes linearly at
          their ends;
        * the ``t`` range is split into five Gauss–Legendre panels at the tail
          probabilities 1/2 and 1/16 and at the radii ``cos θ/|ṽ|`` where the
          forbidden arcs of ``i`` and ``o`` appear (the circle integral is not
          smooth there); the five breakpoints are sorted per lane by a
          compare-exchange network.

        Every node moves smoothly with σ, γ and the directions, so the result is
        deterministic and differentiable in σ, γ, ni and Kd; it is symmetric in
        ``i ↔ o`` (reciprocal), exact for σ → 0 (all nodes at ``m = n``) and
        finite in float32 for γ → 3/2 and slopes up to 1e30.
        """
        setup = self._body_setup(wi, wo)
        total = 0.0
        for panel in range(len(setup["edges"]) - 1):
            for x_k, w_k in self._s_rule:
                total = total + self._body_ring(setup, panel, x_k, w_k)
        return self._body_finish(setup, total)

    def _body_setup(self, wi, wo):
        """Per-direction quantities of the body rule (:meth:`body_integral`)."""
        t = float_t(wi)
        eps = tiny(t)
        dist = self.distribution
        su, sv = dist.sigma_u, dist.sigma_v
        radial = _RadialMap(dist, t)

        def stretched(v):      # i·m > 0  ⇔  r s_v cos(φ − φ_v) < c_v
            x, y = su * v.x, sv * v.y
            return dr.atan2(y, x), _sqrt0(x * x + y * y), dr.maximum(v.z, 0)

        phi_i, s_i, c_i = stretched(wi)
        phi_o, s_o, c_o = stretched(wo)

        def t_break(s_v, c_v):   # t where the forbidden arc of v appears (r = c_v/s_v)
            r0 = c_v / dr.maximum(s_v, eps)
            return dr.select(s_v > 0, radial.t_of_r(r0), 1.0)

        breaks = _sort([radial.t_quantile(q) for q in _RADIAL_QUANTILES] +
                       [t_break(s_i, c_i), t_break(s_o, c_o)])
        return dict(wi=wi, wo=wo, su=su, sv=sv, sig_max=dr.maximum(su, sv), radial=radial,
                    phi_i=phi_i, s_i=s_i, c_i=c_i, phi_o=phi_o, s_o=s_o, c_o=c_o,
                    edges=[0.0] + breaks + [1.0])

    def _body_ring(self, setup, panel, x_k, w_k):
        """Contribution of the radial node ``x_k`` (weight ``w_k``) of panel ``panel``."""
        wi, wo, su, sv = setup["wi"], setup["wo"], setup["su"], setup["sv"]
        vec_t = type(wi)
        lo, hi = setup["edges"][panel], setup["edges"][panel + 1]
        per_node_g = self.gaf == "vcavity"
        sig_max = setup["sig_max"]
        width = hi - lo
        tk = lo + width * x_k
        r, log_w = setup["radial"].r_and_log_weight(tk)
        a0, la = _allowed_arc(setup["phi_i"], setup["s_i"] * r, setup["c_i"])
        b0, lb = _allowed_arc(setup["phi_o"], setup["s_o"] * r, setup["c_o"])
        # a full circle starts where the other arc does (i ↔ o symmetric pieces)
        a0 = dr.select(la >= 2 * math.pi, b0, a0)
        b0 = dr.select(lb >= 2 * math.pi, a0, b0)
        d = _wrap(b0 - a0)
        len1 = dr.maximum(dr.minimum(la, d + lb) - d, 0)
        len2 = dr.maximum(dr.minimum(la, d + lb - 2 * math.pi), 0)
        q = dr.maximum(r * sig_max, 1)           # scaled normal: no overflow
        rq = r / q
        ring = 0.0
        for start, length in ((a0 + d, len1), (a0, len2)):
            for x_j, w_j in self._phi_rule:
                sp, cp = dr.sincos(start + length * x_j)
                v = vec_t(-su * cp * rq, -sv * sp * rq, 1 / q)
                nv = dr.norm(v)
                m = v / nv                           # 1/m_z = q |v|
                c_im = dr.maximum(dr.dot(wi, m), 0)
                c_om = dr.maximum(dr.dot(wo, m), 0)
                trans = (1 - fresnel_dielectric(c_im, self.ni)) * \
                    (1 - fresnel_dielectric(c_om, self.ni))
                val = trans * c_im * c_om * (nv * (w_j * length))
                if per_node_g:
                    val = val * self._masking(wi, wo, m)
                ring = ring + val
        # (2π)⁻¹ dCDF/dt · q  (the 1/m_z factor q |v|, |v| taken above)
        return ring * dr.exp(log_w + dr.log(q)) * (width * w_k / (2 * math.pi))

    def _body_finish(self, setup, total):
        """``body_integral`` from the sum of the rings."""
        return total * self._body_post(setup["wi"], setup["wo"])

    def _body_post(self, wi, wo):
        """The factor applied to the ring sum: ``G(i, o)/(cos θi cos θo)`` (Smith: G
        depends on m only through the masks) or ``1/(cos θi cos θo)`` (V-cavity), 0
        below the horizon."""
        t = float_t(wi)
        ci, co = wi.z, wo.z
        res = 1 / dr.maximum(ci * co, tiny(t))
        if self.gaf != "vcavity":
            res = res * self._masking(wi, wo, type(wi)(0, 0, 1))
        return dr.select((ci > 0) & (co > 0), res, 0)

    def body(self, wi, wo):
        """``f_b``: the body term, an RGB (or scalar) value like ``kd``."""
        return self.body_factor() * self.body_integral(wi, wo)

    def eval(self, wi, wo):
        """``f = f_s + f_b`` (without the cosine)."""
        return self.body(wi, wo) + self.specular(wi, wo)



def _gauss_legendre(n):
    """Gauss–Legendre nodes and weights on [0, 1] (Python floats)."""
    import numpy as np
    x, w = np.polynomial.legendre.leggauss(n)
    return [(0.5 * (xi + 1), 0.5 * wi) for xi, wi in zip(x.tolist(), w.tolist())]


def _wrap(x):
    """Reduce an angle to [0, 2π)."""
    two_pi = 2 * math.pi
    return x - two_pi * dr.floor(x / two_pi)


def _sqrt0(x):
    """``sqrt(max(x, 0))`` with a finite derivative at 0 (there it is 0)."""
    t = float_t(x)
    return dr.select(x > 0, dr.sqrt(dr.maximum(x, tiny(t))), 0)


def _sort(values):
    """Sort a short list of arrays per lane (odd–even transposition network of
    compare-exchanges: differentiable, no branches)."""
    v = list(values)
    n = len(v)
    for r in range(n):
        for j in range(r % 2, n - 1, 2):
            v[j], v[j + 1] = dr.minimum(v[j], v[j + 1]), dr.maximum(v[j], v[j + 1])
    return v


def _allowed_arc(phi_v, k, c):
    """Arc of φ where ``k cos(φ − φ_v) < c`` (k, c ≥ 0), as (start, length).

    Full circle when ``k ≤ c``; else the complement of the arc of half-width
    ``acos(c/k)`` centred on ``φ_v``.
    """
    t = float_t(k)
    ratio = c / dr.maximum(k, tiny(t))
    # acos' is infinite at 1: clamp just below it (full circles use the select below)
    half = dr.acos(dr.clip(ratio, -1, 1 - (1e-15 if is_double(t) else 1e-7)))
    full = ratio >= 1
    start = dr.select(full, 0.0, _wrap(phi_v + half))
    length = dr.select(full, 2 * math.pi, 2 * math.pi - 2 * half)
    return start, length


class _RadialMap:
    """The radial variable ``t`` of the body rule (formulas.md §2.2, §5.1).

    STD with ``a = γ − 1``, ``e = γ − 3/2``: tail probability
    ``(1 + r²/a)^(−a) = (1 − t²)^(a/e)``, i.e. ``r² = a expm1(−log1p(−t²)/e)``,
    ``t² = −expm1(−e log(1 + r²/a))``.  GGX is γ = 2; Beckmann the limit γ → ∞:
    ``r² = −log1p(−t²)``.  Overflow-free in float32 (slopes clamped at 1e30).
    """

    def __init__(self, dist, t):
        self.t = t
        self.beckmann = isinstance(dist, Beckmann)
        if isinstance(dist, GGX):
            self.a, self.e = 1.0, 0.5
        elif not self.beckmann:
            self.a = dist._a
            self.e = dist._a - 0.5
        self.log_rmax = math.log(1e100 if is_double(t) else 1e30)

    def t_of_r(self, r):
        if self.beckmann:
            return _sqrt0(-expm1(-dr.minimum(r * r, 1e4)))
        lg = log1p_sq(r, dr.sqrt(self.a))
        return _sqrt0(-expm1(-self.e * lg))

    def t_quantile(self, tail):
        """``t`` at tail probability ``tail``: ``t² = 1 − tail^(1/k)``."""
        if self.beckmann:
            return math.sqrt(1 - tail) + 0 * self.t(0)
        return dr.sqrt(-expm1(math.log(tail) * self.e / self.a))

    def r_and_log_weight(self, tk):
        """``r(t)`` and ``log dCDF/dt = log(2 k t) + (k − 1) log(1 − t²)``."""
        t = self.t
        # nodes of empty panels may sit at t = 1 exactly: keep log(1 − t²) finite
        tk = dr.clip(tk, tiny(t), 1 - (1e-15 if is_double(t) else 1e-7))
        l1 = -log1p(-tk * tk)                        # −log(1 − t²) ≥ 0
        if self.beckmann:
            log_r2 = dr.log(dr.maximum(l1, tiny(t)))
            log_w = dr.log(2 * tk)
        else:
            big_l = l1 / self.e
            small = big_l < 30
            em1 = expm1(dr.select(small, big_l, 0))
            log_r2 = dr.log(self.a) + dr.select(small, dr.log(dr.maximum(em1, tiny(t))), big_l)
            k = self.a / self.e
            log_w = dr.log(2 * k * tk) - (0.5 / self.e) * l1
        log_r = dr.minimum(0.5 * log_r2, self.log_rmax)
        return dr.exp(log_r), log_w

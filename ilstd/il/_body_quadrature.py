"""The polar product rule of the IL body integral: the reference body evaluator.

The body term of the IL model factors as ``f_b = body_factor · B(i, o)`` with
(Ribardière et al. 2017, MAM, Eq. 1 and 4; docs/theory/interfaced-lambertian.md#macro-brdf)

    B(i, o) = (1/(cos θi cos θo)) ∫ T(i·m) T(o·m) ⟨i, m⟩⁺ ⟨o, m⟩⁺ D(m) G(i, o, m) dω_m,

``T = 1 − F``.  :class:`PolarBodyRule` evaluates ``B`` by a fixed, deterministic
product rule over ``m`` in polar coordinates ``(r, φ)`` of the unit-roughness slope
plane (docs/theory/interfaced-lambertian.md#macro-brdf):

* with slopes ``s = (σu r cos φ, σv r sin φ)``, ``D(m) dω_m = P22 r dr dφ / m_z`` and
  ``(i·m)(o·m) D dω_m = P22(r) r dr dφ · (i·m)(o·m)/m_z``; the radius is parameterised
  by ``t ∈ [0, 1)`` through the closed-form radial CDF of the Student-t slopes
  (:class:`RadialMap`), with tail probability ``1 − CDF(r) = (1 − t²)^k``,
  ``k = a/(a − 1/2)`` (``a`` the tail shape, γ − 1 for STD):

      r² = a ((1 − t²)^(−1/(a − 1/2)) − 1),
      dCDF = 2 k t (1 − t²)^(k − 1) dt.

  ``r ∝ t`` at the centre (the integrand is smooth in ``t`` there) and the
  ``1/m_z ∝ r`` growth of the heavy tails is cancelled exactly by ``(1 − t²)^(k − 1)``:
  the integrand tends to a finite constant as ``t → 1`` for every γ > 3/2;
* the masks are exact: ``i·m > 0 ⇔ r |ĩ| cos(φ − φ_ĩ) < cos θi`` (ĩ the stretched
  tangential part of ``i``), so each circle carries the (up to two) arcs of the
  intersection of the allowed arcs of ``i`` and ``o`` (:func:`allowed_arc`), each with
  a Gauss–Legendre rule; the integrand vanishes linearly at their ends;
* the ``t`` range is split into :attr:`PolarBodyRule.n_panels` Gauss–Legendre panels at
  the tail probabilities 1/2 and 1/16 and at the radii ``cos θ/|ṽ|`` where the
  forbidden arcs of ``i`` and ``o`` appear (the circle integral is not smooth there);
  the breakpoints are sorted per lane by a compare-exchange network.

Every node moves smoothly with σ, γ and the directions, so ``B`` is deterministic and
differentiable in σ, γ and ni; it is symmetric in ``i ↔ o`` (reciprocal), exact for
σ → 0 (all nodes at ``m = n``) and finite in float32 for γ → 3/2 and slopes up to 1e30.

The rule is exposed ring by ring (:meth:`PolarBodyRule.setup`,
:meth:`PolarBodyRule.ring`, :meth:`PolarBodyRule.post_factor`) so that the body table
can integrate one radial node at a time.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import drjit as dr

from .._numerics.arrays import expm1, float_t, is_double, log1p, log1p_sq, tiny
from .._numerics.quadrature import gauss_legendre
from ..fresnel import fresnel_dielectric

__all__ = ["PolarBodyRule", "RingSetup", "RadialMap", "body_rule", "allowed_arc"]

#: Tail probabilities at which the radial range is split into panels (besides the
#: radii where the masks start to cut the circles).
_RADIAL_QUANTILES = (0.5, 1 / 16)


def body_rule(n: int) -> tuple[int, int]:
    """``(n_t, n_φ)`` of the body rule for ``body_samples = n``.

    The rule evaluates ``5 n_t`` radii (five panels) times ``2 n_φ`` angles (two
    arc pieces), i.e. ``10 n_t n_φ ≤ max(n, 10)`` nodes.  The angular count
    matters most at grazing angles, so ``n_t`` stays small (docs/accuracy.md#body-quadrature).
    """
    n = max(int(n), 10)
    n_t = 1 if n < 60 else 2 if n < 120 else 3 if n < 480 else 4
    return n_t, max(1, n // (10 * n_t))


@dataclasses.dataclass(frozen=True)
class RingSetup:
    """Per-direction quantities of :class:`PolarBodyRule` shared by all its rings.

    ``phi_v, s_v, c_v`` (v = i, o): polar angle and length of the stretched tangential
    part ``(σu v_x, σv v_y)`` and ``max(v_z, 0)``; ``edges``: the sorted panel edges
    in ``t`` (``0``, the breakpoints, ``1``).
    """

    wi: Any
    wo: Any
    su: Any
    sv: Any
    sig_max: Any
    radial: RadialMap
    phi_i: Any
    s_i: Any
    c_i: Any
    phi_o: Any
    s_o: Any
    c_o: Any
    edges: list


class PolarBodyRule:
    """``B(i, o)`` of an :class:`~ilstd.il.InterfacedLambertian` by the polar product
    rule (module docstring) with ``body_samples`` nodes (:func:`body_rule`).

    A body evaluator: :meth:`integral` ``(model, wi, wo)`` returns ``B``, and the model
    multiplies it by its ``body_factor``.  The model supplies σu, σv and the tail shape
    of its distribution, ``ni``, ``gaf`` and its masking ``G(i, o, m)``.
    """

    #: Panels of the radial range: split at the two quantiles and the two mask radii.
    n_panels = len(_RADIAL_QUANTILES) + 3

    def __init__(self, body_samples: int):
        n_t, n_phi = body_rule(body_samples)
        self.body_samples = body_samples
        #: Gauss–Legendre ``(x, w)`` pairs on [0, 1] per radial panel and per arc.
        self.radial_rule = list(zip(*gauss_legendre(n_t)))
        self.angular_rule = list(zip(*gauss_legendre(n_phi)))

    def integral(self, model, wi, wo):
        """``B(i, o)``: the sum of the rings of every panel times :meth:`post_factor`."""
        setup = self.setup(model, wi, wo)
        total = 0.0
        for panel in range(self.n_panels):
            for x_k, w_k in self.radial_rule:
                total = total + self.ring(model, setup, panel, x_k, w_k)
        return total * self.post_factor(model, wi, wo)

    @staticmethod
    def setup(model, wi, wo) -> RingSetup:
        """The per-direction quantities of the rule (:class:`RingSetup`)."""
        t = float_t(wi)
        eps = tiny(t)
        dist = model.distribution
        su, sv = dist.sigma_u, dist.sigma_v
        radial = RadialMap(dist.tail_shape, t)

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
        return RingSetup(wi=wi, wo=wo, su=su, sv=sv, sig_max=dr.maximum(su, sv), radial=radial,
                         phi_i=phi_i, s_i=s_i, c_i=c_i, phi_o=phi_o, s_o=s_o, c_o=c_o,
                         edges=[0.0] + breaks + [1.0])

    def ring(self, model, setup: RingSetup, panel: int, x_k, w_k):
        """Contribution of the radial node ``x_k`` (weight ``w_k``, on [0, 1]) of panel
        ``panel`` to the ring sum: the circle integral over the allowed arcs times
        ``(2π)⁻¹ dCDF/dt`` and the panel width."""
        wi, wo, su, sv = setup.wi, setup.wo, setup.su, setup.sv
        vec_t = type(wi)
        lo, hi = setup.edges[panel], setup.edges[panel + 1]
        per_node_g = model.gaf == "vcavity"
        width = hi - lo
        tk = lo + width * x_k
        r, log_w = setup.radial.r_and_log_weight(tk)
        a0, la = allowed_arc(setup.phi_i, setup.s_i * r, setup.c_i)
        b0, lb = allowed_arc(setup.phi_o, setup.s_o * r, setup.c_o)
        # a full circle starts where the other arc does (i ↔ o symmetric pieces)
        a0 = dr.select(la >= 2 * math.pi, b0, a0)
        b0 = dr.select(lb >= 2 * math.pi, a0, b0)
        d = _wrap(b0 - a0)
        len1 = dr.maximum(dr.minimum(la, d + lb) - d, 0)
        len2 = dr.maximum(dr.minimum(la, d + lb - 2 * math.pi), 0)
        q = dr.maximum(r * setup.sig_max, 1)     # scaled normal: no overflow
        rq = r / q
        ring = 0.0
        for start, length in ((a0 + d, len1), (a0, len2)):
            for x_j, w_j in self.angular_rule:
                sp, cp = dr.sincos(start + length * x_j)
                v = vec_t(-su * cp * rq, -sv * sp * rq, 1 / q)
                nv = dr.norm(v)
                m = v / nv                           # 1/m_z = q |v|
                c_im = dr.maximum(dr.dot(wi, m), 0)
                c_om = dr.maximum(dr.dot(wo, m), 0)
                trans = (1 - fresnel_dielectric(c_im, model.ni)) * \
                    (1 - fresnel_dielectric(c_om, model.ni))
                val = trans * c_im * c_om * (nv * (w_j * length))
                if per_node_g:
                    val = val * model.masking(wi, wo, m)
                ring = ring + val
        # (2π)⁻¹ dCDF/dt · q  (the 1/m_z factor q |v|, |v| taken above)
        return ring * dr.exp(log_w + dr.log(q)) * (width * w_k / (2 * math.pi))

    @staticmethod
    def post_factor(model, wi, wo):
        """The factor applied to the ring sum: ``G(i, o)/(cos θi cos θo)`` (Smith: G
        depends on m only through the masks) or ``1/(cos θi cos θo)`` (V-cavity, whose
        G is applied per node), 0 below the horizon."""
        t = float_t(wi)
        ci, co = wi.z, wo.z
        res = 1 / dr.maximum(ci * co, tiny(t))
        if model.gaf != "vcavity":
            res = res * model.masking(wi, wo, type(wi)(0, 0, 1))
        return dr.select((ci > 0) & (co > 0), res, 0)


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


def allowed_arc(phi_v, k, c):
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


class RadialMap:
    """The radial variable ``t`` of the body rule.

    See docs/theory/std.md#slope-statistics and docs/theory/sampling.md#sampling-d-cos.

    ``a`` is the tail shape of the slope distribution (``tail_shape``: γ − 1 for STD,
    1 for GGX, ∞ for Beckmann), ``e = a − 1/2``: tail probability
    ``(1 + r²/a)^(−a) = (1 − t²)^(a/e)``, i.e. ``r² = a expm1(−log1p(−t²)/e)``,
    ``t² = −expm1(−e log(1 + r²/a))``; for ``a = ∞`` (Beckmann) the limit
    ``r² = −log1p(−t²)``.  Overflow-free in float32 (slopes clamped at 1e30).
    ``t`` is the float array type of the kernels.
    """

    def __init__(self, a, t):
        self.t = t
        self.beckmann = isinstance(a, float) and math.isinf(a)
        if not self.beckmann:
            self.a = a
            self.e = a - 0.5
        self.log_rmax = math.log(1e100 if is_double(t) else 1e30)

    def t_of_r(self, r):
        """``t`` at radius ``r``."""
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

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
  intersection of the allowed arcs of ``i`` and ``o`` (``_body_arcs.py``), each with
  a Gauss–Legendre rule; the integrand vanishes linearly at their ends.  Under V-cavity
  masking the arcs are also split where its ``min`` switches, into
  :data:`~ilstd.il._body_arcs.VCAVITY_PIECES` pieces with a rule of their own (from 330
  nodes on: :func:`body_rule`);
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

from .._numerics.arrays import expm1, float_t, is_double, log1p, log1p_sq, tangent, tiny
from .._numerics.quadrature import gauss_legendre
from ..fresnel import fresnel_dielectric
from ._body_arcs import VCAVITY_PIECES, allowed_arc, allowed_pieces, sort_network, vcavity_pieces

__all__ = ["PolarBodyRule", "RingSetup", "RadialMap", "body_rule"]

#: Most lanes (direction pairs × nodes) of one wide evaluation; wider inputs are
#: evaluated with the rings unrolled (the same sum, without the wide arrays' memory).
WIDE_LANES_MAX = 1 << 25

#: Fewest angular nodes per piece with which the circles are split at the V-cavity switches.
VCAVITY_MIN_NODES = 4

#: Tail probabilities at which the radial range is split into panels (besides the
#: radii where the masks start to cut the circles).
_RADIAL_QUANTILES = (0.5, 1 / 16)


def body_rule(n: int) -> tuple[int, int]:
    """``(n_t, n_φ)`` of the body rule for ``body_samples = n``.

    The rule evaluates ``5 n_t`` radii (five panels) times ``2 n_φ`` angles (two
    arc pieces), i.e. ``10 n_t n_φ ≤ max(n, 10)`` nodes.  The angular count
    matters most at grazing angles, so ``n_t`` stays small (docs/accuracy.md#body-quadrature).
    Under V-cavity masking, from ``n_φ = 11`` on (``n ≥ 330``), the ``2 n_φ`` angles of a
    circle are spread over its :data:`~ilstd.il._body_arcs.VCAVITY_PIECES` pieces
    (:attr:`PolarBodyRule.vcavity_rule`, at least :data:`VCAVITY_MIN_NODES` per piece); with
    fewer, pieces of 1–3 nodes would do worse than the two allowed arcs.
    """
    n = max(int(n), 10)
    n_t = 1 if n < 60 else 2 if n < 120 else 3 if n < 480 else 4
    return n_t, max(1, n // (10 * n_t))


@dataclasses.dataclass(frozen=True)
class RingSetup:
    """Per-direction quantities of :class:`PolarBodyRule` shared by all its rings.

    ``phi_v, s_v, c_v`` (v = i, o): polar angle and length of the stretched tangential
    part ``(σu v_x, σv v_y)`` and ``max(v_z, 0)``; ``edges``: the sorted panel edges
    in ``t`` (``0``, the breakpoints, ``1``); ``split``: whether the circles are also
    split where the V-cavity masking switches.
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
    split: bool = False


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
        #: Gauss–Legendre ``(x, w)`` pairs on [0, 1] per radial panel and per arc (of the
        #: two of a circle; of its :data:`VCAVITY_PIECES` under V-cavity masking).
        self.radial_rule = list(zip(*gauss_legendre(n_t)))
        self.angular_rule = list(zip(*gauss_legendre(n_phi)))
        n_split = round(2 * n_phi / VCAVITY_PIECES)
        self.vcavity_rule = list(zip(*gauss_legendre(n_split))) if n_split >= VCAVITY_MIN_NODES else None

    def splits(self, model) -> bool:
        """Whether the circles of ``model`` are split at the V-cavity switches (its masking
        is the V-cavity and this rule has :attr:`vcavity_rule`)."""
        return model.gaf == "vcavity" and self.vcavity_rule is not None

    def piece_rule(self, split: bool) -> list:
        """The angular rule of each piece of a circle (:attr:`angular_rule`, or
        :attr:`vcavity_rule` when the circles are split at the V-cavity switches)."""
        if split and self.vcavity_rule is not None:
            return self.vcavity_rule
        return self.angular_rule

    def integral(self, model, wi, wo):
        """``B(i, o)``: the sum of the rings of every panel times :meth:`post_factor`.

        The traced kernel does not grow with the node count: outside a symbolic scope the
        nodes are evaluated as one wide array (every direction pair times every node, one
        lane each) and summed per pair by a block reduction (:meth:`integral_wide`);
        inside a symbolic scope (a render's loop), where the width of an array cannot
        change, and for more than :data:`WIDE_LANES_MAX` lanes, the rings are a symbolic
        loop (:meth:`integral_looped`).  Arrays that are not JIT arrays (the ``scalar_*``
        variants) unroll the rings (:meth:`integral_unrolled`).  All sum the same nodes.
        """
        if not dr.is_jit_v(wi):
            return self.integral_unrolled(model, wi, wo)
        if dr.flag(dr.JitFlag.SymbolicScope) or \
                self._width(model, wi, wo) * self.nodes_per_pair(self.splits(model)) > WIDE_LANES_MAX:
            return self.integral_looped(model, wi, wo)
        return self.integral_wide(model, wi, wo)

    def nodes_per_pair(self, split: bool) -> int:
        """Nodes per direction pair: panels × radial nodes × pieces × angular nodes."""
        pieces = VCAVITY_PIECES if split and self.vcavity_rule is not None else 2
        return self.n_panels * len(self.radial_rule) * pieces * len(self.piece_rule(split))

    @staticmethod
    def _width(model, wi, wo) -> int:
        dist = model.distribution
        return max(dr.width(x) for x in (wi, wo, dist.sigma_u, dist.sigma_v, model.ni))

    def integral_unrolled(self, model, wi, wo):
        """``B(i, o)`` with the rings unrolled in the trace (one kernel of all nodes)."""
        setup = self.setup(model, wi, wo)
        total = 0.0
        for panel in range(self.n_panels):
            for x_k, w_k in self.radial_rule:
                total = total + self.ring(model, setup, panel, x_k, w_k)
        return total * self.post_factor(model, wi, wo)

    def integral_looped(self, model, wi, wo):
        """``B(i, o)`` with the rings as one symbolic loop: the kernel holds the code of one
        ring (its ``2 n_φ`` angular nodes), whatever the node count.

        The loop runs on detached values, so that reverse mode (PRB) needs no
        differentiable loop.  Its result carries the first-order derivatives in σu, σv,
        the tail shape and ni where they carry AD: each iteration also accumulates the
        ring's forward-mode derivatives in private copies of them, and the sums are
        attached through the parameters' tangents, ``Σ + Σ_p (∂Σ/∂p)(p − detach(p))``.
        The directions enter detached."""
        t = float_t(wi)
        u_t = dr.uint32_array_t(t)
        dist = model.distribution
        params = [dist.sigma_u, dist.sigma_v, dist.tail_shape, model.ni]
        diff = [k for k, p in enumerate(params) if dr.is_diff_v(p) and dr.grad_enabled(p)]
        fixed = [dr.detach(p) if dr.is_array_v(p) else p for p in params]
        wi_d, wo_d = dr.detach(wi), dr.detach(wo)
        n_t = len(self.radial_rule)
        x_r, w_r = (t(list(v)) for v in zip(*self.radial_rule))

        def body(k, total, *d_total):
            ps = list(fixed)
            for j in diff:
                ps[j] = t(fixed[j])                   # a private leaf of the parameter
                dr.enable_grad(ps[j])
            setup = self._setup(ps[0], ps[1], ps[2], t, wi_d, wo_d, self.splits(model))
            panel, node = k // n_t, k % n_t
            ring = t(self._ring_sum(model, setup, *self._panel_edges(setup, panel), dr.gather(t, x_r, node),
                                    dr.gather(t, w_r, node), ps[3]))
            grads = []
            for j in diff:
                dr.forward_from(ps[j], flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
                grads.append(dr.detach(dr.grad(ring)))
                dr.clear_grad(ring)
            return (k + 1, total + dr.detach(ring), *(d + g for d, g in zip(d_total, grads)))

        zero = dr.zeros(t, self._width(model, wi, wo))
        state = dr.while_loop((dr.zeros(u_t, dr.width(zero)), zero) + (zero,) * len(diff),
                              lambda k, *acc: k < self.n_panels * n_t, body, label="ilstd_body_rings")
        total = state[1]
        for j, d in zip(diff, state[2:]):
            total = total + d * tangent(params[j])
        return total * self.post_factor(model, wi, wo)

    def integral_wide(self, model, wi, wo):
        """``B(i, o)`` with the nodes as lanes: the rings of every direction pair are
        one array (lane = pair × ring), their angular nodes another (lane = pair ×
        ring × node), and ``dr.block_sum`` adds each pair's nodes.  Differentiable (the
        gathers and the block sum carry AD) and generic over the JIT backends."""
        t = float_t(wi)
        u_t = dr.uint32_array_t(t)
        dist = model.distribution
        split = self.splits(model)
        n_t, rule = len(self.radial_rule), self.piece_rule(split)
        n_rings, n_nodes = self.n_panels * n_t, self.nodes_per_pair(split) // (self.n_panels * n_t)
        width = self._width(model, wi, wo)
        # rings: lane = pair × ring
        ring_idx = dr.arange(u_t, width * n_rings)
        pair2 = ring_idx // n_rings
        k2 = ring_idx - pair2 * n_rings
        panel = k2 // n_t
        node = k2 - panel * n_t

        def at2(x):
            return _spread(x, pair2, width)
        setup = self._setup(at2(dist.sigma_u), at2(dist.sigma_v), at2(dist.tail_shape), t,
                            at2(wi), at2(wo), split)
        lo, hi = self._panel_edges(setup, panel)
        x_r, w_r = (dr.gather(t, t(list(v)), node) for v in zip(*self.radial_rule))
        pieces, rq, q, weight = self._arcs(setup, lo, hi, x_r, w_r)
        # the ring quantities in one buffer (ring-major): one kernel evaluates them, and one
        # their derivatives in a forward-mode pass
        fields = (*(x for piece in pieces for x in piece), rq, q, weight)
        n_f = len(fields)
        dr.eval(*fields)
        rings = dr.zeros(t, width * n_rings * n_f)
        for k, x in enumerate(fields):
            dr.scatter(rings, x, ring_idx * n_f + k)
        dr.eval(rings)
        # nodes: lane = pair × ring × (piece, angular node)
        node_idx = dr.arange(u_t, width * n_rings * n_nodes)
        ring3 = node_idx // n_nodes
        j3 = node_idx - ring3 * n_nodes
        arc = j3 // len(rule)
        jj = j3 - arc * len(rule)
        pair3 = ring3 // n_rings

        def at3(x):
            return _spread(x, pair3, width)

        def ring_at3(k):
            return dr.gather(t, rings, ring3 * n_f + k)
        start, length = ring_at3(2 * arc), ring_at3(2 * arc + 1)
        x_a, w_a = (dr.gather(t, t(list(v)), jj) for v in zip(*rule))
        k_rq = 2 * len(pieces)
        val = self._node(model, at3(wi), at3(wo), at3(dist.sigma_u), at3(dist.sigma_v),
                         at3(model.ni), ring_at3(k_rq), ring_at3(k_rq + 1), start + length * x_a,
                         w_a * length)
        total = dr.block_sum(val * ring_at3(k_rq + 2), n_rings * n_nodes)
        return total * self.post_factor(model, wi, wo)

    def setup(self, model, wi, wo) -> RingSetup:
        """The per-direction quantities of the rule (:class:`RingSetup`)."""
        dist = model.distribution
        return PolarBodyRule._setup(dist.sigma_u, dist.sigma_v, dist.tail_shape, float_t(wi),
                                    wi, wo, self.splits(model))

    @staticmethod
    def _setup(su, sv, tail_shape, t, wi, wo, split: bool = False) -> RingSetup:
        eps = tiny(t)
        radial = RadialMap(tail_shape, t)

        def stretched(v):      # i·m > 0  ⇔  r s_v cos(φ − φ_v) < c_v
            x, y = su * v.x, sv * v.y
            return dr.atan2(y, x), _sqrt0(x * x + y * y), dr.maximum(v.z, 0)

        phi_i, s_i, c_i = stretched(wi)
        phi_o, s_o, c_o = stretched(wo)

        def t_break(s_v, c_v):   # t where the forbidden arc of v appears (r = c_v/s_v)
            r0 = c_v / dr.maximum(s_v, eps)
            return dr.select(s_v > 0, radial.t_of_r(r0), 1.0)

        breaks = sort_network([radial.t_quantile(q) for q in _RADIAL_QUANTILES] +
                       [t_break(s_i, c_i), t_break(s_o, c_o)])
        return RingSetup(wi=wi, wo=wo, su=su, sv=sv, sig_max=dr.maximum(su, sv), radial=radial,
                         phi_i=phi_i, s_i=s_i, c_i=c_i, phi_o=phi_o, s_o=s_o, c_o=c_o,
                         edges=[0.0] + breaks + [1.0], split=split)

    def ring(self, model, setup: RingSetup, panel: int, x_k, w_k):
        """Contribution of the radial node ``x_k`` (weight ``w_k``, on [0, 1]) of panel
        ``panel`` to the ring sum: the circle integral over the allowed arcs times
        ``(2π)⁻¹ dCDF/dt`` and the panel width."""
        return self._ring_sum(model, setup, setup.edges[panel], setup.edges[panel + 1], x_k, w_k, model.ni)

    def _ring_sum(self, model, setup: RingSetup, lo, hi, x_k, w_k, ni):
        """:meth:`ring` of the panel ``[lo, hi]`` (per lane) at the index ``ni``."""
        pieces, rq, q, weight = self._arcs(setup, lo, hi, x_k, w_k)
        ring = 0.0
        for start, length in pieces:
            for x_j, w_j in self.piece_rule(setup.split):
                ring = ring + self._node(model, setup.wi, setup.wo, setup.su, setup.sv, ni,
                                         rq, q, start + length * x_j, w_j * length)
        return ring * weight

    def _panel_edges(self, setup: RingSetup, panel):
        """``(lo, hi)`` of the panel of per-lane index ``panel``."""
        lo, hi = setup.edges[0], setup.edges[1]
        for p in range(1, self.n_panels):
            sel = panel == p
            lo, hi = dr.select(sel, setup.edges[p], lo), dr.select(sel, setup.edges[p + 1], hi)
        return lo, hi

    @staticmethod
    def _arcs(setup: RingSetup, lo, hi, x_k, w_k):
        """The circle of the radial node ``lo + (hi − lo) x_k``: its pieces
        ``[(start, length), …]`` (the two allowed arc pieces, or the
        :data:`VCAVITY_PIECES` ones when split at the V-cavity switches), ``r/q`` and
        ``q = max(r σ_max, 1)`` (the scaled normal, no overflow), and the ring weight
        ``(2π)⁻¹ dCDF/dt · q · (hi − lo) w_k`` (the ``1/m_z = q |v|`` factor, ``|v|`` taken
        per node)."""
        width = hi - lo
        r, log_w = setup.radial.r_and_log_weight(lo + width * x_k)
        arc_i = allowed_arc(setup.phi_i, setup.s_i * r, setup.c_i)
        arc_o = allowed_arc(setup.phi_o, setup.s_o * r, setup.c_o)
        pieces = allowed_pieces(arc_i, arc_o)
        if setup.split:
            pieces = vcavity_pieces(pieces, arc_i, arc_o, setup.su, setup.sv, setup.wi, setup.wo)
        q = dr.maximum(r * setup.sig_max, 1)
        weight = dr.exp(log_w + dr.log(q)) * (width * w_k / (2 * math.pi))
        return pieces, r / q, q, weight

    @staticmethod
    def _node(model, wi, wo, su, sv, ni, rq, q, phi, w_phi):
        """One angular node ``φ`` (weight ``w_phi``) of a circle:
        ``T(i·m) T(o·m) (i·m)⁺ (o·m)⁺ |v|`` (times ``G`` for the V-cavity), ``m = v/|v|``,
        ``v = (−σu r cos φ, −σv r sin φ, 1)/q``."""
        sp, cp = dr.sincos(phi)
        v = type(wi)(-su * cp * rq, -sv * sp * rq, 1 / q)
        nv = dr.norm(v)
        m = v / nv                           # 1/m_z = q |v|
        c_im = dr.maximum(dr.dot(wi, m), 0)
        c_om = dr.maximum(dr.dot(wo, m), 0)
        trans = (1 - fresnel_dielectric(c_im, ni)) * (1 - fresnel_dielectric(c_om, ni))
        val = trans * c_im * c_om * (nv * w_phi)
        if model.gaf == "vcavity":
            val = val * model.masking(wi, wo, m)
        return val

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


def _spread(x, index, width):
    """``x`` at the lanes ``index`` of a wide array: gathered when ``x`` has one entry
    per direction pair (``width``), unchanged when it is uniform (width 1 or a float)."""
    if not dr.is_array_v(x) or dr.width(x) == 1 or width == 1:
        return x
    return dr.gather(type(x), x, index)


def _sqrt0(x):
    """``sqrt(max(x, 0))`` with a finite derivative at 0 (there it is 0)."""
    t = float_t(x)
    return dr.select(x > 0, dr.sqrt(dr.maximum(x, tiny(t))), 0)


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

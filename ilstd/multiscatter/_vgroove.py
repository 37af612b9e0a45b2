"""Multiple bounces inside symmetric V-grooves with IL facets.

See docs/theory/multiple-scattering.md#v-groove-walk.

The V-cavity (Torrance–Sparrow) counterpart of the Smith random walk, evaluated by
Monte Carlo in the cross-section of one groove; see :class:`VGrooveWalkIL`.
"""
from __future__ import annotations

import drjit as dr

from .._numerics.arrays import float_t
from ..fresnel import fresnel_dielectric
from ._facet import array2_t, facet_body, scatter
from ._rng import uniform_at
from ._walk import Walk

__all__ = ["VGrooveWalkIL"]


class VGrooveWalkIL(Walk):
    """Multiple bounces inside symmetric V-grooves (Torrance–Sparrow V-cavities) with IL facets.

    Meneveaux et al. (2017), cited by Ribardière et al. 2017 (MAM), treat the inter-reflections
    of IL microfacets in V-cavities; this walk derives the same geometry and
    evaluates it by Monte Carlo:

    - A groove is drawn with facet normal ``m ~ D(m) cos θm`` (its opening
      width, per unit macro area, is proportional to ``cos θm``); its two facets
      are ``m`` and the mirror ``m' = (−m_x, −m_y, m_z)`` about the groove axis.
    - Everything happens in the groove's cross-section, spanned by the macro
      normal ``z`` and ``d = (m_x, m_y, 0)/|…|``; with ``s = sin θm``,
      ``c = cos θm``, facet A (normal ``(s, c)`` in ``(d, z)``) runs from the
      bottom ``(0, 0)`` to ``(−c, s)``, facet B (normal ``(−s, c)``) to
      ``(c, s)``, and the opening is the segment ``z = s``.  The component of a
      direction along the groove axis never changes the hit points.
    - Light enters at a uniform point of the opening, travels along ``−wi`` and
      hits a facet (the groove is closed, so nothing passes).  At each hit the
      IL facet scatters as in the Smith walk (specular with probability
      ``F``, else cosine about the facet normal with the weight factor
      ``Kd T(o·m) / (ni² (1 − Kd r_i))``); the new ray either leaves through the
      opening or hits the other facet.  The first hit and escape is exactly
      the V-cavity single scattering (``G = min(1, 2 c cos θ/(ω·m), …)``).
    - ``eval`` estimates ``f cos θo`` by next-event estimation at each hit:
      ``weight · f_b^μ(ω, wo, m) ⟨wo, m⟩⁺ · V(p, wo)`` with ``V`` the exact
      visibility of the opening from the hit point ``p`` along ``wo``, plus
      the same connection through one specular reflection on the other facet
      (towards ``o₁ = wo − 2 (wo·m') m'``, times ``F``; a reflection keeps
      solid angle).  The specular part of a facet is a delta for a fixed
      groove, so paths that end with two or more specular events (pure
      specular inter-reflections included) cannot be connected: they are left
      out of ``eval`` and, to keep ``sample`` consistent with it, dropped by
      ``sample`` too.  For ``ni = 1`` (rough Lambertian facets) nothing is
      left out; for ``ni = 1.5`` it is ~F² of the multiple-scattering energy.

    Arguments as for :class:`~ilstd.multiscatter._walk.Walk`.
    """

    def _groove(self, key, ctr, t, vec_t):
        """Groove of the walk: ``(mA, mB, d, s, c, ctr)``."""
        u1, ctr = uniform_at(key, ctr, t)
        u2, ctr = uniform_at(key, ctr, t)
        arr2 = array2_t(vec_t)
        m, _ = self.model.distribution.sample(vec_t(0, 0, 1), arr2(u1, u2), False)
        s = dr.sqrt(dr.maximum(m.x * m.x + m.y * m.y, 0))
        ok = s > 1e-7
        inv = dr.select(ok, 1 / dr.maximum(s, 1e-7), 0)
        d = vec_t(dr.select(ok, m.x * inv, 1), dr.select(ok, m.y * inv, 0), 0)
        c = dr.sqrt(dr.maximum(1 - s * s, 0))
        m_a = d * s + vec_t(0, 0, 1) * c
        m_b = vec_t(0, 0, 1) * c - d * s
        return m_a, m_b, d, s, c, ctr

    @staticmethod
    def _trace(px, pz, vx, vz, s, c, wall):
        """First boundary crossed from ``(px, pz)`` along ``(vx, vz)``: ``(t, hit, ok)``,
        ``hit`` = 0 opening, 1 facet A, 2 facet B (``wall``: the facet the point is on).
        The groove is convex, so that is the nearest boundary line approached."""
        inf = dr.inf
        den_a = s * vx + c * vz
        den_b = -s * vx + c * vz
        t_a = dr.select((den_a < 0) & (wall != 1), dr.maximum(-(s * px + c * pz) / dr.minimum(den_a, -1e-30), 0), inf)
        t_b = dr.select((den_b < 0) & (wall != 2), dr.maximum(-(-s * px + c * pz) / dr.minimum(den_b, -1e-30), 0), inf)
        t_o = dr.select(vz > 0, dr.maximum((s - pz) / dr.maximum(vz, 1e-30), 0), inf)
        hit = dr.select(t_a < t_b, 1, 2)
        tw = dr.minimum(t_a, t_b)
        opening = t_o <= tw
        u_t = type(wall)
        return dr.select(opening, t_o, tw), dr.select(opening, u_t(0), u_t(hit)), \
            dr.isfinite(dr.minimum(t_o, tw))

    def _start(self, wi, key):
        t = float_t(wi)
        vec_t = type(wi)
        u_t = dr.uint32_array_t(t)
        n = dr.width(wi)
        ctr = dr.zeros(u_t, n)
        m_a, m_b, d, s, c, ctr = self._groove(key, ctr, t, vec_t)
        u, ctr = uniform_at(key, ctr, t)
        px = (2 * u - 1) * c
        pz = s + 0 * px
        return m_a, m_b, d, s, c, px, pz, ctr

    def _walk_sample(self, wi, key):
        """One walk in a groove from the detached ``wi`` (AD suspended): ``(wo, weight,
        order)``; escapes right after a specular event at order ≥ 2 get weight 0 (class doc)."""
        t, spec_t, u_t = self._types(wi)
        n = dr.width(wi)
        kmax = u_t(self.max_bounces)
        model = self.model
        m_a, m_b, d, s, c, px, pz, ctr = self._start(wi, key)
        v = -wi
        wall = dr.zeros(u_t, n)
        weight = dr.full(spec_t, 1, n)
        alive = wi.z > 0
        out_w = dr.zeros(spec_t, n)
        out_o = type(wi)(0, 0, 1) + 0 * wi
        order = dr.zeros(u_t, n)
        last_spec = dr.zeros(dr.mask_t(t), n)
        prev_spec = dr.zeros(dr.mask_t(t), n)
        k = dr.zeros(u_t, n)

        def cond(px, pz, v, wall, weight, alive, out_w, out_o, order, last_spec, prev_spec, ctr, k):
            return alive & (k <= kmax)

        def body(px, pz, v, wall, weight, alive, out_w, out_o, order, last_spec, prev_spec, ctr, k):
            vx = dr.dot(v, d)
            tt, hit, ok = self._trace(px, pz, vx, v.z, s, c, wall)
            esc = alive & ok & (hit == 0)
            keep = esc & ~(last_spec & prev_spec & (k >= 2))
            out_w = dr.select(keep, weight, out_w)
            out_o = dr.select(esc, v, out_o)
            order = dr.select(esc, k, order)
            alive = alive & ok & (hit != 0)
            px, pz = px + tt * vx, pz + tt * v.z
            m = dr.select(hit == 1, m_a, m_b)
            o, spec, weight, ctr = scatter(model, -v, m, weight, key, ctr, t)
            v = dr.select(alive, o, v)
            wall = dr.select(alive, hit, wall)
            prev_spec = last_spec
            last_spec = spec
            alive = alive & dr.isfinite(px) & dr.isfinite(v.z)
            return px, pz, v, wall, weight, alive, out_w, out_o, order, last_spec, prev_spec, ctr, k + 1

        state = self._loop((px, pz, v, wall, weight, alive, out_w, out_o, order, last_spec, prev_spec,
                            ctr, k),
                           cond, body, "vgroove_sample")
        return state[7], state[6], state[8]

    def _walk_eval(self, wi, wo, key, kmin, kmax):
        """The body-connected NEE estimate (class doc) for the detached ``wi``, ``wo``
        (AD suspended), orders in ``[kmin, kmax]``."""
        t, spec_t, u_t = self._types(wi)
        model = self.model
        n = max(dr.width(wi), dr.width(wo))
        wi, wo = wi + 0 * wo, wo + 0 * wi
        m_a, m_b, d, s, c, px, pz, ctr = self._start(wi, key)
        wox = dr.dot(wo, d)
        v = -wi
        wall = dr.zeros(u_t, n)
        weight = dr.full(spec_t, 1, n)
        alive = (wi.z > 0) & (wo.z > 0)
        total = dr.zeros(spec_t, n)
        k = dr.zeros(u_t, n)

        def cond(px, pz, v, wall, weight, alive, total, ctr, k):
            return alive & (k < kmax)

        def body(px, pz, v, wall, weight, alive, total, ctr, k):
            vx = dr.dot(v, d)
            tt, hit, ok = self._trace(px, pz, vx, v.z, s, c, wall)
            alive = alive & ok & (hit != 0)
            px, pz = px + tt * vx, pz + tt * v.z
            m = dr.select(hit == 1, m_a, m_b)
            omega = -v
            # next event: the body lobe of this facet towards wo, if the opening is visible
            _, hit_o, ok_o = self._trace(px, pz, wox, wo.z, s, c, hit)
            nee = weight * facet_body(model, omega, wo, m)
            use = alive & ok_o & (hit_o == 0) & (k + 1 >= kmin) & dr.isfinite(nee)
            total = total + dr.select(use, nee, 0)
            # ... and through one specular reflection on the other facet (reflections
            # preserve solid angle): body towards o1 = (I − 2 m mᵀ) wo, then F
            other = dr.select(hit == 1, u_t(2), u_t(1))
            m_o = dr.select(hit == 1, m_b, m_a)
            c_wo = dr.dot(wo, m_o)
            o1 = wo - 2 * c_wo * m_o                  # Householder: reflecting o1 on m_o gives wo
            o1x = dr.dot(o1, d)
            t1, hit1, ok1 = self._trace(px, pz, o1x, o1.z, s, c, hit)
            _, hit2, ok2 = self._trace(px + t1 * o1x, pz + t1 * o1.z, wox, wo.z, s, c, hit1)
            chain = weight * facet_body(model, omega, o1, m) * fresnel_dielectric(c_wo, model.ni)
            use1 = alive & ok1 & ok2 & (hit1 == other) & (hit2 == 0) & (c_wo > 0) & \
                (k + 2 >= kmin) & (k + 2 <= kmax) & dr.isfinite(chain)
            total = total + dr.select(use1, chain, 0)
            o, _, weight, ctr = scatter(model, omega, m, weight, key, ctr, t)
            v = dr.select(alive, o, v)
            wall = dr.select(alive, hit, wall)
            alive = alive & dr.isfinite(px) & dr.isfinite(v.z)
            return px, pz, v, wall, weight, alive, total, ctr, k + 1

        state = self._loop((px, pz, v, wall, weight, alive, total, ctr, k), cond, body, "vgroove_eval")
        return state[6]

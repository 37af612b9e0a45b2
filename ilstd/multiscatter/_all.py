"""Multiple scattering between IL microfacets (issue 5).

Two tools:

1. :class:`RandomWalkIL`: the stochastic Smith random walk of Heitz, Hanika,
   d'Eon and Dachsbacher (2016) on an STD (or any
   :class:`~ilstd.distributions.MicrofacetDistribution`) microsurface with
   uniform heights ``C1(h) = clamp((h + 1)/2, 0, 1)`` and the IL microfacet
   phase function (formulas.md §8.3):

   - at a collision with incident direction ``ω = −w_r`` a facet ``m ~ D_ω`` is
     drawn; with probability ``F(ω·m)`` the ray reflects specularly (weight
     unchanged), otherwise it leaves cosine-distributed about ``m`` and the
     weight is multiplied by ``Kd T(o·m) / (ni² (1 − Kd r_i))``;
   - ``sample(wi, key)`` follows one walk and returns the escape direction and
     the throughput (exactly 1 for ``Kd = 1``, any ``ni``);
   - ``eval(wi, wo, key)`` is an unbiased estimate of ``f(wi, wo) cos θo`` by
     next-event estimation at every collision: ``weight · p(ω, wo) · G1(wo, h)``
     with ``p(ω, o) = F(ω·h) D_ω(h)/(4 ω·h) + f_b^μ(ω, o, m) ⟨o, m⟩⁺`` evaluated with
     the facet ``m`` drawn for that collision (the same ``m`` then continues the
     walk, which keeps both estimators unbiased and saves one VNDF inversion).
     ``min_order=2`` drops the first collision, so that ``single + multiple``
     can use ilstd's deterministic single-scattering IL BSDF for order 1.

   Everything is vectorised with masks over a fixed, unrolled Python loop of
   ``max_bounces`` collisions (no symbolic loops: they break reverse-mode AD in
   Mitsuba's PRB, mitsuba-notes G8).  The random numbers come from a
   counter-based hash (:mod:`ilstd._rng`) keyed from the sample numbers or from
   the bits of ``(wi, wo)``.

2. :class:`EnergyCompensation`: a deterministic, differentiable Kulla–Conty
   style lobe built from ilstd's own single-scattering albedo ``E(μ)``,
   tabulated by quadrature at a few ``μ`` nodes in Dr.Jit (with AD) and
   interpolated linearly between them (:func:`albedo_grid`):

       f_ms(i, o) = (1 − E₁(μi)) (1 − E₁(μo)) / (π (1 − E₁,avg)) · ρ_ms,
       ρ_ms = ρ̄² E₁,avg / (1 − ρ̄ (1 − E₁,avg)),
       ρ̄ = r_e + (1 − r_e) Kd (1 − r_i)/(1 − Kd r_i)

   where ``E₁`` is the single-scattering albedo of the *white* (``Kd = 1``)
   surface with the same σ, γ, ni (its facets are lossless, so everything it
   misses is multiple scattering) and ``ρ̄`` is the cosine-weighted average
   albedo of one IL facet.  For ``Kd = 1`` ``ρ_ms = 1`` and the total albedo is
   exactly ``E(μi) + (1 − E(μi)) = 1`` (up to the quadrature of ``E``).
   ``ρ_ms`` is Kulla & Conty's (2017) coloured-Fresnel factor with the facet
   albedo in place of the average Fresnel reflectance: a geometric series over
   bounces in which each bounce keeps ``ρ̄`` of the energy and a fraction
   ``E_avg`` escapes.
"""
from __future__ import annotations

import math

import drjit as dr

from .._numerics.arrays import float_t, tiny
from ._rng import hash_floats, uniform_at
from ..fresnel import diffuse_reflectance_external, fresnel_dielectric

__all__ = ["RandomWalkIL", "VGrooveWalkIL", "EnergyCompensation", "energy_compensation", "C1", "invC1",
           "gauss_legendre", "albedo_grid", "PluginMultiscatter", "plugin_options",
           "MULTISCATTER_OPTIONS"]


# ----------------------------------------------------------------- heights
def C1(h):
    """Uniform height CDF of Heitz et al. (2016): ``clamp((h + 1)/2, 0, 1)``."""
    return dr.clip(0.5 * (h + 1), 0, 1)


def invC1(u):
    """Its inverse ``clamp(2u − 1, −1, 1)``."""
    return dr.clip(2 * u - 1, -1, 1)


_H_START = 1.0 + (2 * 0.999 - 1)     # 1 + invC1(0.999), as in Heitz's code


def _frame(m):
    """Two unit tangents orthogonal to ``m`` (Duff et al. 2017), ``m.z > 0`` expected."""
    vec_t = type(m)
    sgn = dr.select(m.z >= 0, 1.0, -1.0)
    a = -1 / (sgn + m.z)
    b = m.x * m.y * a
    s = vec_t(1 + sgn * m.x * m.x * a, sgn * b, -sgn * m.x)
    t = vec_t(b, sgn + m.y * m.y * a, -m.y)
    return s, t


def _spec_type(model, t):
    kd = model.kd
    if dr.is_array_v(kd) and dr.depth_v(kd) > 1:
        return type(kd)
    return t


class RandomWalkIL:
    """Smith random walk on an IL microsurface (module docstring).

    **Arguments:**

    - ``model``: an :class:`~ilstd.il.InterfacedLambertian` (its distribution,
      ``ni``, ``kd`` and ``r_i`` are used; ``gaf`` and ``body_samples`` are not:
      the walk produces the height-correlated Smith masking by itself).
    - ``max_bounces``: collisions followed (paths still inside after that are
      dropped: a small, positive bias in the lost energy).
    - ``wavefront``: run the walk as an *evaluated* ``dr.while_loop`` (one
      kernel launch per bounce, only outside symbolic Mitsuba calls).  The
      default is a *symbolic* ``dr.while_loop``: one kernel whose size does not
      grow with ``max_bounces``, usable inside Mitsuba's ``sample``/``eval``.

    The walk is always detached from AD (a symbolic loop cannot carry
    reverse-mode derivatives inside Mitsuba's PRB, mitsuba-notes G8; and the
    derivative of a stochastic estimate with frozen paths is not the gradient
    of the BSDF anyway).  Use :class:`EnergyCompensation` for gradients.
    """

    def __init__(self, model, max_bounces=64, *, wavefront=False):
        if isinstance(max_bounces, bool) or not isinstance(max_bounces, int) or max_bounces < 1:
            raise ValueError(f"'max_bounces' must be a positive integer, got {max_bounces!r}")
        self.model = model
        self.max_bounces = max_bounces
        self.wavefront = wavefront

    # ------------------------------------------------------------ pieces
    def _height(self, wr, hr, u):
        """One free flight (formulas.md §8.2): ``(new height, escaped)``."""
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

    def _sample_facet(self, omega, u1, u2):
        arr2 = _array2_t(type(omega))
        m, _ = self.model.distribution.sample(omega, arr2(u1, u2), True)
        return m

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
        return spec + _facet_body(model, omega, wo, m)

    def _phase_sample(self, omega, m, u_choice, u1, u2):
        """``(o, is_specular, body weight factor)`` of the IL facet phase function."""
        return _facet_sample(self.model, omega, m, u_choice, u1, u2)

    def _loop(self, state, cond, body, name):
        mode = "evaluated" if self.wavefront else "symbolic"
        return dr.while_loop(state, cond, body, mode=mode, label=f"ilstd_{name}")

    # ------------------------------------------------------------ walks
    def sample(self, wi, key, *, return_order=False):
        """Follow one walk from ``wi`` (``wi.z > 0``).

        ``key``: a ``UInt32`` array (e.g. :func:`key_from_samples`).

        Returns ``(wo, weight)`` with ``wo`` the escape direction and ``weight``
        the path throughput (0 for paths still inside after ``max_bounces``);
        ``E[weight · g(wo)] = ∫ f(wi, wo) cos θo g(wo) dωo``.  With
        ``return_order=True`` also the number of collisions (``UInt32``).
        """
        t = float_t(wi)
        spec_t = _spec_type(self.model, t)
        u_t = dr.uint32_array_t(t)
        n = dr.width(wi)
        kmax = u_t(self.max_bounces)
        with dr.suspend_grad():
            wi = dr.detach(wi)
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
                u1, ctr = uniform_at(key, ctr, t)
                u2, ctr = uniform_at(key, ctr, t)
                m = self._sample_facet(omega, u1, u2)
                uc, ctr = uniform_at(key, ctr, t)
                u1, ctr = uniform_at(key, ctr, t)
                u2, ctr = uniform_at(key, ctr, t)
                o, spec, fac = self._phase_sample(omega, m, uc, u1, u2)
                weight = dr.select(spec, weight, weight * fac)
                wr = dr.select(alive, o, wr)
                alive = alive & dr.isfinite(hr) & dr.isfinite(wr.z)
                return wr, hr, weight, alive, out_w, out_o, order, ctr, k + 1

            state = self._loop((wr, hr, weight, alive, out_w, out_o, order, ctr, k), cond, body, "walk_sample")
            out_o, out_w, order = state[5], state[4], state[6]
            out_w = dr.select(dr.isfinite(out_w), out_w, 0)
        if return_order:
            return out_o, out_w, order
        return out_o, out_w

    def eval(self, wi, wo, key=None, *, min_order=1, max_order=None):
        """Unbiased estimate of ``f(wi, wo) cos θo`` by NEE at every collision (detached).

        - ``key``: ``UInt32`` array; default :func:`key_from_directions` (``wi``, ``wo``).
        - ``min_order`` / ``max_order``: keep only scattering orders in that
          range (``min_order=2``: the multiple-scattering part alone).
        """
        t = float_t(wi)
        spec_t = _spec_type(self.model, t)
        u_t = dr.uint32_array_t(t)
        if key is None:
            key = key_from_directions(wi, wo)
        max_order = self.max_bounces if max_order is None else min(max_order, self.max_bounces)
        dist = self.model.distribution
        n = max(dr.width(wi), dr.width(wo))
        kmax, kmin = u_t(max_order), u_t(min_order)
        with dr.suspend_grad():
            wi, wo = dr.detach(wi), dr.detach(wo)
            lam_o = dist.smith_lambda(wo)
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
                u1, ctr = uniform_at(key, ctr, t)
                u2, ctr = uniform_at(key, ctr, t)
                m = self._sample_facet(omega, u1, u2)
                nee = weight * self._phase_eval(omega, wo, m) * self._masking_at(wo, hr, lam_o)
                total = total + dr.select(alive & (k + 1 >= kmin) & dr.isfinite(nee), nee, 0)
                uc, ctr = uniform_at(key, ctr, t)
                u1, ctr = uniform_at(key, ctr, t)
                u2, ctr = uniform_at(key, ctr, t)
                o, spec, fac = self._phase_sample(omega, m, uc, u1, u2)
                weight = dr.select(spec, weight, weight * fac)
                wr = dr.select(alive, o, wr)
                alive = alive & dr.isfinite(hr) & dr.isfinite(wr.z)
                return wr, hr, weight, alive, total, ctr, k + 1

            state = self._loop((wr, hr, weight, alive, total, ctr, k), cond, body, "walk_eval")
        return state[4]


class VGrooveWalkIL:
    """Multiple bounces inside symmetric V-grooves (Torrance–Sparrow V-cavities) with IL facets.

    Meneveaux et al. (2017), cited by the seed (§3), handle the inter-reflections
    of IL microfacets in V-cavities; their formulas were not available
    (formulas.md §8.4), so this is a derivation of the same geometry, evaluated
    by Monte Carlo:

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

    Arguments as for :class:`RandomWalkIL`.
    """

    def __init__(self, model, max_bounces=64, *, wavefront=False):
        if isinstance(max_bounces, bool) or not isinstance(max_bounces, int) or max_bounces < 1:
            raise ValueError(f"'max_bounces' must be a positive integer, got {max_bounces!r}")
        self.model = model
        self.max_bounces = max_bounces
        self.wavefront = wavefront

    def _loop(self, state, cond, body, name):
        mode = "evaluated" if self.wavefront else "symbolic"
        return dr.while_loop(state, cond, body, mode=mode, label=f"ilstd_{name}")

    def _groove(self, key, ctr, t, vec_t):
        """Groove of the walk: ``(mA, mB, d, s, c, ctr)``."""
        u1, ctr = uniform_at(key, ctr, t)
        u2, ctr = uniform_at(key, ctr, t)
        arr2 = _array2_t(vec_t)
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

    def sample(self, wi, key, *, return_order=False):
        """One walk in a groove: ``(wo, weight)`` as :meth:`RandomWalkIL.sample`
        (escapes right after a specular event at order ≥ 2 get weight 0, see the class doc)."""
        t = float_t(wi)
        spec_t = _spec_type(self.model, t)
        u_t = dr.uint32_array_t(t)
        n = dr.width(wi)
        kmax = u_t(self.max_bounces)
        model = self.model
        with dr.suspend_grad():
            wi = dr.detach(wi)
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
                uc, ctr = uniform_at(key, ctr, t)
                u1, ctr = uniform_at(key, ctr, t)
                u2, ctr = uniform_at(key, ctr, t)
                o, spec, fac = _facet_sample(model, -v, m, uc, u1, u2)
                weight = dr.select(spec, weight, weight * fac)
                v = dr.select(alive, o, v)
                wall = dr.select(alive, hit, wall)
                prev_spec = last_spec
                last_spec = spec
                alive = alive & dr.isfinite(px) & dr.isfinite(v.z)
                return px, pz, v, wall, weight, alive, out_w, out_o, order, last_spec, prev_spec, ctr, k + 1

            state = self._loop((px, pz, v, wall, weight, alive, out_w, out_o, order, last_spec, prev_spec,
                                ctr, k),
                               cond, body, "vgroove_sample")
            out_w, out_o, order = state[6], state[7], state[8]
            out_w = dr.select(dr.isfinite(out_w), out_w, 0)
        if return_order:
            return out_o, out_w, order
        return out_o, out_w

    def eval(self, wi, wo, key=None, *, min_order=1, max_order=None):
        """Estimate of the body-connected part of ``f(wi, wo) cos θo`` (class doc), detached."""
        t = float_t(wi)
        spec_t = _spec_type(self.model, t)
        u_t = dr.uint32_array_t(t)
        if key is None:
            key = key_from_directions(wi, wo)
        max_order = self.max_bounces if max_order is None else min(max_order, self.max_bounces)
        kmax, kmin = u_t(max_order), u_t(min_order)
        model = self.model
        n = max(dr.width(wi), dr.width(wo))
        with dr.suspend_grad():
            wi, wo = dr.detach(wi) + 0 * wo, dr.detach(wo) + 0 * wi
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
                nee = weight * _facet_body(model, omega, wo, m)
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
                chain = weight * _facet_body(model, omega, o1, m) * fresnel_dielectric(c_wo, model.ni)
                use1 = alive & ok1 & ok2 & (hit1 == other) & (hit2 == 0) & (c_wo > 0) & \
                    (k + 2 >= kmin) & (k + 2 <= kmax) & dr.isfinite(chain)
                total = total + dr.select(use1, chain, 0)
                uc, ctr = uniform_at(key, ctr, t)
                u1, ctr = uniform_at(key, ctr, t)
                u2, ctr = uniform_at(key, ctr, t)
                o, spec, fac = _facet_sample(model, omega, m, uc, u1, u2)
                weight = dr.select(spec, weight, weight * fac)
                v = dr.select(alive, o, v)
                wall = dr.select(alive, hit, wall)
                alive = alive & dr.isfinite(px) & dr.isfinite(v.z)
                return px, pz, v, wall, weight, alive, total, ctr, k + 1

            state = self._loop((px, pz, v, wall, weight, alive, total, ctr, k), cond, body, "vgroove_eval")
        return state[6]


def _facet_body(model, omega, wo, m):
    """``f_b^μ(ω, wo, m) ⟨wo, m⟩⁺`` of one IL facet (formulas.md §7.1)."""
    c_om = dr.dot(wo, m)
    c_wm = dr.dot(omega, m)
    body = (1 - fresnel_dielectric(c_wm, model.ni)) * (1 - fresnel_dielectric(c_om, model.ni)) * \
        dr.maximum(c_om, 0)
    return model.body_factor() * dr.select((c_om > 0) & (c_wm > 0), body, 0)


def _facet_sample(model, omega, m, u_choice, u1, u2):
    """Scatter ``ω`` at the facet ``m`` (formulas.md §8.3): specular with
    probability ``F(ω·m)``, else cosine about ``m`` with the weight factor
    ``Kd T(o·m) / (ni² (1 − Kd r_i))``.  Returns ``(o, is_specular, factor)``."""
    c_wm = dr.dot(omega, m)
    f = fresnel_dielectric(c_wm, model.ni)
    spec = u_choice < f
    o_spec = 2 * c_wm * m - omega
    r = dr.sqrt(u1)
    s, c = dr.sincos(2 * math.pi * u2)
    tx, ty = _frame(m)
    o_body = dr.normalize(tx * (r * c) + ty * (r * s) + m * dr.sqrt(dr.maximum(1 - u1, 0)))
    c_om = dr.maximum(dr.dot(o_body, m), 0)
    fac_body = (math.pi * model.body_factor()) * (1 - fresnel_dielectric(c_om, model.ni))
    o = dr.select(spec, o_spec, o_body)
    return o, spec, fac_body


def _array2_t(vec3_t):
    """The 2-vector type matching a 3-vector type."""
    f = dr.value_t(vec3_t)
    mod = __import__(f.__module__, fromlist=["Array2f"])
    return getattr(mod, "Array2f64" if dr.type_v(f) == dr.VarType.Float64 else "Array2f")


def key_from_samples(sample1, sample2, seed=0):
    """``UInt32`` walk key from Mitsuba's ``sample1`` (Float) and ``sample2`` (Point2f)."""
    return hash_floats(sample1, sample2.x, sample2.y, seed=seed)


def key_from_directions(wi, wo, seed=1):
    """``UInt32`` key from the bits of ``(wi, wo)``: deterministic per direction pair."""
    return hash_floats(wi.x, wi.y, wi.z, wo.x, wo.y, wo.z, seed=seed)


# ------------------------------------------------------- energy compensation
def gauss_legendre(n, a=0.0, b=1.0):
    """Gauss–Legendre nodes and weights on ``[a, b]`` (Python floats)."""
    import numpy as np
    x, w = np.polynomial.legendre.leggauss(n)
    x = 0.5 * (b - a) * x + 0.5 * (b + a)
    w = 0.5 * (b - a) * w
    return [float(v) for v in x], [float(v) for v in w]


#: First node of the albedo table: θ = 0.81°.  The IL kernels' σ-derivative is NaN
#: for float32 ``μ ≥ 0.99999`` (θ ≲ 0.26°); above this node the table is held constant
#: (at γ = 1.6 that underestimates E(1) by 0.9 %, at γ ≥ 2 by < 0.1 %).
_MU_TOP = 0.9999
#: Grazing incidences (degrees) added to the albedo table of :func:`albedo_grid`.
_GRAZING_NODES_DEG = (75.0, 78.0, 81.0, 84.0, 86.0, 88.0, 89.5)


def albedo_grid(n=12):
    """Nodes ``μ_j`` (decreasing) of the albedo table and the weights of ``E_avg``.

    ``μ_0 = 0.9999`` and ``μ_j = 1 − (j/n)⁴`` for ``2 ≤ j < n`` put nodes close to normal incidence,
    where the single-scattering albedo of heavy-tailed STDs (γ < 2) has a cusp
    (at γ = 1.6 it rises by 3 % between θ = 3° and 0°); the cosines of
    ``_GRAZING_NODES_DEG`` resolve the fall towards grazing.  ``E(μ)`` is
    interpolated linearly in μ and held constant outside the nodes.  The
    weights ``c_j`` give ``E_avg = ∫₀¹ 2 μ E(μ) dμ = Σ c_j E_j`` *exactly* for
    that interpolant, which keeps Kulla–Conty's lobe energy-exact.
    """
    mus = [_MU_TOP] + [1 - (j / n) ** 4 for j in range(2, n)]
    mus = [m for m in mus if m > math.cos(math.radians(_GRAZING_NODES_DEG[0])) + 1e-3]
    mus += [math.cos(math.radians(t)) for t in _GRAZING_NODES_DEG]
    c = [0.0] * len(mus)
    for j in range(len(mus) - 1):
        a, b = mus[j + 1], mus[j]                 # segment [a, b]; E linear from E_{j+1} to E_j
        # ∫_a^b 2μ (E_{j+1} (b − μ) + E_j (μ − a)) / (b − a) dμ
        c[j] += (2 * b ** 3 / 3 - a * b * b + a ** 3 / 3) / (b - a)
        c[j + 1] += (b * b * b / 3 - b * a * a + 2 * a ** 3 / 3) / (b - a)
    c[-1] += mus[-1] ** 2                         # constant below the last node
    c[0] += 1 - mus[0] ** 2                       # and above the first
    return mus, c


class EnergyCompensation:
    """Deterministic Kulla–Conty multiple-scattering lobe for an IL model (module docstring).

    **Arguments:**

    - ``model``: the :class:`~ilstd.il.InterfacedLambertian` of the single
      scattering (its σ, γ, ni, gaf and body_samples define ``E₁``; σ and γ must
      be uniform: one value, a Python float or a width-1 array).
    - ``n_mu``: near-normal nodes of the albedo table in ``μ = cos θ``
      (:func:`albedo_grid`; 7 grazing nodes are added; linear interpolation).
    - ``n_spec``: nodes per dimension of the specular albedo (visible normals of
      ``wi``, a product Gauss–Legendre rule in the sample square).
    - ``n_body``: nodes per dimension of the body albedo (Gauss–Legendre in
      ``μo`` ∈ [0, 1] and ``φo`` ∈ [0, π], mirrored).

    The table is computed in Dr.Jit when the object is built, with AD through
    σ, γ and ni (the visible-normal nodes move with the parameters), so
    gradients of :meth:`eval` are exact derivatives of the deterministic lobe.
    """

    def __init__(self, model, *, n_mu=12, n_spec=24, n_body=12):
        from ..il import InterfacedLambertian
        self.model = model
        self.white = InterfacedLambertian(model.distribution, model.ni, 1.0, gaf=model.gaf,
                                          body_samples=model.body_samples, r_i=model.r_i,
                                          validate=False)
        self.mu_nodes, self.avg_weights = albedo_grid(n_mu)
        self.n_spec, self.n_body = n_spec, n_body
        self._table = None

    # ------------------------------------------------------------ table
    def _types(self):
        d = self.model.distribution
        for p in (d.sigma_u, getattr(d, "gamma", None), self.model.ni):
            if dr.is_array_v(p):
                t = type(p)
                mod = __import__(t.__module__, fromlist=["Array3f"])
                v3 = getattr(mod, "Array3f64" if dr.type_v(t) == dr.VarType.Float64 else "Array3f")
                return t, v3
        import drjit.llvm.ad as m
        return m.Float, m.Array3f

    def single_albedo(self, model, mu, *, n_spec=None, n_body=None):
        """Single-scattering directional albedo of ``model`` at the Python cosines ``mu``.

        Returns a list of width-1 arrays, one per ``mu`` (RGB if ``model.kd`` is).
        """
        t, v3 = self._types()
        dist = model.distribution
        n_mu = len(mu)
        n_spec = self.n_spec if n_spec is None else n_spec
        n_body = self.n_body if n_body is None else n_body
        # --- specular: visible normals of wi at product Gauss nodes
        gx, gw = gauss_legendre(n_spec)
        ns = n_spec * n_spec
        import numpy as np
        mu_arr = np.repeat(np.asarray(mu, dtype=np.float64), ns)
        u1 = np.tile(np.repeat(gx, n_spec), n_mu)
        u2 = np.tile(np.tile(gx, n_spec), n_mu)
        ww = np.tile(np.outer(gw, gw).ravel(), n_mu)
        ci = t(mu_arr)
        wi = v3(dr.sqrt(dr.maximum(1 - ci * ci, 0)), 0, ci)
        arr2 = _array2_t(v3)
        h, _ = dist.sample(wi, arr2(t(u1), t(u2)), True)
        c_ih = dr.dot(wi, h)
        o = 2 * c_ih * h - wi
        f = fresnel_dielectric(c_ih, model.ni)
        g = model._masking(wi, o, h)
        spec = f * g * dist.projected_area(wi) / dr.maximum(ci, tiny(t))
        spec = dr.select(o.z > 0, spec, 0) * t(ww)
        # --- body: Gauss-Legendre over (mu_o, phi_o)
        bx, bw = gauss_legendre(n_body)
        px, pw = gauss_legendre(n_body, 0.0, math.pi)
        nb = n_body * n_body
        mu_b = np.repeat(np.asarray(mu, dtype=np.float64), nb)
        mo = np.tile(np.repeat(bx, n_body), n_mu)
        ph = np.tile(np.tile(px, n_body), n_mu)
        wb = np.tile(np.outer(bw, pw).ravel(), n_mu) * 2.0
        cib = t(mu_b)
        wib = v3(dr.sqrt(dr.maximum(1 - cib * cib, 0)), 0, cib)
        co = t(mo)
        so = dr.sqrt(dr.maximum(1 - co * co, 0))
        wo = v3(so * t(np.cos(ph)), so * t(np.sin(ph)), co)
        body = model.body(wib, wo) * co * t(wb)
        # per-μ sums as separate width-1 arrays (a list): block_reduce/gather are
        # avoided because their reverse-mode derivative was pathologically slow here
        out = []
        for j in range(n_mu):
            sj = dr.sum(dr.gather(type(spec), spec, dr.arange(dr.uint32_array_t(t), j * ns, (j + 1) * ns)))
            bj = dr.sum(dr.gather(type(body), body, dr.arange(dr.uint32_array_t(t), j * nb, (j + 1) * nb)))
            out.append(sj + bj)
        return out

    def table(self):
        """``(E₁ at the μ nodes, E₁,avg)`` (cached)."""
        if self._table is None:
            # clipped to [0, 1] *before* E_avg, so that E_avg is the exact mean of the
            # interpolant that eval uses (a node at 1.002 from quadrature error would
            # otherwise break the energy balance when 1 − E_avg is small)
            e = [dr.clip(ej, 0, 1) for ej in self.single_albedo(self.white, self.mu_nodes)]
            e_avg = 0
            for ej, cj in zip(e, self.avg_weights):
                e_avg = e_avg + cj * ej
            self._table = (e, e_avg)
        return self._table

    def E1(self, mu):
        """White single-scattering albedo ``E₁(μ)`` interpolated at an array ``mu``."""
        e, _ = self.table()
        xs = self.mu_nodes
        res = e[-1]
        for j in range(len(xs) - 1):           # piecewise linear in μ (xs decreasing)
            res = res + (e[j] - e[j + 1]) * dr.clip((mu - xs[j + 1]) * (1 / (xs[j] - xs[j + 1])), 0, 1)
        return dr.clip(res, 0, 1)

    def rho_ms(self, kd=None):
        """Coloured factor ``ρ̄² E_avg / (1 − ρ̄ (1 − E_avg))`` (1 for ``Kd = 1``).

        ``kd`` overrides the model's albedo (e.g. a texture value per lane)."""
        model = self.model
        kd = model.kd if kd is None else kd
        _, e_avg = self.table()
        r_e = diffuse_reflectance_external(model.ni)
        kk = kd * (1 - model.r_i) / (1 - kd * model.r_i)
        rho = r_e + (1 - r_e) * kk
        return rho * rho * e_avg / (1 - rho * (1 - e_avg))

    def eval(self, wi, wo, kd=None):
        """``f_ms(wi, wo) · cos θo`` (zero below the horizon); ``kd`` as in :meth:`rho_ms`."""
        _, e_avg = self.table()
        ci, co = wi.z, wo.z
        val = (1 - self.E1(ci)) * (1 - self.E1(co)) / (math.pi * dr.maximum(1 - e_avg, 1e-6)) * co
        return dr.select((ci > 0) & (co > 0), val * self.rho_ms(kd), 0)

    def albedo(self, mu, kd=None):
        """Directional albedo of ``f_ms`` alone: ``(1 − E₁(μ)) ρ_ms`` (exact for the GL table)."""
        return (1 - self.E1(mu)) * self.rho_ms(kd)


def energy_compensation(sigma, gamma, ni, kd, wi, wo, **kw):
    """Functional form of :class:`EnergyCompensation` for the STD: ``f_ms · cos θo``."""
    from ..distributions import STD
    from ..il import InterfacedLambertian
    model = InterfacedLambertian(STD(sigma, gamma, validate=False), ni, kd, validate=False)
    return EnergyCompensation(model, **kw).eval(wi, wo)


# ------------------------------------------------------------ plugin options
#: Values of the plugin option ``multiscatter``.
MULTISCATTER_OPTIONS = ("none", "walk", "compensate")
#: Plugin property names read by :func:`plugin_options`.
PLUGIN_KEYS = frozenset({"multiscatter", "max_bounces"})
#: Default ``max_bounces``: γ = 1.6, σ = 1 loses 8.6 % of the paths after 16
#: collisions and 0.08 % after 64 (tests/test_multiscatter.py).
DEFAULT_MAX_BOUNCES = 64


def plugin_options(props, *, textured=False, gaf="smith"):
    """Read and check ``multiscatter`` and ``max_bounces`` from Mitsuba ``props``.

    Returns ``None`` for ``multiscatter='none'`` (single scattering), else a
    :class:`PluginMultiscatter`.  ``textured``: σ or γ is a texture (not
    supported by ``'compensate'``, whose table is built per parameter set).
    Raises ``ValueError`` with the allowed values for bad input.
    """
    mode = props.get("multiscatter", "none") if "multiscatter" in props else "none"
    if not isinstance(mode, str) or mode not in MULTISCATTER_OPTIONS:
        raise ValueError(f"ilstd: 'multiscatter' must be one of {MULTISCATTER_OPTIONS}, got {mode!r}")
    bounces = props.get("max_bounces", DEFAULT_MAX_BOUNCES) if "max_bounces" in props \
        else DEFAULT_MAX_BOUNCES
    if isinstance(bounces, bool) or not isinstance(bounces, int) or not 1 <= bounces <= 4096:
        raise ValueError(f"ilstd: 'max_bounces' must be an integer in [1, 4096], got {bounces!r}")
    if mode == "none":
        return None
    import mitsuba as mi
    if not dr.is_jit_v(mi.Float):
        raise ValueError(f"ilstd: multiscatter={mode!r} needs a JIT variant (llvm_* or cuda_*), "
                         f"not {mi.variant()!r}")
    if mode == "compensate" and textured:
        raise ValueError("ilstd: multiscatter='compensate' needs uniform 'sigma' and 'gamma' "
                         "(its albedo table is built per parameter set); use 'walk' with textures")
    return PluginMultiscatter(mode, bounces, gaf)


class PluginMultiscatter:
    """The multiple-scattering part of the ``ilstd`` plugin (what ``bsdf.py`` calls).

    - ``'walk'``: ``eval`` adds the orders ≥ 2 of the random walk
      (:class:`RandomWalkIL`, or :class:`VGrooveWalkIL` for ``gaf='vcavity'``)
      to the deterministic single scattering: an unbiased *stochastic*
      estimate, keyed from the bits of ``(wi, wo, si.p)`` (the same query
      gives the same value).  ``sample`` follows one full walk keyed from
      ``(sample1, sample2)``; its weight is the path throughput (mean ≤ 1).
      ``pdf`` stays the single-scattering mixture pdf: a *proxy* density used
      consistently by both MIS strategies, so MIS weights still sum to one and
      the estimator stays unbiased (only less efficient than with the walk's
      true, unknown density).  Derivatives: the walk is detached, so gradients
      see only the single-scattering part, and ``weight ≠ eval/pdf`` per sample
      (PRB's assumption), so PRB gradients are biased in this mode.
    - ``'compensate'``: ``eval`` adds the deterministic, differentiable lobe of
      :class:`EnergyCompensation` (built in ``update`` with AD through σ, γ,
      ni; Kd enters per lane); ``sample``/``pdf`` are the single-scattering ones
      (their cosine lobe covers the compensation lobe), weight = eval/pdf.

    The multiple-scattering light is added only when both lobes are enabled
    in the BSDF context (all of Mitsuba's integrators do so).
    """

    def __init__(self, mode, max_bounces, gaf="smith"):
        self.mode = mode
        self.max_bounces = max_bounces
        self.gaf = gaf
        self.compensation = None

    def __repr__(self):
        return f"PluginMultiscatter({self.mode!r}, max_bounces={self.max_bounces})"

    @property
    def samples(self):
        """True when ``sample`` must follow the walk (mode ``'walk'``)."""
        return self.mode == "walk"

    def update(self, dist, ni, r_i, gaf, body_samples):
        """Rebuild the compensation table (``'compensate'``, uniform σ and γ)."""
        if self.mode != "compensate":
            return
        from ..il import InterfacedLambertian
        white = InterfacedLambertian(dist, ni, 1.0, gaf=gaf, body_samples=body_samples,
                                     r_i=r_i, validate=False)
        ec = EnergyCompensation(white)
        e, e_avg = ec.table()
        dr.make_opaque(*e, e_avg)
        self.compensation = ec

    def walk(self, model):
        """The walk for ``model``: :class:`VGrooveWalkIL` for ``gaf='vcavity'``, else :class:`RandomWalkIL`."""
        if self.gaf == "vcavity":
            return VGrooveWalkIL(model, self.max_bounces)
        return RandomWalkIL(model, self.max_bounces)

    def eval(self, model, si, wo):
        """The multiple-scattering ``f_ms · cos θo`` to add to the single scattering."""
        wi = si.wi
        if self.mode == "compensate":
            return self.compensation.eval(wi, wo, kd=model.kd)
        key = hash_floats(wi.x, wi.y, wi.z, wo.x, wo.y, wo.z, si.p.x, si.p.y, si.p.z, seed=1)
        return self.walk(model).eval(wi, wo, key, min_order=2)

    def sample(self, plugin, ctx, model, si, sample1, sample2, active):
        """``(BSDFSample3f, weight)`` of one walk (mode ``'walk'``), pdf = ``plugin.pdf``."""
        import mitsuba as mi
        wo, weight = self.walk(model).sample(si.wi, key_from_samples(sample1, sample2))
        active = mi.Bool(active) & (wo.z > 0)
        pdf = plugin.pdf(ctx, si, wo, active)
        active &= pdf > 0
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = wo
        bs.pdf = dr.select(active, pdf, 0.0)
        bs.eta = 1.0
        bs.sampled_component = mi.UInt32(1)
        bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
        return bs, dr.select(active, mi.Color3f(weight), 0.0)

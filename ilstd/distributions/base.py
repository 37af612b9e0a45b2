"""The shared machinery of every slope distribution.

The formulas are those of docs/theory/std.md (D, Λ), docs/theory/masking.md (G1, G2) and
docs/theory/sampling.md (sampling ``D cos θm`` and the visible normals).

A distribution is defined by a handful of one-dimensional pieces at *unit
roughness*: the log slope density ``log P22(r²)``, the projected-area excess
``A = cos θ · Λ`` and the radial inverse CDF for ``D(m) cos θm`` sampling, plus,
for visible-normal sampling, either the marginal slope CDF pieces ``F2``, ``J``,
``P2`` and the conditional slope quantile, or a closed-form sampler.  Roughness
and anisotropy enter once, here, by the linear slope stretch
``(x̃, ỹ) → (σu x̃, σv ỹ)`` (the design of Mitsuba's ``MicrofacetDistribution``
and of dj_brdf).

Conventions (docs/theory/conventions.md#frame, #slopes): local frame with the macro normal
``(0, 0, 1)``; ``wi``/``wo`` point away from the surface; slopes ``x̃ = −m_x/m_z``.
"""
from __future__ import annotations

import math

import drjit as dr

from .._numerics import fastmath as fm
from .._numerics.arrays import ArrayLike, as_type, float_t, is_double, log1p, replace_grad, tiny
from .._numerics.newton import NEWTON_STEPS, bracketed_step, implicit_step
from .._validate import check_range, check_sigma_pair, check_width

__all__ = ["MicrofacetDistribution"]


class MicrofacetDistribution:
    """Abstract isotropic or anisotropic microfacet distribution.

    Concrete subclasses (:class:`~ilstd.distributions.GGX`,
    :class:`~ilstd.distributions.Beckmann`, :class:`~ilstd.distributions.STD`)
    are final; they only provide the unit-roughness pieces named ``_log_p22``,
    ``_excess``, ``_sample_r2`` (or ``_sample_r``) and the visible-slope pieces.

    **Arguments:**

    - ``sigma``: roughness σ > 0, a Python float or a Dr.Jit array, or a pair
      ``(sigma_u, sigma_v)`` for anisotropy.
    - ``validate``: check the parameters (disable only for per-lane values inside
      a symbolic Mitsuba call, which were checked when the scene was loaded).
    """

    name: str = "abstract"

    def __init__(self, sigma: ArrayLike | tuple[ArrayLike, ArrayLike] = 0.3, *,
                 validate: bool = True) -> None:
        su, sv = check_sigma_pair(sigma)
        if validate:
            check_range("sigma_u" if su is not sv else "sigma", su, gt=0)
            if sv is not su:
                check_range("sigma_v", sv, gt=0)
            check_width(sigma_u=su, sigma_v=sv)
        self.sigma_u = su
        self.sigma_v = sv

    # ------------------------------------------------------------------ repr
    def _params_repr(self):
        if self.sigma_u is self.sigma_v:
            return f"sigma={_short(self.sigma_u)}"
        return f"sigma_u={_short(self.sigma_u)}, sigma_v={_short(self.sigma_v)}"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._params_repr()})"

    def is_anisotropic(self) -> bool:
        """True when ``sigma_u`` and ``sigma_v`` are distinct parameters."""
        return self.sigma_u is not self.sigma_v

    @property
    def tail_shape(self) -> ArrayLike:
        """The shape ``a`` of the radial tail of the slope distribution: the slope density
        falls off like that of a Student-t with ``2a + 1`` degrees of freedom,
        ``P22 ∝ (1 + r²/a)^(−(a + 1))`` (``a = γ − 1`` for STD, 1 for GGX, ``math.inf`` for
        Beckmann's Gaussian tail)."""
        raise NotImplementedError

    # ------------------------------------------------- unit-roughness pieces
    def _log_p22(self, r2):
        """log of the unit-roughness slope density at squared slope radius r²."""
        raise NotImplementedError

    def _log_p22_r(self, r):
        """``log P22`` at slope radius ``r`` (overflow-safe for huge ``r``)."""
        return self._log_p22(r * r)

    def _log_p22_log(self, log_r2):
        """``log P22`` from ``log r²`` (derivative-safe for slopes up to 1e30)."""
        return self._log_p22(dr.exp(dr.minimum(log_r2, 2 * math.log(_slope_max(float_t(log_r2))))))

    def _excess(self, c, s):
        """Projected-area excess ``A = cos θ · Λ`` at ``c = cos θ ≥ 0`` and stretched
        ``s = sqrt(σu² ωx² + σv² ωy²) ≥ 0`` (homogeneous of degree one)."""
        raise NotImplementedError

    def _excess_sq(self, c, s2):
        """:meth:`_excess` from ``s² = σu² ωx² + σv² ωy²`` (kernels that need only ``s²``
        override this and skip the square root)."""
        return self._excess(c, dr.sqrt(s2))

    def _sample_r2(self, u):
        """Squared unit-roughness slope radius with CDF ``u`` (radial inverse CDF)."""
        raise NotImplementedError

    def _marginal(self, x):
        """``(F2, J, P2)``: CDF, first moment and density of one slope coordinate."""
        raise NotImplementedError

    def _conditional_slope(self, x, u):
        """Second slope coordinate given the first, by inverse CDF of ``u``."""
        raise NotImplementedError

    # ------------------------------------------------------------ evaluation
    def _stretched_sin(self, v):
        return dr.sqrt(self._stretched_sin2(v))

    def _stretched_sin2(self, v):
        return dr.square(self.sigma_u * v.x) + dr.square(self.sigma_v * v.y)

    def eval(self, m: ArrayLike) -> ArrayLike:
        """The microfacet distribution ``D(m)`` (docs/theory/std.md#slope-density;
        Ribardière et al. 2017, Eq. 5 for STD).

        ``D(m) = P22(−m_x/(σu m_z), −m_y/(σv m_z)) / (σu σv m_z⁴)`` for ``m_z > 0``,
        evaluated in log space so that it stays finite (and consistent with what
        :meth:`sample` returns) down to ``m_z`` = 1e-30 (float32) / 1e-200 (float64).
        """
        return dr.select(m.z > 0, dr.exp(self._log_eval(m)), 0)

    def _log_eval(self, m):
        """``log D(m)`` for ``m_z > 0`` (``m_z`` floored at 1e-30 / 1e-200).

        Works with ``log r²`` = ``log((m_x/σu)² + (m_y/σv)²) − 2 log m_z``: the slope
        radius itself reaches 1e30 (float32) near the horizon, where the derivative
        of ``ρ/m_z`` would overflow.
        """
        t = float_t(m)
        log_cz = dr.log(dr.maximum(m.z, _mz_floor(t)))
        rho2 = dr.square(m.x / self.sigma_u) + dr.square(m.y / self.sigma_v)
        log_r2 = dr.log(dr.maximum(rho2, tiny(t))) - 2 * log_cz
        return self._log_p22_log(log_r2) - dr.log(self.sigma_u * self.sigma_v) - 4 * log_cz

    def projected_area(self, v: ArrayLike) -> ArrayLike:
        """Cross section ``σ_t(ω) = ∫ ⟨ω, m⟩⁺ D(m) dω_m`` for either hemisphere
        (docs/theory/std.md#smith-lambda)."""
        c = dr.abs(v.z)
        a = self._excess_sq(c, self._stretched_sin2(v))
        return dr.select(v.z > 0, c + a, a)

    def smith_lambda(self, v: ArrayLike) -> ArrayLike:
        """Smith's ``Λ(ω)`` (docs/theory/std.md#smith-lambda), with ``Λ(−ω) = −1 − Λ(ω)`` below the horizon."""
        t = float_t(v)
        c = dr.abs(v.z)
        lam = self._excess_sq(c, self._stretched_sin2(v)) / dr.maximum(c, tiny(t))
        return dr.select(v.z >= 0, lam, -1 - lam)

    def smith_g1(self, v: ArrayLike, m: ArrayLike) -> ArrayLike:
        """Smith masking ``G1(ω, m) = χ⁺(ω·m) / (1 + Λ(ω))`` (docs/theory/masking.md#smith-g1).

        As in Mitsuba, ``|cos θ|`` is used, and 0 is returned where ``ω·m`` and
        ``ω·n`` disagree in sign (the back of a facet is never visible).
        """
        t = float_t(v)
        c = dr.abs(v.z)
        g = c / dr.maximum(c + self._excess_sq(c, self._stretched_sin2(v)), tiny(t))
        return dr.select(dr.dot(v, m) * v.z > 0, g, 0)

    def G(self, wi: ArrayLike, wo: ArrayLike, m: ArrayLike, correlated: bool = True) -> ArrayLike:
        """Smith masking-shadowing ``G2(wi, wo, m)``.

        Height-correlated by default, ``1 / (1 + Λ(wi) + Λ(wo))``
        (docs/theory/masking.md#height-correlated-g2); separable ``G1(wi) G1(wo)`` with
        ``correlated=False`` (Mitsuba's ``G``; docs/theory/masking.md#separable-g2).
        """
        t = float_t(wi)
        ci, co = dr.abs(wi.z), dr.abs(wo.z)
        ai = self._excess_sq(ci, self._stretched_sin2(wi))
        ao = self._excess_sq(co, self._stretched_sin2(wo))
        if correlated:
            g = ci * co / dr.maximum(ci * co + ai * co + ao * ci, tiny(t))
        else:
            g = (ci / dr.maximum(ci + ai, tiny(t))) * (co / dr.maximum(co + ao, tiny(t)))
        vis = (dr.dot(wi, m) * wi.z > 0) & (dr.dot(wo, m) * wo.z > 0)
        return dr.select(vis, g, 0)

    def pdf(self, wi: ArrayLike, m: ArrayLike, visible: bool = True) -> ArrayLike:
        """Density of :meth:`sample` in solid angle of ``m``.

        ``visible=True``: ``D_wi(m) = ⟨wi, m⟩⁺ D(m) / σ_t(wi)``
        (docs/theory/sampling.md#visible-normals), valid for ``wi`` in either hemisphere.
        ``visible=False``: ``D(m) cos θm`` (docs/theory/sampling.md#sampling-d-cos).
        """
        if not visible:
            return self.eval(m) * dr.maximum(m.z, 0)
        return self._visible_pdf(wi, m, self.projected_area(wi))

    def _visible_pdf(self, wi, m, area, scale=1.0):
        """``⟨wi, m⟩⁺ D(m) / (σ_t · scale)`` given the projected area ``σ_t``.

        D/σ_t in log space: both underflow together for wi far below the horizon
        (σ_t ~ 1e-300), where the quotient's derivative would overflow.
        """
        t = float_t(m)
        dot = dr.dot(wi, m)
        ok = (m.z > 0) & (dot > 0) & (area > 0)
        log_q = self._log_eval(m) - fm.log(dr.maximum(area, tiny(t)))
        if not (isinstance(scale, float) and scale == 1.0):
            log_q = log_q - fm.log(scale)           # separately: area · scale may underflow
        return dr.select(ok, fm.exp(dr.minimum(log_q, _log_max(t))) * dot, 0)

    # -------------------------------------------------------------- sampling
    def sample(self, wi: ArrayLike, sample2: ArrayLike,
               visible: bool = True) -> tuple[ArrayLike, ArrayLike]:
        """Sample a microfacet normal; returns ``(m, pdf)`` with ``pdf = pdf(wi, m)``.

        ``visible=False`` inverts the radial CDF of ``D(m) cos θm`` in closed form
        (docs/theory/sampling.md#sampling-d-cos).  ``visible=True`` draws the visible normals
        of ``wi`` deterministically from ``sample2`` (docs/theory/sampling.md#visible-normals): stretch ``wi`` to unit
        roughness, draw the two slopes by inverse CDF, rotate and unstretch.
        Derivatives with respect to σ and γ flow through the sample position
        (reparameterisation by the implicit function theorem).

        Slopes are clamped to ``|x̃| ≤ 1e30`` (float32) / ``1e100`` (float64); the
        normal is built with a scaled normalisation, so ``m_z`` can be as small
        as ``1/slope`` without overflow.
        """
        t = float_t(wi, sample2)
        eps = 1e-300 if is_double(t) else 1e-30
        u1 = dr.clip(sample2.x, eps, 1)
        u2 = sample2.y
        if not visible:
            r = self._sample_r(u1)
            s, c = dr.sincos(2 * math.pi * u2)
            sx, sy = r * c * self.sigma_u, r * s * self.sigma_v
        else:
            # the stretched direction (σu wi.x, σv wi.y, wi.z), scaled by 1/max(σu, σv, 1) (a
            # width-1 factor) so that its squares cannot overflow: two rsqrt, no division
            k_s = dr.maximum(dr.maximum(self.sigma_u, self.sigma_v), 1)
            i_s = 1 / k_s
            wx, wy, wz = (self.sigma_u * i_s) * wi.x, (self.sigma_v * i_s) * wi.y, i_s * wi.z
            l2 = dr.fma(wx, wx, wy * wy)
            has_phi = l2 > 0
            inv_l = dr.rsqrt(dr.select(has_phi, l2, 1))
            n2 = dr.maximum(dr.fma(wz, wz, l2), tiny(t))
            inv_n = dr.rsqrt(n2)
            cos_s, sin_s = wz * inv_n, l2 * inv_l * inv_n
            norm = n2 * inv_n * k_s                      # |(σu wi.x, σv wi.y, wi.z)|
            cos_p = dr.select(has_phi, wx * inv_l, 1)
            sin_p = dr.select(has_phi, wy * inv_l, 0)
            xs, ys, area_u = self._sample_visible_slopes(cos_s, sin_s, u1, u2)
            sx = (cos_p * xs - sin_p * ys) * self.sigma_u
            sy = (sin_p * xs + cos_p * ys) * self.sigma_v
        vec_t = type(wi)
        k = dr.maximum(dr.maximum(dr.abs(sx), dr.abs(sy)), 1)
        ik = 1 / k
        m = dr.normalize(vec_t(-sx * ik, -sy * ik, ik))
        if not visible or area_u is None:
            return m, self.pdf(wi, m, visible)
        # pdf(wi, m) with σ_t(wi) = |wi_s| σ_t(unit-roughness direction) (homogeneous of
        # degree one), reusing the area of the inversion instead of a second Λ
        return m, self._visible_pdf(wi, m, area_u, norm)

    def _sample_r(self, u):
        """Unit-roughness slope radius with radial CDF ``u`` (clamped to finite)."""
        t = float_t(u)
        return dr.minimum(dr.sqrt(self._sample_r2(u)), _slope_max(t))

    def _visible_cdf_log(self, x, mu, log_phi):
        """``(log C(x), log C'(x))`` of the visible-slope CDF ``C = (μ F2 − J)/Φ``
        (docs/theory/sampling.md#first-slope)."""
        t = float_t(x)
        f2, j, p2 = self._marginal(x)
        log_c = dr.log(dr.maximum(mu * f2 - j, tiny(t))) - log_phi
        log_dc = dr.log(dr.maximum(mu - x, tiny(t))) + dr.log(dr.maximum(p2, tiny(t))) - log_phi
        return log_c, log_dc

    def _visible_setup(self, cos_s, sin_s):
        """``(μ, σ_t, log Φ)`` of the unit-roughness direction ``(sin_s, 0, cos_s)``
        (docs/theory/sampling.md#first-slope): ``μ = cot θ`` (clamped), its projected area ``σ_t = c⁺ + A`` and
        ``log Φ = log(σ_t/sin θ)``, the normalisation of the visible-slope CDF.

        float32 JIT arrays take ``log Φ`` as one logarithm of the quotient, ``μ`` and ``σ_t/sin θ``
        with one reciprocal of ``sin θ``: ``σ_t`` (floored at 1e-37) is at most ``1 + A`` of a
        unit-roughness direction and ``sin θ`` is floored at ``1/μ_max`` = 1e-15, so the quotient
        is a normal float32 (1e-37 to ~1e16); others take the difference of two logarithms."""
        return _visible_setup_of(self._excess, cos_s, sin_s)

    def _visible_first_slope(self, mu, log_phi, log_u, u1, cos_s, steps=None, start=None):
        """Detached ``ξ* = asinh x̃*`` solving ``log C(x̃) = log u`` (safeguarded Newton).

        ``start``: ``(ξ₀, steps, clamp)`` from :meth:`_visible_start`; with ``clamp`` a
        Newton step that leaves the bracket is clamped into it (a close start), else
        the bracket is bisected (the generic GGX-mapped start).
        """
        t = float_t(mu, log_u)
        xmax = _slope_max(t)
        with dr.suspend_grad():
            lo = -math.asinh(xmax) + 0 * mu
            if start is None:
                start = self._visible_start(mu, u1, log_u, cos_s, t)
            s0, n_steps, clamp = start
            if steps is not None:
                n_steps = steps
            if clamp and n_steps == 0:
                # a table start taken as the root: its upper bound x̃ ≤ μ is enforced on x̃
                # (by _sample_visible_slopes), which needs no asinh μ
                return dr.maximum(s0, lo)
            hi = dr.minimum(fm.asinh(mu), math.asinh(xmax))
            if clamp:
                s = dr.clip(s0, lo, hi)
            else:
                s = dr.clip(s0, lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))
            for _ in range(n_steps):
                f, df = self._visible_residual(s, mu, log_phi, log_u)
                if not clamp:
                    s, lo, hi = bracketed_step(s, f, df, lo, hi, tiny(t))
                    continue
                lo = dr.select(f < 0, s, lo)
                hi = dr.select(f >= 0, s, hi)
                s_new = s - f / dr.maximum(df, tiny(t))
                # A close start: keep it where the step leaves the bracket, or where
                # |f| is at the rounding level of log C (u → 1 at small θ, where
                # log C ≈ log u ≈ 0 is the difference of two O(log Φ) numbers).
                noise = (2.0 ** -21 if not is_double(t) else 1e-13) * (1 + dr.abs(log_phi))
                s = dr.select((s_new >= lo) & (s_new <= hi) & (dr.abs(f) > noise), s_new, s)
        return s

    def _visible_start(self, mu, u1, log_u, cos_s, t):
        """Newton's start for the first visible slope: ``(ξ₀, steps, clamp)``; by default
        :meth:`_visible_guess` of the closed-form GGX visible slope."""
        return _generic_visible_start(self._visible_guess, mu, u1, t), self._newton_steps(t), False

    def _sample_visible_slopes(self, cos_s, sin_s, u1, u2):
        """``(x̃, ỹ, σ_t)``: unit-roughness visible slopes for the direction
        ``(sin_s, 0, cos_s)`` (docs/theory/sampling.md#visible-normals), and its projected area computed on the way (reused
        by :meth:`sample` for the pdf; ``None`` from samplers that do not compute it).

        Default: invert ``C(x) = (μ F2(x) − J(x)) / Φ(μ)`` for the first slope by a
        safeguarded Newton iteration on ``log C − log u`` in ``ξ = asinh(x)``
        (power-law tails of ``C`` become linear there, and slopes up to the clamp
        are resolved in float32), then draw the second slope from its conditional
        distribution.
        """
        t = float_t(cos_s, u1)
        mu, area, log_phi = self._visible_setup(cos_s, sin_s)
        log_u = fm.log(u1)
        xi0 = self._visible_first_slope(mu, log_phi, log_u, u1, cos_s)
        xi = xi0
        if self._needs_grad():
            if dr.is_jit_v(t) and not dr.flag(dr.JitFlag.SymbolicScope):
                # evaluated with the sample: reverse mode reduces the adjoint of every
                # broadcast use of a width-1 parameter in a kernel of its own, and each would
                # otherwise repeat the whole (detached) Newton iteration
                dr.schedule(xi0)
            f, df = self._visible_residual(xi0, mu, log_phi, log_u)
            # where σ_t underflows (wi far below the horizon) the CDF is noise: no derivative
            xi = implicit_step(xi0, f, df, area > (1e-280 if is_double(t) else 1e-30))
        x = dr.minimum(_sinh_slope(xi), mu)         # x̃ ≤ μ: the facet faces wi
        return x, self._conditional_slope(x, u2), area

    def _newton_steps(self, t):
        """Newton steps of the first visible slope for array type ``t``."""
        return NEWTON_STEPS[is_double(t)]

    def _visible_residual(self, xi, mu, log_phi, log_u):
        """``(log C(x) − log u, d/dξ log C)`` at ``x = sinh ξ`` (docs/theory/sampling.md#first-slope):
        the Newton residual of :meth:`_sample_visible_slopes`, from :meth:`_visible_cdf_log`."""
        return _residual_from_cdf(lambda x: self._visible_cdf_log(x, mu, log_phi), xi, log_u)

    def _visible_guess(self, x_ggx):
        """Newton's starting point, from the GGX visible slope ``x_ggx`` of the same sample."""
        return x_ggx

    def _needs_grad(self):
        return any(dr.is_array_v(p) and dr.grad_enabled(p) for p in self._parameters())

    def _parameters(self):
        return (self.sigma_u, self.sigma_v)


def _visible_setup_of(excess, cos_s, sin_s):
    """``(μ, σ_t, log Φ)`` of the unit-roughness direction ``(sin_s, 0, cos_s)`` given its
    excess ``excess(c, s) = cos θ · Λ`` (see :meth:`MicrofacetDistribution._visible_setup`)."""
    t = float_t(cos_s, sin_s)
    mu_max = 1e150 if is_double(t) else 1e15
    sin_c = dr.maximum(sin_s, 1 / mu_max)
    fast = fm.fast_path(cos_s, sin_s)
    inv_s = 1 / sin_c if fast else None
    mu = dr.clip(cos_s * inv_s if fast else cos_s / sin_c, -mu_max, mu_max)
    c = dr.abs(cos_s)
    area = excess(c, sin_s)
    area = dr.select(cos_s > 0, c + area, area)
    if fast:
        log_phi = fm.log(dr.maximum(area, tiny(t)) * inv_s)
    else:
        log_phi = fm.log(dr.maximum(area, tiny(t))) - fm.log(sin_c)
    return mu, area, log_phi


def _residual_from_cdf(cdf_log, xi, log_u):
    """``(log C(x) − log u, d/dξ log C)`` at ``x = sinh ξ`` from ``cdf_log(x) = (log C, log C')``:
    ``d/dξ log C = C'/C · cosh ξ``, with ``log cosh ξ`` overflow-free."""
    log_c, log_dc = cdf_log(dr.sinh(xi))
    axi = dr.abs(xi)
    log_cosh = axi + _log1p_exp_neg(2 * axi) - math.log(2)
    return log_c - log_u, dr.exp(dr.minimum(log_dc - log_c + log_cosh, 80))


def _generic_visible_start(guess, mu, u1, t):
    """Newton's generic start ``ξ₀ = asinh(guess(x_GGX))`` for the first visible slope, from the
    closed-form GGX visible slope of the same sample (clamped to the slope range of ``t``)."""
    xmax = _slope_max(t)
    return dr.asinh(dr.clip(guess(_ggx_visible_slope_x(mu, u1)), -xmax, xmax))


def _sinh_slope(xi):
    """The slope ``x̃ = sinh ξ`` of the sampler's variable ``ξ`` (``|ξ| ≤ asinh 1e30`` in float32).

    float32 JIT: ``(e − 1/e)/2`` with the bit-split ``e = exp ξ`` of :mod:`ilstd._numerics.fastmath`
    (measured against float64: within 2.5e-7 of
    ``sinh ξ`` absolute for ``|ξ| < 1``, where the relative precision of a tiny slope is not
    needed, the normal built from it being exact to float32 either way; within
    ``1.8e-7 · |ξ|`` relative above, 3.6e-6 at the clamp, where half an ulp of the float32 ``ξ``
    itself moves ``x̃`` by 3.8e-6); others: ``dr.sinh``.  The derivative is ``cosh ξ``, formed
    from the same ``e`` (the chain rule through ``1/e`` would overflow, ``e⁻²``, beyond
    ``|ξ|`` ≈ 44)."""
    if not fm.fast_path(xi):
        return dr.sinh(xi)
    e = fm.exp(dr.detach(xi))
    ie = 1 / e
    return replace_grad(0.5 * (e - ie), xi, 0.5 * (e + ie))


def _mz_floor(t):
    """Smallest ``m_z`` used by :meth:`MicrofacetDistribution.eval` (then D stays finite)."""
    return 1e-200 if is_double(t) else 1e-30


def _log_max(t):
    """log of a large but safely finite value of type ``t``."""
    return 600.0 if is_double(t) else 80.0


def _slope_max(t):
    """Largest slope magnitude produced by the samplers."""
    return 1e100 if is_double(t) else 1e30


def _log1p_exp_neg(y):
    """``log(1 + exp(−y))`` for ``y ≥ 0``."""
    return log1p(dr.exp(-y))


def _softplus(y):
    """``log(1 + exp(y))`` without overflow: ``max(y, 0) + log1p(exp(−|y|))``."""
    return dr.maximum(y, 0) + log1p(dr.exp(-dr.abs(y)))


def _log_x(m, su, sv, inv_a, need_log=True):
    """``(log x, 1/b)`` with ``b = m_z² + ρ²/a``, ``x = m_z²/b``: the ratio of the
    overflow-free D of STD (``STD.eval``, docs/theory/std.md#overflow-free-evaluation) and, with
    ``inv_a = 1``, of GGX.

    ``log x = log(1 − y)``, ``y = (ρ²/a)/b``, is what the exponent γ − 2 multiplies
    (γ up to 1e6): for ``y < ½`` it is taken as ``log u + δ/u`` with ``u = fl(1 − y)``
    and its exact rounding error ``δ = (1 − u) − y`` (``1/u ≈ 1 + y + y²``, enough at
    that size of ``δ``); otherwise as ``log(m_z²/b)``, with ``m_z`` scaled by 2⁶⁴
    below 1e-15 so that ``m_z²`` (``m_z`` floored at 1e-30 / 1e-200) does not underflow.
    """
    t = float_t(m)
    dbl = is_double(t)
    mz = dr.maximum(m.z, 1e-200 if dbl else 1e-30)
    rho2a = (dr.square(m.x / su) + dr.square(m.y / sv)) * inv_a
    inv_b = 1 / (mz * mz + rho2a)
    if not need_log:
        return None, inv_b
    y = rho2a * inv_b
    near1 = y < 0.5
    tiny_z = mz < (1e-150 if dbl else 1e-15)
    scale = 2.0 ** (400 if dbl else 64)
    mzs = mz * dr.select(tiny_z, as_type(t, scale), as_type(t, 1.0))
    u = dr.select(near1, 1 - y, dr.square(mzs) * inv_b)
    delta = (1 - u) - y
    big_l = dr.log(u)
    off = dr.select(tiny_z, as_type(t, 2 * math.log(scale)), as_type(t, 0.0))
    log_x_ = dr.select(near1, big_l + delta * dr.fma(y, 1 + y, 1), big_l - off)
    return log_x_, inv_b


def _ggx_visible_slope_x(mu, u):
    """Heitz & d'Eon (2014) closed-form GGX visible slope (unit α): the Newton guess."""
    t = float_t(mu, u)
    tan_t = dr.minimum(1 / dr.maximum(mu, 1e-30 if not is_double(t) else 1e-300), 1e7)
    g1 = 2 / (1 + dr.sqrt(1 + tan_t * tan_t))
    a = 2 * u / g1 - 1
    tmp = dr.minimum(1 / dr.maximum(dr.abs(a * a - 1), 1e-10), 1e10) * dr.sign(a * a - 1)
    b = tan_t
    d = dr.sqrt(dr.maximum(b * b * tmp * tmp - (a * a - b * b) * tmp, 0))
    x1, x2 = b * tmp - d, b * tmp + d
    x = dr.select((a < 0) | (x2 > mu), x1, x2)
    return dr.select(mu > 0, dr.minimum(x, mu), mu - 1)


def _short(v):
    if dr.is_array_v(v):
        w = dr.width(v)
        if w == 1:
            try:
                return f"{dr.detach(v)[0]:g}"
            except Exception:  # symbolic
                return "<symbolic>"
        return f"<array of {w}>"
    return f"{v:g}"

"""The public :class:`STD`: one formula per method, each delegating to the kernels of the package."""
from __future__ import annotations

import math

import drjit as dr

from ..._numerics.arrays import ArrayLike, float_t, is_double, log1p, log1p_sq, tiny
from ..._numerics.fastmath import exp2, fast_path
from ..._numerics.newton import NEWTON_STEPS, atan_newton, implicit_step
from ..._validate import check_range, check_width
from ..base import MicrofacetDistribution, _log_x, _short, _slope_max, _softplus
from . import _asymptotic, _fast, _lambda_fit, _reference
from ._constants import exact_constants, gamma_asymptotic
from ._shape import STDShape
from ._stencils import table_eta

__all__ = ["STD"]

#: Newton steps of the first visible slope in float32 without a table: with 8, max |Δm|
#: against the float64 sampler is that of the float64-style iteration, also for u1 in the
#: far tails (7 steps: up to 2× larger at θ = 45°, u1 → 1).
_FAST_NEWTON_STEPS = 8

#: Newton steps of the Student-t quantile without a table (float32, float64).  float32: 4
#: steps suffice for q > 1e-5, but the Cornish–Fisher start is poor in the far tails at
#: γ ≤ 2 (30 % off at q = 2e-7 after 4 steps, 0.5 % after 6, 9e-5 after 8).
_T_QUANTILE_STEPS = {False: 8, True: NEWTON_STEPS[True]}

#: Newton steps after a table lookup in the mixed regime (lanes on both sides of
#: ``gamma_asymptotic``), for the first slope and the t quantile.
_MIXED_TABLE_STEPS = 2

_LOG_PI = math.log(math.pi)


class STD(MicrofacetDistribution):
    """Student's t-distribution of slopes with roughness σ and shape γ ∈ (1.5, ∞].

    ``D(m) = 1/(π σu σv m_z⁴) · [1 + ((m_x/σu)² + (m_y/σv)²)/((γ − 1) m_z²)]^(−γ)``
    (Ribardière et al. 2017, Eq. 5): GGX at γ = 2, Beckmann at γ = ``math.inf``
    (docs/theory/std.md#the-beckmann-limit).

    **Arguments:**

    - ``sigma``: σ > 0, a float, a Dr.Jit array, or a pair ``(sigma_u, sigma_v)``.
    - ``gamma``: γ > 1.5 (Λ is infinite for γ ≤ 1.5), ``math.inf`` for Beckmann, a float or
      a Dr.Jit array; or an
      :class:`~ilstd.distributions.STDShape`, whose constants, Λ fit and sampling tables
      are then shared (nothing is rebuilt).
    - ``validate``: check the parameters (disable only for per-lane values inside a
      symbolic Mitsuba call, which were checked when the scene was loaded).

    Which kernel runs is documented in :mod:`ilstd.distributions.std`.
    """

    name: str = "std"

    def __init__(self, sigma: ArrayLike | tuple[ArrayLike, ArrayLike] = 0.3,
                 gamma: ArrayLike | STDShape = 4.0, *, validate: bool = True) -> None:
        super().__init__(sigma, validate=validate)
        t = float_t(self.sigma_u, self.sigma_v)
        if isinstance(gamma, STDShape):
            shape = gamma
            if t is not float and shape.float_type is not float and t is not shape.float_type:
                raise TypeError(f"STD: sigma of type {t.__name__} with an STDShape of "
                                f"{shape.float_type.__name__}")
        else:
            if validate:
                check_range("gamma", gamma, gt=1.5, allow_inf=True)
            shape = STDShape(gamma, float_t(gamma, self.sigma_u, self.sigma_v), validate=False)
        if validate:
            check_width(sigma_u=self.sigma_u, sigma_v=self.sigma_v, gamma=shape.gamma)
        self.shape = shape
        self.gamma = shape.gamma
        self._k = shape.constants
        self._inv_norm = 1 / (math.pi * self.sigma_u * self.sigma_v)
        self._inv_su = 1 / self.sigma_u
        self._inv_sv = self._inv_su if self.sigma_v is self.sigma_u else 1 / self.sigma_v

    @property
    def tail_shape(self) -> ArrayLike:
        """``a = γ − 1`` (a Dr.Jit value with AD where γ is one): the slopes' radial tail is
        that of a Student-t with ``2γ − 1`` degrees of freedom.  γ is the clamped one of the
        kernels (:data:`~ilstd.distributions.std.GAMMA_BECKMANN`: finite also for γ = ∞)."""
        return self._k.a

    @property
    def _a(self):
        return self._k.a

    def prepare_sampling(self) -> bool:
        """Build the sampling tables of this distribution's γ now
        (:meth:`STDShape.prepare_sampling`, shared with every STD of the same shape)."""
        return self.shape.prepare_sampling()

    def _params_repr(self):
        return f"{super()._params_repr()}, gamma={_short(self.gamma)}"

    def _parameters(self):
        return (self.sigma_u, self.sigma_v, self.gamma)

    # ------------------------------------------------------------------ NDF
    def eval(self, m: ArrayLike) -> ArrayLike:
        """``D(m) = x^(γ−2) / (π σu σv b²)``, ``m_z > 0`` (Ribardière et al. 2017, Eq. 5,
        rewritten; docs/theory/std.md#overflow-free-evaluation).

        With ``b = m_z² + ρ²/(γ − 1)``, ``ρ² = (m_x/σu)² + (m_y/σv)²`` and
        ``x = m_z²/b ∈ (0, 1]``, ``[1 + ρ²/((γ − 1) m_z²)]^(−γ)/m_z⁴ = x^γ/m_z⁴ = x^(γ−2)/b²``:
        one logarithm, one exponential, one division, and no slope ``ρ/m_z``, so values and
        derivatives stay finite down to ``m_z`` = 1e-30 (float32) / 1e-200 (float64).  float32
        JIT: ``exp2((γ − 2) log2 x)`` by :func:`._fast.log2_x`; others: the log-space ratio
        ``_log_x`` of :mod:`ilstd.distributions.base`.  The reference is the generic log-space form of the base
        class.
        """
        k = self._k
        if fast_path(m.z):
            log2_x, inv_b = _fast.log2_x(m, self._inv_su, self._inv_sv, k.inv_a)
            d = exp2((k.g - 2) * log2_x) * dr.square(inv_b) * self._inv_norm
        else:
            log_x, inv_b = _log_x(m, self.sigma_u, self.sigma_v, k.inv_a)
            d = dr.exp((k.g - 2) * log_x) * dr.square(inv_b) * self._inv_norm
        return dr.select(m.z > 0, d, 0)

    def _log_eval(self, m):
        """``log D = (γ − 2) log x + 2 log(1/b) − log(π σu σv)`` (see :meth:`eval`)."""
        log_x, inv_b = _log_x(m, self.sigma_u, self.sigma_v, self._k.inv_a)
        return (self._k.g - 2) * log_x + 2 * dr.log(inv_b) + dr.log(self._inv_norm)

    def _visible_pdf(self, wi, m, area, scale=1.0):
        """float32 JIT: ``2^((γ − 2) log2 x − e) / (b² k) / (π σu σv) · ⟨wi, m⟩⁺``, one ``log2``
        and one ``exp2``, with ``σ_t · scale = 2^e k`` (the projected area of ``wi``, at most
        ``1 + Λ``, clamped to [1e-37, 1e37]) split by its exponent bits, ``k ∈ [1, 2)``:
        ``D/σ_t`` stays in log space, where both underflow together for ``wi`` far below the
        horizon.  The density is capped at 1e38."""
        if not fast_path(m.z):
            return super()._visible_pdf(wi, m, area, scale)
        dot = dr.dot(wi, m)
        ok = (m.z > 0) & (dot > 0) & (area > 0)
        log2_x, inv_b = _fast.log2_x(m, self._inv_su, self._inv_sv, self._k.inv_a)
        big_a = dr.clip(area * scale, 1e-37, 1e37)
        t = type(big_a)
        i32 = dr.int32_array_t(t)
        e_bits = dr.reinterpret_array(i32, dr.detach(big_a)) >> 23                  # e + 127
        k = big_a * dr.reinterpret_array(t, (254 - e_bits) << 23)                  # · 2^−e, exact
        p = exp2((self._k.g - 2) * log2_x + (127.0 - t(e_bits)))
        return dr.select(ok, dr.minimum(p * (dr.square(inv_b) * self._inv_norm / k), 1e38) * dot, 0)

    def _log_p22(self, r2):
        """``log P22 = −log π − γ log1p(r²/(γ − 1))`` (overflow-free form)."""
        return -_LOG_PI - self._k.g * log1p(r2 / self._k.a)

    def _log_p22_r(self, r):
        """``log P22`` at slope radius ``r``, overflow-free for huge ``r``."""
        return -_LOG_PI - self._k.g * log1p_sq(r, dr.sqrt(self._k.a))

    def _log_p22_log(self, log_r2):
        """``log P22 = −log π − γ log(1 + r²/(γ − 1))`` from ``log r²`` (softplus form)."""
        return -_LOG_PI - self._k.g * _softplus(log_r2 - dr.log(self._k.a))

    def _sample_r(self, u):
        """``r = sqrt((γ − 1) expm1(L))``, ``L = −ln(u)/(γ − 1)`` (docs/theory/sampling.md),
        overflow-free, as ``r = sqrt(a · (1 − e^{−L}))/e^{−L/2}``: one ``log``, one ``exp``;
        ``1 − e^{−L}`` by its Taylor series to ``L⁵`` below L = 0.1 (float32; relative error
        ≤ L⁵/720 = 1.4e-8) or 1e-3 (float64; 1e-18).  The reference is
        :func:`._reference.sample_r`."""
        t = float_t(u)
        a = self._k.a
        big_l = -dr.log(u) * self._k.inv_a
        e = dr.exp(-0.5 * big_l)
        taylor = big_l * (1 - 0.5 * big_l * (1 - big_l / 3 * (1 - 0.25 * big_l * (1 - 0.2 * big_l))))
        em = dr.select(big_l < (1e-3 if is_double(t) else 0.1), taylor, 1 - e * e)
        return dr.minimum(dr.sqrt(a * em) / e, _slope_max(t))

    # ------------------------------------------------------------- Smith Λ
    def _excess(self, c, s):
        """``A = cos θ · Λ`` (overflow-free at grazing angles)."""
        return self._excess_sq(c, s * s, s)

    def _excess_sq(self, c, s2, s=None):
        """``A = cos θ · Λ`` from ``s²``: float64 :func:`._reference.excess`; float32 the
        shape's Λ fit (:func:`._lambda_fit.excess`) where it was made, else
        :func:`._fast.excess`; γ above :func:`._constants.gamma_asymptotic` (10³ float32, 10⁶
        float64) :func:`._asymptotic.excess`."""
        t = float_t(c, s2)
        k = self._k
        if is_double(t):
            s = dr.sqrt(s2) if s is None else s
            exact = lambda: _reference.excess(exact_constants(k), c, s)
        else:
            fit = self.shape.lambda_fit(t)
            if fit is not None:
                return _lambda_fit.excess(fit, k.a, c, s2)
            exact = lambda: _fast.excess(exact_constants(k), c, s2)
        if k.regime == "exact":
            return exact()
        s = dr.sqrt(s2) if s is None else s
        if k.regime == "asymptotic":
            return _asymptotic.excess(k, c, s)
        return dr.select(k.g > gamma_asymptotic(t), _asymptotic.excess(k, c, s), exact())

    # ------------------------------------------- visible-slope pieces
    def _marginal(self, x):
        """``(F2, J, P2)`` of the 1-D slope marginal: :func:`._reference.marginal`, or
        :func:`._asymptotic.marginal` where γ > :func:`._constants.gamma_asymptotic`."""
        k = self._k
        if k.regime == "exact":
            return _reference.marginal(k, x)
        if k.regime == "asymptotic":
            return _asymptotic.marginal(k, x)
        big = k.g > gamma_asymptotic(k.t)
        ea, aa = _reference.marginal(exact_constants(k), x), _asymptotic.marginal(k, x)
        return tuple(dr.select(big, p, q) for p, q in zip(aa, ea))

    def _visible_cdf_log(self, x, mu, log_phi):
        """Log visible-slope CDF: :func:`._reference.visible_cdf_log` in the exact regime."""
        if self._k.regime != "exact":
            return super()._visible_cdf_log(x, mu, log_phi)
        return _reference.visible_cdf_log(self._k, x, mu, log_phi)

    def _newton_steps(self, t):
        if self._k.regime == "exact" and not is_double(t):
            return _FAST_NEWTON_STEPS
        return super()._newton_steps(t)

    def _visible_residual(self, xi, mu, log_phi, log_u):
        """Newton residual of the first visible slope; float32 exact regime:
        :func:`._fast.visible_residual_fit` with the tail fit of prepared tables, else
        :func:`._fast.visible_residual`; otherwise from :meth:`_visible_cdf_log`."""
        t = float_t(xi)
        k = self._k
        if k.regime == "exact" and not is_double(t):
            own = self.shape.own_tables(t)
            if own is not None:
                return _fast.visible_residual_fit(k, xi, mu, log_phi, log_u, own.tail)
            return _fast.visible_residual(k, xi, mu, log_phi, log_u)
        return super()._visible_residual(xi, mu, log_phi, log_u)

    def _visible_guess(self, x_ggx):
        return _reference.visible_guess(self._k, x_ggx)

    def _tables(self, t):
        """The sampling tables of float32 type ``t``, or None (float64, γ above
        ``gamma_asymptotic`` everywhere, or none prepared)."""
        if is_double(t) or self._k.regime == "asymptotic":
            return None
        return self.shape.sampling_tables(t)

    def _visible_start(self, mu, u1, log_u, cos_s, t):
        tab = self._tables(t)
        if tab is None:
            return super()._visible_start(mu, u1, log_u, cos_s, t)
        s0 = tab.first_slope(self._k.g, table_eta(mu), u1)
        return s0, (tab.newton_steps if self._k.regime == "exact" else _MIXED_TABLE_STEPS), True

    def _conditional_slope(self, x, u):
        """ỹ | x̃ is Student-t with ν = 2γ − 1 and scale √((γ − 1 + x̃²)/ν)
        (docs/theory/sampling.md).

        The quantile ``z`` of ``q = min(u, 1 − u)``: float32 with tables by their lookup (no
        Newton step in the exact regime, two in the mixed one); otherwise from the
        Cornish–Fisher expansion with the safeguarded Newton iteration in ``atan z``
        (:func:`~ilstd._numerics.newton.atan_newton`), the reference.
        """
        t = float_t(x, u)
        k = self._k
        g = k.g
        nu = 2 * g - 1
        eps = 1e-15 if is_double(t) else 1e-7
        q = dr.clip(dr.minimum(u, 1 - u), eps, 0.5)
        sign = dr.select(u > 0.5, 1.0, -1.0)
        if k.regime == "asymptotic":
            z = _reference.cornish_fisher(nu, q)
        else:
            fast = k.regime == "exact" and not is_double(t)
            residual = (_fast if fast else _reference).t_residual(exact_constants(k), t)
            tab = self._tables(t)
            with dr.suspend_grad():
                if tab is not None:
                    z_star = tab.t_quantile(nu, q)
                    for _ in range(0 if k.regime == "exact" else _MIXED_TABLE_STEPS):
                        f, dens = residual(z_star, q)
                        z_star = dr.clip(z_star + f / dr.maximum(dens, tiny(t)), 0.5 * z_star, 2 * z_star)
                else:
                    z_star = atan_newton(residual, q, dr.atan(_reference.cornish_fisher(nu, q)),
                                         _T_QUANTILE_STEPS[is_double(t)])
            z = z_star
            if self._needs_grad():
                # implicit step in s = atan z, where ∂f/∂s = −dens (1 + z²) stays representable
                f, dens = residual(z_star, q)
                z = dr.tan(implicit_step(dr.atan(z_star), -f, dens * (1 + z_star * z_star)))
            if k.regime == "mixed":
                z = dr.select(g > gamma_asymptotic(t), _reference.cornish_fisher(nu, q), z)
        ax = dr.abs(x)
        xc = dr.minimum(ax, 1e18)                    # √(a + x̃²) = |x̃| to 1e-36 above 1e18
        scale = dr.select(ax > 1e18, ax, dr.sqrt(dr.fma(xc, xc, k.a)))
        return sign * z * (scale * dr.rsqrt(nu))

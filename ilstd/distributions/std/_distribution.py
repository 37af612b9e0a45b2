"""The Student's t-distribution of slopes (STD) of Ribardière et al. (2017).

Seed Eq. 5 / formulas.md §2.1:

    D(m) = 1/(π σu σv m_z⁴) · [1 + ((m_x/σu)² + (m_y/σv)²) / ((γ − 1) m_z²)]^(−γ)

γ = 2 is GGX with α = σ; γ → ∞ is Beckmann with α = σ (§2.4).  Everything here
is at unit roughness (σ = 1); the base class applies σ by stretching.

Two regimes, selected per lane:

- float64, or γ ≤ ``GAMMA_ASYMPTOTIC``: exact closed forms through the incomplete beta
  continued fraction (Λ: the cancellation-free two-branch form of §3.6; the
  slope CDFs of §2.3 and §5.2).
- float32 and γ > ``GAMMA_ASYMPTOTIC``: the first-order expansion in 1/(γ − 1) around
  Beckmann, ``P2(x) ≈ e^{−x²}/√π · [1 + (x⁴ − x² − ¼)/(2(γ − 1))]``, whose
  integrals are closed forms in ``erfc`` and ``exp``.  Its error is O(1/γ²)
  near the peak and grows in the far tails, where Λ is tiny.

Within the exact regime, float32 JIT kernels use cheaper forms of the same formulas
(issue 2):

- the powers by the bit-split ``log2``/``exp2`` of :mod:`ilstd._fastmath` (1–2 ulp);
- Λ by a per-γ Chebyshev fit of the cancellation-free form (§3.4;
  :mod:`~ilstd.distributions.std_lambda`), and the tail of the slope marginal in the
  first slope's Newton residual by another (:class:`_TailFit`, §2.3), both made when the
  distribution is built from one γ outside a symbolic scope (:mod:`.chebyshev`);
- otherwise (per-lane γ, or built inside a symbolic scope): Λ by :meth:`STD._excess_fast`, the
  visible-slope CDF by :meth:`STD._visible_residual_fast`, with the continued fractions by the
  forward recurrence (:func:`~ilstd.special.betacf_wallis`).

float64 kernels keep the reference forms (:meth:`STD._excess_exact`,
:meth:`STD._visible_cdf_log`, Lentz's ``betacf``), and tests/test_distributions.py compares
each fast form with its reference.  ``D`` uses the power form of :meth:`STD.eval` in both
precisions.

float32 visible sampling starts both inversions from tables that depend on no parameter
(:func:`prepare_tables`: the first slope ξ = asinh x̃ over (1/(γ − 1), asinh μ, logit u₁),
then one Newton step; the t quantile ζ/λ over (1/ν, −log 2q), no Newton step), built once
per float32 Dr.Jit type in float64 by the reference iterations and evaluated outside any
symbolic scope.  A distribution of one γ cuts them down to its γ when it is built
(:class:`_GammaTables`: a bilinear first-slope start plus one Newton step, a 1-D cubic t
quantile of z/λ); its first sampling outside a symbolic scope (or
:meth:`STD.prepare_sampling`) then solves the first slope in float64 on a fine
(asinh μ, logit u₁) grid for that γ (~0.1 s), looked up cubic × quadratic with no Newton step:
more accurate than the coarse start plus a float32 step, and cheaper.  Per-lane γ uses the
coarse trilinear start and its step.  Without a table (float64, Python floats, or inside a
symbolic scope before :func:`prepare_tables` was called) the Newton iterations from the
generic starts run (``STD._use_tables = False`` selects them; the tests compare the two).
"""
from __future__ import annotations

import math

import drjit as dr

from ..._numerics.arrays import (as_type, float_t, is_double, lgamma64, log1p, log1p_sq, replace_grad, tiny,
                      to_float)
from ..._numerics import fastmath as fm
from ..._numerics.fastmath import exp2, fast_path, log2_1m
from ..._validate import as_values, check_range, check_width
from ..._numerics.special import betacf, betacf_coefficients, betacf_select, betacf_wallis, betainc
from ..base import MicrofacetDistribution, _NEWTON_STEPS, _implicit_step, softplus
from . import _lambda_fit as _lambda

__all__ = ["STD", "GAMMA_ASYMPTOTIC", "prepare_tables"]

#: Above this γ, float32 kernels evaluate STD by its 1/γ expansion around
#: Beckmann (the continued fraction loses float32 precision there: 2.6e-3 at
#: γ = 1000, 0.5 at 1e6, while the expansion is within 9e-4 of the float64
#: value at 1000).  float64 kernels always use the exact forms.
GAMMA_ASYMPTOTIC = 1000.0

#: float32 fast Λ: continued-fraction terms and the branch switch, in units of
#: the threshold 1.5/(γ + 1.5) of ``v`` (see :meth:`STD._excess_fast`).
_FAST_TERMS = 13
_FAST_KAPPA = 0.66

#: Newton steps of the first visible slope in float32 without a table (the reference path;
#: with a table: ``_TABLE_NEWTON_STEPS``) (:meth:`STD._visible_residual_fast`):
#: as many as the float64-style sampler had; with 8, max |Δm| against the float64 sampler
#: equals that of the previous float32 sampler, also for u1 in the far tails (7 steps:
#: up to 2× larger at θ = 45°, u1 → 1).
_FAST_NEWTON_STEPS = 8

#: Newton steps of the Student-t quantile of the conditional slope (float32, float64).
#: float32: 4 steps suffice for q > 1e-5, but the Cornish–Fisher start is poor in the far
#: tails at γ ≤ 2 (30 % off at q = 2e-7 after 4 steps, 0.5 % after 6, 9e-5 after 8).
_T_QUANTILE_STEPS = {False: 8, True: _NEWTON_STEPS[True]}

_SQRT_PI = math.sqrt(math.pi)
_LN2 = math.log(2.0)
_LOG_PI = math.log(math.pi)


class STD(MicrofacetDistribution):
    """Student's t-distribution of slopes with roughness σ and shape γ > 1.5.

    **Arguments:**

    - ``sigma``: σ > 0, a float, a Dr.Jit array, or a pair ``(sigma_u, sigma_v)``.
    - ``gamma``: γ > 1.5 (Λ is infinite for γ ≤ 1.5, formulas.md §2.2).

    Constants that depend only on γ (``R = Γ(γ − ½)/Γ(γ)`` and friends) are
    computed here, in float64 and with AD, so derivatives with respect to γ are
    exact.
    """

    name = "std"

    #: Make the float32 Λ fit where it applies (``STD._use_lambda_fit = False``: the
    #: continued-fraction reference :meth:`_excess_fast` everywhere; the tests compare the two).
    _use_lambda_fit = True

    def __init__(self, sigma=0.3, gamma=4.0, *, validate=True, _lambda_fit=None, _gamma_tables=None):
        super().__init__(sigma, validate=validate)
        if validate:
            check_range("gamma", gamma, gt=1.5)
            check_width(sigma_u=self.sigma_u, sigma_v=self.sigma_v, gamma=gamma)
        self._setup(gamma, lambda_fit=_lambda_fit, gamma_tables=_gamma_tables)

    def _setup(self, gamma, regime=None, lambda_fit=None, gamma_tables=None):
        """The γ-dependent constants.  ``lambda_fit``: a :class:`~.std_lambda.LambdaFit` made
        (outside a symbolic scope) for this same uniform γ ≤ ``GAMMA_ASYMPTOTIC``, e.g. by the
        Mitsuba plugin for a distribution rebuilt inside a render with per-lane σ; without it,
        one is made here where :func:`~.std_lambda.can_fit` allows.  ``gamma_tables``: likewise
        the :class:`_GammaTables` of that γ (they do not depend on σ)."""
        self.gamma = gamma
        self._gamma_tables = gamma_tables
        t = float_t(gamma, self.sigma_u, self.sigma_v)
        g = to_float(t, gamma) if t is not float else float(gamma)
        self._g = g
        self._a = g - 1
        log_r = lgamma64(t, g - 0.5) - lgamma64(t, g)
        self._log_r = log_r
        self._c = dr.exp(log_r) / (4 * _SQRT_PI)            # C of §3.4
        self._log_k1 = log_r + 0.5 * dr.log(self._a) - 0.5 * _LOG_PI   # K1 of §2.3
        self._regime = regime or ("exact" if is_double(t) else _regime(gamma))
        self._inv_a = 1 / self._a
        self._inv_norm = 1 / (math.pi * self.sigma_u * self.sigma_v)
        self._inv_su = 1 / self.sigma_u
        self._inv_sv = self._inv_su if self.sigma_v is self.sigma_u else 1 / self.sigma_v
        if _get_tables_if_built(t) is not None:
            self._tables(t)          # cut the prepared tables down to this γ now, if it can be
        # float32 Λ by the per-γ Chebyshev fit (std_lambda.py), where γ is one known value
        self._lambda_fit = lambda_fit
        if lambda_fit is None and self._use_lambda_fit and self._regime == "exact" \
                and _lambda.can_fit(t, gamma):
            self._lambda_fit = _lambda.fit(t, g)

    def _exact_twin(self):
        """This distribution with γ clamped to ``GAMMA_ASYMPTOTIC``, in the exact regime.

        Lanes of a "mixed" distribution (per-lane γ on both sides of the threshold,
        or γ not readable, inside a symbolic call) evaluate the float32 fast forms on
        the twin: they are selected away where γ > ``GAMMA_ASYMPTOTIC``, but their
        derivatives must stay finite there (the fast forms are checked up to γ = 1000).
        """
        if self._regime == "exact":
            return self
        # Built on every call, never cached: a cached Dr.Jit variable first created inside
        # one symbolic scope (a loop body, an if branch) must not be reused in another
        # (invalid IR, "Instruction does not dominate all uses"); Dr.Jit's value
        # numbering merges the repeated traces within one scope anyway.
        twin = STD.__new__(STD)
        sig = self.sigma_u if self.sigma_u is self.sigma_v else (self.sigma_u, self.sigma_v)
        MicrofacetDistribution.__init__(twin, sig, validate=False)
        g = self.gamma
        twin._setup(dr.minimum(g, GAMMA_ASYMPTOTIC) if dr.is_array_v(g) else min(g, GAMMA_ASYMPTOTIC),
                    "exact")
        return twin

    def _params_repr(self):
        from ..base import _short
        return f"{super()._params_repr()}, gamma={_short(self.gamma)}"

    def _parameters(self):
        return (self.sigma_u, self.sigma_v, self.gamma)

    # ------------------------------------------------------------------ NDF
    def eval(self, m):
        """``D(m) = x^(γ−2) / (π σu σv b²)`` (formulas.md §2.1 rewritten), ``m_z > 0``.

        With ``b = m_z² + ρ²/(γ − 1)``, ``ρ² = (m_x/σu)² + (m_y/σv)²`` and
        ``x = m_z²/b ∈ (0, 1]``, the seed's ``[1 + ρ²/((γ − 1) m_z²)]^(−γ)/m_z⁴`` is
        ``x^γ/m_z⁴ = x^(γ−2)/b²``: one ``log`` (of ``x``, see :func:`_log_x`), one
        ``exp`` and one division.  No slope ``ρ/m_z`` is formed, so values and
        derivatives stay finite down to ``m_z`` = 1e-30 (float32) / 1e-200 (float64).
        float32 JIT kernels take the power as ``exp2((γ − 2) log2 x)`` with the bit-split
        kernels of :mod:`ilstd._fastmath` (:func:`_log2_x_fast`); others use Dr.Jit's
        ``exp``/``log`` (:func:`_log_x`).
        The reference is the generic log-space form of the base class
        (:meth:`MicrofacetDistribution._log_eval` with :meth:`_log_p22_log`).
        """
        if fast_path(m.z):
            log2_x, inv_b = _log2_x_fast(m, self._inv_su, self._inv_sv, self._inv_a)
            d = exp2((self._g - 2) * log2_x) * dr.square(inv_b) * self._inv_norm
        else:
            log_x, inv_b = _log_x(m, self.sigma_u, self.sigma_v, self._inv_a)
            d = dr.exp((self._g - 2) * log_x) * dr.square(inv_b) * self._inv_norm
        return dr.select(m.z > 0, d, 0)

    def _log_eval(self, m):
        """``log D = (γ − 2) log x + 2 log(1/b) − log(π σu σv)`` (see :meth:`eval`)."""
        log_x, inv_b = _log_x(m, self.sigma_u, self.sigma_v, self._inv_a)
        return (self._g - 2) * log_x + 2 * dr.log(inv_b) + dr.log(self._inv_norm)

    def _visible_pdf(self, wi, m, area, scale=1.0):
        """float32 JIT: ``2^((γ − 2) log2 x − e) / (b² k) / (π σu σv) · ⟨wi, m⟩⁺``, one ``log2``
        (the generic form takes three logarithms) and one ``exp2``, with ``σ_t · scale = 2^e k``
        (the projected area of ``wi``, at most ``1 + Λ``, clamped to [1e-37, 1e37]) split by its
        exponent bits, ``k ∈ [1, 2)``: ``D/σ_t`` stays in log space, where both underflow
        together for ``wi`` far below the horizon.  The density is capped at 1e38."""
        if not fast_path(m.z):
            return super()._visible_pdf(wi, m, area, scale)
        dot = dr.dot(wi, m)
        ok = (m.z > 0) & (dot > 0) & (area > 0)
        log2_x, inv_b = _log2_x_fast(m, self._inv_su, self._inv_sv, self._inv_a)
        big_a = dr.clip(area * scale, 1e-37, 1e37)
        t = type(big_a)
        i32 = dr.int32_array_t(t)
        e_bits = dr.reinterpret_array(i32, dr.detach(big_a)) >> 23                  # e + 127
        k = big_a * dr.reinterpret_array(t, (254 - e_bits) << 23)                  # · 2^−e, exact
        p = exp2((self._g - 2) * log2_x + (127.0 - t(e_bits)))
        return dr.select(ok, dr.minimum(p * (dr.square(inv_b) * self._inv_norm / k), 1e38) * dot, 0)

    def _log_p22(self, r2):
        """``log P22 = −log π − γ log1p(r²/(γ − 1))`` (§2.1, overflow-free form)."""
        return -_LOG_PI - self._g * log1p(r2 / self._a)

    def _log_p22_r(self, r):
        """``log P22`` at slope radius ``r``, overflow-free for huge ``r``."""
        return -_LOG_PI - self._g * log1p_sq(r, dr.sqrt(self._a))

    def _log_p22_log(self, log_r2):
        """``log P22 = −log π − γ log(1 + r²/(γ − 1))`` from ``log r²`` (softplus form)."""
        return -_LOG_PI - self._g * softplus(log_r2 - dr.log(self._a))

    def _sample_r(self, u):
        """``r = sqrt((γ − 1) expm1(L))``, ``L = −ln(u)/(γ − 1)`` (formulas.md §5.1), overflow-free.

        Written as ``r = sqrt(a · (1 − e^{−L}))/e^{−L/2}``: one ``log``, one ``exp``;
        ``1 − e^{−L}`` by its Taylor series to ``L⁵`` below L = 0.1 (float32; relative
        error ≤ L⁵/720 = 1.4e-8) or 1e-3 (float64; 1e-18).
        The reference is :meth:`_sample_r_reference`.
        """
        t = float_t(u)
        big_l = -dr.log(u) * self._inv_a
        e = dr.exp(-0.5 * big_l)
        taylor = big_l * (1 - 0.5 * big_l * (1 - big_l / 3 * (1 - 0.25 * big_l * (1 - 0.2 * big_l))))
        em = dr.select(big_l < (1e-3 if is_double(t) else 0.1), taylor, 1 - e * e)
        from ..base import _slope_max
        return dr.minimum(dr.sqrt(self._a * em) / e, _slope_max(t))

    def _sample_r_reference(self, u):
        """The previous form of :meth:`_sample_r` (``expm1`` by Kahan's trick)."""
        from ..._numerics.arrays import expm1
        t = float_t(u)
        big_l = -dr.log(u) / self._a
        large = big_l > 30
        r_small = dr.sqrt(self._a * expm1(dr.select(large, 0, big_l)))
        r_large = dr.exp(0.5 * (dr.log(self._a) + dr.minimum(big_l, 600)))
        from ..base import _slope_max
        return dr.minimum(dr.select(large, r_large, r_small), _slope_max(t))

    # ------------------------------------------------------------- Smith Λ
    def _excess(self, c, s):
        """``A = cos θ · Λ`` (§3.6, overflow-free at grazing angles)."""
        return self._excess_sq(c, s * s, s)

    def _excess_sq(self, c, s2, s=None):
        """``A = cos θ · Λ`` from ``s²``.

        float32: the per-γ Chebyshev fit of :mod:`~ilstd.distributions.std_lambda` where it was
        made (float32 JIT type, γ of width 1 in the exact regime, built outside a symbolic
        scope), else :meth:`_excess_fast` (which needs no ``s``); float64:
        :meth:`_excess_exact`, the reference."""
        t = float_t(c, s2)
        if is_double(t):
            s = dr.sqrt(s2) if s is None else s
            exact = lambda: self._excess_exact(c, s)
        elif self._lambda_fit is not None and self._lambda_fit.t is t:
            return _lambda.excess(self._lambda_fit, self._a, c, s2)
        else:
            exact = lambda: self._exact_twin()._excess_fast(c, s2)
        if self._regime == "exact":
            return exact()
        s = dr.sqrt(s2) if s is None else s
        if self._regime == "asymptotic":
            return self._excess_asymptotic(c, s)
        return dr.select(self._g > GAMMA_ASYMPTOTIC, self._excess_asymptotic(c, s), exact())

    def _excess_fast(self, c, s2, terms=None, kappa=None):
        """``A = cos θ · Λ`` for float32, from ``c = cos θ`` and ``s² = σ_ω² sin²θ``.

        The two branches of :meth:`_excess_exact` (formulas.md §3.4, §3.6) rearranged so
        that one ``log``, one ``exp``, one ``sqrt`` and three divisions serve both, with
        the continued fraction by the forward recurrence
        (:func:`~ilstd.special.betacf_wallis`, with a 2-periodic tail) on coefficients
        that depend on γ only.  With ``den = c² + a s²``, ``w = a s²/den``,
        ``v = c²/den`` and ``E = w^(γ−1) √den`` (so ``√v w^(γ−1) = c E/den``):

            A_A = C E (2/(2γ − 3) + (w/γ) H(γ, −½, w))                        (v ≥ v_s)
            A_B = 4 C a E/(2γ − 3) − ½ c (1 − 8 C a (c E/den) H(½, a, v))     (v < v_s)

        ``v_s = κ · 1.5/(γ + 1.5)``: branch B loses precision to cancellation above
        ``v_s``, branch A needs more terms below it; κ = ``_FAST_KAPPA`` and
        ``_FAST_TERMS`` terms balance the two (measured against the float64 reference:
        relative error ≤ 4e-6 for γ ≤ 4, 6e-5 for γ ≤ 200, t ∈ [1e-3, 3e3]).
        """
        t = float_t(c, s2)
        terms = _FAST_TERMS if terms is None else terms
        kappa = _FAST_KAPPA if kappa is None else kappa
        g, a, C = as_type(t, self._g), as_type(t, self._a), self._c
        c2 = c * c
        as2 = a * s2
        den = dr.maximum(c2 + as2, tiny(t))
        inv_den = 1 / den
        w, v = as2 * inv_den, c2 * inv_den
        v_s = kappa * 1.5 / (g + 1.5)                     # branch B for v < v_s
        branch_a = v >= v_s
        coefs = [dr.select(branch_a, ca, cb) for ca, cb in self._cf_coefficients(terms + 2)]
        x = dr.select(branch_a, dr.minimum(w, 1 - v_s), dr.minimum(v, v_s))
        h = betacf_wallis(coefs[:terms], x, tail=coefs[terms:])
        # log w = log(1 − v) with the rounding of u = 1 − v corrected (u + δ = 1 − v
        # exactly for v < ½): w's rounding error would be amplified by γ − 1.
        small_v = v < 0.5
        u = dr.select(small_v, 1 - v, dr.maximum(w, tiny(t)))
        delta = dr.select(small_v, (1 - u) - v, 0)
        log_w = dr.log(u) + delta / u
        e = dr.exp(a * log_w) * dr.sqrt(den)
        inv_2g3 = 1 / (2 * g - 3)
        a_a = C * e * (2 * inv_2g3 + (w * (1 / g)) * h)
        ca8 = 8 * C * a
        a_b = (0.5 * ca8 * inv_2g3) * e - 0.5 * c * (1 - ca8 * (c * e * inv_den) * h)
        res = dr.select(branch_a, a_a, a_b)
        return dr.select(s2 > 0, dr.maximum(res, 0), 0)

    def _cf_coefficients(self, terms):
        """Coefficient pairs (branch A, branch B) of the forward-recurrence fraction.

        Traced afresh on every call (not cached on the object: see :meth:`_exact_twin`).
        """
        g = self._g
        ca = betacf_coefficients(g, -0.5, terms)
        cb = betacf_coefficients(0.5, g - 1, terms)
        return list(zip(ca, cb))

    def _excess_exact(self, c, s, steps=None):
        """``A = cos θ · Λ`` by the two branches of formulas.md §3.6 (the reference; ``steps``:
        continued-fraction steps, default :data:`~ilstd.special.DEFAULT_CF_STEPS`)."""
        t = float_t(c, s)
        g, a, C = as_type(t, self._g), as_type(t, self._a), self._c
        s2, c2 = s * s, c * c
        den = dr.maximum(c2 + a * s2, tiny(t))
        w, v = a * s2 / den, c2 / den
        w_s = (g + 1) / (g + 1.5)
        branch_a = w <= w_s
        # One continued fraction per lane, with the arguments of either branch.
        h = betacf(dr.select(branch_a, g, 0.5), dr.select(branch_a, -0.5, a),
                   dr.select(branch_a, dr.minimum(w, w_s), dr.minimum(v, 1 - w_s)), steps)
        # log w = −log1p(1/q), log v = −log1p(q), q = (γ − 1) t²: precise in float32,
        # where a rounding error of w is amplified by the exponent γ − 1.
        eps = tiny(t)
        log_w = -log1p(c2 / dr.maximum(a * s2, eps))
        log_v = -log1p(a * s2 / dr.maximum(c2, eps))
        inv_2g3 = 1 / (2 * g - 3)
        a_a = C * dr.exp(a * log_w) * dr.sqrt(den) * (2 * inv_2g3 + (w / g) * h)
        i_v = dr.exp(0.5 * log_v + a * log_w) * (8 * C * a) * h        # I_v(½, γ − 1)
        a_b = (4 * C * a * dr.sqrt(a) * inv_2g3) * dr.exp((g - 1.5) * log_w) * s \
            - 0.5 * c * (1 - i_v)
        res = dr.select(branch_a, a_a, a_b)
        return dr.select(s2 > 0, dr.maximum(res, 0), 0)

    def _excess_asymptotic(self, c, s):
        t = float_t(c, s)
        big = 1e150 if is_double(t) else 1e7
        mu = dr.minimum(c / dr.maximum(s, tiny(t)), big)
        m0, m1, m2, m3, m4, m5 = _gauss_moments(mu)
        x = m5 - mu * m4 - m3 + mu * m2 - 0.25 * m1 + 0.25 * mu * m0
        res = s * (m1 + x / (2 * self._a)) - c * m0
        return dr.select(s > 0, dr.maximum(res, 0), 0)

    # ------------------------------------------- visible-slope pieces (§5.2)
    def _marginal(self, x):
        if self._regime == "exact":
            return self._marginal_exact(x)
        if self._regime == "asymptotic":
            return self._marginal_asymptotic(x)
        big = self._g > GAMMA_ASYMPTOTIC
        ea, aa = self._marginal_exact(x), self._marginal_asymptotic(x)
        return tuple(dr.select(big, p, q) for p, q in zip(aa, ea))

    def _marginal_exact(self, x):
        """``F2``, ``J``, ``P2`` of the 1-D Student-t marginal (§2.3), overflow-free."""
        t = float_t(x)
        g, a = self._g, self._a
        sa = dr.sqrt(a)
        # log B(γ − 1, ½) = −log(R (γ − 1)/√π)
        log_b = -(self._log_r + dr.log(a) - 0.5 * _LOG_PI)
        l1p = log1p_sq(x, sa)                         # log(1 + x²/a)
        w, y, log_y = _t_weights(x, sa, t)
        tail = 0.5 * betainc(a, 0.5, w, y, log_beta_ab=log_b, log_x=-l1p, log_y=log_y)
        f2 = dr.select(x < 0, tail, 1 - tail)
        p2 = dr.exp(self._log_k1 + (0.5 - g) * l1p)
        j = -dr.exp(self._log_k1 + (1.5 - g) * l1p) * (a / (2 * g - 3))
        return f2, j, p2

    def _visible_cdf_log(self, x, mu, log_phi):
        """Log visible-slope CDF, accurate in the power-law lower tail (§5.2).

        ``μ F2 − J = (−J) (1 + μ F2/(−J))`` with ``log F2`` from the continued
        fraction in log form, so nothing underflows for ``|x|`` up to 1e30.
        """
        if self._regime != "exact":
            return super()._visible_cdf_log(x, mu, log_phi)
        t = float_t(x)
        g, a = as_type(t, self._g), as_type(t, self._a)
        sa = dr.sqrt(a)
        log_b = -(self._log_r + dr.log(a) - 0.5 * _LOG_PI)
        l1p = log1p_sq(x, sa)
        w, y, log_y = _t_weights(x, sa, t)
        lo = w < (a + 1) / (a + 2.5)
        if is_double(t):
            h = betacf(dr.select(lo, a, 0.5), dr.select(lo, 0.5, a), dr.select(lo, w, y))
        else:
            h = betacf_select(lo, self._a, 0.5, 0.5, self._a, dr.select(lo, w, y), _FAST_TERMS)
        # lower branch: tail = ½ w^a y^½ / (a B) · H; upper: tail = ½ (1 − y^½ w^a/(½ B) H)
        log_front = -a * l1p + 0.5 * log_y - log_b
        log_tail_lo = math.log(0.5) + log_front - dr.log(a) + dr.log(dr.maximum(h, tiny(t)))
        tail_hi = 0.5 * (1 - dr.exp(log_front) * 2 * h)
        log_tail = dr.select(lo, log_tail_lo, dr.log(dr.maximum(tail_hi, tiny(t))))
        log_mj = self._log_k1 + (1.5 - g) * l1p + dr.log(a / (2 * g - 3))     # log(−J)
        neg = x < 0
        ratio = mu * dr.exp(dr.minimum(log_tail - log_mj, 80))                 # μ F2/(−J), x < 0
        log_num_neg = log_mj + log1p(dr.maximum(ratio, -1 + 1e-7))
        num_pos = mu * (1 - dr.exp(log_tail)) + dr.exp(log_mj)
        log_num = dr.select(neg, log_num_neg, dr.log(dr.maximum(num_pos, tiny(t))))
        log_c = log_num - log_phi
        log_dc = (dr.log(dr.maximum(mu - x, tiny(t))) + self._log_k1 + (0.5 - g) * l1p) - log_phi
        return log_c, log_dc

    def _newton_steps(self, t):
        if self._regime == "exact" and not is_double(t):
            return _FAST_NEWTON_STEPS
        return super()._newton_steps(t)

    def _visible_residual(self, xi, mu, log_phi, log_u):
        """Newton residual of the first visible slope; float32: :meth:`_visible_residual_fit`
        where γ's tables were cut (:class:`_GammaTables`), else :meth:`_visible_residual_fast`."""
        t = float_t(xi)
        if self._regime == "exact" and not is_double(t):
            cut = self._gamma_tables
            if isinstance(cut, _GammaTables) and cut.t is t:
                return self._visible_residual_fit(xi, mu, log_phi, log_u, cut.tail)
            return self._visible_residual_fast(xi, mu, log_phi, log_u)
        return super()._visible_residual(xi, mu, log_phi, log_u)

    def _visible_residual_fit(self, xi, mu, log_phi, log_u, tail_fit):
        """:meth:`_visible_residual_fast` with the tail from its per-γ fit (:class:`_TailFit`)
        and the bit-split ``log2``/``exp2`` of :mod:`ilstd._fastmath`: no continued fraction.

        ``tail = w^a T/(2aB)``; for ``x < 0`` the ratio ``μ F2/(−J) = μ T √w/(2aB K_j)``
        needs no power, for ``x ≥ 0`` ``num = μ (1 − tail) + K_j w^a/√w``; ``log C`` is
        taken in base 2 and returned in natural units, like the derivative.  ``w`` is
        formed from ``z = |x̃|/√a`` capped at 1e18 (``z²`` stays finite): beyond, ``log w`` is
        overestimated, which only matters where ``C ≲ (1e18)^(3 − 2γ)``, below the sampler's
        ``u₁ ≥ 1e-30`` for γ ≥ 2.4, at slopes whose normals all lie within 1e-18 of the
        horizon otherwise.  In float64 (with a float64 ``tail_fit``: the solver of the per-γ
        tables, :func:`_solve_first_slopes`) nothing is capped and Dr.Jit's ``log2``/``exp2``
        are used.
        """
        a = self._a
        ex = fm.exp(xi)
        iex = 1 / ex
        x = 0.5 * (ex - iex)
        ch = 0.5 * (ex + iex)
        ax = dr.abs(x)
        z = dr.minimum(ax * (1 / dr.sqrt(a)), 1e150 if is_double(float_t(xi)) else 1e18)
        zz = z * z
        w = 1 / (1 + zz)
        log2_w = log2_1m(w, zz * w)
        wa = exp2(a * log2_w, clip_high=False)                  # w^a, w ≤ 1
        tz = tail_fit(ax)
        sqw = dr.sqrt(w)                                        # √w
        neg = x < 0
        ratio = mu * tz * sqw * (tail_fit.inv_2ab / tail_fit.kj)          # μ F2/(−J), x < 0
        mj = tail_fit.kj * wa * ((1 + zz) * sqw)                          # −J = K_j w^a/√w
        num_pos = mu * (1 - wa * tz * tail_fit.inv_2ab) + mj
        arg = dr.select(neg, 1 + ratio, dr.maximum(num_pos, tiny(float_t(xi))))
        inv_arg = 1 / arg
        l2num = fm.log2(arg)
        log2_c = dr.select(neg, tail_fit.log2_kj + (a - 0.5) * log2_w + l2num, l2num)
        dmx = mu - x
        # (μ − x) P2 cosh ξ/num: x < 0 with P2/(−J) = (K1/K_j) w, x ≥ 0 with P2 = K1 w^a √w;
        # multiplied in an order that cannot form ∞ · 0 at |x̃| ~ 1e30
        dneg = ((dmx * w) * ch) * tail_fit.k1_kj
        dpos = (dmx * ((tail_fit.kj * tail_fit.k1_kj) * wa * sqw)) * ch
        dlog = dr.select(neg, dneg, dpos) * inv_arg
        return log2_c * _LN2 - log_phi - log_u, dr.minimum(dr.maximum(dlog, 0), 1e30)

    def _visible_residual_fast(self, xi, mu, log_phi, log_u):
        """``(log C − log u, d log C/dξ)`` at ``x = sinh ξ`` with two ``log``, two ``exp``
        (formulas.md §2.3, §5.2); the reference is :meth:`_visible_cdf_log`.

        With ``z = |x|/√a``, ``w = a/(a + x²)``, ``y = 1 − w`` (both formed from
        ``z²`` or ``1/z²``, whichever is ≤ 1 … so nothing overflows up to
        ``|x|`` = 1e30) and ``ℓ = log(1 + x²/a) = −log w``:

        - ``tail = 1 − F2(|x|) = ½ I_w(a, ½)`` by the continued fraction
          (:func:`~ilstd.special.betacf_select`), ``front = w^a √y / B(a, ½)``;
        - ``−J = K_j w^(a − ½)``, ``K_j = K1 a/(2γ − 3)``, ``P2 = K1 w^(a + ½)``;
        - ``x < 0``: ``log(μ F2 − J) = log K_j − (a − ½) ℓ + log(1 + μ F2/(−J))``, where
          ``F2/(−J) = √(w y) H/(2 a B K_j)`` in the lower branch (no underflow);
          ``x ≥ 0``: ``log(μ (1 − tail) − J)``;
        - ``d log C/dξ = (μ − x) P2 cosh ξ/(μ F2 − J)``, ``P2/(−J) = (K1/K_j) w``.
        """
        t = float_t(xi)
        g, a = self._g, self._a
        eps = tiny(t)
        ex = fm.exp(xi)
        iex = 1 / ex
        x = 0.5 * (ex - iex)
        ch = 0.5 * (ex + iex)
        z = dr.abs(x) * (1 / dr.sqrt(a))
        big = z > 1e4
        iz = 1 / dr.select(big, z, 1)
        zz = dr.select(big, iz * iz, z * z)
        r = 1 / (1 + zz)
        w = dr.select(big, zz * r, r)
        y = dr.select(big, r, zz * r)
        lw = fm.log(dr.select(big, z, dr.maximum(w, eps)))
        ell = dr.select(big, 2 * lw + zz, -lw)                  # log(1 + x²/a)
        lo = w < (a + 1) / (a + 2.5)
        h = betacf_select(lo, a, 0.5, 0.5, a, dr.select(lo, w, y), _FAST_TERMS)
        inv_b = dr.exp(self._log_r + dr.log(a) - 0.5 * _LOG_PI)  # 1/B(a, ½)
        k1 = dr.exp(self._log_k1)
        kj = k1 * a / (2 * g - 3)
        wa = fm.exp(-a * ell)                                   # w^a
        fh = wa * dr.sqrt(y) * inv_b * h                        # front · H
        tail = dr.select(lo, (0.5 / a) * fh, 0.5 - fh)
        sq_iw = dr.sqrt(1 + zz) * dr.select(big, z, 1)          # w^(−½)
        mj = kj * wa * sq_iw                                    # −J
        neg = x < 0
        sqrt_wy = dr.select(big, iz, z) * r
        ratio = dr.select(lo, mu * ((0.5 / a) * inv_b / kj) * sqrt_wy * h,
                          mu * tail / dr.maximum(mj, eps))      # μ F2/(−J), x < 0
        num_pos = mu * (1 - tail) + mj
        lnum = fm.log(dr.select(neg, dr.maximum(1 + ratio, 1e-7), dr.maximum(num_pos, eps)))
        log_mj = dr.log(kj) - (a - 0.5) * ell
        log_c = dr.select(neg, log_mj + lnum, lnum) - log_phi
        dmx = mu - x
        p2 = k1 * wa / sq_iw
        # (μ − x) w cosh ξ, with w = r/z² formed as (μ − x)/z · cosh ξ/z · r where z is big
        dwc = dr.select(big, (dmx * iz) * (ch * iz) * r, (dmx * w) * ch)
        dlog = dr.select(neg, dwc * ((k1 / kj) / dr.maximum(1 + ratio, 1e-7)),
                         ((dmx * p2) * ch) / dr.maximum(num_pos, eps))
        return log_c - log_u, dr.minimum(dr.maximum(dlog, 0), 1e30)

    def _marginal_asymptotic(self, x):
        m0, m1, m2, m3, m4, m5 = _gauss_moments(x)
        k = 1 / (2 * self._a)
        tail = m0 + (m4 - m2 - 0.25 * m0) * k
        j = -(m1 + (m5 - m3 - 0.25 * m1) * k)
        x2 = x * x
        p2 = dr.exp(-x2) / _SQRT_PI * (1 + (x2 * x2 - x2 - 0.25) * k)
        return 1 - tail, j, p2

    def _visible_guess(self, x_ggx):
        # Lower tail of the visible CDF: ∝ |x|^(2 − 2γ) (GGX: |x|⁻²), and
        # Gaussian as γ → ∞; take the wider of the two mapped guesses.
        ax = dr.abs(x_ggx)
        power = dr.exp(dr.log(dr.maximum(ax, 1)) / self._a)
        gauss = dr.sqrt(1 + dr.log(dr.maximum(ax * ax, 1)))
        return dr.select(ax > 1, dr.sign(x_ggx) * dr.maximum(power, gauss), x_ggx)

    def _t_residuals(self, t):
        """``(tail(z) − q, density(z))`` of the Student-t quantile, ν = 2γ − 1 (§5.2):
        the float32 one-log form in the exact regime, else the reference (whose
        derivatives stay finite at any γ, for mixed lanes)."""
        g = self._g
        nu = 2 * g - 1
        log_b = self._log_r + 0.5 * _LOG_PI          # log B(γ − ½, ½)

        def residual_exact(z, q):
            z2 = z * z
            l1p = log1p(z2 / nu)
            tail = 0.5 * betainc(g - 0.5, 0.5, nu / (nu + z2), z2 / (nu + z2), log_beta_ab=log_b,
                                 log_x=-l1p, log_y=-log1p(nu / dr.maximum(z2, tiny(t))))
            dens = dr.exp(-log_b - 0.5 * dr.log(nu) - g * l1p)
            return tail - q, dens

        inv_beta = dr.exp(-log_b)
        ah = g - 0.5

        def residual_fast(z, q):
            # float32: tail = ½ I_x(γ − ½, ½), x = ν/(ν + z²), front = x^(γ−½) √y/B,
            # density x^(γ−½) √(1/(ν + z²))/B: one log, one exp, one sqrt (§5.2)
            z2 = z * z
            inv = 1 / (nu + z2)
            x, y = nu * inv, z2 * inv
            xa = dr.exp(ah * dr.log(dr.maximum(x, tiny(t))))
            rs = dr.sqrt(inv)
            lo = x < (ah + 1) / (ah + 2.5)
            h = betacf_select(lo, ah, 0.5, 0.5, ah, dr.select(lo, x, y), _FAST_TERMS)
            val = xa * (z * rs) * inv_beta * h / dr.select(lo, ah, 0.5)
            tail = 0.5 * dr.select(lo, val, 1 - val)
            return tail - q, xa * rs * inv_beta

        return residual_fast if self._regime == "exact" and not is_double(t) else residual_exact

    def _conditional_slope(self, x, u):
        """ỹ | x̃ is Student-t with ν = 2γ − 1 and scale √((γ − 1 + x̃²)/ν) (§5.2).

        The quantile ``z`` of ``q = min(u, 1 − u)``: float32 with the tables
        (:func:`prepare_tables`) by their bicubic interpolation (no Newton step in the
        exact regime, two in the mixed one); otherwise (float64, ``_use_tables = False``,
        or no table inside a symbolic scope) from the Cornish–Fisher expansion with the
        safeguarded Newton iteration in ``atan z``, the reference.
        """
        t = float_t(x, u)
        tab = self._tables(t)
        g = self._g
        nu = 2 * g - 1
        eps = 1e-15 if is_double(t) else 1e-7
        q = dr.clip(dr.minimum(u, 1 - u), eps, 0.5)
        sign = dr.select(u > 0.5, 1.0, -1.0)
        # Cornish–Fisher expansion of the t quantile about the normal quantile.
        def cornish_fisher():
            n = math.sqrt(2) * dr.erfinv(1 - 2 * q)
            n2 = n * n
            return n + n * (n2 + 1) / (4 * nu) + n * (5 * n2 * n2 + 16 * n2 + 3) / (96 * nu * nu)
        if self._regime == "asymptotic":
            z = cornish_fisher()
        else:
            residual = self._t_residuals(t)
            with dr.suspend_grad():
                if tab is not None:
                    z_star = tab.t_quantile(nu, q)
                    for _ in range(_T_TABLE_NEWTON_STEPS if self._regime == "exact" else 2):
                        f, dens = residual(z_star, q)
                        z_star = dr.clip(z_star + f / dr.maximum(dens, tiny(t)), 0.5 * z_star, 2 * z_star)
                else:
                    z_star = _t_newton(residual, q, dr.atan(cornish_fisher()), _T_QUANTILE_STEPS[is_double(t)])
            z = z_star
            if self._needs_grad():
                # implicit step in s = atan z, where ∂f/∂s = −dens (1 + z²) stays representable
                f, dens = residual(z_star, q)
                z = dr.tan(_implicit_step(dr.atan(z_star), -f, dens * (1 + z_star * z_star)))
            if self._regime == "mixed":
                z = dr.select(g > GAMMA_ASYMPTOTIC, cornish_fisher(), z)
        ax = dr.abs(x)
        xc = dr.minimum(ax, 1e18)                    # √(a + x̃²) = |x̃| to 1e-36 above 1e18
        scale = dr.select(ax > 1e18, ax, dr.sqrt(dr.fma(xc, xc, self._a)))
        return sign * z * (scale * dr.rsqrt(nu))

    # ------------------------------------------- table-started visible sampling
    _use_tables = True

    def _tables(self, t):
        """The starting-point tables for type ``t`` (float32 Dr.Jit types only), or None.

        Where γ is one value (width 1) the tables are first cut down to that γ
        (:class:`_GammaTables`, built once per object outside any symbolic scope): a
        bilinear first-slope start and a 1-D cubic t quantile instead of the trilinear
        and bicubic lookups over all γ.
        """
        if not self._use_tables or is_double(t) or self._regime == "asymptotic":
            return None
        cut = self._gamma_tables
        if cut is not None and cut.t is t:
            return cut
        tab = _get_tables(t)
        if tab is None or self._regime != "exact" or dr.width(self._g) != 1 or \
                dr.flag(dr.JitFlag.SymbolicScope):
            return tab
        self._gamma_tables = _GammaTables(tab, self)
        return self._gamma_tables

    def prepare_sampling(self, float_type=None):
        """Build the tables of float32 visible sampling for this distribution now: the shared
        ones (:func:`prepare_tables`) and, where γ is one value, its own fine first-slope
        table (~0.1 s, else built by the first sampling outside a symbolic scope).  Call it
        outside any symbolic scope, before a loop or render that samples; without it such a
        loop samples from the coarse start and one Newton step.  Returns True when the
        distribution's own table exists afterwards."""
        if float_type is None:
            import mitsuba as mi
            float_type = mi.Float
        t = float_t(float_type()) if dr.is_array_v(float_type) else float_type
        if t is float or is_double(t) or not prepare_tables(t):
            return False
        tab = self._tables(t)
        if not isinstance(tab, _GammaTables):
            return False
        if not dr.flag(dr.JitFlag.SymbolicScope):
            tab.build_fine()
        return tab.fine is not None

    def _visible_start(self, mu, u1, log_u, cos_s, t):
        tab = self._tables(t)
        if isinstance(tab, _GammaTables) and tab.fine is None and \
                not dr.flag(dr.JitFlag.SymbolicScope):
            tab.build_fine()
        if tab is None:
            return super()._visible_start(mu, u1, log_u, cos_s, t)
        s0 = tab.first_slope(self._g, _table_eta(mu), u1)
        return s0, (tab.newton_steps if self._regime == "exact" else 2), True

    @property
    def tail_shape(self):
        """Shape ``a`` of the Student-t radial tail of the slopes: γ − 1."""
        return self._a


def _t_newton(residual, q, s, steps, lo=0.0, hi=0.5 * math.pi, evaluate=False):
    """Safeguarded Newton iteration for the t quantile in ``s = atan z``; returns ``z``."""
    t = float_t(s, q)
    s = dr.clip(s, 0, 0.5 * math.pi * 0.999)
    for _ in range(steps):
        z = dr.tan(s)
        f, dens = residual(z, q)
        lo = dr.select(f > 0, s, lo)
        hi = dr.select(f <= 0, s, hi)
        s_new = s + f / dr.maximum(dens * (1 + z * z), tiny(t))
        inside = (s_new >= lo) & (s_new <= hi)
        s = dr.select(inside, s_new, 0.5 * (lo + hi))
        if evaluate:
            dr.eval(s, lo, hi)
    return dr.tan(s)


def _log_x(m, su, sv, inv_a, need_log=True):
    """``(log x, 1/b)`` with ``b = m_z² + ρ²/a``, ``x = m_z²/b`` (:meth:`STD.eval`; ``a = 1``: GGX).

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
    k = 2.0 ** (400 if dbl else 64)
    mzs = mz * dr.select(tiny_z, as_type(t, k), as_type(t, 1.0))
    u = dr.select(near1, 1 - y, dr.square(mzs) * inv_b)
    delta = (1 - u) - y
    big_l = dr.log(u)
    off = dr.select(tiny_z, as_type(t, 2 * math.log(k)), as_type(t, 0.0))
    log_x = dr.select(near1, big_l + delta * dr.fma(y, 1 + y, 1), big_l - off)
    return log_x, inv_b


def _log2_x_fast(m, inv_su, inv_sv, inv_a):
    """``(log2 x, 1/b)`` of :func:`_log_x` for float32 JIT arrays, by :func:`~ilstd._fastmath.log2_1m`.

    ``y = (ρ²/a)/b`` and ``x = m_z²/b`` are two ratios with full relative precision, so
    ``log2_1m`` needs no rounding correction.  ``m_z`` is floored at 1e-30, as in :func:`_log_x`,
    and ``x`` passed as ``(2⁶⁰ m_z)²/b`` (at most 2¹²⁰), a normal float32 down to the floor.
    The derivative is taken unscaled, ``d log2 x = (2 dm_z/m_z − db/b)/ln 2``: the adjoint
    ``1/(x ln 2)`` of the scaled ``x`` (down to 2⁻¹²⁰) would flush to zero in float32 reverse
    mode at the small adjoints of a render.  Isotropic σ takes
    ``ρ²/a = (m_x² + m_y²) · 1/(σ² a)``.
    """
    if inv_sv is inv_su:
        rho2a = dr.fma(m.x, m.x, m.y * m.y) * (inv_su * inv_su * inv_a)
    else:
        rho2a = (dr.square(m.x * inv_su) + dr.square(m.y * inv_sv)) * inv_a
    mz = dr.maximum(m.z, 1e-30)
    b = dr.fma(mz, mz, rho2a)
    inv_b = 1 / b
    mzs = dr.detach(mz) * 1152921504606846976.0                 # 2⁶⁰
    val = log2_1m(dr.square(mzs) * dr.detach(inv_b), dr.detach(rho2a * inv_b), shift=120)
    return replace_grad(val, mz, 2 / (_LN2 * mz), b, -inv_b / _LN2), inv_b


def _t_weights(x, sa, t):
    """``w = a/(a + x²)``, ``y = x²/(a + x²)`` and ``log y`` without overflow (``sa = √a``)."""
    z = dr.abs(x) / sa
    big = z > 1
    iz = 1 / dr.select(big, z, 1)
    zs = dr.select(big, 1, z)
    w = dr.select(big, iz * iz / (1 + iz * iz), 1 / (1 + zs * zs))
    y = dr.select(big, 1 / (1 + iz * iz), zs * zs / (1 + zs * zs))
    log_y = dr.select(big, -log1p(iz * iz), dr.log(dr.maximum(zs * zs, tiny(t))) - log1p(zs * zs))
    return w, y, log_y


def _gauss_moments(x):
    """``M_k(x) = ∫_x^∞ s^k e^{−s²} ds / √π`` for k = 0..5 (closed-form recurrence)."""
    e = dr.exp(-x * x) / (2 * _SQRT_PI)
    m0 = 0.5 * (1 - dr.erf(x))
    m1 = e
    m2 = 0.5 * m0 + x * e
    m3 = e * (1 + x * x)
    m4 = 1.5 * m2 + x * x * x * e
    m5 = 2 * m3 + x * x * x * x * e
    return m0, m1, m2, m3, m4, m5


def _regime(gamma):
    """'exact', 'asymptotic' or 'mixed': which formulas the lanes of γ need."""
    try:
        vals = as_values("gamma", gamma)
    except ValueError:
        vals = None
    if vals is None or vals.size == 0:
        return "mixed"
    if (vals <= GAMMA_ASYMPTOTIC).all():
        return "exact"
    if (vals > GAMMA_ASYMPTOTIC).all():
        return "asymptotic"
    return "mixed"


# ------------------------------------------------------------ starting-point tables
#: Newton steps of the first visible slope from the coarse table's start (float32, exact
#: regime, per-lane γ); the per-γ tables of :class:`_GammaTables` take none.
_TABLE_NEWTON_STEPS = 1

#: First visible slope ξ = asinh x̃ on a grid of (g = 1/(γ − 1), η = asinh μ = asinh cot θ of
#: the stretched direction (ξ's upper bound), p = logit u₁).  p is piecewise uniform: steps of 1 in the lower tail
#: p < −20 (where ξ is linear in p: C ∝ |x̃|^(3 − 2γ)), 1/4 above.
_FS_G = (1 / (GAMMA_ASYMPTOTIC - 1), 1 / 0.51, 40)
_FS_C = (-36.0, -4.0, 10.0, 0.5, 4.0)          # η: low, switch, high, 1/step below, 1/step above
_FS_P = (-70.0, -20.0, 17.0, 1.0, 4.0)          # p: the same
#: Student-t quantile as ζ/λ, ζ = asinh z, on a grid of (c = 1/ν, λ = −log 2q): z ∝ λ near
#: q = ½ (where the relative error of z matters), log z ≈ λ c + const in the tail.
_TQ_C = (1 / (2 * GAMMA_ASYMPTOTIC - 1), 0.5, 129)
_TQ_L = (0.0, 15.5, 1025)
#: Newton steps of the t quantile from its table (float32, exact regime): none.  The bicubic
#: table's tail probability is within 2e-5 of q and its density within 5e-4 of the t density
#: (2e-3 in the far tail q < 1e-3, at γ = 200; test_table_t_quantile_density), while a
#: float32 Newton step is limited by the continued fraction's own error (1e-3 at γ = 1000).
_T_TABLE_NEWTON_STEPS = 0

#: Newton steps of the float64 solutions the tables are built from.
_BUILD_STEPS = 60

#: The per-γ first-slope table of :class:`_GammaTables`: ξ on (η, p), each variable in two
#: uniform pieces (``(low, switch, high, 1/step₁, 1/step₂)``, the switch node in both pieces),
#: interpolated within a piece by 4-point Lagrange in η and 3-point in p
#: (:func:`_piecewise_cubic_stencil`, :func:`_piecewise_quadratic_stencil`: 12 gathers).  It
#: replaces the Newton step: against the exact float64 inversion (σ = 0.3, wi uniform, u₁
#: uniform, γ = 1.6 / 4 / 30 / 200; benchmarks/study_table_only_first_slope.py) its ξ is within
#: 3.3e-5 / 3.3e-6 / 8.1e-6 / 1.3e-5 and its sampled density within 1.1e-3 / 5.3e-4 / 4.4e-4 /
#: 6.0e-4 (rms 3.3e-5 / 1.3e-5 / 1.4e-5 / 1.4e-5); the coarse bilinear start plus one float32
#: Newton step was within 1.3e-3 / 1.9e-3 / 8.8e-4 of ξ and 17 % / 14 % / 14 % (rms 5e-4) of
#: the density, the step being skipped where float32 cannot resolve it.
_GT_C = (-36.0, -4.0, 10.0, 1.0, 16.0)
_GT_P = (-70.0, -20.0, 17.0, 1.0, 24.0)
#: Safeguarded float64 Newton steps of its 242k nodes, from the coarse table's bilinear values
#: (~0.1 s per γ, with the per-γ tail fit's residual).
_GT_SOLVE_STEPS = 40

_TABLES = {}


def _two_step_nodes(spec):
    """Nodes of a grid with two uniform steps, ``spec = (low, switch, high, 1/step₁, 1/step₂)``."""
    import numpy as np
    x0, xm, x1, k1, k2 = spec
    n1, n2 = int(round((xm - x0) * k1)), int(round((x1 - xm) * k2))
    return np.concatenate([x0 + np.arange(n1) / k1, xm + np.arange(n2 + 1) / k2])


def _two_step_index(x, spec):
    """Cell index and weight of ``x`` on :func:`_two_step_nodes` (``x`` clamped to the grid)."""
    x0, xm, x1, k1, k2 = spec
    n1, n2 = int(round((xm - x0) * k1)), int(round((x1 - xm) * k2))
    x = dr.clip(x, x0, x1)
    f = dr.select(x < xm, (x - x0) * k1, n1 + (x - xm) * k2)
    i = dr.minimum(dr.floor(f), n1 + n2 - 1)
    return i, f - i, n1 + n2 + 1


def _fs_nodes():
    import numpy as np
    g0, g1, ng = _FS_G
    return np.linspace(g0, g1, ng), _two_step_nodes(_FS_C), _two_step_nodes(_FS_P)


def _grid_index(x, x0, x1, n, t):
    """Cell index and weight of ``x`` on the uniform grid of ``n`` nodes over [x0, x1]."""
    f = (dr.clip(x, x0, x1) - x0) * ((n - 1) / (x1 - x0))
    i = dr.minimum(dr.floor(f), n - 2)
    return i, f - i


class _Tables:
    """The evaluated tables of one float32 Dr.Jit type (see :func:`prepare_tables`)."""

    def __init__(self, t, first, tq):
        self.t, self.first, self.tq = t, first, tq
        self.u = dr.uint32_array_t(t)

    @property
    def newton_steps(self):
        """Newton steps of the first slope from this table's start (exact regime)."""
        return _TABLE_NEWTON_STEPS

    def first_slope(self, g, eta, u1):
        """Trilinear interpolation of ξ at (γ, η = asinh μ, u₁)."""
        t = self.t
        g0, g1, ng = _FS_G
        gc = 1 / (as_type(t, g) - 1) if dr.is_array_v(g) else t(1 / (g - 1))
        ig, wg = _grid_index(gc, g0, g1, ng, t)
        ic, wc, nc = _two_step_index(eta, _FS_C)
        ip, wp, np_ = _two_step_index(_logit(u1), _FS_P)
        base = self.u((ig * nc + ic) * np_ + ip)
        sg, sc = nc * np_, np_
        out = 0
        for dg, fg in ((0, 1 - wg), (sg, wg)):
            acc = 0
            for dc, fc in ((0, 1 - wc), (sc, wc)):
                i = base + (dg + dc)
                v0 = dr.gather(t, self.first, i)
                v1 = dr.gather(t, self.first, i + 1)
                acc = acc + fc * dr.fma(wp, v1 - v0, v0)
            out = out + fg * acc
        return out

    def t_quantile(self, nu, q):
        """The t quantile ``z(ν, q)``, ``q ≤ ½``: bicubic (4-point Lagrange in ``c = 1/ν``
        and in ``λ = −log 2q``) interpolation of ``ζ/λ``, ``ζ = asinh z``.

        The sampled density is that of the interpolant, ``dq/dz``: bilinear interpolation
        put a saw-tooth of up to 0.5 % on it (1.9e-3 rms at γ = 200) and a smooth 1e-3
        bias on the tail probability, although ``z`` was within 4e-4; the bicubic is within
        ~1e-4 of the exact density (tests/test_distribution_sampling.py).
        """
        t = self.t
        c0, c1, nc = _TQ_C
        l0, l1, nl = _TQ_L
        c = 1 / as_type(t, nu) if dr.is_array_v(nu) else t(1 / nu)
        ic, wc = _cubic_stencil(c, c0, c1, nc)
        lam = -fm.log(2 * q)
        il, wl = _cubic_stencil(lam, l0, l1, nl)
        i = self.u(ic * nl + il)
        zeta_l = 0
        for a in range(4):
            row = 0
            for b in range(4):
                row = dr.fma(wl[b], dr.gather(t, self.tq, i + (a * nl + b)), row)
            zeta_l = dr.fma(wc[a], row, zeta_l)
        e = fm.exp(lam * zeta_l)
        return 0.5 * (e - 1 / e)


class _GammaTables:
    """The tables of :class:`_Tables` for one γ, evaluated; same interface.

    - first slope: the coarse table cut down to γ (linear in ``1/(γ − 1)``), interpolated
      bilinearly and followed by one Newton step, until :meth:`build_fine` (run by the first
      visible sampling outside a symbolic scope, or by :meth:`STD.prepare_sampling`) has
      solved ξ exactly (float64) on a fine (η, p) grid for this γ (:data:`_GT_C`,
      :data:`_GT_P`, ~0.1 s): then a cubic × quadratic lookup and no Newton step;
    - t quantile: 4-point Lagrange in ``1/ν`` done once (a 1-D cubic of ``z/λ`` in ``λ`` per lane);
    - the per-γ fit of the marginal's tail (:class:`_TailFit`) for the Newton residual (of
      the coarse start's step, and of the implicit-function derivative).
    """

    def __init__(self, tab, dist):
        t = self.t = tab.t
        self.u = tab.u
        self.tail = _TailFit(dist, t)
        self.fine = None
        with dr.suspend_grad():
            # an opaque γ: a literal would compile the cutting kernels anew for every value
            g = dr.detach(dist._g) if dr.is_array_v(dist._g) else dr.opaque(t, dist._g)
            dr.make_opaque(g)
            self._g = g
            _, nc, np_ = (len(n) for n in _fs_nodes())
            g0, g1, ng = _FS_G
            ig, wg = _grid_index(1 / (g - 1), g0, g1, ng, t)
            k = dr.arange(self.u, nc * np_)
            base = self.u(ig) * (nc * np_) + k
            v0 = dr.gather(t, tab.first, base)
            self.first = dr.fma(wg, dr.gather(t, tab.first, base + nc * np_) - v0, v0)
            c0, c1, nt = _TQ_C
            l0, l1, nl = _TQ_L
            ic, wc = _cubic_stencil(1 / (2 * g - 1), c0, c1, nt)
            k = dr.arange(self.u, nl)
            col = 0
            for a in range(4):
                col = dr.fma(wc[a], dr.gather(t, tab.tq, (self.u(ic) + a) * nl + k), col)
            # z/λ = sinh(λ ζ/λ)/λ at the nodes (λ floored at 1e-6, as the table was built)
            t64 = dr.float64_array_t(t)
            lam = dr.maximum(dr.linspace(t64, l0, l1, nl), 1e-6)
            self.zq = t(dr.sinh(lam * t64(col)) / lam)
            dr.eval(self.first, self.zq)
        self._np = np_
        self._ncol = len(_piecewise_nodes(_GT_P))

    @property
    def newton_steps(self):
        """Newton steps of the first slope after :meth:`first_slope`: none from the fine table."""
        return 0 if self.fine is not None else _TABLE_NEWTON_STEPS

    def build_fine(self):
        """Solve the fine first-slope table (once; outside a symbolic scope)."""
        if self.fine is not None:
            return
        import numpy as np
        t = self.t
        t64 = dr.float64_array_t(t)
        with dr.suspend_grad():
            eta, p = (a.ravel() for a in np.meshgrid(_piecewise_nodes(_GT_C),
                                                     _piecewise_nodes(_GT_P), indexing="ij"))
            start = self._coarse_slope(t(eta), t(1 / (1 + np.exp(-p))))
            g64 = t64(self._g)
            fit = _TailFit(_GammaValue(g64), t64)
            xi = _solve_first_slopes(g64, np.sinh(eta), p, t, start=t64(start),
                                     steps=_GT_SOLVE_STEPS, tail_fit=fit)
            fine = t(xi)
            dr.eval(fine)
        self.fine = fine

    def _coarse_slope(self, eta, u1):
        """Bilinear interpolation of the coarse cut table at (η, u₁)."""
        t = self.t
        ic, wc, _ = _two_step_index(eta, _FS_C)
        ip, wp, _ = _two_step_index(_logit(u1), _FS_P)
        i = self.u(ic * self._np + ip)
        v00, v01 = dr.gather(t, self.first, i), dr.gather(t, self.first, i + 1)
        v10, v11 = dr.gather(t, self.first, i + self._np), dr.gather(t, self.first, i + self._np + 1)
        a = dr.fma(wp, v01 - v00, v00)
        return dr.fma(wc, dr.fma(wp, v11 - v10, v10) - a, a)

    def first_slope(self, g, eta, u1):
        """ξ at (η = asinh μ, p = logit u₁) for this γ: interpolation of the fine table
        (4-point Lagrange in η, 3-point in p, within each uniform piece of :data:`_GT_C` and
        :data:`_GT_P`), or the coarse bilinear start before :meth:`build_fine`."""
        t = self.t
        if self.fine is None:
            return self._coarse_slope(eta, u1)
        ic, wc = _piecewise_cubic_stencil(eta, _GT_C)
        ip, wp = _piecewise_quadratic_stencil(_logit(u1), _GT_P)
        i = self.u(ic * self._ncol + ip)
        out = 0
        for a in range(4):
            row = 0
            for b in range(3):
                row = dr.fma(wp[b], dr.gather(t, self.fine, i + (a * self._ncol + b)), row)
            out = dr.fma(wc[a], row, out)
        return out

    def t_quantile(self, nu, q):
        """The t quantile ``z(q)``, ``q ≤ ½``, for this γ: 4-point Lagrange in ``λ = −log 2q``
        of ``z/λ`` (:attr:`zq`: the cut ``ζ/λ`` of :meth:`_Tables.t_quantile` turned into
        ``sinh ζ/λ`` at the nodes, in float64).  With γ fixed no ``asinh`` is needed to make the
        interpolation across ν linear: ``z/λ`` itself is smooth (``∝ e^{λ/ν}/λ`` in the tail,
        cubic error ~(h/ν)⁴ at the step h = 0.015), so no ``exp`` per lane."""
        t = self.t
        l0, l1, nl = _TQ_L
        lam = -fm.log(2 * q)
        il, wl = _cubic_stencil(lam, l0, l1, nl)
        i = self.u(il)
        z_l = 0
        for b in range(4):
            z_l = dr.fma(wl[b], dr.gather(t, self.zq, i + b), z_l)
        return lam * z_l


#: Chebyshev terms of the tail factor T (:class:`_TailFit`), and its node scale k(γ).
_TAIL_TERMS = 14
#: Lentz steps of T's float64 node values (30, the float64 default, is 1e-6 off at γ = 1000).
_NODE_CF_STEPS = 120


def _tail_scale(g):
    """``k`` of the variable ``z = k/(k + |x̃|)``: heavy tails (small γ) prefer a small k."""
    return 1.0 if g < 2 else (2.0 if g <= 10 else 4.0)


class _GammaValue:
    """Stands in for a distribution where only its γ (``_g``) is read (:class:`_TailFit`)."""

    def __init__(self, g):
        self._g = g


class _TailFit:
    """The tail of the 1-D marginal as ``1 − F2(|x̃|) = w^a · T(z)/(2a B(a, ½))`` for one γ.

    ``a = γ − 1``, ``w = a/(a + x̃²)``, ``z = k/(k + |x̃|)``.  ``T = √y · H(a, ½, w)``
    (``y = 1 − w``, ``H`` the continued fraction of ``I_w(a, ½)``, formulas.md §2.3, §3.6) is
    smooth on [0, 1] (``T(1) = a B(a, ½)``, the tail ½ at ``x̃ = 0``); it is interpolated in
    ``z`` by :class:`~ilstd.distributions.chebyshev.ChebyshevFit` from its exact float64
    values (the upper branch ``a B/w^a − 2a √y H(½, a, y)`` near ``x̃ = 0``), with AD in γ.
    Max relative error of the float32 tail against a 200-step float64 reference
    (tests/test_distributions.py): 3.2e-7 at γ = 30, 1.1e-6 at 200, 5.3e-6 at 1000 (where
    the tail is 2e-20; NumPy prototype of the fit alone: 3e-7 for γ ≤ 2, 5e-8 at 4).
    """

    def __init__(self, dist, t):
        from ..._numerics.chebyshev import ChebyshevFit
        t64 = dr.float64_array_t(t)
        if dr.is_array_v(dist._g):
            g = to_float(t64, dist._g)
            dr.make_opaque(g)            # keeps its AD edge; a literal γ would mean a kernel per value
        else:
            g = dr.opaque(t64, dist._g)
        gv = float(dr.detach(g)[0])
        k = dr.opaque(t64, _tail_scale(gv))
        a = g - 1
        log_b = dr.lgamma(a) + 0.5 * _LOG_PI - dr.lgamma(a + 0.5)         # log B(a, ½)

        def values(z):
            x = k * (1 - z) / z
            x2 = x * x
            den = a + x2
            w, y = a / den, x2 / den
            lo = w < (a + 1) / (a + 2.5)
            h = betacf(dr.select(lo, a, 0.5), dr.select(lo, 0.5, a), dr.select(lo, w, y), _NODE_CF_STEPS)
            upper = a * dr.exp(log_b + a * log1p(x2 / a)) - 2 * a * dr.sqrt(y) * h
            return dr.select(lo, dr.sqrt(y) * h, upper)

        self.fit = ChebyshevFit(values, _TAIL_TERMS, t)
        self.k = t(k)                     # opaque: no new kernel when k(γ) changes
        dr.eval(self.k)
        inv_2ab = dr.exp(-log_b) / (2 * a)
        log_k1 = dr.lgamma(g - 0.5) - dr.lgamma(g) + 0.5 * dr.log(a) - 0.5 * _LOG_PI
        log2_kj = (log_k1 + dr.log(a / (2 * g - 3))) * (1 / _LN2)
        self.inv_2ab, self.log2_kj = t(inv_2ab), t(log2_kj)
        self.kj, self.k1_kj = t(dr.exp(log_k1) * a / (2 * g - 3)), t((2 * g - 3) / a)
        dr.eval(self.inv_2ab, self.log2_kj, self.kj, self.k1_kj)

    def __call__(self, ax):
        """``T`` at ``|x̃| = ax``."""
        return self.fit(self.k / (self.k + ax))


def _cubic_stencil(x, x0, x1, n):
    """First node and the four 4-point Lagrange weights of ``x`` on the uniform grid of
    ``n`` nodes over [x0, x1] (``x`` clamped; the stencil shifted inside at the ends)."""
    f = (dr.clip(x, x0, x1) - x0) * ((n - 1) / (x1 - x0))
    i0 = dr.clip(dr.floor(f) - 1, 0, n - 4)
    return i0, _lagrange4(f - i0)                    # position in the stencil i0 … i0 + 3


def _table_eta(mu):
    """The table variable ``η = asinh μ``, as ``sign μ · log(|μ| + √(1 + μ²))`` (one log; the
    absolute error, ~1e-7, is all an index needs; ``|μ| ≤ 1e15``)."""
    return dr.mulsign(fm.log(dr.abs(mu) + dr.sqrt(dr.fma(mu, mu, 1))), mu)


def _logit(u1):
    """The table variable ``p = log(u₁/(1 − u₁))`` (one log), ``u₁ ∈ [1e-30, 1)``."""
    return fm.log(u1 / dr.maximum(1 - u1, tiny(float_t(u1))))


def _lagrange4(y):
    """The 4-point Lagrange weights at position ``y`` of a stencil of nodes 0, 1, 2, 3."""
    y1, y2, y3 = y - 1, y - 2, y - 3
    return (-(y1 * y2 * y3) * (1 / 6), (y * y2 * y3) * 0.5,
            -(y * y1 * y3) * 0.5, (y * y1 * y2) * (1 / 6))


def _piecewise_nodes(spec):
    """Nodes of a grid of two uniform pieces, ``spec = (low, switch, high, 1/step₁, 1/step₂)``,
    the switch node stored in both (each piece is interpolated on its own)."""
    import numpy as np
    x0, xm, x1, k1, k2 = spec
    n1, n2 = int(round((xm - x0) * k1)), int(round((x1 - xm) * k2))
    return np.concatenate([x0 + np.arange(n1 + 1) / k1, xm + np.arange(n2 + 1) / k2])


def _piecewise_position(x, spec):
    """``(low, f, n)`` of ``x`` on :func:`_piecewise_nodes`: whether it lies in the first piece,
    its position in node steps from the start of its piece (``x`` clamped to the grid), and
    the number of steps of that piece."""
    x0, xm, x1, k1, k2 = spec
    n1, n2 = int(round((xm - x0) * k1)), int(round((x1 - xm) * k2))
    low = x < xm
    f = dr.select(low, (dr.maximum(x, x0) - x0) * k1, (dr.minimum(x, x1) - xm) * k2)
    return low, f, n1, n2


def _piecewise_cubic_stencil(x, spec):
    """First node and 4-point Lagrange weights of ``x`` on :func:`_piecewise_nodes`: within the
    piece that holds ``x``, the stencil shifted inside at its ends, so that no stencil
    straddles the change of step."""
    low, f, n1, n2 = _piecewise_position(x, spec)
    i0 = dr.clip(dr.floor(f) - 1, 0, dr.select(low, n1 - 3, n2 - 3))
    return i0 + dr.select(low, 0, n1 + 1), _lagrange4(f - i0)


def _piecewise_quadratic_stencil(x, spec):
    """First node and 3-point Lagrange weights of ``x`` on :func:`_piecewise_nodes`: the
    nearest node and its two neighbours within the piece that holds ``x``, shifted inside at
    the piece's ends."""
    low, f, n1, n2 = _piecewise_position(x, spec)
    i0 = dr.clip(dr.round(f) - 1, 0, dr.select(low, n1 - 2, n2 - 2))
    y = f - i0 - 1                                   # position relative to the middle node
    return i0 + dr.select(low, 0, n1 + 1), (0.5 * y * (y - 1), 1 - y * y, 0.5 * y * (y + 1))


def _solve_first_slopes(g, mu_n, p, t, start=None, steps=_BUILD_STEPS, tail_fit=None):
    """float64 first visible slopes ξ (exact regime, safeguarded Newton with bisection) at
    ``μ = mu_n``, ``u₁ = 1/(1 + e^−p)`` (NumPy arrays), for float64 γ ``g`` (an array of one
    or ``len(p)`` values), within the float32 slope clamp of type ``t``; ``start``: float64
    starting values (default: the generic GGX-mapped start).  The residual is the reference
    :meth:`STD._visible_residual`, or with ``tail_fit`` (a float64 :class:`_TailFit` of this
    one γ) :meth:`STD._visible_residual_fit`, ~10× cheaper (the fit's tail is within ~3e-7)."""
    import numpy as np
    from ..base import _slope_max
    t64 = type(g)
    d = STD.__new__(STD)
    MicrofacetDistribution.__init__(d, 1.0, validate=False)
    d._setup(g, "exact")
    cs, ss = t64(mu_n / np.sqrt(1 + mu_n * mu_n)), t64(1 / np.sqrt(1 + mu_n * mu_n))
    mu, _, log_phi = d._visible_setup(cs, ss)
    log_u = t64(-np.log1p(np.exp(-p)))
    u = t64(1 / (1 + np.exp(-p)))
    xmax = _slope_max(t)                  # the float32 clamp
    lo = -dr.asinh(xmax) + 0 * mu
    hi = dr.asinh(dr.minimum(mu, xmax))
    s = MicrofacetDistribution._visible_start(d, mu, u, log_u, cs, t64)[0] if start is None else start
    s = dr.clip(s, lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))
    dr.eval(mu, log_phi, log_u, lo, hi, s)

    def residual(s):
        if tail_fit is None:
            return d._visible_residual(s, mu, log_phi, log_u)
        return STD._visible_residual_fit(d, s, mu, log_phi, log_u, tail_fit)

    def step(i, s, lo, hi):
        f, df = residual(s)
        lo = dr.select(f < 0, s, lo)
        hi = dr.select(f >= 0, s, hi)
        s_new = s - f / dr.maximum(df, 1e-300)
        inside = (s_new >= lo) & (s_new <= hi)
        return i + 1, dr.select(inside, s_new, 0.5 * (lo + hi)), lo, hi

    # one symbolic loop: one trace and one kernel instead of one per step
    i = dr.zeros(dr.uint32_array_t(t64), dr.width(s))
    return dr.while_loop((i, s, lo, hi), lambda i, s, lo, hi: i < steps, step)[1]


def _build_tables(t):
    """Solve the grid nodes in float64 (exact regime, ``_BUILD_STEPS`` safeguarded Newton
    steps from the generic starts) and store them as type ``t``, evaluated."""
    import numpy as np
    t64 = dr.float64_array_t(t)
    with dr.suspend_grad():
        # first visible slope
        g, c, p = _fs_nodes()
        G, C, P = (a.ravel() for a in np.meshgrid(g, c, p, indexing="ij"))
        s = _solve_first_slopes(t64(1 + 1 / G), np.sinh(C), P, t)
        first = t(s)
        # Student-t quantile
        c0, c1, nc = _TQ_C
        l0, l1, nl = _TQ_L
        CC, LL = (a.ravel() for a in np.meshgrid(np.linspace(c0, c1, nc), np.linspace(l0, l1, nl),
                                                  indexing="ij"))
        d = STD.__new__(STD)
        MicrofacetDistribution.__init__(d, 1.0, validate=False)
        nu = 1 / CC
        d._setup(t64(0.5 * (nu + 1)), "exact")
        LL = np.maximum(LL, 1e-6)              # ζ/λ is stored: its limit at λ = 0
        q = t64(0.5 * np.exp(-LL))
        nu64 = t64(nu)
        n = math.sqrt(2) * dr.erfinv(1 - 2 * q)
        n2 = n * n
        z0 = n + n * (n2 + 1) / (4 * nu64) + n * (5 * n2 * n2 + 16 * n2 + 3) / (96 * nu64 * nu64)
        dr.eval(q, z0)
        z = _t_newton(d._t_residuals(t64), q, dr.atan(z0), _BUILD_STEPS, evaluate=True)
        tq = t(dr.asinh(z) / t64(LL))
        dr.eval(first, tq)
    return _Tables(t, first, tq)


def _get_tables_if_built(t):
    """The tables of ``t`` if :func:`prepare_tables` (or a sampler) has built them, else None."""
    return _TABLES.get(t) if t is not float and not is_double(t) else None


def _get_tables(t):
    """The tables of float32 type ``t``, built on first use outside a symbolic scope;
    None inside one when :func:`prepare_tables` was not called for ``t`` beforehand."""
    tab = _TABLES.get(t)
    if tab is None and not dr.flag(dr.JitFlag.SymbolicScope):
        tab = _TABLES[t] = _build_tables(t)
    return tab


def prepare_tables(float_type=None):
    """Build (once) the starting-point tables of float32 STD visible sampling for
    ``float_type`` (a float32 Dr.Jit array type, e.g. ``mi.Float`` of an llvm/cuda
    variant; default: ``mi.Float`` of the current Mitsuba variant).

    Call it outside any symbolic scope (before a Mitsuba render or a ``dr.while_loop``
    that samples STD): inside one the tables cannot be built, and sampling falls back
    to the Newton iterations from generic starts (correct, ~10× slower).  Float64 and
    Python-float types need no table; for them this does nothing.  Returns True when
    the tables exist for ``float_type`` afterwards.
    """
    if float_type is None:
        import mitsuba as mi
        float_type = mi.Float
    t = float_t(float_type()) if dr.is_array_v(float_type) else float_type
    if t is float or is_double(t):
        return False
    if dr.flag(dr.JitFlag.SymbolicScope):
        if t not in _TABLES:
            raise RuntimeError("ilstd.distributions.std.prepare_tables: called inside a symbolic "
                               "scope (call it before the loop or render)")
        return True
    return _get_tables(t) is not None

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
"""
from __future__ import annotations

import math

import drjit as dr

from .._array import as_type, float_t, is_double, lgamma64, log1p, log1p_sq, hypot, tiny, to_float
from .._validate import as_values, check_range, check_width
from ..special import betacf, betainc
from .base import MicrofacetDistribution, _NEWTON_STEPS, _implicit_step, softplus

__all__ = ["STD", "GAMMA_ASYMPTOTIC"]

#: Above this γ, float32 kernels evaluate STD by its 1/γ expansion around
#: Beckmann (the continued fraction loses float32 precision there: 2.6e-3 at
#: γ = 1000, 0.5 at 1e6, while the expansion is within 9e-4 of the float64
#: value at 1000).  float64 kernels always use the exact forms.
GAMMA_ASYMPTOTIC = 1000.0

_SQRT_PI = math.sqrt(math.pi)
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

    def __init__(self, sigma=0.3, gamma=4.0, *, validate=True):
        super().__init__(sigma, validate=validate)
        if validate:
            check_range("gamma", gamma, gt=1.5)
            check_width(sigma_u=self.sigma_u, sigma_v=self.sigma_v, gamma=gamma)
        self.gamma = gamma
        t = float_t(gamma, self.sigma_u, self.sigma_v)
        g = to_float(t, gamma) if t is not float else float(gamma)
        self._g = g
        self._a = g - 1
        log_r = lgamma64(t, g - 0.5) - lgamma64(t, g)
        self._log_r = log_r
        self._c = dr.exp(log_r) / (4 * _SQRT_PI)            # C of §3.4
        self._log_k1 = log_r + 0.5 * dr.log(self._a) - 0.5 * _LOG_PI   # K1 of §2.3
        self._regime = "exact" if is_double(t) else _regime(gamma)

    def _params_repr(self):
        from .base import _short
        return f"{super()._params_repr()}, gamma={_short(self.gamma)}"

    def _parameters(self):
        return (self.sigma_u, self.sigma_v, self.gamma)

    # ------------------------------------------------------------------ NDF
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
        """``r = sqrt((γ − 1) expm1(L))``, ``L = −ln(u)/(γ − 1)``, overflow-free."""
        from .._array import expm1
        t = float_t(u)
        big_l = -dr.log(u) / self._a
        large = big_l > 30
        r_small = dr.sqrt(self._a * expm1(dr.select(large, 0, big_l)))
        r_large = dr.exp(0.5 * (dr.log(self._a) + dr.minimum(big_l, 600)))
        from .base import _slope_max
        return dr.minimum(dr.select(large, r_large, r_small), _slope_max(t))

    # ------------------------------------------------------------- Smith Λ
    def _excess(self, c, s):
        """``A = cos θ · Λ`` (§3.6, overflow-free at grazing angles)."""
        if self._regime == "exact":
            return self._excess_exact(c, s)
        if self._regime == "asymptotic":
            return self._excess_asymptotic(c, s)
        return dr.select(self._g > GAMMA_ASYMPTOTIC, self._excess_asymptotic(c, s),
                         self._excess_exact(c, s))

    def _excess_exact(self, c, s):
        t = float_t(c, s)
        g, a, C = as_type(t, self._g), as_type(t, self._a), self._c
        s2, c2 = s * s, c * c
        den = dr.maximum(c2 + a * s2, tiny(t))
        w, v = a * s2 / den, c2 / den
        w_s = (g + 1) / (g + 1.5)
        branch_a = w <= w_s
        # One continued fraction per lane, with the arguments of either branch.
        h = betacf(dr.select(branch_a, g, 0.5), dr.select(branch_a, -0.5, a),
                   dr.select(branch_a, dr.minimum(w, w_s), dr.minimum(v, 1 - w_s)))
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
        h = betacf(dr.select(lo, a, 0.5), dr.select(lo, 0.5, a), dr.select(lo, w, y))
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

    def _conditional_slope(self, x, u):
        """ỹ | x̃ is Student-t with ν = 2γ − 1 and scale √((γ − 1 + x̃²)/ν) (§5.2)."""
        t = float_t(x, u)
        g = self._g
        nu = 2 * g - 1
        eps = 1e-15 if is_double(t) else 1e-7
        q = dr.clip(dr.minimum(u, 1 - u), eps, 0.5)
        sign = dr.select(u > 0.5, 1.0, -1.0)
        # Cornish–Fisher expansion of the t quantile about the normal quantile.
        n = math.sqrt(2) * dr.erfinv(1 - 2 * q)
        n2 = n * n
        z0 = n + n * (n2 + 1) / (4 * nu) + n * (5 * n2 * n2 + 16 * n2 + 3) / (96 * nu * nu)
        if self._regime == "asymptotic":
            z = z0
        else:
            log_b = self._log_r + 0.5 * _LOG_PI          # log B(γ − ½, ½)

            def residual(z):
                z2 = z * z
                l1p = log1p(z2 / nu)
                tail = 0.5 * betainc(g - 0.5, 0.5, nu / (nu + z2), z2 / (nu + z2), log_beta_ab=log_b,
                                     log_x=-l1p, log_y=-log1p(nu / dr.maximum(z2, tiny(t))))
                dens = dr.exp(-log_b - 0.5 * dr.log(nu) - g * l1p)
                return tail - q, dens

            with dr.suspend_grad():
                lo, hi = 0.0, 0.5 * math.pi
                s = dr.clip(dr.atan(z0), 0, 0.5 * math.pi * 0.999)
                for _ in range(_NEWTON_STEPS[is_double(t)]):
                    z = dr.tan(s)
                    f, dens = residual(z)
                    lo = dr.select(f > 0, s, lo)
                    hi = dr.select(f <= 0, s, hi)
                    s_new = s + f / dr.maximum(dens * (1 + z * z), tiny(t))
                    inside = (s_new >= lo) & (s_new <= hi)
                    s = dr.select(inside, s_new, 0.5 * (lo + hi))
                z_star = dr.tan(s)
            z = z_star
            if self._needs_grad():
                # implicit step in s = atan z, where ∂f/∂s = −dens (1 + z²) stays representable
                f, dens = residual(z_star)
                z = dr.tan(_implicit_step(s, -f, dens * (1 + z_star * z_star)))
            if self._regime == "mixed":
                z = dr.select(g > GAMMA_ASYMPTOTIC, z0, z)
        return sign * z * (hypot(dr.sqrt(self._a), x) / dr.sqrt(nu))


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

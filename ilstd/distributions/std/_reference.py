"""The reference forms of STD: float64 kernels, and the references of the float32 ones.

Each function takes the γ constants ``k`` (:func:`._constants.std_constants`) and its
arguments.  These are the forms float64 kernels run, and those the tests compare every
float32 kernel of :mod:`._fast` and :mod:`._lambda_fit` with.  Notation (docs/theory/std.md):
``a = γ − 1``; ``c = cos θ``, ``s = σ_ω sin θ``; ``w = a s²/(c² + a s²)``, ``v = 1 − w``;
``H(A, B, x)`` the continued fraction of the incomplete beta function
(:func:`~ilstd._numerics.special.betacf`, Lentz's algorithm).
"""
from __future__ import annotations

import math

import drjit as dr

from ..._numerics.arrays import as_type, expm1, float_t, log1p, log1p_sq, tiny
from ..._numerics.special import betacf, betainc
from ..base import _residual_from_cdf, _slope_max

__all__ = ["excess", "marginal", "visible_cdf_log", "visible_residual", "t_residual", "sample_r",
           "visible_guess", "cornish_fisher"]

_LOG_PI = math.log(math.pi)


def excess(k, c, s, steps=None):
    """``A = cos θ · Λ`` by the two branches of the cancellation-free form (Ribardière et al.
    2017, Eq. 13 rewritten; docs/theory/std.md), with ``C = Γ(γ − ½)/(4√π Γ(γ))``:

        A_A = C w^a √den (2/(2γ − 3) + (w/γ) H(γ, −½, w))                     (w ≤ w_s)
        A_B = 4 C a^{3/2}/(2γ − 3) w^{γ − 3/2} s − ½ c (1 − I_v(½, a))           (w > w_s)

    ``den = c² + a s²``, ``w_s = (γ + 1)/(γ + 1.5)``; ``steps``: continued-fraction steps
    (default :data:`~ilstd._numerics.special.DEFAULT_CF_STEPS`)."""
    t = float_t(c, s)
    g, a, C = as_type(t, k.g), as_type(t, k.a), k.c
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


def _log_beta_a_half(k, a):
    """``log B(γ − 1, ½) = −log(R (γ − 1)/√π)`` (``a = γ − 1``)."""
    return -(k.log_r + dr.log(a) - 0.5 * _LOG_PI)


def marginal(k, x):
    """``(F2, J, P2)`` of the 1-D Student-t slope marginal (docs/theory/std.md), overflow-free:
    ``1 − F2(|x|) = ½ I_w(a, ½)`` with ``w = a/(a + x²)``, ``P2 = K1 (1 + x²/a)^(½ − γ)``,
    ``J = ∫_{−∞}^x s P2(s) ds = −K1 a/(2γ − 3) (1 + x²/a)^(3/2 − γ)``."""
    t = float_t(x)
    g, a = k.g, k.a
    sa = dr.sqrt(a)
    l1p = log1p_sq(x, sa)                         # log(1 + x²/a)
    w, y, log_y = _t_weights(x, sa, t)
    tail = 0.5 * betainc(a, 0.5, w, y, log_beta_ab=_log_beta_a_half(k, a), log_x=-l1p, log_y=log_y)
    f2 = dr.select(x < 0, tail, 1 - tail)
    p2 = dr.exp(k.log_k1 + (0.5 - g) * l1p)
    j = -dr.exp(k.log_k1 + (1.5 - g) * l1p) * (a / (2 * g - 3))
    return f2, j, p2


def visible_cdf_log(k, x, mu, log_phi):
    """``(log C(x), log C'(x))`` of the visible-slope CDF ``C = (μ F2 − J)/Φ`` (Heitz & d'Eon
    2014; docs/theory/sampling.md), accurate in the power-law lower tail.

    ``μ F2 − J = (−J) (1 + μ F2/(−J))`` with ``log F2`` from the continued fraction in log
    form, so nothing underflows for ``|x|`` up to 1e30."""
    t = float_t(x)
    g, a = as_type(t, k.g), as_type(t, k.a)
    sa = dr.sqrt(a)
    log_b = _log_beta_a_half(k, a)
    l1p = log1p_sq(x, sa)
    w, y, log_y = _t_weights(x, sa, t)
    lo = w < (a + 1) / (a + 2.5)
    h = betacf(dr.select(lo, a, 0.5), dr.select(lo, 0.5, a), dr.select(lo, w, y))
    # lower branch: tail = ½ w^a y^½ / (a B) · H; upper: tail = ½ (1 − y^½ w^a/(½ B) H)
    log_front = -a * l1p + 0.5 * log_y - log_b
    log_tail_lo = math.log(0.5) + log_front - dr.log(a) + dr.log(dr.maximum(h, tiny(t)))
    tail_hi = 0.5 * (1 - dr.exp(log_front) * 2 * h)
    log_tail = dr.select(lo, log_tail_lo, dr.log(dr.maximum(tail_hi, tiny(t))))
    log_mj = k.log_k1 + (1.5 - g) * l1p + dr.log(a / (2 * g - 3))     # log(−J)
    neg = x < 0
    ratio = mu * dr.exp(dr.minimum(log_tail - log_mj, 80))                 # μ F2/(−J), x < 0
    log_num_neg = log_mj + log1p(dr.maximum(ratio, -1 + 1e-7))
    num_pos = mu * (1 - dr.exp(log_tail)) + dr.exp(log_mj)
    log_num = dr.select(neg, log_num_neg, dr.log(dr.maximum(num_pos, tiny(t))))
    log_c = log_num - log_phi
    log_dc = (dr.log(dr.maximum(mu - x, tiny(t))) + k.log_k1 + (0.5 - g) * l1p) - log_phi
    return log_c, log_dc


def visible_residual(k, xi, mu, log_phi, log_u):
    """``(log C(x) − log u, d log C/dξ)`` at ``x = sinh ξ``, from :func:`visible_cdf_log`: the
    Newton residual of the first visible slope (docs/theory/sampling.md)."""
    return _residual_from_cdf(lambda x: visible_cdf_log(k, x, mu, log_phi), xi, log_u)


def t_residual(k, t):
    """The residual ``(z, q) → (tail(z) − q, density(z))`` of the Student-t quantile of the
    conditional slope, ``ν = 2γ − 1``: ``tail = ½ I_x(γ − ½, ½)``, ``x = ν/(ν + z²)``, by
    :func:`~ilstd._numerics.special.betainc` (docs/theory/sampling.md).  Its derivatives stay
    finite at any γ."""
    g = k.g
    nu = 2 * g - 1
    log_b = k.log_r + 0.5 * _LOG_PI          # log B(γ − ½, ½)

    def residual(z, q):
        z2 = z * z
        l1p = log1p(z2 / nu)
        tail = 0.5 * betainc(g - 0.5, 0.5, nu / (nu + z2), z2 / (nu + z2), log_beta_ab=log_b,
                             log_x=-l1p, log_y=-log1p(nu / dr.maximum(z2, tiny(t))))
        dens = dr.exp(-log_b - 0.5 * dr.log(nu) - g * l1p)
        return tail - q, dens

    return residual


def cornish_fisher(nu, q):
    """The Cornish–Fisher expansion of the Student-t quantile ``z(q)`` (ν degrees of freedom,
    ``q ≤ ½`` the upper tail) about the normal quantile ``n``:
    ``z ≈ n + n (n² + 1)/(4ν) + n (5n⁴ + 16n² + 3)/(96ν²)``; the start of the Newton iteration."""
    n = math.sqrt(2) * dr.erfinv(1 - 2 * q)
    n2 = n * n
    return n + n * (n2 + 1) / (4 * nu) + n * (5 * n2 * n2 + 16 * n2 + 3) / (96 * nu * nu)


def sample_r(k, u):
    """Radial inverse CDF of ``D cos θ``: ``r = sqrt((γ − 1) expm1(L))``, ``L = −ln(u)/(γ − 1)``
    (docs/theory/sampling.md), with ``expm1`` by Kahan's trick and ``r = e^{(log a + L)/2}``
    for ``L > 30``; the reference of :meth:`STD._sample_r`."""
    t = float_t(u)
    big_l = -dr.log(u) / k.a
    large = big_l > 30
    r_small = dr.sqrt(k.a * expm1(dr.select(large, 0, big_l)))
    r_large = dr.exp(0.5 * (dr.log(k.a) + dr.minimum(big_l, 600)))
    return dr.minimum(dr.select(large, r_large, r_small), _slope_max(t))


def visible_guess(k, x_ggx):
    """Newton's start for the first visible slope from the GGX visible slope of the same
    sample: the lower tail of the visible CDF is ``∝ |x|^(2 − 2γ)`` (GGX: ``|x|⁻²``), and
    Gaussian as γ → ∞; the wider of the two mapped guesses."""
    ax = dr.abs(x_ggx)
    power = dr.exp(dr.log(dr.maximum(ax, 1)) / k.a)
    gauss = dr.sqrt(1 + dr.log(dr.maximum(ax * ax, 1)))
    return dr.select(ax > 1, dr.sign(x_ggx) * dr.maximum(power, gauss), x_ggx)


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

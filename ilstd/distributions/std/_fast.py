"""The float32 kernels of STD: the same formulas as :mod:`._reference`, in cheaper forms.

- :func:`excess`: Λ by the forward (Wallis) recurrence of the continued fraction
  (:func:`~ilstd._numerics.special.betacf_wallis`) on coefficients of γ only;
- :func:`visible_residual`: the Newton residual of the first visible slope with two
  ``log`` and two ``exp``; :func:`visible_residual_fit` the same with the tail of the slope
  marginal from its per-γ Chebyshev fit (:class:`._tail_fit.TailFit`), no continued fraction;
- :func:`t_residual`: the Student-t quantile's residual with one ``log``, one ``exp``;
- :func:`log2_x`: ``log2`` of the ratio ``x`` of :meth:`STD.eval` by the bit-split kernels
  of :mod:`ilstd._numerics.fastmath`.

tests/test_distributions.py compares each with its reference.  Notation as in
:mod:`._reference` (docs/theory/std.md).
"""
from __future__ import annotations

import math

import drjit as dr

from ..._numerics import fastmath as fm
from ..._numerics.arrays import as_type, float_t, is_double, replace_grad, tiny
from ..._numerics.fastmath import exp2, log2_1m
from ..._numerics.special import betacf_coefficients, betacf_select, betacf_wallis

__all__ = ["excess", "visible_residual", "visible_residual_fit", "t_residual", "log2_x",
           "FAST_TERMS", "FAST_KAPPA"]

#: Continued-fraction terms of the float32 kernels, and the branch switch of :func:`excess`
#: in units of the threshold 1.5/(γ + 1.5) of ``v``.
FAST_TERMS = 13
FAST_KAPPA = 0.66

_LN2 = math.log(2.0)
_LOG_PI = math.log(math.pi)


def excess(k, c, s2, terms=FAST_TERMS, kappa=FAST_KAPPA):
    """``A = cos θ · Λ`` for float32, from ``c = cos θ`` and ``s² = σ_ω² sin²θ``.

    The two branches of :func:`._reference.excess` rearranged so that one ``log``, one
    ``exp``, one ``sqrt`` and three divisions serve both, with the continued fraction by
    the forward recurrence (with a 2-periodic tail).  With ``den = c² + a s²``,
    ``w = a s²/den``, ``v = c²/den`` and ``E = w^(γ−1) √den`` (so ``√v w^(γ−1) = c E/den``):

        A_A = C E (2/(2γ − 3) + (w/γ) H(γ, −½, w))                        (v ≥ v_s)
        A_B = 4 C a E/(2γ − 3) − ½ c (1 − 8 C a (c E/den) H(½, a, v))     (v < v_s)

    ``v_s = κ · 1.5/(γ + 1.5)``: branch B loses precision to cancellation above ``v_s``,
    branch A needs more terms below it; κ = :data:`FAST_KAPPA` and :data:`FAST_TERMS`
    terms balance the two (relative error against the reference ≤ 4e-6 for γ ≤ 4, 6e-5 for
    γ ≤ 200, σ tan θ ∈ [1e-3, 3e3]; tests/test_distributions.py).
    """
    t = float_t(c, s2)
    g, a, C = as_type(t, k.g), as_type(t, k.a), k.c
    c2 = c * c
    as2 = a * s2
    den = dr.maximum(c2 + as2, tiny(t))
    inv_den = 1 / den
    w, v = as2 * inv_den, c2 * inv_den
    v_s = kappa * 1.5 / (g + 1.5)                     # branch B for v < v_s
    branch_a = v >= v_s
    pairs = zip(betacf_coefficients(k.g, -0.5, terms + 2), betacf_coefficients(0.5, k.g - 1, terms + 2))
    coefs = [dr.select(branch_a, ca, cb) for ca, cb in pairs]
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


def visible_residual(k, xi, mu, log_phi, log_u):
    """``(log C − log u, d log C/dξ)`` at ``x = sinh ξ`` with two ``log``, two ``exp``
    (docs/theory/sampling.md); the reference is :func:`._reference.visible_residual`.

    With ``z = |x|/√a``, ``w = a/(a + x²)``, ``y = 1 − w`` (both formed from ``z²`` or
    ``1/z²``, whichever is ≤ 1, so nothing overflows up to ``|x|`` = 1e30) and
    ``ℓ = log(1 + x²/a) = −log w``:

    - ``tail = 1 − F2(|x|) = ½ I_w(a, ½)`` by the continued fraction
      (:func:`~ilstd._numerics.special.betacf_select`), ``front = w^a √y / B(a, ½)``;
    - ``−J = K_j w^(a − ½)``, ``K_j = K1 a/(2γ − 3)``, ``P2 = K1 w^(a + ½)``;
    - ``x < 0``: ``log(μ F2 − J) = log K_j − (a − ½) ℓ + log(1 + μ F2/(−J))``, where
      ``F2/(−J) = √(w y) H/(2 a B K_j)`` in the lower branch (no underflow);
      ``x ≥ 0``: ``log(μ (1 − tail) − J)``;
    - ``d log C/dξ = (μ − x) P2 cosh ξ/(μ F2 − J)``, ``P2/(−J) = (K1/K_j) w``.
    """
    t = float_t(xi)
    g, a = k.g, k.a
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
    h = betacf_select(lo, a, 0.5, 0.5, a, dr.select(lo, w, y), FAST_TERMS)
    inv_b = dr.exp(k.log_r + dr.log(a) - 0.5 * _LOG_PI)     # 1/B(a, ½)
    k1 = dr.exp(k.log_k1)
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


def visible_residual_fit(k, xi, mu, log_phi, log_u, tail_fit):
    """:func:`visible_residual` with the tail from its per-γ fit ``tail_fit``
    (:class:`._tail_fit.TailFit`) and the bit-split ``log2``/``exp2``: no continued fraction.

    ``tail = w^a T/(2aB)``; for ``x < 0`` the ratio ``μ F2/(−J) = μ T √w/(2aB K_j)`` needs
    no power, for ``x ≥ 0`` ``num = μ (1 − tail) + K_j w^a/√w``; ``log C`` is taken in base 2
    and returned in natural units, like the derivative.  ``w`` is formed from ``z = |x̃|/√a``
    capped at 1e18 (``z²`` stays finite): beyond, ``log w`` is overestimated, which only
    matters where ``C ≲ (1e18)^(3 − 2γ)``, below the sampler's ``u₁ ≥ 1e-30`` for γ ≥ 2.4, at
    slopes whose normals all lie within 1e-18 of the horizon otherwise.  In float64 (with a
    float64 ``tail_fit``: the solver of the per-γ tables) nothing is capped and Dr.Jit's
    ``log2``/``exp2`` are used.
    """
    a = k.a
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


def t_residual(k, t):
    """The float32 residual ``(z, q) → (tail(z) − q, density(z))`` of the Student-t quantile,
    ``ν = 2γ − 1``: ``tail = ½ I_x(γ − ½, ½)``, ``x = ν/(ν + z²)``, front ``x^(γ−½) √y/B``,
    density ``x^(γ−½) √(1/(ν + z²))/B``: one ``log``, one ``exp``, one ``sqrt``
    (docs/theory/sampling.md); the reference is :func:`._reference.t_residual`."""
    g = k.g
    nu = 2 * g - 1
    inv_beta = dr.exp(-(k.log_r + 0.5 * _LOG_PI))          # 1/B(γ − ½, ½)
    ah = g - 0.5

    def residual(z, q):
        z2 = z * z
        inv = 1 / (nu + z2)
        x, y = nu * inv, z2 * inv
        xa = dr.exp(ah * dr.log(dr.maximum(x, tiny(t))))
        rs = dr.sqrt(inv)
        lo = x < (ah + 1) / (ah + 2.5)
        h = betacf_select(lo, ah, 0.5, 0.5, ah, dr.select(lo, x, y), FAST_TERMS)
        val = xa * (z * rs) * inv_beta * h / dr.select(lo, ah, 0.5)
        tail = 0.5 * dr.select(lo, val, 1 - val)
        return tail - q, xa * rs * inv_beta

    return residual


def log2_x(m, inv_su, inv_sv, inv_a):
    """``(log2 x, 1/b)`` of the reference ratio ``_log_x`` (:mod:`ilstd.distributions.base`)
    for float32 JIT arrays, by
    :func:`~ilstd._numerics.fastmath.log2_1m`.

    ``y = (ρ²/a)/b`` and ``x = m_z²/b`` are two ratios with full relative precision, so
    ``log2_1m`` needs no rounding correction.  ``m_z`` is floored at 1e-30, as in ``log_x``,
    and ``x`` passed as ``(2⁶⁰ m_z)²/b`` (at most 2¹²⁰), a normal float32 down to the floor.
    The derivative is taken unscaled and cancellation-free, with ``y = (ρ²/a)/b``:
    ``d log2 x = (2 dm_z/m_z − db/b)/ln 2 = (2 y dm_z/m_z − d(ρ²/a)/b)/ln 2`` (``b = m_z² + ρ²/a``;
    the first form cancels ``2 dm_z/m_z`` against ``2 m_z dm_z/b`` and loses ``ε/y ~ ε γ``, which
    the exponent γ − 2 then multiplies: the pdf's derivative along ``m`` was 2× off at γ = 10⁹);
    the adjoint ``1/(x ln 2)`` of the scaled ``x`` (down to 2⁻¹²⁰) would flush to zero in
    float32 reverse mode at the small adjoints of a render.  Isotropic σ takes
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
    y = dr.detach(rho2a * inv_b)
    val = log2_1m(dr.square(mzs) * dr.detach(inv_b), y, shift=120)
    return replace_grad(val, mz, 2 * y / (_LN2 * mz), rho2a, -inv_b / _LN2), inv_b

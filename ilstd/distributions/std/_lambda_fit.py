"""STD's float32 Smith Λ by a per-γ Chebyshev fit.

The excess ``A = cos θ · Λ`` is evaluated in the cancellation-free form of
docs/theory/std.md#cancellation-free-form (docs/theory/std.md#continued-fractions for the
overflow-free variables): with ``c = cos θ``, ``s² = σ_ω² sin²θ``, ``a = γ − 1``,
``den = c² + a s²``, ``w = a s²/den``, ``v = c²/den`` and ``C = Γ(γ − ½)/(4√π Γ(γ))``,

    A = C · w^(γ−1) · √den · B(w),      B(w) = 2/(2γ − 3) + (w/γ) ₂F₁(1, γ − ½; γ + 1; w).

All factors are positive (no cancellation, also at grazing angles).  ``B`` is smooth but has a
``√v`` part at ``w → 1`` and its branch points at ``μ² = −a`` (``μ = c/s = cot θ/σ_ω``), so it
is fitted in the variable

    y = c / √(c² + k² s²) = μ/√(μ² + k²) ∈ [0, 1]     (y = 0 grazing, y = 1 normal incidence),

with ``k = min(√a, K_MAX)`` (a detached number: it only reparametrises the fit; for ``k = √a``,
``y = √v`` and ``B(y)`` is analytic except at ``y = −1`` and ``∞``), as

    B = B₀ + w_k · P(2y − 1),     B₀ = 2/(2γ − 3),  w_k = 1 − y² = k² s²/(c² + k² s²),

``P`` the degree-``DEGREE`` Chebyshev interpolant of ``(B − B₀)/w_k`` at the Chebyshev points
(first kind) in ``y``.  Splitting off ``B₀`` keeps float32's relative precision where ``B`` is
close to ``B₀`` (near normal incidence ``B/B₀`` spans ``2(γ − 1)``): ``P`` itself varies by
a factor ≤ ~20, so its Clenshaw rounding stays at float32 level.

Measured fit error of ``B`` (the interpolant in float64 against a 2000-step continued-fraction
reference in NumPy, on 6000 points of ``y ∈ [0, 1]``, 65 values of γ): ≤ 4.9e-8 relative for
every γ ∈ (1.5, 1000] (1.8e-15 at γ = 1.5 + 1e-6, 9e-11 at 1.55, 1.1e-9 at 2, 7.7e-9 at 3,
2.0e-8 at 4, 4.1e-8 at 10, 4.3–4.9e-8 from 30 to 1000).  float32 ``A`` (coefficients rounded
to float32, Clenshaw in float32) is within 4.5e-7 of the float64 reference where
``|(γ − 1) log w| ≤ 2``; beyond, the float32 rounding of ``w`` and of the exponent, amplified
by it, adds up to ~3e-7 ``|(γ − 1) log w|`` where Λ is exponentially small
(tests/test_distributions.py, ``test_lambda_fit_matches_exact``).

The coefficients depend on γ only.  :func:`fit` computes them once per
:class:`~ilstd.distributions.STDShape` (at its construction, outside any symbolic scope): the node values in float64 from the reference machinery (Lentz's
continued fraction :func:`~ilstd._numerics.special.betacf`, 30 to 120 steps by γ (``NODE_CF_STEPS``: the
float64 default of 30 is only 1e-6 accurate at γ = 1000); the two branches of
docs/theory/std.md#continued-fractions), then the
coefficients as a constant matrix times the node vector in Dr.Jit operations, so derivatives
with respect to γ flow through them; ``C`` is folded in, and the results are float32,
evaluated and opaque (a new γ recompiles no kernel).  :func:`excess` is the per-lane kernel
(Clenshaw's recurrence, one ``rsqrt``, one ``sqrt``, one division and one power by
:mod:`ilstd._numerics.fastmath`).  :func:`._fast.excess` (the 13-term continued fraction)
serves per-lane γ, shapes made inside symbolic scopes and float32 types without JIT (the
Mitsuba plugin builds the shape of a uniform γ in ``parameters_changed`` and shares it with
the per-lane STD of a textured σ).  Derivatives are automatic, except that of ``w``, which is written
cancellation-free (:func:`_ratio_w`; float32 ``∂Λ/∂γ`` within 2e-4 of the float64 reference
at γ = 1000, tests/test_distribution_gradients.py).
"""
from __future__ import annotations

import math

import drjit as dr
import numpy as np

from ..._numerics.arrays import tiny
from ..._numerics.fastmath import exp2, log2_1m
from ..._numerics.special import betacf
from ..._numerics.chebyshev import chebyshev_nodes, clenshaw, coefficients
from ._constants import GAMMA_ASYMPTOTIC

__all__ = ["LambdaFit", "fit", "excess", "DEGREE", "K_MAX", "NODE_CF_STEPS", "can_fit"]

#: Degree of the Chebyshev interpolant (``DEGREE + 1`` coefficients).  Measured max relative
#: fit error of ``B`` over γ ∈ (1.5, 1000] (``K_MAX`` = 1.6): 10: 1.1e-6, 11: 4.9e-7,
#: 12: 4.9e-8, 13: 4.7e-8 (all at large γ).
DEGREE = 12

#: Upper bound of the scale ``k`` of the fit variable ``y = μ/√(μ² + k²)``.  ``k = √a`` is best
#: for small γ (no branch point of ``B`` in the finite ``y`` plane); for large γ, ``B`` varies
#: on the scale ``μ ~ 1`` (Beckmann), and ``k ≈ 1.6`` is best (max fit error at degree 12:
#: 4.9e-8 at 1.6; 1.5e-7 at 1.5, 1.4e-7 at 1.8, 3e-6 at 1.2, 6e-7 at 2.2).
K_MAX = 1.6

#: Lentz steps of the float64 node values, by γ: ``(γ_max, steps)``, the first with
#: ``γ ≤ γ_max`` applies.  Measured relative error of ``B``: 30 steps ≤ 2.4e-11 up to γ = 16,
#: 60 steps ≤ 3.5e-11 up to 160, 120 steps ≤ 1.2e-11 up to 1000 (the float64 default of 30 is
#: 9e-7 at 1000).  Fewer steps for smaller γ keep the AD graph of the coefficients small: a
#: backward pass through it costs ~0.1 ms per step (measured: 36 ms at 120 steps, 12 ms at
#: 30); each bucket is one node kernel, compiled once.
NODE_CF_STEPS = ((16.0, 30), (160.0, 60), (1000.0, 120))

_SQRT_PI = math.sqrt(math.pi)


_NODES = chebyshev_nodes(DEGREE + 1)


class LambdaFit:
    """The per-γ constants of :func:`excess` (float32 width-1 opaque Dr.Jit arrays).

    - ``coefs``: ``C · c_k``, the Chebyshev coefficients of ``P`` times ``C``;
    - ``cb0``: ``C · B₀ = C · 2/(2γ − 3)``;
    - ``k2``: ``k²`` (no derivative), ``gamma``: the γ they were made for (a Python float).
    """

    __slots__ = ("t", "coefs", "cb0", "k2", "gamma")

    def __init__(self, t, coefs, cb0, k2, gamma):
        self.t, self.coefs, self.cb0, self.k2, self.gamma = t, coefs, cb0, k2, gamma

    def __repr__(self):
        return f"LambdaFit(gamma={self.gamma:g}, degree={len(self.coefs) - 1}, k2={self.k2[0]:g})"


def can_fit(t, gamma):
    """Whether :func:`fit` applies: a float32 JIT type ``t``, a γ of width 1 and no symbolic
    scope (a fit cannot be evaluated while a loop or call is being recorded)."""
    if t is float or not dr.is_jit_v(t) or dr.type_v(t) != dr.VarType.Float32:
        return False
    if dr.is_array_v(gamma) and dr.width(gamma) != 1:
        return False
    return not dr.flag(dr.JitFlag.SymbolicScope)


def fit(t, g):
    """The :class:`LambdaFit` of γ = ``g`` (``t``: the float32 array type; ``g``: a Python
    float or a width-1 array, possibly carrying a gradient), or None where γ is outside
    (1.5, ``GAMMA_ASYMPTOTIC``] (the callers check the regime too).

    Node values ``(B(y_j) − B₀)/w_k(y_j)`` in float64 with AD: branch A of
    docs/theory/std.md#continued-fractions
    (``w ≤ w_s = (γ + 1)/(γ + 1.5)``) as ``(w/γ) H(γ, −½, w)`` directly (no ``w^(γ−1)``, which
    underflows at large γ), branch B as ``B − B₀ = 2 − √v w^(1−γ)/(2C) + 4 a v H(½, a, v)``
    (``A_B/(C w^(γ−1) √den) − B₀``; ``4a/(2γ − 3) − B₀ = 2``).
    """
    t64 = dr.float64_array_t(t)
    if dr.is_array_v(g):
        gval = float(dr.detach(g)[0])
    else:
        gval = float(g)
    if not (1.5 < gval <= GAMMA_ASYMPTOTIC):
        return None
    if dr.is_array_v(g):
        g64 = t64(g)
        # a literal γ would make the node kernel depend on its value: store it instead
        dr.make_opaque(g64)
    else:
        g64 = dr.opaque(t64, gval)
    a = g64 - 1
    k2 = float(np.float32(min(gval - 1, K_MAX * K_MAX)))
    y = _NODES
    wk = 1 - y * y
    mu2 = t64(k2 * y * y / wk)
    den = mu2 + a
    w, v = a / den, mu2 / den
    w_s = (g64 + 1) / (g64 + 1.5)
    branch_a = w <= w_s
    h = betacf(dr.select(branch_a, g64, 0.5), dr.select(branch_a, -0.5, a),
               dr.select(branch_a, dr.minimum(w, w_s), dr.minimum(v, 1 - w_s)),
               steps=next(n for g_max, n in NODE_CF_STEPS if gval <= g_max))
    c = dr.exp(dr.lgamma(g64 - 0.5) - dr.lgamma(g64)) / (4 * _SQRT_PI)
    diff_a = (w / g64) * h
    diff_b = 2 - dr.sqrt(v) * dr.exp(-a * dr.log(w)) / (2 * c) + 4 * a * v * h
    p = dr.select(branch_a, diff_a, diff_b) / t64(wk)
    coefs = coefficients(c * p, t)
    cb0 = t(c * (2 / (2 * g64 - 3)))
    k2v = dr.opaque(t, k2)
    dr.eval(coefs, cb0)
    for x in coefs + [cb0]:
        dr.make_opaque(x)
    return LambdaFit(t, coefs, cb0, k2v, gval)


def power(a, w, v):
    """``w^a`` for ``w = 1 − v`` given both (each with full relative precision): the one
    power of :func:`excess`, by :mod:`ilstd._numerics.fastmath` (``exp2(a log2 w)``)."""
    return exp2(a * log2_1m(w, v), clip_high=False)          # w ≤ 1


def _ratio_w(a, c, s2, as2, inv_den):
    """``w = a s²/(c² + a s²)`` with the derivative written cancellation-free.

    The automatic derivative of ``as2 · inv_den`` with respect to ``a`` is a difference,
    ``s²/den − a s⁴/den²``, of two terms that cancel to ``w v/a`` (``v = 1 − w``): float32
    loses ``log₁₀(1/v)`` digits, which the exponent ``a`` (where ``v ~ 1/a``) and the
    cancellation of ``log w + v`` in ``∂(a log w)/∂a`` amplify to a 30 % error of ``∂Λ/∂γ``
    at γ = 1000.  Here ``dw = (s² c² da + a c² ds² − 2 a s² c dc)/den²``, each a product.
    """
    w = as2 * inv_den
    if not (dr.grad_enabled(a) or dr.grad_enabled(c) or dr.grad_enabled(s2)):
        return w
    ad, cd, sd = dr.detach(a), dr.detach(c), dr.detach(s2)
    k = dr.square(dr.detach(inv_den)) * cd
    return dr.detach(w) + (k * cd) * (sd * (a - ad) + ad * (s2 - sd)) - (2 * ad * sd * k) * (c - cd)


def excess(lf, a, c, s2):
    """``A = cos θ · Λ`` (float32) from ``c = cos θ ≥ 0`` and ``s² = σ_ω² sin²θ`` with the fit
    ``lf`` of γ (``a = γ − 1``, with its gradient): ``A = w^a √den (C B₀ + w_k C P(2y − 1))``."""
    t = type(c) if dr.is_array_v(c) else type(s2)
    eps = tiny(t)
    c2 = c * c
    as2 = a * s2
    den = dr.maximum(c2 + as2, eps)
    inv_den = 1 / den
    e = power(a, _ratio_w(a, c, s2, as2, inv_den), c2 * inv_den)     # w^(γ−1)
    k2s2 = lf.k2 * s2
    r = dr.rsqrt(dr.maximum(c2 + k2s2, eps))
    y = c * r
    wk = k2s2 * (r * r)                                     # 1 − y², with full precision
    b = dr.fma(wk, clenshaw(lf.coefs, dr.fma(2, y, -1)), lf.cb0)
    return dr.select(s2 > 0, e * dr.sqrt(den) * b, 0)

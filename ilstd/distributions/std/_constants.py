"""The γ-dependent constants of the STD kernels, computed in one place.

Every kernel of the package takes a :class:`_Constants` (made by :func:`std_constants`)
and its arguments; nothing else derives quantities from γ.  With ``a = γ − 1``
(Ribardière et al. 2017, Eq. 5; docs/theory/std.md):

- ``R = Γ(γ − ½)/Γ(γ)``, kept as ``log R`` (float64 ``lgamma``, with AD in γ);
- ``C = R/(4√π)``, the factor of the cancellation-free Λ;
- ``K1 = R √a/√π``, the peak of the 1-D slope marginal ``P2(x) = K1 (1 + x²/a)^(½ − γ)``.

γ = ∞ (Beckmann) is a valid value.  γ is clamped to :func:`gamma_beckmann` of the float
type (10¹² in float32, 10²² in float64) before anything is derived from it: above it STD
equals Beckmann to rounding (docs/theory/std.md#the-beckmann-limit), every constant stays
finite, and ∂/∂γ is 0.  Between :func:`gamma_asymptotic` and the clamp the kernels run the
1/(γ − 1) expansion around Beckmann (:mod:`._asymptotic`), in float32 and float64.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import drjit as dr

from ..._numerics.arrays import is_double, log1p, to_float, to_float64
from ..._validate import as_values

__all__ = ["GAMMA_ASYMPTOTIC", "GAMMA_ASYMPTOTIC_64", "GAMMA_BECKMANN", "gamma_asymptotic",
           "gamma_beckmann", "std_constants"]

#: Above this γ, float32 kernels evaluate STD by its 1/γ expansion around Beckmann (the
#: continued fraction loses float32 precision there: 2.6e-3 at γ = 1000, 0.5 at 1e6, while
#: the expansion is within 9e-4 of the float64 value at 1000).
GAMMA_ASYMPTOTIC = 1000.0

#: The same switch for float64 kernels.  The float64 exact forms lose precision at large γ
#: (the 30-step continued fraction of Λ is 1.2e-6 off at γ ≥ 1e6, and the exponent γ − 1
#: amplifies the rounding of ``w``: 6e-3 at 1e12, 3e5 at 1e14), while the truncation error of
#: the first-order expansion falls like 1/γ²: ≤ 2.2e-7 relative for μ = cot θ/σ ≤ 6 at 1e6,
#: ≤ 1.2e-6 (the exact form's own error) for μ ≤ 4 from 1e5 (docs/accuracy.md).
GAMMA_ASYMPTOTIC_64 = 1e6

#: The γ above which STD is Beckmann to rounding, by float type (False: float32, True: float64).
#: Every kernel deviates from Beckmann by at most ``~r⁴/(2γ)`` relative (``r`` the unit slope
#: radius; Λ: ``~μ⁴/(2γ)``), and only ``r² ≲ 87`` (float32) / ``708`` (float64) are
#: representable before ``e^{−r²}`` underflows: the deviation is ≤ 87²/(2γ) = 3.8e-9 < ε₃₂/30 at
#: 10¹² and ≤ 708²/(2γ) = 2.5e-17 < ε₆₄/8 at 10²², below the rounding of the kernels.
GAMMA_BECKMANN = {False: 1e12, True: 1e22}

_SQRT_PI = math.sqrt(math.pi)
_LOG_PI = math.log(math.pi)


@dataclass(frozen=True, eq=False)
class _Constants:
    """The constants of one γ (a Python float, or a Dr.Jit array of type ``t``).

    ``regime`` names the formulas the lanes of γ need: ``"exact"`` (every γ ≤
    :func:`gamma_asymptotic` of the float type), ``"asymptotic"`` (every γ above it) or
    ``"mixed"`` (lanes on both sides, or γ not readable inside a symbolic scope).  ``g`` is
    γ clamped to :func:`gamma_beckmann`.
    """

    t: Any
    g: Any
    a: Any
    inv_a: Any
    log_r: Any
    c: Any
    log_k1: Any
    regime: str


def gamma_asymptotic(t) -> float:
    """The γ above which kernels of float type ``t`` use the expansion around Beckmann:
    :data:`GAMMA_ASYMPTOTIC` (float32) or :data:`GAMMA_ASYMPTOTIC_64` (float64, Python float)."""
    return GAMMA_ASYMPTOTIC_64 if is_double(t) else GAMMA_ASYMPTOTIC


def gamma_beckmann(t) -> float:
    """The γ to which kernels of float type ``t`` clamp γ (:data:`GAMMA_BECKMANN`)."""
    return GAMMA_BECKMANN[bool(is_double(t))]


def std_constants(gamma, t, regime=None) -> _Constants:
    """The :class:`_Constants` of ``gamma`` for the float type ``t`` (``float`` or a Dr.Jit
    array type), in float64 and with AD, so that derivatives with respect to γ are exact;
    ``regime``: forced (default: read from the values of γ).

    γ (up to ``+inf``) is clamped to :func:`gamma_beckmann` of ``t`` (branch-free per lane;
    ∂/∂γ = 0 above it)."""
    g_max = gamma_beckmann(t)
    if t is float:
        g = min(float(gamma), g_max)
    else:
        g = to_float(t, gamma)
        g = dr.select(g < g_max, g, g_max)          # ∂/∂γ = 0 from g_max on (ties included)
    a = g - 1
    log_r = log_gamma_ratio(t, g)
    return _Constants(t=t, g=g, a=a, inv_a=1 / a, log_r=log_r,
                      c=dr.exp(log_r) / (4 * _SQRT_PI),
                      log_k1=log_r + 0.5 * dr.log(a) - 0.5 * _LOG_PI,
                      regime=regime or _regime(gamma, gamma_asymptotic(t)))


#: Above this γ, :func:`log_gamma_ratio` takes Stirling's series (its truncation error there
#: is below 2e-16; the difference of two ``lgamma`` loses ~γ ε₆₄ to cancellation).
_GAMMA_STIRLING = 20.0


def log_gamma_ratio(t, g):
    """``log R = log Γ(γ − ½) − log Γ(γ)`` in float64 (cast to ``t``, with AD).

    γ ≤ 20: the difference of ``lgamma``.  γ > 20: Stirling's series of each term with the
    large parts cancelled analytically (DLMF 5.11.1),
    ``log R = −½ log γ + (γ − 1) log1p(−1/(2γ)) + ½ + S(γ − ½) − S(γ)``,
    ``S(x) = 1/(12x) − 1/(360x³) + 1/(1260x⁵) − 1/(1680x⁷)``, which keeps full precision
    up to γ = 10²² (the ``lgamma`` difference is 1.3e-7 off at 10⁸)."""
    if t is float:
        if g <= _GAMMA_STIRLING:
            return math.lgamma(g - 0.5) - math.lgamma(g)
        return _stirling_log_ratio(g, math.log, math.log1p)
    g64 = to_float64(t, g)
    big = g64 > _GAMMA_STIRLING
    small = dr.minimum(g64, _GAMMA_STIRLING)
    large = dr.maximum(g64, _GAMMA_STIRLING)
    direct = dr.lgamma(small - 0.5) - dr.lgamma(small)
    return to_float(t, dr.select(big, _stirling_log_ratio(large, dr.log, log1p), direct))


def _stirling_log_ratio(g, log, log1p_):
    def s(x):
        ix = 1 / x
        ix2 = ix * ix
        return ix * (1 / 12 - ix2 * (1 / 360 - ix2 * (1 / 1260 - ix2 / 1680)))
    return -0.5 * log(g) + (g - 1) * log1p_(-0.5 / g) + 0.5 + s(g - 0.5) - s(g)


def exact_constants(k: _Constants) -> _Constants:
    """``k`` with γ clamped to :func:`gamma_asymptotic`, in the exact regime.

    Lanes of a mixed γ evaluate the float32 exact forms on these constants: the lanes
    above the threshold are selected away, but their derivatives must stay finite there
    (the exact forms are checked up to γ = 1000).  Made on every call, never stored: a
    Dr.Jit variable first created inside one symbolic scope (a loop body, an ``if``
    branch) must not be reused in another (invalid IR); Dr.Jit's value numbering merges
    the repeated traces within one scope.
    """
    if k.regime == "exact":
        return k
    g, g_a = k.g, gamma_asymptotic(k.t)
    return std_constants(dr.minimum(g, g_a) if dr.is_array_v(g) else min(g, g_a), k.t, "exact")


def _regime(gamma, threshold):
    """'exact', 'asymptotic' or 'mixed': which formulas the lanes of γ need (the
    asymptotic ones above ``threshold``)."""
    try:
        vals = as_values("gamma", gamma)
    except ValueError:
        vals = None
    if vals is None or vals.size == 0:
        return "mixed"
    if (vals <= threshold).all():
        return "exact"
    if (vals > threshold).all():
        return "asymptotic"
    return "mixed"

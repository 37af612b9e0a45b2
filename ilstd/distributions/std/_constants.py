"""The γ-dependent constants of the STD kernels, computed in one place.

Every kernel of the package takes a :class:`_Constants` (made by :func:`std_constants`)
and its arguments; nothing else derives quantities from γ.  With ``a = γ − 1``
(Ribardière et al. 2017, Eq. 5; docs/theory/std.md):

- ``R = Γ(γ − ½)/Γ(γ)``, kept as ``log R`` (float64 ``lgamma``, with AD in γ);
- ``C = R/(4√π)``, the factor of the cancellation-free Λ;
- ``K1 = R √a/√π``, the peak of the 1-D slope marginal ``P2(x) = K1 (1 + x²/a)^(½ − γ)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import drjit as dr

from ..._numerics.arrays import is_double, lgamma64, to_float
from ..._validate import as_values

__all__ = ["GAMMA_ASYMPTOTIC", "std_constants"]

#: Above this γ, float32 kernels evaluate STD by its 1/γ expansion around Beckmann (the
#: continued fraction loses float32 precision there: 2.6e-3 at γ = 1000, 0.5 at 1e6, while
#: the expansion is within 9e-4 of the float64 value at 1000).  float64 kernels always use
#: the exact forms.
GAMMA_ASYMPTOTIC = 1000.0

_SQRT_PI = math.sqrt(math.pi)
_LOG_PI = math.log(math.pi)


@dataclass(frozen=True, eq=False)
class _Constants:
    """The constants of one γ (a Python float, or a Dr.Jit array of type ``t``).

    ``regime`` names the formulas the lanes of γ need: ``"exact"`` (float64, or every
    γ ≤ :data:`GAMMA_ASYMPTOTIC`), ``"asymptotic"`` (float32, every γ above it) or
    ``"mixed"`` (float32, lanes on both sides, or γ not readable inside a symbolic scope).
    """

    t: Any
    g: Any
    a: Any
    inv_a: Any
    log_r: Any
    c: Any
    log_k1: Any
    regime: str


def std_constants(gamma, t, regime=None) -> _Constants:
    """The :class:`_Constants` of ``gamma`` for the float type ``t`` (``float`` or a Dr.Jit
    array type), in float64 and with AD, so that derivatives with respect to γ are exact;
    ``regime``: forced (default: read from the values of γ)."""
    g = to_float(t, gamma) if t is not float else float(gamma)
    a = g - 1
    log_r = lgamma64(t, g - 0.5) - lgamma64(t, g)
    return _Constants(t=t, g=g, a=a, inv_a=1 / a, log_r=log_r,
                      c=dr.exp(log_r) / (4 * _SQRT_PI),
                      log_k1=log_r + 0.5 * dr.log(a) - 0.5 * _LOG_PI,
                      regime=regime or ("exact" if is_double(t) else _regime(gamma)))


def exact_constants(k: _Constants) -> _Constants:
    """``k`` with γ clamped to :data:`GAMMA_ASYMPTOTIC`, in the exact regime.

    Lanes of a mixed γ evaluate the float32 exact forms on these constants: the lanes
    above the threshold are selected away, but their derivatives must stay finite there
    (the exact forms are checked up to γ = 1000).  Made on every call, never stored: a
    Dr.Jit variable first created inside one symbolic scope (a loop body, an ``if``
    branch) must not be reused in another (invalid IR); Dr.Jit's value numbering merges
    the repeated traces within one scope.
    """
    if k.regime == "exact":
        return k
    g = k.g
    return std_constants(dr.minimum(g, GAMMA_ASYMPTOTIC) if dr.is_array_v(g) else min(g, GAMMA_ASYMPTOTIC),
                         k.t, "exact")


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

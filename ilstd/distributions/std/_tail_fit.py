"""The tail of STD's 1-D slope marginal as a per-γ Chebyshev fit (the first slope's residual).

With ``a = γ − 1``, ``w = a/(a + x̃²)``, ``z = k/(k + |x̃|)``, the tail is
``1 − F2(|x̃|) = w^a · T(z)/(2a B(a, ½))``, where ``T = √y · H(a, ½, w)`` (``y = 1 − w``, ``H``
the continued fraction of ``I_w(a, ½)``; docs/theory/std.md) is smooth on [0, 1]
(``T(1) = a B(a, ½)``, the tail ½ at ``x̃ = 0``).  ``T`` is interpolated in ``z`` by
:class:`~ilstd._numerics.chebyshev.ChebyshevFit` from its exact float64 values (the upper
branch ``a B/w^a − 2a √y H(½, a, y)`` near ``x̃ = 0``), with AD in γ.  Max relative error of
the float32 tail against a 200-step float64 reference (tests/test_distributions.py): 3.2e-7
at γ = 30, 1.1e-6 at 200, 5.3e-6 at 1000 (where the tail is 2e-20).
"""
from __future__ import annotations

import math

import drjit as dr

from ..._numerics.arrays import log1p, to_float
from ..._numerics.chebyshev import ChebyshevFit
from ..._numerics.special import betacf

__all__ = ["TailFit", "TAIL_TERMS", "NODE_CF_STEPS"]

#: Chebyshev terms of the tail factor T.
TAIL_TERMS = 14
#: Lentz steps of T's float64 node values (30, the float64 default, is 1e-6 off at γ = 1000).
NODE_CF_STEPS = 120

_LN2 = math.log(2.0)
_LOG_PI = math.log(math.pi)


def _tail_scale(g):
    """``k`` of the variable ``z = k/(k + |x̃|)``: heavy tails (small γ) prefer a small k."""
    return 1.0 if g < 2 else (2.0 if g <= 10 else 4.0)


class TailFit:
    """The tail factor ``T`` of one γ for arrays of type ``t``, and the constants of the
    residual :func:`._fast.visible_residual_fit` (each an evaluated width-1 array of type
    ``t``): ``inv_2ab = 1/(2a B(a, ½))``, ``kj = K1 a/(2γ − 3)`` (``−J = K_j w^(a − ½)``),
    ``log2_kj = log2 K_j``, ``k1_kj = K1/K_j``.

    ``gamma``: a Python float or a width-1 Dr.Jit array (possibly with a gradient).  Made
    outside any symbolic scope (the coefficients are evaluated).
    """

    def __init__(self, gamma, t):
        t64 = dr.float64_array_t(t)
        if dr.is_array_v(gamma):
            g = to_float(t64, gamma)
            dr.make_opaque(g)            # keeps its AD edge; a literal γ would mean a kernel per value
        else:
            g = dr.opaque(t64, gamma)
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
            h = betacf(dr.select(lo, a, 0.5), dr.select(lo, 0.5, a), dr.select(lo, w, y), NODE_CF_STEPS)
            upper = a * dr.exp(log_b + a * log1p(x2 / a)) - 2 * a * dr.sqrt(y) * h
            return dr.select(lo, dr.sqrt(y) * h, upper)

        self.fit = ChebyshevFit(values, TAIL_TERMS, t)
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

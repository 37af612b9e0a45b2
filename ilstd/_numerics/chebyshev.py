"""Per-γ Chebyshev interpolants of the smooth factors of STD's closed forms.

With γ fixed, the continued fractions of the float32 kernels (Λ of
docs/theory/std.md#cancellation-free-form, the slope CDFs of docs/theory/std.md#marginal) are smooth functions of one variable.  Such a function is sampled at the
Chebyshev points (first kind) of [0, 1], by the exact float64 formulas and with AD, and the
samples are turned into coefficients by a constant matrix (:func:`coefficients`), so
derivatives with respect to γ flow through the coefficients.  The per-lane cost is then
:func:`clenshaw`, ``n`` fused multiply-adds, instead of a continued fraction's ``4n``
operations and divisions.  Used by STD's float32 Λ (``ilstd/distributions/std/_lambda_fit.py``) and the tail of its
slope marginal (``ilstd/distributions/std/_tail_fit.py``).

The coefficients are width-1 evaluated (opaque) variables: a new γ gives new values, not a new
kernel.
"""
from __future__ import annotations

import drjit as dr
import numpy as np

__all__ = ["ChebyshevFit", "chebyshev_nodes", "clenshaw", "coefficients"]


def chebyshev_nodes(n):
    """The ``n`` Chebyshev points of the first kind on [0, 1], as a NumPy array."""
    return 0.5 * (1 + np.cos(np.pi * (np.arange(n) + 0.5) / n))


def coefficient_matrix(n):
    """``M`` with ``c = M f``: the coefficients of the interpolant ``Σ_k c_k T_k(2z − 1)`` of the
    values ``f`` at :func:`chebyshev_nodes` (``c_0`` halved)."""
    theta = np.pi * (np.arange(n) + 0.5) / n
    m = (2.0 / n) * np.cos(np.outer(np.arange(n), theta))
    m[0] *= 0.5
    return m


def coefficients(f, t):
    """The Chebyshev coefficients of the node values ``f`` (a float64 array of width ``n``,
    possibly with AD) as ``n`` evaluated width-1 arrays of type ``t``."""
    n = dr.width(f)
    u32 = dr.uint32_array_t(type(f))
    fj = [dr.gather(type(f), f, u32(j)) for j in range(n)]
    cs = []
    for row in coefficient_matrix(n):
        ck = fj[0] * float(row[0])
        for mj, q in zip(row[1:], fj[1:]):
            ck = dr.fma(q, float(mj), ck)
        cs.append(t(ck))
    dr.eval(cs)
    return cs


def clenshaw(coefs, x):
    """``Σ_k coefs[k] T_k(x)`` by Clenshaw's recurrence (stable for ``x ∈ [−1, 1]``)."""
    n = len(coefs) - 1
    if n == 0:
        return coefs[0] + 0 * x
    x2 = x + x
    b2 = coefs[n]
    b1 = dr.fma(x2, b2, coefs[n - 1])
    for k in range(n - 2, 0, -1):
        b1, b2 = dr.fma(x2, b1, coefs[k] - b2), b1
    return dr.fma(x, b1, coefs[0] - b2)


class ChebyshevFit:
    """The degree ``n − 1`` Chebyshev interpolant on [0, 1] of ``values(z)``.

    ``values``: a function of a float64 node array (same backend as ``t``) returning the
    function's values there, computed with AD; ``t``: the float type of the coefficients.
    """

    def __init__(self, values, n, t):
        t64 = dr.float64_array_t(t)
        self.coefs = coefficients(values(t64(chebyshev_nodes(n))), t)

    def __call__(self, z):
        """The interpolant at ``z ∈ [0, 1]``."""
        return clenshaw(self.coefs, dr.fma(2, z, -1))

"""Per-γ Chebyshev interpolants of the smooth factors of STD's closed forms (issue 2's speed).

With γ fixed, the continued fractions of the float32 kernels (Λ of formulas.md §3.4, the
slope CDFs of §2.3) are smooth functions of one variable.  :class:`ChebyshevFit` samples such
a function at the Chebyshev points of [0, 1], by the exact float64 formulas and with AD, and
turns the samples into coefficients by a constant matrix, so derivatives with respect to γ flow
through the coefficients.  The per-lane cost is then :func:`clenshaw`, ``n`` fused
multiply-adds, instead of the continued fraction's ``4n`` operations and divisions.

The coefficients are width-1 opaque variables: a new γ gives new values, not a new kernel.
"""
from __future__ import annotations

import drjit as dr

__all__ = ["ChebyshevFit", "chebyshev_nodes", "clenshaw"]


def chebyshev_nodes(n):
    """The ``n`` Chebyshev points of the first kind on [0, 1], as a NumPy array."""
    import numpy as np
    return 0.5 * (1 + np.cos(np.pi * (np.arange(n) + 0.5) / n))


def _coefficient_matrix(n):
    """``c = M f``: Chebyshev coefficients of the interpolant of the values ``f`` at the nodes
    (``c_0`` halved, so that ``p(z) = Σ c_k T_k(2z − 1)``)."""
    import numpy as np
    j = np.arange(n) + 0.5
    m = (2.0 / n) * np.cos(np.pi * np.outer(np.arange(n), j) / n)
    m[0] *= 0.5
    return m


def clenshaw(coefs, z):
    """``Σ c_k T_k(2z − 1)`` by Clenshaw's recurrence (stable in float32)."""
    x2 = 4 * z - 2
    b1, b2 = 0, 0
    for c in coefs[:0:-1]:
        b1, b2 = dr.fma(x2, b1, c - b2), b1
    return dr.fma(0.5 * x2, b1, coefs[0] - b2)


class ChebyshevFit:
    """The degree ``n − 1`` Chebyshev interpolant on [0, 1] of ``values(z)``.

    ``values``: a function of a float64 node array (same backend as ``t``) returning the
    function's values there, computed with AD; ``t``: the float type of the coefficients.
    """

    def __init__(self, values, n, t):
        t64 = dr.float64_array_t(t)
        u = dr.uint32_array_t(t)
        f = values(t64(chebyshev_nodes(n)))
        # c = M f as one block reduction over the n² products (differentiable)
        k = dr.arange(u, n * n)
        prod = t64(_coefficient_matrix(n).ravel()) * dr.gather(t64, f, k % n)
        c = t(dr.block_sum(prod, n))
        self.coefs = [dr.gather(t, c, u(i)) for i in range(n)]
        dr.eval(*self.coefs)
        self.n = n

    def __call__(self, z):
        return clenshaw(self.coefs, z)

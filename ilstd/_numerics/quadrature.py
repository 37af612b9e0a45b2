"""Node rules of the deterministic quadratures in ilstd (Python floats, built once).

- :func:`gauss_legendre`: the ``n``-point Gauss–Legendre rule on ``[a, b]``, exact
  for polynomials of degree ``2n − 1``; the nodes of NumPy's ``leggauss`` on
  ``[−1, 1]`` mapped affinely, ``x = ½ (b − a) ξ + ½ (b + a)``, ``w = ½ (b − a) ω``.
- :func:`fibonacci_nodes`: the rank-1 Fibonacci lattice on the unit square.

The rules are plain Python floats: callers turn them into Dr.Jit literals or
opaque arrays as their kernels need.
"""
from __future__ import annotations

import math

__all__ = ["gauss_legendre", "fibonacci_nodes"]

_GOLDEN = (math.sqrt(5) - 1) / 2


def gauss_legendre(n: int, a: float = 0.0, b: float = 1.0) -> tuple[list[float], list[float]]:
    """Nodes and weights ``(x, w)`` of the ``n``-point Gauss–Legendre rule on ``[a, b]``:
    ``∫_a^b f(x) dx ≈ Σ_k w_k f(x_k)``."""
    import numpy as np
    x, w = np.polynomial.legendre.leggauss(n)
    x = 0.5 * (b - a) * x + 0.5 * (b + a)
    w = 0.5 * (b - a) * w
    return [float(v) for v in x], [float(v) for v in w]


def fibonacci_nodes(n: int) -> list[tuple[float, float]]:
    """``n`` points of the rank-1 Fibonacci lattice ``((k + ½)/n, frac(k φ))``,
    ``φ = (√5 − 1)/2``."""
    return [((k + 0.5) / n, (k * _GOLDEN) % 1.0) for k in range(n)]

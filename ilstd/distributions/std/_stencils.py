"""Grids and interpolation stencils of the sampling tables (:mod:`._sampling_tables`).

A grid is uniform, or made of two uniform pieces ``spec = (low, switch, high, 1/step₁,
1/step₂)`` (finer where the tabulated function bends).  The lookups are Lagrange
interpolation on 2, 3 or 4 nodes, each stencil kept inside one piece.
"""
from __future__ import annotations

import drjit as dr
import numpy as np

from ..._numerics import fastmath as fm
from ..._numerics.arrays import float_t, tiny

__all__ = ["lagrange4", "cubic_stencil", "grid_index", "two_step_nodes", "two_step_index",
           "piecewise_nodes", "piecewise_cubic_stencil", "piecewise_quadratic_stencil",
           "table_eta", "logit"]


def _piece_counts(spec):
    """The numbers of steps of the two pieces of ``spec``."""
    x0, xm, x1, k1, k2 = spec
    return int(round((xm - x0) * k1)), int(round((x1 - xm) * k2))


def lagrange4(y):
    """The 4-point Lagrange weights at position ``y`` of a stencil of nodes 0, 1, 2, 3."""
    y1, y2, y3 = y - 1, y - 2, y - 3
    return (-(y1 * y2 * y3) * (1 / 6), (y * y2 * y3) * 0.5,
            -(y * y1 * y3) * 0.5, (y * y1 * y2) * (1 / 6))


def cubic_stencil(x, x0, x1, n):
    """First node and the four 4-point Lagrange weights of ``x`` on the uniform grid of
    ``n`` nodes over [x0, x1] (``x`` clamped; the stencil shifted inside at the ends)."""
    f = (dr.clip(x, x0, x1) - x0) * ((n - 1) / (x1 - x0))
    i0 = dr.clip(dr.floor(f) - 1, 0, n - 4)
    return i0, lagrange4(f - i0)                    # position in the stencil i0 … i0 + 3


def grid_index(x, x0, x1, n):
    """Cell index and weight of ``x`` on the uniform grid of ``n`` nodes over [x0, x1]."""
    f = (dr.clip(x, x0, x1) - x0) * ((n - 1) / (x1 - x0))
    i = dr.minimum(dr.floor(f), n - 2)
    return i, f - i


def two_step_nodes(spec):
    """Nodes of a grid of two uniform pieces, the switch node stored once."""
    x0, xm, _, k1, k2 = spec
    n1, n2 = _piece_counts(spec)
    return np.concatenate([x0 + np.arange(n1) / k1, xm + np.arange(n2 + 1) / k2])


def two_step_index(x, spec):
    """Cell index and weight of ``x`` on :func:`two_step_nodes` (``x`` clamped to the grid),
    and the number of nodes."""
    x0, xm, x1, k1, k2 = spec
    n1, n2 = _piece_counts(spec)
    x = dr.clip(x, x0, x1)
    f = dr.select(x < xm, (x - x0) * k1, n1 + (x - xm) * k2)
    i = dr.minimum(dr.floor(f), n1 + n2 - 1)
    return i, f - i, n1 + n2 + 1


def piecewise_nodes(spec):
    """Nodes of a grid of two uniform pieces, the switch node stored in both (each piece is
    interpolated on its own)."""
    x0, xm, _, k1, k2 = spec
    n1, n2 = _piece_counts(spec)
    return np.concatenate([x0 + np.arange(n1 + 1) / k1, xm + np.arange(n2 + 1) / k2])


def _piecewise_position(x, spec):
    """``(low, f, n1, n2)`` of ``x`` on :func:`piecewise_nodes`: whether it lies in the first
    piece, its position in node steps from the start of its piece (``x`` clamped to the
    grid), and the numbers of steps of the two pieces."""
    x0, xm, x1, k1, k2 = spec
    n1, n2 = _piece_counts(spec)
    low = x < xm
    f = dr.select(low, (dr.maximum(x, x0) - x0) * k1, (dr.minimum(x, x1) - xm) * k2)
    return low, f, n1, n2


def piecewise_cubic_stencil(x, spec):
    """First node and 4-point Lagrange weights of ``x`` on :func:`piecewise_nodes`: within the
    piece that holds ``x``, the stencil shifted inside at its ends, so that no stencil
    straddles the change of step."""
    low, f, n1, n2 = _piecewise_position(x, spec)
    i0 = dr.clip(dr.floor(f) - 1, 0, dr.select(low, n1 - 3, n2 - 3))
    return i0 + dr.select(low, 0, n1 + 1), lagrange4(f - i0)


def piecewise_quadratic_stencil(x, spec):
    """First node and 3-point Lagrange weights of ``x`` on :func:`piecewise_nodes`: the
    nearest node and its two neighbours within the piece that holds ``x``, shifted inside at
    the piece's ends."""
    low, f, n1, n2 = _piecewise_position(x, spec)
    i0 = dr.clip(dr.round(f) - 1, 0, dr.select(low, n1 - 2, n2 - 2))
    y = f - i0 - 1                                   # position relative to the middle node
    return i0 + dr.select(low, 0, n1 + 1), (0.5 * y * (y - 1), 1 - y * y, 0.5 * y * (y + 1))


def table_eta(mu):
    """The table variable ``η = asinh μ``, as ``sign μ · log(|μ| + √(1 + μ²))`` (one log; the
    absolute error, ~1e-7, is all an index needs; ``|μ| ≤ 1e15``)."""
    return dr.mulsign(fm.log(dr.abs(mu) + dr.sqrt(dr.fma(mu, mu, 1))), mu)


def logit(u1):
    """The table variable ``p = log(u₁/(1 − u₁))`` (one log), ``u₁ ∈ [1e-30, 1)``."""
    return fm.log(u1 / dr.maximum(1 - u1, tiny(float_t(u1))))

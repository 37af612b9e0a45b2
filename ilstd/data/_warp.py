"""Piecewise-bilinear 2-D densities on the unit square (NumPy, float64).

These reproduce the two table operations that Mitsuba's ``measured`` plugin applies to the RGL
tables (``Marginal2D<Float, Dim, Continuous=true>`` in ``mitsuba/core/distr_2d.h``), written from
the mathematics rather than translated:

* :func:`bilinear_lookup`: bilinear interpolation of an ``(h, w)`` table whose nodes sit on the
  regular grid ``x = i/(w-1)``, ``y = j/(h-1)`` (rows are ``y``, columns ``x``);
* :func:`sample_bilinear`: the forward warp of the density that the same interpolant defines:
  pick ``y`` by inverting the continuous marginal CDF ``∫ p(x, y) dx dy``, then ``x`` by
  inverting the conditional CDF at that ``y``. Inside a cell both 1-D densities are linear, so
  each inversion solves a quadratic; we use the cancellation-free root
  ``t = s / (v0 + sqrt(v0² + s (v1 - v0)))`` of ``v0 t + (v1 - v0) t²/2 = s/2``, which is
  exact for constant and for linearly varying cells alike.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["bilinear_lookup", "sample_bilinear"]

_EPS = float(np.finfo(np.float32).eps) / 2  # Mitsuba clamps samples to [2^-24, 1 - 2^-24]


def _cell(u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell index in ``[0, n-2]`` and fractional position of ``u ∈ [0, 1]`` on an ``n``-node grid."""
    s = np.clip(u, 0.0, 1.0) * (n - 1)
    i = np.minimum(s.astype(np.int64), n - 2)
    return i, s - i


def bilinear_lookup(table: np.ndarray, x: npt.ArrayLike, y: npt.ArrayLike) -> np.ndarray:
    """Bilinearly interpolate ``table[y, x]`` (shape ``(h, w)``) at ``x, y ∈ [0, 1]`` (clamped)."""
    t = np.asarray(table, dtype=np.float64)
    h, w = t.shape
    ix, fx = _cell(np.asarray(x, dtype=np.float64), w)
    iy, fy = _cell(np.asarray(y, dtype=np.float64), h)
    top = (1 - fx) * t[iy, ix] + fx * t[iy, ix + 1]
    bottom = (1 - fx) * t[iy + 1, ix] + fx * t[iy + 1, ix + 1]
    return (1 - fy) * top + fy * bottom


def _invert_linear_segment(s: np.ndarray, v0: np.ndarray, v1: np.ndarray) -> np.ndarray:
    """Solve ``∫_0^t lerp(v0, v1, τ) dτ = s/2`` for ``t ∈ [0, 1]`` (``s`` already scaled by 2)."""
    disc = np.sqrt(np.maximum(v0 * v0 + s * (v1 - v0), 0.0))
    den = v0 + disc
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(den > 0, s / np.where(den > 0, den, 1.0), 0.0)
    return np.clip(t, 0.0, 1.0)


def sample_bilinear(density: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward warp of uniform ``(x, y) ∈ [0, 1]²`` by the bilinear density ``density[y, x]``.

    ``density`` has shape ``(h, w)`` (rows ``y``, columns ``x``) and is normalised here. ``y`` is
    the marginal (row) variate and ``x`` the conditional (column) variate, as in Mitsuba's
    ``Marginal2D::sample``. Returns the warped point ``(x', y')``, each in ``[0, 1]``.
    """
    d = np.asarray(density, dtype=np.float64)
    h, w = d.shape
    dx, dy = 1.0 / (w - 1), 1.0 / (h - 1)

    # Conditional CDFs along x for every row (trapezoid rule is exact for linear segments).
    cond = np.concatenate([np.zeros((h, 1)), np.cumsum(0.5 * dx * (d[:, 1:] + d[:, :-1]), axis=1)], axis=1)
    row_mass = cond[:, -1]  # ∫ p(x, y_j) dx at each row node; linear in y between rows
    marg = np.concatenate([[0.0], np.cumsum(0.5 * dy * (row_mass[1:] + row_mass[:-1]))])
    total = marg[-1]
    if not total > 0:
        raise ValueError("sample_bilinear: density has no positive mass")
    d, cond, row_mass, marg = d / total, cond / total, row_mass / total, marg / total

    x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    shape = x.shape
    x = np.clip(x.ravel(), _EPS, 1 - _EPS)
    y = np.clip(y.ravel(), _EPS, 1 - _EPS)

    # Row: first interval whose upper CDF value reaches y.
    row = np.clip(np.searchsorted(marg[1:], y, side="left"), 0, h - 2)
    r0, r1 = row_mass[row], row_mass[row + 1]
    ty = _invert_linear_segment(2.0 * (y - marg[row]) / dy, r0, r1)

    # Column: conditional CDF at the fractional row ty (linear blend of the two rows' CDFs).
    cdf_x = (1 - ty)[:, None] * cond[row] + ty[:, None] * cond[row + 1]  # (N, w)
    target = x * cdf_x[:, -1]
    col = np.clip((cdf_x[:, 1:] < target[:, None]).sum(axis=1), 0, w - 2)
    idx = np.arange(len(col))
    c0 = (1 - ty) * d[row, col] + ty * d[row + 1, col]
    c1 = (1 - ty) * d[row, col + 1] + ty * d[row + 1, col + 1]
    tx = _invert_linear_segment(2.0 * (target - cdf_x[idx, col]) / dx, c0, c1)

    return ((col + tx) * dx).reshape(shape), ((row + ty) * dy).reshape(shape)

"""Newton iterations on a bracket, and the implicit-function derivative of their roots.

The samplers invert monotone CDFs per lane: a detached root is found by safeguarded
Newton steps (a step that leaves the bracket is replaced by bisection), then the
derivative with respect to the parameters is attached by the implicit function theorem
(``dx*/dθ = −(∂f/∂θ)/(∂f/∂x)``), so no derivative flows through the iteration itself.
See docs/theory/sampling.md.
"""
from __future__ import annotations

import math

import drjit as dr

from .arrays import float_t, tiny

__all__ = ["NEWTON_STEPS", "bracketed_step", "bracketed_loop", "implicit_step", "atan_newton",
           "atan_residual"]

#: Newton steps of the visible-slope inversions from a generic start (float32, float64),
#: keyed by ``is_double``.  Measured: max |Δm| vs a 30-step float64 reference ≤ 1e-5
#: (float32, away from u → 1) and ≤ 1e-11 (float64) over γ ∈ [1.6, 200], θ ∈ [0°, 89°].
NEWTON_STEPS = {False: 8, True: 10}


def bracketed_step(x, f, df, lo, hi, eps):
    """One safeguarded Newton step on an increasing residual ``f`` (derivative ``df``).

    The bracket ``[lo, hi]`` is narrowed to the side of the root (``f < 0``: ``x`` is a new
    lower bound); the Newton point ``x − f/df`` is taken where it lies inside the new
    bracket, its midpoint elsewhere.  ``eps`` floors ``df``.  Returns ``(x, lo, hi)``.
    """
    lo = dr.select(f < 0, x, lo)
    hi = dr.select(f >= 0, x, hi)
    x_new = x - f / dr.maximum(df, eps)
    inside = (x_new >= lo) & (x_new <= hi)
    return dr.select(inside, x_new, 0.5 * (lo + hi)), lo, hi


def implicit_step(x_star, f, df, active=True):
    """Attach the implicit-function derivative to a root ``x*`` of ``f(x, θ) = 0``.

    Returns ``x* − (f − detach(f)) / detach(∂f/∂x)``: the primal value is exactly
    ``x*`` (whatever the residual left by the solver), and the derivative is
    ``dx*/dθ = −(∂f/∂θ)/(∂f/∂x)``.  Lanes where ``∂f/∂x`` is not a positive finite
    number, or ``f`` is not finite, get no derivative (instead of NaN).
    """
    t = float_t(x_star)
    df = dr.detach(df)
    ok = (df > 0) & dr.isfinite(df) & dr.isfinite(dr.detach(f)) & active
    inv = dr.select(ok, 1 / dr.maximum(df, tiny(t)), 0)
    return x_star - dr.select(ok, f - dr.detach(f), 0) * inv


def bracketed_loop(residual, x, lo, hi, steps, eps):
    """``steps`` :func:`bracketed_step` iterations of ``residual(x) = (f, df)`` from ``x`` in
    ``[lo, hi]`` (arrays of the width of ``x``), in one symbolic loop: one trace and one
    kernel (the table builders).  Returns ``x``."""
    i = dr.zeros(dr.uint32_array_t(type(x)), dr.width(x))

    def step(i, x, lo, hi):
        f, df = residual(x)
        return (i + 1, *bracketed_step(x, f, df, lo, hi, eps))

    return dr.while_loop((i, x, lo, hi), lambda i, x, lo, hi: i < steps, step)[1]


def atan_residual(residual, q):
    """The increasing residual in ``s = atan z`` of a decreasing tail ``residual(z, q) =
    (tail(z) − q, density(z))``: ``s → (q − tail, density · (1 + z²))``."""
    def in_s(s):
        z = dr.tan(s)
        f, dens = residual(z, q)
        return -f, dens * (1 + z * z)
    return in_s


def atan_newton(residual, q, s, steps):
    """The root ``z ≥ 0`` of a decreasing tail ``residual(z, q) = (tail(z) − q, density(z))``
    by ``steps`` safeguarded Newton steps in ``s = atan z ∈ [0, π/2)`` (where the tail is
    smooth and the bracket finite), from the start ``s``.  Returns ``z``."""
    t = float_t(s, q)
    lo, hi = 0.0, 0.5 * math.pi
    s = dr.clip(s, 0, 0.5 * math.pi * 0.999)
    in_s = atan_residual(residual, q)
    for _ in range(steps):
        f, df = in_s(s)
        s, lo, hi = bracketed_step(s, f, df, lo, hi, tiny(t))
    return dr.tan(s)

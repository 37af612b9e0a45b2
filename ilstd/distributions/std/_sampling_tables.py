"""Starting-point tables of float32 STD visible sampling (docs/theory/sampling.md).

Visible sampling inverts two CDFs per lane: the first slope ξ = asinh x̃ of the visible-slope
CDF, then the Student-t quantile of the conditional slope.  Without a table each is a
safeguarded Newton iteration from a generic start (the reference).  Two kinds of tables,
each solved in float64 by the reference iterations and stored in float32:

- :class:`SamplingTables`, independent of every parameter, for per-lane γ: ξ over
  (1/(γ − 1), η = asinh μ, p = logit u₁), looked up trilinearly and followed by one Newton
  step; the t quantile as ζ/λ (ζ = asinh z) over (1/ν, λ = −log 2q), bicubic, no step.
  Built by its constructor (~1 s);
- :class:`ShapeTables`, for one γ, built by :meth:`STDShape.prepare_sampling`: ξ on a fine
  (η, p) grid (cubic × quadratic lookup, no Newton step), the t quantile as z/λ over λ (1-D
  cubic, no step), and the per-γ fit of the marginal's tail (:class:`._tail_fit.TailFit`)
  for the residual of the implicit-function derivative.

A table knows its float type; a lookup with another type raises ``TypeError``.
"""
from __future__ import annotations

import math
from typing import Any

import drjit as dr
import numpy as np

from ..._numerics import fastmath as fm
from ..._numerics.arrays import ArrayLike, as_type, float_t
from ..._numerics.newton import atan_residual, bracketed_loop
from ..base import _generic_visible_start, _slope_max, _visible_setup_of
from . import _fast, _reference
from ._constants import GAMMA_ASYMPTOTIC, std_constants
from ._stencils import (cubic_stencil, grid_index, logit, piecewise_cubic_stencil, piecewise_nodes,
                        piecewise_quadratic_stencil, two_step_index, two_step_nodes)
from ._tail_fit import TailFit

__all__ = ["SamplingTables", "ShapeTables", "solve_first_slopes", "float32_jit_type"]

#: First visible slope ξ = asinh x̃ of :class:`SamplingTables` on a grid of
#: (g = 1/(γ − 1), η = asinh μ = asinh cot θ of the stretched direction (ξ's upper bound),
#: p = logit u₁).  η and p in two uniform pieces (low, switch, high, 1/step₁, 1/step₂): p in
#: steps of 1 in the lower tail p < −20 (where ξ is linear in p: C ∝ |x̃|^(3 − 2γ)), 1/4 above.
_FS_G = (1 / (GAMMA_ASYMPTOTIC - 1), 1 / 0.51, 40)
_FS_C = (-36.0, -4.0, 10.0, 0.5, 4.0)
_FS_P = (-70.0, -20.0, 17.0, 1.0, 4.0)
#: Student-t quantile as ζ/λ, ζ = asinh z, on a grid of (c = 1/ν, λ = −log 2q): z ∝ λ near
#: q = ½ (where the relative error of z matters), log z ≈ λ c + const in the tail.
_TQ_C = (1 / (2 * GAMMA_ASYMPTOTIC - 1), 0.5, 129)
_TQ_L = (0.0, 15.5, 1025)
#: The first-slope grid of :class:`ShapeTables`: ξ on (η, p), each variable in two uniform
#: pieces, the switch node in both, interpolated within a piece by 4-point Lagrange in η and
#: 3-point in p (12 gathers).  Against the exact float64 inversion (σ = 0.3, wi uniform, u₁
#: uniform, γ = 1.6 / 4 / 30 / 200; benchmarks/study_table_only_first_slope.py) its ξ is within
#: 3.3e-5 / 3.3e-6 / 8.1e-6 / 1.3e-5 and its sampled density within 1.1e-3 / 5.3e-4 / 4.4e-4 /
#: 6.0e-4 (rms 3.3e-5 / 1.3e-5 / 1.4e-5 / 1.4e-5).
_GT_C = (-36.0, -4.0, 10.0, 1.0, 16.0)
_GT_P = (-70.0, -20.0, 17.0, 1.0, 24.0)
#: Safeguarded float64 Newton steps of the nodes (from the generic starts): those of
#: :class:`SamplingTables` and of the t quantiles, and those of the fine first-slope table of
#: :class:`ShapeTables` (its float32 values are then those of 60 steps).
_BUILD_STEPS = 60
_FINE_STEPS = 40


def float32_jit_type(float_type, what):
    """The float32 JIT array type named by ``float_type`` (default: ``mi.Float`` of the current
    Mitsuba variant), or ``TypeError``."""
    if float_type is None:
        import mitsuba as mi
        float_type = mi.Float
    t = float_t(float_type()) if dr.is_array_v(float_type) else float_type
    if t is float or not dr.is_jit_v(t) or dr.type_v(t) != dr.VarType.Float32:
        raise TypeError(f"{what}: needs a float32 Dr.Jit JIT array type, got {getattr(t, '__name__', t)}")
    return t


def _no_symbolic_scope(what):
    if dr.flag(dr.JitFlag.SymbolicScope):
        raise RuntimeError(f"{what}: called inside a symbolic scope (build the tables before the "
                           "loop or render)")


class _Table:
    """What both tables share: the float type, its index type and the type check."""

    def __init__(self, t):
        self.float_type = t
        self._u = dr.uint32_array_t(t)

    def check_type(self, t: type) -> None:
        """Raise ``TypeError`` unless ``t`` is the float type the table was built for."""
        if t is not self.float_type:
            raise TypeError(f"{type(self).__name__} built for {self.float_type.__name__} used with "
                            f"{getattr(t, '__name__', t)}")


class SamplingTables(_Table):
    """The parameter-free tables of float32 STD visible sampling for one float32 Dr.Jit type.

    **Arguments:**

    - ``float_type``: a float32 Dr.Jit JIT type (default: ``mi.Float`` of the current
      Mitsuba variant).

    Built by the constructor (~1 s, in float64), which must run outside any symbolic scope
    (``RuntimeError`` otherwise).  Pass them to an :class:`~ilstd.distributions.STDShape`
    of per-lane γ (``STDShape(gamma, tables=...)``); a shape of one γ prepares its own,
    finer tables instead (:meth:`~ilstd.distributions.STDShape.prepare_sampling`).
    """

    #: Newton steps of the first slope after the lookup (exact regime).
    newton_steps = 1

    def __init__(self, float_type: type | None = None) -> None:
        t = float32_jit_type(float_type, "SamplingTables")
        _no_symbolic_scope("SamplingTables")
        super().__init__(t)
        t64: Any = dr.float64_array_t(t)
        with dr.suspend_grad():
            g0, g1, ng = _FS_G
            gg, cc, pp = (a.ravel() for a in np.meshgrid(np.linspace(g0, g1, ng), two_step_nodes(_FS_C),
                                                       two_step_nodes(_FS_P), indexing="ij"))
            self._first = t(solve_first_slopes(t64(1 + 1 / gg), np.sinh(cc), pp, t))
            c0, c1, nc = _TQ_C
            cc, ll = (a.ravel() for a in np.meshgrid(np.linspace(c0, c1, nc), _lambda_nodes(),
                                                      indexing="ij"))
            nu = 1 / cc
            z = _solve_t_quantiles(t64(0.5 * (nu + 1)), t64(nu), t64(0.5 * np.exp(-ll)))
            self._tq = t(dr.asinh(z) / t64(ll))
            dr.eval(self._first, self._tq)

    def __repr__(self) -> str:
        return f"SamplingTables({self.float_type.__name__})"

    def first_slope(self, g: ArrayLike, eta: ArrayLike, u1: ArrayLike) -> ArrayLike:
        """Trilinear interpolation of ξ at (γ, η = asinh μ, u₁)."""
        t = float_t(eta, u1)
        self.check_type(t)
        g0, g1, ng = _FS_G
        gc = 1 / (as_type(t, g) - 1) if dr.is_array_v(g) else t(1 / (g - 1))
        ig, wg = grid_index(gc, g0, g1, ng)
        ic, wc, nc = two_step_index(eta, _FS_C)
        ip, wp, np_ = two_step_index(logit(u1), _FS_P)
        base = self._u((ig * nc + ic) * np_ + ip)
        sg, sc = nc * np_, np_
        out = 0
        for dg, fg in ((0, 1 - wg), (sg, wg)):
            acc = 0
            for dc, fc in ((0, 1 - wc), (sc, wc)):
                i = base + (dg + dc)
                v0 = dr.gather(t, self._first, i)
                v1 = dr.gather(t, self._first, i + 1)
                acc = acc + fc * dr.fma(wp, v1 - v0, v0)
            out = out + fg * acc
        return out

    def t_quantile(self, nu: ArrayLike, q: ArrayLike) -> ArrayLike:
        """The t quantile ``z(ν, q)``, ``q ≤ ½``: bicubic (4-point Lagrange in ``c = 1/ν``
        and in ``λ = −log 2q``) interpolation of ``ζ/λ``, ``ζ = asinh z``.

        The sampled density is that of the interpolant, ``dq/dz``: within ~1e-4 of the exact
        t density (tests/test_distribution_sampling.py)."""
        t = float_t(q)
        self.check_type(t)
        c0, c1, nc = _TQ_C
        _, _, nl = _TQ_L
        c = 1 / as_type(t, nu) if dr.is_array_v(nu) else t(1 / nu)
        ic, wc = cubic_stencil(c, c0, c1, nc)
        lam = -fm.log(2 * q)
        il, wl = cubic_stencil(lam, _TQ_L[0], _TQ_L[1], nl)
        i = self._u(ic * nl + il)
        zeta_l = 0
        for a in range(4):
            row = 0
            for b in range(4):
                row = dr.fma(wl[b], dr.gather(t, self._tq, i + (a * nl + b)), row)
            zeta_l = dr.fma(wc[a], row, zeta_l)
        e = fm.exp(lam * zeta_l)
        return 0.5 * (e - 1 / e)


class ShapeTables(_Table):
    """The sampling tables of one γ (``k``: its constants, of width 1 and type ``t``), made by
    :meth:`STDShape.prepare_sampling` outside any symbolic scope (~0.2 s, in float64):

    - the first slope ξ solved on the fine (η, p) grid of :data:`_GT_C`, :data:`_GT_P` (safeguarded
      Newton from the generic starts, with the tail fit's residual, within ~3e-7 of the exact
      one), looked up cubic × quadratic with no Newton step;
    - the t quantile ``z/λ`` at the λ nodes of :class:`SamplingTables` for ν = 2γ − 1,
      looked up by 4-point Lagrange in λ (``z/λ`` is smooth in λ: ``∝ e^{λ/ν}/λ`` in the tail);
    - ``tail``: the per-γ fit of the marginal's tail (:class:`._tail_fit.TailFit`).
    """

    #: Newton steps of the first slope after the lookup.
    newton_steps = 0

    def __init__(self, k, t):
        _no_symbolic_scope("STDShape.prepare_sampling")
        super().__init__(t)
        self.tail = TailFit(k.g, t)
        t64 = dr.float64_array_t(t)
        with dr.suspend_grad():
            # an opaque γ: a literal would compile the solver kernels anew for every value
            g64 = t64(dr.detach(k.g)) if dr.is_array_v(k.g) else dr.opaque(t64, k.g)
            dr.make_opaque(g64)
            eta, p = (a.ravel() for a in np.meshgrid(piecewise_nodes(_GT_C), piecewise_nodes(_GT_P),
                                                     indexing="ij"))
            tail64 = TailFit(g64, t64)
            self._fine = t(solve_first_slopes(g64, np.sinh(eta), p, t, steps=_FINE_STEPS, tail_fit=tail64))
            lam = _lambda_nodes()
            z = _solve_t_quantiles(g64, 2 * g64 - 1, t64(0.5 * np.exp(-lam)))
            self._zq = t(z / t64(lam))
            dr.eval(self._fine, self._zq)
        self._ncol = len(piecewise_nodes(_GT_P))

    def first_slope(self, g, eta, u1):
        """ξ at (η = asinh μ, p = logit u₁): 4-point Lagrange in η, 3-point in p, within each
        uniform piece of the grid (``g`` is not read: the table is of one γ)."""
        t = float_t(eta, u1)
        self.check_type(t)
        ic, wc = piecewise_cubic_stencil(eta, _GT_C)
        ip, wp = piecewise_quadratic_stencil(logit(u1), _GT_P)
        i = self._u(ic * self._ncol + ip)
        out = 0
        for a in range(4):
            row = 0
            for b in range(3):
                row = dr.fma(wp[b], dr.gather(t, self._fine, i + (a * self._ncol + b)), row)
            out = dr.fma(wc[a], row, out)
        return out

    def t_quantile(self, nu, q):
        """The t quantile ``z(q)``, ``q ≤ ½``, of this γ: ``λ · (z/λ)(λ)``, ``λ = −log 2q``, by
        4-point Lagrange of the stored ``z/λ`` (``nu`` is not read).  With γ fixed, ``z/λ``
        itself is smooth (cubic error ~(h/ν)⁴ at the step h = 0.015): no ``exp`` per lane."""
        t = float_t(q)
        self.check_type(t)
        l0, l1, nl = _TQ_L
        lam = -fm.log(2 * q)
        il, wl = cubic_stencil(lam, l0, l1, nl)
        i = self._u(il)
        z_l = 0
        for b in range(4):
            z_l = dr.fma(wl[b], dr.gather(t, self._zq, i + b), z_l)
        return lam * z_l


def _lambda_nodes():
    """The λ nodes of the t-quantile tables, floored at 1e-6 (z/λ and ζ/λ are stored: their
    limits at λ = 0)."""
    l0, l1, nl = _TQ_L
    return np.maximum(np.linspace(l0, l1, nl), 1e-6)


def _solve_t_quantiles(g, nu, q):
    """float64 Student-t quantiles ``z`` of the tail probabilities ``q`` (ν = 2γ − 1 degrees of
    freedom, given as both ``g`` and ``nu``), by ``_BUILD_STEPS`` safeguarded Newton steps in
    ``atan z`` from the Cornish–Fisher start (float64 arrays of one or equal widths)."""
    t64 = type(q)
    k = std_constants(g, t64, "exact")
    n = dr.width(q)
    s = dr.clip(dr.atan(_reference.cornish_fisher(nu, q)), 0, 0.5 * math.pi * 0.999)
    lo, hi = dr.zeros(t64, n), dr.full(t64, 0.5 * math.pi, n)
    dr.eval(q, s)
    s = bracketed_loop(atan_residual(_reference.t_residual(k, t64), q), s, lo, hi, _BUILD_STEPS, 1e-300)
    return dr.tan(s)


def solve_first_slopes(g, mu_n, p, t, steps=_BUILD_STEPS, tail_fit=None):
    """float64 first visible slopes ξ (exact regime, safeguarded Newton with bisection from
    the generic GGX-mapped start) at ``μ = mu_n``, ``u₁ = 1/(1 + e^−p)`` (NumPy arrays), for
    float64 γ ``g`` (an array of one or ``len(p)`` values), within the float32 slope clamp of
    type ``t``.  The residual is the reference :func:`._reference.visible_residual`, or with
    ``tail_fit`` (a float64 :class:`._tail_fit.TailFit` of this one γ)
    :func:`._fast.visible_residual_fit`, ~10× cheaper (the fit's tail is within ~3e-7)."""
    t64 = type(g)
    k = std_constants(g, t64, "exact")
    cs, ss = t64(mu_n / np.sqrt(1 + mu_n * mu_n)), t64(1 / np.sqrt(1 + mu_n * mu_n))
    mu, _, log_phi = _visible_setup_of(lambda c, s: _reference.excess(k, c, s), cs, ss)
    log_u = t64(-np.log1p(np.exp(-p)))
    u = t64(1 / (1 + np.exp(-p)))
    xmax = _slope_max(t)                  # the float32 clamp
    lo = -dr.asinh(xmax) + 0 * mu
    hi = dr.asinh(dr.minimum(mu, xmax))
    s = _generic_visible_start(lambda x: _reference.visible_guess(k, x), mu, u, t64)
    s = dr.clip(s, lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))
    dr.eval(mu, log_phi, log_u, lo, hi, s)
    if tail_fit is None:
        residual = lambda s: _reference.visible_residual(k, s, mu, log_phi, log_u)
    else:
        residual = lambda s: _fast.visible_residual_fit(k, s, mu, log_phi, log_u, tail_fit)
    return bracketed_loop(residual, s, lo, hi, steps, 1e-300)

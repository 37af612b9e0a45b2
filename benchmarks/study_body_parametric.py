"""Which representation of the IL body ratio can follow σ, γ and ni (a measurement study).

:class:`ilstd.il._body_table.BodyTable` tabulates ``log R``, ``R = B/(T(θi) T(θo))``, on a
warped ``(θi, θo, φ)`` grid for one uniform ``(σ, γ, ni)``.  A body evaluator for textured
σ, γ (per lane) and for parameters that move between optimiser steps needs ``log R`` as a
function of ``x = (θi, θo, φ)`` *and* of the parameter coordinates

    u = log σ  on [log 0.01, log 1.5],
    v = 1/(γ − 1)  on [0, 1/0.55]  (v = 0: the Beckmann limit),
    w = ni  on [1, 2.5]  (the grids use asinh(sqrt(ni² − 1)/η0), see ``axis``).

This script measures, on the half table ``BodyTable(...)._base`` of a coarse x-grid (the
vector of ``log R`` over the x-nodes θi ≤ θo, one "slice" per parameter point):

``cost``
    the time of one slice on this x-grid and on the default 96 × 96 × 96 grid, from which the
    build times of the representations are estimated.
``limit``
    the ends of the parameter box: STD at large γ against the Beckmann slice (v = 0), and
    ``log R`` at σ = 0.01 (how far the flat limit R = 1 still is).
``axis``
    per-axis interpolation error: along one parameter axis with the other two fixed, the
    slices at n nodes are interpolated and compared with the slices at the points of a dense
    uniform line (``--dense`` intervals; the nodes of the uniform methods are a subset of it):
    piecewise linear, Catmull-Rom and not-a-knot cubic spline on uniform nodes; on
    Chebyshev–Lobatto nodes the global polynomial (``cheb``) and Catmull-Rom and the cubic
    spline in the Chebyshev angle ``t`` (``catmull_t``, ``spline_t``: piecewise cubics on
    nodes that are dense at both ends, 4 taps per axis).  Coordinates: log σ, σ, σ² and
    ``log R/σ²`` in log σ; 1/(γ − 1), (γ − 1)^(-1/2), 1/(γ − 3/2); ni, ``η = sqrt(ni² − 1)``
    and ``asinh(η/η0)``.
``lowrank``
    SVD of the matrix [parameter point, x-node] of ``log R`` on a tensor grid in
    (``--coords``; uniform or Chebyshev–Lobatto nodes): the error vs rank K on the grid and on
    random held-out points with the best (least-squares) coefficients, with the coefficients
    ``c_k`` interpolated from the grid (and from its every-other-node subgrid), and with the
    coefficients fitted to only M x-nodes (pivoted QR): what a per-step rebuild from a
    quadrature at M directions would give.  The basis is fitted either to the x-nodes up to
    the first θ node ≥ 87° (``ok``: the nodes that interpolation up to 87° uses) or to all.
    ``--fine-grid N``: also coefficients on an N-node Lobatto grid per axis, fitted to the rule
    at 2K x-nodes per grid point with per-lane parameters (no slices), interpolated.
``fixedni``
    the same with ni fixed (``--fixed-ni-value``, default 1.5): (σ, γ) only.

Errors are ``max |Δ log R|`` over the x-nodes (≈ the relative error of B), in percent, over
all nodes and over the nodes with θi, θo ≤ 87° (``--theta-ok``).  The slices are computed by
``BodyTable`` with the 480-node polar rule (float32, LLVM backend); the Beckmann limit by the
same table with the STD distribution replaced by :class:`ilstd.distributions.Beckmann`.
Computed slices are cached, one ``.npz`` per slice, under ``--cache`` (default
``/tmp/study-cache``), so an interrupted or repeated run rebuilds nothing.

Usage::

    python benchmarks/study_body_parametric.py --quick
    python benchmarks/study_body_parametric.py --parts cost,limit,axis --gaf smith
    python benchmarks/study_body_parametric.py --parts lowrank --grid 13,13,13
    python benchmarks/study_body_parametric.py --parts fixedni --grid 25,25,1

Run with ``DRJIT_LIBLLVM_PATH`` set as for the tests; it uses one Dr.Jit thread
(``--threads``) and one BLAS thread.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

SIGMA_MIN, SIGMA_MAX = 0.01, 1.5
GAMMA_MIN = 1.55
NI_MIN, NI_MAX = 1.0, 2.5
U_RANGE = (math.log(SIGMA_MIN), math.log(SIGMA_MAX))
V_RANGE = (0.0, 1 / (GAMMA_MIN - 1))
W_RANGE = (NI_MIN, NI_MAX)
#: x-nodes of the table at 96 × 96 × 96: the full table the lookup gathers from, and its half
FULL_96 = 96 * 96 * 96
HALF_96 = 96 * 97 // 2 * 96


# ============================================================== slices
class Slices:
    """``log R`` half tables of one masking option and x-grid, by parameter point, cached.

    ``gamma = math.inf`` is the Beckmann limit; ``sigma = 0`` the flat limit (``log R = 0``,
    not computed)."""

    def __init__(self, gaf, n_theta, n_phi, cache, verbose=True):
        import drjit as dr
        from drjit.llvm.ad import Float
        from ilstd.il._body_table import THETA_MAX_DEG, _Grid
        self.dr, self.Float = dr, Float
        self.gaf, self.n_theta, self.n_phi = gaf, n_theta, n_phi
        self.dir = os.path.join(cache, f"{gaf}-{n_theta}x{n_phi}")
        os.makedirs(self.dir, exist_ok=True)
        self.grid = grid = _Grid(n_theta, n_phi, math.radians(THETA_MAX_DEG), 1.0, 0.5)   # BodyTable's defaults
        th = np.degrees(np.asarray(grid.theta_nodes()))
        a_idx, b_idx = np.triu_indices(n_theta)
        self.theta_i = np.repeat(th[a_idx], n_phi)
        self.theta_o = np.repeat(th[b_idx], n_phi)
        self.n_x = len(self.theta_i)
        self.verbose = verbose
        self.built, self.build_time, self.loaded = 0, 0.0, 0

    def mask(self, theta_ok):
        """x-nodes with both θ ≤ ``theta_ok`` degrees."""
        return np.maximum(self.theta_i, self.theta_o) <= theta_ok + 1e-9

    def fit_theta(self, theta_ok):
        """The first θ node ≥ ``theta_ok``: the nodes that interpolation up to ``theta_ok`` uses."""
        th = np.unique(self.theta_i)
        return float(th[np.searchsorted(th, theta_ok - 1e-9)])

    def _path(self, sigma, gamma, ni):
        g = "beckmann" if math.isinf(gamma) else f"{gamma:.10g}"
        return os.path.join(self.dir, f"s{sigma:.10g}_g{g}_n{ni:.10g}.npz")

    def build(self, sigma, gamma, ni, n_theta=None, n_phi=None):
        """``(log R half table, seconds)`` of one parameter point (no cache)."""
        dr, Float = self.dr, self.Float
        import ilstd.distributions as dists
        from ilstd.il._body_table import BodyTable
        params = [dr.opaque(Float, float(x)) for x in (sigma, 2.0 if math.isinf(gamma) else gamma, ni)]
        orig = dists.STD
        if math.isinf(gamma):          # BodyTable builds an STD; give it Beckmann's slopes instead
            dists.STD = lambda s, g, validate=False: dists.Beckmann(s, validate=validate)
        try:
            t0 = time.perf_counter()
            table = BodyTable(*params, gaf=self.gaf, n_theta=n_theta or self.n_theta,
                              n_phi=n_phi or self.n_phi)
            values = table._base.numpy()
            return values, time.perf_counter() - t0
        finally:
            dists.STD = orig

    def at_nodes(self, points, nodes, chunk=1 << 18):
        """``log R`` (P, len(nodes)) at the half-table x-nodes ``nodes`` for the (σ, γ, ni)
        ``points``, by the same rule as the slices with per-lane parameters (no cache)."""
        dr, Float = self.dr, self.Float
        from drjit.llvm.ad import Array3f
        import ilstd.distributions as dists
        from ilstd.il._body_quadrature import PolarBodyRule
        from ilstd.il._body_table import DEFAULT_BUILD_SAMPLES, BodyTable
        if getattr(self, "_dirs", None) is None:
            wi, wo, _ = self.grid.nodes(Float)
            self._dirs = (np.asarray(wi.numpy()), np.asarray(wo.numpy()))   # (3, n_x) each
        ctx = type("Ctx", (), {})()         # what BodyTable._integrate reads of its table
        ctx.rule, ctx.gaf, ctx.body_samples = PolarBodyRule(DEFAULT_BUILD_SAMPLES), self.gaf, DEFAULT_BUILD_SAMPLES
        nodes = np.asarray(nodes)
        out = np.empty((len(points), len(nodes)))
        pts = np.asarray(points, float)
        per = max(1, chunk // len(nodes))
        orig = dists.STD
        try:
            for beck in (False, True):
                idx = np.flatnonzero(np.isinf(pts[:, 1]) == beck)
                if beck:
                    dists.STD = lambda s_, g_, validate=False: dists.Beckmann(s_, validate=validate)
                for c0 in range(0, len(idx), per):
                    sel = idx[c0:c0 + per]
                    rep = lambda a: Float(np.repeat(a, len(nodes)).astype(np.float32))   # noqa: E731
                    g = np.where(np.isinf(pts[sel, 1]), 2.0, pts[sel, 1])
                    params = [rep(pts[sel, 0]), rep(g), rep(pts[sel, 2])]
                    wi, wo = (Array3f(*[np.tile(d[c][nodes], len(sel)).astype(np.float32) for c in range(3)])
                              for d in self._dirs)
                    s_val, q_val, _, _ = BodyTable._integrate(ctx, params, [], wi, wo)
                    vals = dr.log(dr.maximum(s_val * q_val, 1e-30))
                    out[sel] = np.asarray(vals.numpy(), float).reshape(len(sel), len(nodes))
        finally:
            dists.STD = orig
        return out

    def get(self, sigma, gamma, ni):
        """The half table of ``log R`` at (σ, γ, ni) (float64 copy of the float32 values)."""
        if sigma == 0:
            return np.zeros(self.n_x)
        path = self._path(sigma, gamma, ni)
        if os.path.exists(path):
            self.loaded += 1
            return np.load(path)["log_r"].astype(np.float64)
        values, dt = self.build(sigma, gamma, ni)
        if not np.all(np.isfinite(values)):
            raise RuntimeError(f"non-finite log R at sigma={sigma}, gamma={gamma}, ni={ni}")
        np.savez(path + ".tmp.npz", log_r=values, seconds=dt)
        os.replace(path + ".tmp.npz", path)
        self.built += 1
        self.build_time += dt
        if self.verbose and self.built % 25 == 0:
            print(f"    [{self.gaf}] {self.built} slices built, {self.build_time / self.built:.2f} s each",
                  flush=True)
        return values.astype(np.float64)

    def many(self, points, dtype=np.float64):
        """``(P, n_x)`` half tables of the (σ, γ, ni) points."""
        out = np.empty((len(points), self.n_x), dtype)
        for k, p in enumerate(points):
            out[k] = self.get(*p)
        return out


# ======================================================= coordinates
def sigma_of_u(u):
    return math.exp(u)


def gamma_of_v(v):
    """γ = 1 + 1/v (v = 0: the Beckmann limit)."""
    return math.inf if v <= 0 else 1 + 1 / v


#: η0 of the stretched ni coordinate asinh(η/η0), η = sqrt(ni² − 1) (set by --eta0)
ETA0 = [0.05]


def ni_of_eta(eta):
    return math.sqrt(1 + eta * eta)


def ni_coordinate(ni):
    """The stretched ni coordinate ``asinh(sqrt(ni² − 1)/η0)``: the Fresnel factors depend on
    ni and cos θ through ``η/cos θ`` near grazing, so R has a layer of width ∝ cos θ in η."""
    return math.asinh(math.sqrt(max(ni * ni - 1, 0)) / ETA0[0])


#: per axis: coordinate name -> (range, parameter of the coordinate)
AXES = {
    "sigma": {
        "logsigma": (U_RANGE, sigma_of_u),
        "sigma": ((0.0, SIGMA_MAX), lambda q: q),
        "sigma2": ((0.0, SIGMA_MAX ** 2), lambda q: math.sqrt(q)),
    },
    "gamma": {
        "inv": (V_RANGE, gamma_of_v),
        "invsqrt": ((0.0, 1 / math.sqrt(GAMMA_MIN - 1)), lambda q: math.inf if q <= 0 else 1 + 1 / q ** 2),
        "inv15": ((0.0, 1 / (GAMMA_MIN - 1.5)), lambda q: math.inf if q <= 0 else 1.5 + 1 / q),
    },
    "ni": {
        "ni": (W_RANGE, lambda q: q),
        "eta": ((0.0, math.sqrt(NI_MAX ** 2 - 1)), ni_of_eta),
        "asinh": (None, lambda q: ni_of_eta(ETA0[0] * math.sinh(q))),
    },
}


def axis_range(axis, coord):
    if axis == "ni" and coord == "asinh":
        return (0.0, ni_coordinate(NI_MAX))
    return AXES[axis][coord][0]


COORD_LABEL = {"logsigma": "u = log σ", "sigma": "σ", "sigma2": "σ²", "inv": "v = 1/(γ − 1)",
               "invsqrt": "(γ − 1)^(-1/2)", "inv15": "1/(γ − 3/2)", "ni": "w = ni",
               "eta": "η = sqrt(ni² − 1)", "asinh": "asinh(η/η0)"}


def fmt_gamma(g):
    return "Beckmann" if math.isinf(g) else f"{g:g}"


# ===================================================== interpolation
def lobatto(a, b, n_int):
    """Chebyshev–Lobatto points (extrema of T_n) on [a, b], ascending."""
    k = np.arange(n_int + 1)
    return 0.5 * (a + b) - 0.5 * (b - a) * np.cos(k * np.pi / n_int)


def chebyshev_angle(nodes, q):
    """``t = acos((a + b − 2q)/(b − a))`` on [a, b] = [nodes[0], nodes[-1]]: the Chebyshev–Lobatto
    points are uniform in t, and a smooth f(q) is a smooth, even function of t at both ends."""
    a, b = nodes[0], nodes[-1]
    return np.arccos(np.clip((a + b - 2 * np.asarray(q, float)) / (b - a), -1, 1))


def catmull_rom_weights(n, t, even_ends=False):
    """Weights (len(t), n) of Catmull-Rom interpolation on n uniform nodes at node coordinates t
    (end tangents by the one-sided 3-point difference, or 0 with ``even_ends``)."""
    t = np.clip(np.asarray(t, float), 0, n - 1)
    w = np.zeros((len(t), n))

    def tangent(j):
        if even_ends and j in (0, n - 1):
            return {}
        if j == 0:
            return {0: -1.5, 1: 2.0, 2: -0.5}
        if j == n - 1:
            return {n - 1: 1.5, n - 2: -2.0, n - 3: 0.5}
        return {j + 1: 0.5, j - 1: -0.5}

    for q, tq in enumerate(t):
        i = min(int(math.floor(tq)), n - 2)
        s = tq - i
        h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
        h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
        w[q, i] += h00
        w[q, i + 1] += h01
        for j, c in tangent(i).items():
            w[q, j] += h10 * c
        for j, c in tangent(i + 1).items():
            w[q, j] += h11 * c
    return w


def interp_weights(method, nodes, query):
    """Weights (len(query), len(nodes)) of 1-D interpolation: ``linear``, ``catmull`` and
    ``spline`` (not-a-knot) on uniform nodes; on Chebyshev–Lobatto nodes ``cheb`` (the
    polynomial through all nodes) and ``catmull_t``, ``spline_t`` (Catmull-Rom, cubic spline in
    the angle ``t`` of :func:`chebyshev_angle`, zero slope at the ends)."""
    from scipy import interpolate
    nodes, query = np.asarray(nodes, float), np.asarray(query, float)
    n = len(nodes)
    eye = np.eye(n)
    if method == "linear" or n <= 2 and method != "cheb":
        return np.stack([np.interp(query, nodes, eye[j]) for j in range(n)], axis=1)
    if method == "catmull":
        return catmull_rom_weights(n, (query - nodes[0]) / (nodes[1] - nodes[0]))
    if method == "spline":
        return interpolate.CubicSpline(nodes, eye, bc_type="not-a-knot")(query)
    if method == "cheb":
        return interpolate.BarycentricInterpolator(nodes, eye)(query)
    if method in ("catmull_t", "spline_t"):       # Chebyshev–Lobatto nodes, uniform in t
        tn, tq = chebyshev_angle(nodes, nodes), chebyshev_angle(nodes, query)
        if method == "catmull_t":
            return catmull_rom_weights(n, tq / (tn[1] - tn[0]), even_ends=True)
        return interpolate.CubicSpline(tn, eye, bc_type="clamped")(tq)
    raise ValueError(method)


def err(delta, mask):
    """(max over all x-nodes, max over the masked ones) of |delta| (..., n_x), in percent."""
    a = np.abs(delta)
    return 100 * a.max(), 100 * a[..., mask].max()


def fmt_pair(e):
    return f"{e[0]:.3g} / {e[1]:.3g}"


# ============================================================== part 1
def axis_lines(axis, fixed_sigma, fixed_gamma, fixed_ni):
    """The fixed (other-parameter) values of the lines along ``axis``: a list of dicts."""
    if axis == "sigma":
        return [dict(gamma=g, ni=n) for g in fixed_gamma for n in fixed_ni]
    if axis == "gamma":
        return [dict(sigma=s, ni=n) for s in fixed_sigma for n in fixed_ni]
    return [dict(sigma=s, gamma=g) for s in fixed_sigma for g in fixed_gamma]


def point(axis, value, fixed):
    p = dict(fixed)
    p[axis] = value
    return (p["sigma"], p["gamma"], p["ni"])


def line_label(fixed):
    parts = []
    for k in ("sigma", "gamma", "ni"):
        if k in fixed:
            parts.append(f"{k}={fmt_gamma(fixed[k]) if k == 'gamma' else f'{fixed[k]:g}'}")
    return ", ".join(parts)


def study_axis(slices, axis, coord, lines, intervals, dense, mask, ratio=False):
    """Per-axis interpolation errors along ``axis`` in coordinate ``coord``.

    Returns ``{(method, n_nodes): (err_all, err_ok, worst line)}`` (max over the lines) and
    per-line results.  ``ratio``: interpolate ``log R/σ²`` (σ axis) instead of ``log R``."""
    (a, b), param = axis_range(axis, coord), AXES[axis][coord][1]
    q_dense = a + (b - a) * np.arange(dense + 1) / dense
    cheb_max = max(intervals)
    q_cheb = lobatto(a, b, cheb_max)
    results, per_line = {}, []
    for fixed in lines:
        t0 = time.perf_counter()
        y_dense = slices.many([point(axis, param(q), fixed) for q in q_dense])
        y_cheb = slices.many([point(axis, param(q), fixed) for q in q_cheb])
        scale_d = np.array([param(q) ** 2 for q in q_dense]) if ratio else None
        scale_c = np.array([param(q) ** 2 for q in q_cheb]) if ratio else None
        line = {}
        for n_int in intervals:
            # uniform nodes: every (dense/n_int)-th dense point, tested at the other dense points
            if dense % n_int == 0 and n_int < dense:
                idx = np.arange(0, dense + 1, dense // n_int)
                test = np.setdiff1d(np.arange(dense + 1), idx)
                for method in ("linear", "catmull", "spline"):
                    w = interp_weights(method, q_dense[idx], q_dense[test])
                    y = y_dense[idx] / scale_d[idx, None] if ratio else y_dense[idx]
                    pred = w @ y
                    if ratio:
                        pred = pred * scale_d[test, None]
                    line[(method, n_int + 1)] = err(pred - y_dense[test], mask)
            if cheb_max % n_int == 0:
                idx = np.arange(0, cheb_max + 1, cheb_max // n_int)
                for method in ("cheb", "catmull_t", "spline_t"):
                    w = interp_weights(method, q_cheb[idx], q_dense)
                    y = y_cheb[idx] / scale_c[idx, None] if ratio else y_cheb[idx]
                    pred = w @ y
                    if ratio:
                        pred = pred * scale_d[:, None]
                    line[(method, n_int + 1)] = err(pred - y_dense, mask)
        per_line.append((fixed, line))
        for key, e in line.items():
            old = results.get(key)
            results[key] = (max(e[0], old[0]) if old else e[0], max(e[1], old[1]) if old else e[1],
                            fixed if not old or e[1] >= old[1] else old[2])
        if slices.verbose:
            print(f"  {axis}/{coord}{' ratio' if ratio else ''} [{line_label(fixed)}]: "
                  f"{time.perf_counter() - t0:.0f} s; range of log R "
                  f"{y_dense.min():.3g}..{y_dense.max():.3g}", flush=True)
    return results, per_line


def print_axis_table(title, results):
    methods = ("linear", "catmull", "spline", "cheb", "catmull_t", "spline_t")
    ns = sorted({k[1] for k in results})
    print(f"\n#### {title}\n")
    print("| method | " + " | ".join(f"n = {n}" for n in ns) + " |")
    print("|---|" + "---|" * len(ns))
    for m in methods:
        cells = [fmt_pair(results[(m, n)]) if (m, n) in results else "–" for n in ns]
        print(f"| {m} | " + " | ".join(cells) + " |")
    # worst line of the finest catmull and cheb entries
    for m in ("catmull", "cheb"):
        keys = [k for k in results if k[0] == m]
        if keys:
            k = max(keys, key=lambda k: k[1])
            print(f"\n{m} n = {k[1]}: worst line (θ ≤ ok) {line_label(results[k][2])}")
    sys.stdout.flush()


def run_axis(slices, args, mask):
    specs = [("sigma", "logsigma", False), ("sigma", "logsigma", True), ("sigma", "sigma", False),
             ("sigma", "sigma2", False), ("gamma", "inv", False), ("gamma", "invsqrt", False),
             ("gamma", "inv15", False), ("ni", "ni", False), ("ni", "eta", False), ("ni", "asinh", False)]
    wanted = set(args.axis_coords.split(",")) if args.axis_coords else None
    for axis, coord, ratio in specs:
        name = f"{coord}{'-ratio' if ratio else ''}"
        if wanted is not None and name not in wanted:
            continue
        base = (coord in ("logsigma", "inv", "asinh")) and not ratio
        fs, fg, fn = args.fixed_sigma, args.fixed_gamma, args.fixed_ni
        if not base and args.alt_reduced:     # the alternative coordinates on fewer lines
            fs, fg, fn = fs[1::2] or fs, fg[::2] or fg, [args.fixed_ni_alt]
        lines = axis_lines(axis, fs, fg, fn)
        t0 = time.perf_counter()
        res, _ = study_axis(slices, axis, coord, lines, args.intervals, args.dense, mask, ratio)
        label = COORD_LABEL[coord] + (f", η0 = {ETA0[0]:g}" if coord == "asinh" else "")
        title = (f"[{slices.gaf}] axis {axis}, coordinate {label}{', log R/σ² interpolated' if ratio else ''}; "
                 f"{len(lines)} lines ({'; '.join(line_label(f) for f in lines)}); "
                 f"{time.perf_counter() - t0:.0f} s")
        print_axis_table(title, res)


# ============================================================== part 2, 3
def coord_of(axis, coord, value):
    """The coordinate ``coord`` of the parameter value (inverse of ``AXES[axis][coord][1]``)."""
    if axis == "sigma":
        return {"logsigma": math.log(value), "sigma": value, "sigma2": value * value}[coord]
    if axis == "gamma":
        if math.isinf(value):
            return 0.0
        return {"inv": 1 / (value - 1), "invsqrt": (value - 1) ** -0.5, "inv15": 1 / (value - 1.5)}[coord]
    return {"ni": value, "eta": math.sqrt(value * value - 1), "asinh": ni_coordinate(value)}[coord]


def uniform(rng, n):
    a, b = rng
    return a + (b - a) * np.arange(n) / (n - 1)


def held_out_points(n, seed, ni_fixed=None):
    """Random (σ, γ, ni): log σ and 1/(γ − 1) uniform; ni uniform on [1, 2.5] for half the
    points and ``asinh(sqrt(ni² − 1)/0.05)`` uniform (many near ni = 1) for the other half,
    whatever the grid's coordinates."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(*U_RANGE, n)
    v = rng.uniform(*V_RANGE, n)
    if ni_fixed is not None:
        w = np.full(n, ni_fixed)
    else:
        w = rng.uniform(*W_RANGE, n)
        q = rng.uniform(0, math.asinh(math.sqrt(NI_MAX ** 2 - 1) / 0.05), n)
        w[1::2] = np.sqrt(1 + (0.05 * np.sinh(q[1::2])) ** 2)
    return [(sigma_of_u(a), gamma_of_v(b), float(c)) for a, b, c in zip(u, v, w)]


def interp_grid(method, axes, grid_values, query):
    """Tensor-product interpolation of ``grid_values`` (len(ax0), …, K) on the uniform axes at
    the query coordinates (P, n_axes)."""
    ws = [interp_weights(method, ax, query[:, j]) for j, ax in enumerate(axes)]
    if len(axes) == 3:
        return np.einsum("pi,pj,pl,ijlk->pk", *ws, grid_values, optimize=True)
    return np.einsum("pi,pj,ijk->pk", *ws, grid_values, optimize=True)


def study_lowrank(slices, args, mask, ni_fixed=None):
    """Low-rank basis over x of the slices on a tensor grid, and its interpolated coefficients."""
    names = ("sigma", "gamma", "ni")
    coords = args.coords
    n_axes = 2 if ni_fixed is not None else 3
    spacing = lobatto if args.grid_spacing == "lobatto" else (lambda a, b, n_int: uniform((a, b), n_int + 1))
    axes = [spacing(*axis_range(names[j], coords[j]), args.grid[j] - 1) for j in range(n_axes)]
    params = [[AXES[names[j]][coords[j]][1](q) for q in axes[j]] for j in range(n_axes)]
    if ni_fixed is not None:
        params.append([ni_fixed])
    pts = [(s_, g_, n_) for s_ in params[0] for g_ in params[1] for n_ in params[2]]
    shape = [len(a) for a in axes]
    label = (f"ni = {ni_fixed:g} fixed" if ni_fixed is not None else "(σ, γ, ni)") + \
        " in " + ", ".join(COORD_LABEL[c] for c in coords[:n_axes]) + f" ({args.grid_spacing} nodes)"
    print(f"\n[{slices.gaf}] low rank, {label}: grid {' × '.join(map(str, shape))} = {len(pts)} slices, "
          f"{args.held} held-out points", flush=True)
    t0 = time.perf_counter()
    a_grid = slices.many(pts, np.float32)
    p_held = held_out_points(args.held, args.seed, ni_fixed)
    a_held = slices.many(p_held, np.float32)
    q_held = np.array([[coord_of(names[j], coords[j], p[j]) for j in range(n_axes)] for p in p_held])
    print(f"  slices {time.perf_counter() - t0:.0f} s", flush=True)
    # the basis from every basis_stride-th grid node per axis (the full grid for stride 1)
    sub_idx = [np.arange(0, n, args.basis_stride) if (n - 1) % args.basis_stride == 0 else np.arange(n)
               for n in shape]
    flat_sub = np.ravel_multi_index(np.ix_(*sub_idx), shape).ravel()
    a_sub = a_grid[flat_sub].astype(np.float64)
    th_fit = slices.fit_theta(args.theta_ok)
    ranks = [k for k in args.ranks if k <= len(flat_sub)]
    bases = {}
    for fit in args.fit_rows:
        rows = slices.mask(th_fit) if fit == "ok" else np.ones(slices.n_x, bool)
        t0 = time.perf_counter()
        u_, sv, vt = np.linalg.svd(a_sub[:, rows], full_matrices=False)
        k_max = min(max(max(ranks), 4 * max(args.interp_ranks), 2 * args.fine_rank * bool(args.fine_grid)), len(sv))
        # the basis on every row: V^T = S⁻¹ Uᵀ A (equal to vt on the fitted rows)
        b_all = (u_[:, :k_max] / sv[:k_max]).T @ a_sub
        bases[fit] = (rows, b_all.astype(np.float32))
        print(f"  SVD of {a_sub.shape[0]} × {rows.sum()} ({'θ ≤ %.4g°' % th_fit if fit == 'ok' else 'all rows'})"
              f": {time.perf_counter() - t0:.1f} s; singular values k = 0, 3, 7, 15, 23, 31: "
              + ", ".join(f"{sv[k]:.3g}" for k in (0, 3, 7, 15, 23, 31) if k < len(sv)), flush=True)
    print(f"\n#### [{slices.gaf}] rank K vs max |Δ log R| (%), {label}, all / θ ≤ {args.theta_ok:g}°: "
          f"basis from the {len(flat_sub)}-node subgrid {' × '.join(str(len(i)) for i in sub_idx)}; "
          f"best (least-squares) coefficients\n")
    print("| K | basis rows | basis subgrid | full grid | held-out |")
    print("|---|---|---|---|---|")
    for k in ranks:
        for fit, (rows, b_all) in bases.items():
            b = b_all[:k]

            def recon(x):
                return (x[:, rows] @ b[:, rows].T) @ b
            cells = [fmt_pair(err(x - recon(x), mask)) for x in (a_grid[flat_sub], a_grid, a_held)]
            print(f"| {k} | {'θ ≤ %.3g°' % th_fit if fit == 'ok' else 'all'} | " + " | ".join(cells) + " |")
    sys.stdout.flush()
    # interpolated coefficients at the held-out points (basis of the first fit option)
    rows, b_all = bases[args.fit_rows[0]]
    k_list = [k for k in args.interp_ranks if k <= b_all.shape[0]]
    strides = [s_ for s_ in args.grid_strides if all((n - 1) % s_ == 0 or n <= 2 for n in shape)]
    print(f"\n#### [{slices.gaf}] interpolated coefficients at held-out points, {label}: max |Δ log R| (%), "
          f"all / θ ≤ {args.theta_ok:g}°\n")
    print("| grid | method | " + " | ".join(f"K = {k}" for k in k_list) + " |")
    print("|---|---|" + "---|" * len(k_list))
    c_grid = (a_grid[:, rows] @ b_all[:, rows].T).reshape(shape + [b_all.shape[0]])
    for st in strides:
        idx = [np.arange(0, n, st) if n > 2 else np.arange(n) for n in shape]
        g_axes = [ax[i] for ax, i in zip(axes, idx)]
        c_sub = c_grid[np.ix_(*idx)]
        for method in args.grid_methods:
            ci = interp_grid(method, g_axes, c_sub, q_held)
            cells = [fmt_pair(err(a_held - ci[:, :k] @ b_all[:k], mask)) for k in k_list]
            print(f"| {' × '.join(str(len(i)) for i in idx)} | {method} | " + " | ".join(cells) + " |")
        sys.stdout.flush()
    # coefficients from a few x-nodes: least squares on M rows chosen by pivoted QR of the basis
    from scipy.linalg import qr
    print(f"\n#### [{slices.gaf}] held-out error with coefficients fitted to M x-nodes (pivoted QR of the "
          f"first max(K, M) basis vectors over the fitted rows), {label}: max |Δ log R| (%), all / θ ≤ "
          f"{args.theta_ok:g}°\n")
    m_factors = (1, 2, 4)
    print("| K | " + " | ".join(f"M = {f}K" for f in m_factors) + " |")
    print("|---|" + "---|" * len(m_factors))
    row_idx = np.flatnonzero(rows)
    for k in k_list:
        cells = []
        for f in m_factors:
            m = f * k
            if m > b_all.shape[0]:
                cells.append("–")
                continue
            _, _, piv = qr(b_all[:m, rows].astype(np.float64), pivoting=True, mode="economic")
            sel = row_idx[piv[:m]]
            bk = b_all[:k].astype(np.float64)
            coef, *_ = np.linalg.lstsq(bk[:, sel].T, a_held[:, sel].T.astype(np.float64), rcond=None)
            cells.append(fmt_pair(err(a_held - (coef.T @ bk), mask)))
        print(f"| {k} | " + " | ".join(cells) + " |")
    sys.stdout.flush()
    if args.fine_grid:
        study_fine_grid(slices, args, mask, rows, b_all, names, coords, n_axes, ni_fixed, a_held, q_held,
                        p_held, label)
    # which coefficients are rough: the error each one adds when interpolated (full grid)
    k_max = max(k_list)
    cubic = [m for m in args.grid_methods if m != "linear"][0]
    ci = interp_grid(cubic, axes, c_grid[..., :k_max], q_held)
    c_best = a_held[:, rows] @ b_all[:k_max, rows].T
    contrib = [100 * np.abs(np.outer(ci[:, k] - c_best[:, k], b_all[k])[:, mask]).max() for k in range(k_max)]
    print(f"\nper-coefficient error of {cubic} on the full grid, max |Δc_k b_k| over θ ≤ {args.theta_ok:g}° "
          f"(%): " + ", ".join(f"{k}: {e:.2g}" for k, e in enumerate(contrib)))
    sys.stdout.flush()


def study_fine_grid(slices, args, mask, rows, b_all, names, coords, n_axes, ni_fixed, a_held, q_held, p_held,
                    label):
    """Coefficients on a finer Lobatto grid (``--fine-grid`` nodes per axis) fitted to the rule at
    M = 2K x-nodes per grid point (no slices), interpolated to the held-out points."""
    from scipy.linalg import qr
    k = args.fine_rank
    m = 2 * k
    b = b_all[:k].astype(np.float64)
    _, _, piv = qr(b_all[:m, rows].astype(np.float64), pivoting=True, mode="economic")
    sel = np.flatnonzero(rows)[piv[:m]]
    n = args.fine_grid
    axes = [lobatto(*axis_range(names[j], coords[j]), n - 1) for j in range(n_axes)]
    params = [[AXES[names[j]][coords[j]][1](q) for q in axes[j]] for j in range(n_axes)]
    if ni_fixed is not None:
        params.append([ni_fixed])
    pts = [(s_, g_, n_) for s_ in params[0] for g_ in params[1] for n_ in params[2]]
    t0 = time.perf_counter()
    # check of the per-lane path against the slices at the held-out points
    chk = slices.at_nodes(p_held[:5], sel)
    dev = np.abs(chk - a_held[:5][:, sel]).max()
    vals = slices.at_nodes(pts, sel)
    dt = time.perf_counter() - t0
    coef, *_ = np.linalg.lstsq(b[:, sel].T, vals.T, rcond=None)
    c_grid = coef.T.reshape([len(a) for a in axes] + [k])
    print(f"\n#### [{slices.gaf}] coefficients on a {' × '.join(str(len(a)) for a in axes)} Lobatto grid from "
          f"the rule at M = {m} x-nodes per point (K = {k}), interpolated to the held-out points, {label}: "
          f"max |Δ log R| (%), all / θ ≤ {args.theta_ok:g}°\n")
    print(f"({len(pts)} points × {m} nodes = {len(pts) * m} rule evaluations, {dt:.0f} s; per-lane path against "
          f"the slices: max |Δ log R| {dev:.2g})\n")
    print("| method | error |")
    print("|---|---|")
    for method in args.grid_methods:
        ci = interp_grid(method, axes, c_grid, q_held)
        print(f"| {method} | {fmt_pair(err(a_held - ci @ b, mask))} |")
    sys.stdout.flush()


# ============================================================ limits
def study_limit(slices, args, mask):
    """The Beckmann end v = 0: STD at large γ against the Beckmann slice (the difference should
    be ∝ v = 1/(γ − 1)), and the flat end: log R at σ = 0.01 (what clamping σ < 0.01 costs)."""
    print(f"\n#### [{slices.gaf}] STD at large γ against Beckmann (ni = 1.5): max |Δ log R| (%), all / "
          f"θ ≤ {args.theta_ok:g}°, and that divided by v = 1/(γ − 1)\n")
    gammas = (100.0, 1000.0, 1e4, 1e5)
    print("| σ | " + " | ".join(f"γ = {g:g}" for g in gammas) + " |")
    print("|---|" + "---|" * len(gammas))
    for sg in (0.05, 0.3, 1.5):
        ref = slices.get(sg, math.inf, 1.5)
        cells = []
        for g in gammas:
            e = err(slices.get(sg, g, 1.5) - ref, mask)
            cells.append(f"{fmt_pair(e)} (÷v: {e[1] * (g - 1):.3g})")
        print(f"| {sg:g} | " + " | ".join(cells) + " |")
    print(f"\nlog R at σ = {SIGMA_MIN:g} (max over x-nodes with θ ≤ {args.theta_ok:g}°; all nodes):")
    for g in (1.55, 2.0, math.inf):
        for ni in (1.0, 1.5, 2.5):
            y = np.abs(slices.get(SIGMA_MIN, g, ni))
            print(f"  γ = {fmt_gamma(g)}, ni = {ni:g}: {y[mask].max():.3g}; {y.max():.3g}")
    sys.stdout.flush()


# ============================================================== part 4
def study_cost(slices, args):
    """Seconds per slice on this x-grid and on the default 96³ grid (after a warm-up)."""
    pts = [(0.3, 2.5, 1.5), (0.7, 6.0, 1.3), (0.1, 1.7, 2.2)]
    slices.build(0.2, 3.0, 1.4)                   # compile the kernels (cached afterwards)
    small = [slices.build(*p)[1] for p in pts]
    slices.build(0.2, 3.0, 1.4, 96, 96)
    big = [slices.build(*p, 96, 96)[1] for p in pts]
    print(f"\n[{slices.gaf}] seconds per slice (BodyTable, no AD, 1 thread): "
          f"{slices.n_theta}×{slices.n_theta}×{slices.n_phi}: {np.median(small):.2f} "
          f"({', '.join(f'{t:.2f}' for t in small)}); 96×96×96: {np.median(big):.2f} "
          f"({', '.join(f'{t:.2f}' for t in big)})", flush=True)
    # SVD time scales with the rows: time one at this grid for a 300-point training set
    a = np.random.default_rng(0).standard_normal((300, slices.n_x))
    t0 = time.perf_counter()
    np.linalg.svd(a, full_matrices=False)
    t_svd = time.perf_counter() - t0
    print(f"SVD of 300 × {slices.n_x}: {t_svd:.1f} s (× {HALF_96 / slices.n_x:.1f} for the 96³ half table)")
    # sizes and gathers of a basis of K vectors on the 96³ x-grid with a coefficient grid
    print("\n| K | basis floats (96³ half / full) | coefficient grid floats | scalar gathers per eval, "
          "per-lane coefficients (bicubic / tricubic) |")
    print("|---|---|---|---|")
    for k in (32, 48, 64):
        print(f"| {k} | {k * HALF_96 / 1e6:.1f} M / {k * FULL_96 / 1e6:.1f} M | 25² K = {25 ** 2 * k}, "
              f"25³ K = {25 ** 3 * k} | {(16 + 6) * k} / {(64 + 6) * k} |")


# ================================================================ main
def floats(s):
    return [math.inf if x.strip().lower() in ("inf", "beckmann") else float(x) for x in s.split(",")]


def ints(s):
    return [int(x) for x in s.split(",")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--parts", default="cost,limit,axis,lowrank,fixedni",
                    help="comma list of cost, limit, axis, lowrank, fixedni")
    ap.add_argument("--gaf", default="smith", help="smith, vcavity or smith_separable")
    ap.add_argument("--n-theta", type=int, default=48)
    ap.add_argument("--n-phi", type=int, default=48)
    ap.add_argument("--theta-ok", type=float, default=87.0, help="θ limit (degrees) of the second error")
    ap.add_argument("--dense", type=int, default=48, help="intervals of the dense test line (axis part)")
    ap.add_argument("--intervals", type=ints, default=[3, 4, 6, 8, 12, 24],
                    help="node intervals n − 1 per axis (must divide --dense for the uniform methods, "
                         "the largest for Chebyshev)")
    ap.add_argument("--fixed-sigma", type=floats, default=[0.05, 0.3, 1.0, 1.5])
    ap.add_argument("--fixed-gamma", type=floats, default=[1.55, 2.0, 8.0, math.inf])
    ap.add_argument("--fixed-ni", type=floats, default=[1.0, 1.5, 2.5])
    ap.add_argument("--fixed-ni-alt", type=float, default=1.5, help="ni of the alternative-coordinate lines")
    ap.add_argument("--alt-reduced", action=argparse.BooleanOptionalAction, default=True,
                    help="alternative coordinates on a subset of the lines")
    ap.add_argument("--axis-coords", default=None,
                    help="only these coordinates: logsigma, logsigma-ratio, sigma, sigma2, inv, invsqrt, inv15, "
                         "ni, eta, asinh")
    ap.add_argument("--grid", type=ints, default=[13, 13, 13],
                    help="parameter grid: nodes per axis (σ, γ, ni) in --coords (--fixedni uses the first two)")
    ap.add_argument("--coords", type=lambda x: x.split(","), default=["logsigma", "inv", "asinh"],
                    help="grid coordinates of σ, γ, ni (names as in --axis-coords)")
    ap.add_argument("--basis-stride", type=int, default=1, help="basis from every k-th grid node per axis")
    ap.add_argument("--fit-rows", type=lambda x: x.split(","), default=["ok", "all"],
                    help="rows the SVD fits: ok (θ up to the first node ≥ --theta-ok) and/or all")
    ap.add_argument("--grid-strides", type=ints, default=[1, 2], help="coefficient grids: every k-th node")
    ap.add_argument("--fine-grid", type=int, default=0,
                    help="also: coefficients on an N-node-per-axis Lobatto grid fitted to the rule at 2K x-nodes")
    ap.add_argument("--fine-rank", type=int, default=64, help="K of --fine-grid")
    ap.add_argument("--grid-spacing", choices=("uniform", "lobatto"), default="lobatto",
                    help="grid nodes per axis: uniform, or Chebyshev–Lobatto (uniform in the angle t)")
    ap.add_argument("--grid-methods", type=lambda x: x.split(","), default=None,
                    help="coefficient interpolation: linear, catmull, spline (uniform) or linear, catmull_t, "
                         "spline_t (lobatto)")
    ap.add_argument("--held", type=int, default=50, help="held-out random parameter points")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--ranks", type=ints, default=[4, 8, 12, 16, 24, 32])
    ap.add_argument("--interp-ranks", type=ints, default=[8, 16, 24])
    ap.add_argument("--fixed-ni-value", type=float, default=1.5)
    ap.add_argument("--eta0", type=float, default=0.05, help="η0 of the ni coordinate asinh(η/η0)")
    ap.add_argument("--cache", default="/tmp/study-cache")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true",
                    help="a small run: 24×24×24 x-grid, few lines per axis, 12-interval lines, 5×5×3 grid")
    args = ap.parse_args(argv)
    if args.quick:
        args.n_theta = args.n_phi = 24
        args.dense, args.intervals = 12, [3, 4, 6]
        args.fixed_sigma, args.fixed_gamma, args.fixed_ni = [0.3, 1.5], [2.0, math.inf], [1.5]
        args.grid, args.held, args.ranks, args.interp_ranks = [5, 5, 3], 10, [4, 8, 16], [8, 16]

    if args.grid_methods is None:
        args.grid_methods = (["linear", "catmull", "spline"] if args.grid_spacing == "uniform"
                             else ["linear", "catmull_t", "spline_t"])
    ETA0[0] = args.eta0
    import drjit as dr
    dr.set_thread_count(args.threads)
    slices = Slices(args.gaf, args.n_theta, args.n_phi, args.cache)
    mask = slices.mask(args.theta_ok)
    parts = args.parts.split(",")
    print(f"# study_body_parametric: gaf={args.gaf}, x-grid {args.n_theta}×{args.n_theta}×{args.n_phi} "
          f"({slices.n_x} half-table nodes, {mask.sum()} with θ ≤ {args.theta_ok:g}°), drjit {dr.__version__}, "
          f"{args.threads} thread(s); errors max |Δ log R| in %, all nodes / θ ≤ {args.theta_ok:g}°", flush=True)
    t_start = time.perf_counter()
    if "cost" in parts:
        study_cost(slices, args)
    if "limit" in parts:
        study_limit(slices, args, mask)
    if "axis" in parts:
        run_axis(slices, args, mask)
    if "lowrank" in parts:
        study_lowrank(slices, args, mask)
    if "fixedni" in parts:
        study_lowrank(slices, args, mask, ni_fixed=args.fixed_ni_value)
    print(f"\n# done in {time.perf_counter() - t_start:.0f} s; slices built {slices.built} "
          f"({slices.build_time:.0f} s, {slices.build_time / max(slices.built, 1):.2f} s each), "
          f"loaded from cache {slices.loaded}")


if __name__ == "__main__":
    main()

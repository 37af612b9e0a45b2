"""Accuracy of the first visible slope of float32 STD sampling, and of table-only alternatives.

float32 STD visible sampling with one γ takes the first slope ``ξ = asinh x̃`` from a per-γ
table in ``(η = asinh μ, p = logit u₁)`` (``ilstd/distributions/std/_sampling_tables.py``, ``ShapeTables``).
Until this study it was a bilinear table followed by one float32 Newton step, the largest
part of the kernel; the study measured that the step did not reach float32 accuracy and
that a fine bicubic table alone is both more accurate and cheaper, which the code now uses:

the exact float64 ``ξ(η, p)`` on random directions (``wi`` uniform on the upper
   hemisphere, σ = 0.3) and uniform ``u₁``, against a bicubic (4-point Lagrange in both
   variables) interpolant of float32-rounded node values on grids of steps ``h_η``, ``h_p``
   over η ∈ [0, 10], p ∈ [−20, 17] (the core region only; the tails would add nodes).  Reported:
   the max and rms error of ξ, and of the sampled density ``∂ξ̂/∂p`` (central differences over
   ``p ± 0.05``, u₁ ≤ 1 − 1e-5) relative to the exact one, over the lanes with ``|x̃| < 1e15``;
the first row of each γ is the float32 sampler of the checked-out code, measured the same
way (run it on an older commit for the previous sampler).  Timings: bench_visible_parts.py.

Usage::

    python benchmarks/study_table_only_first_slope.py [--gammas 1.6,4,30]
"""
from __future__ import annotations

import argparse
import math
import sys


def exact_first_slope(dr, t64, gamma, eta, p, steps=60):
    """``(ξ, ∂ξ/∂p)`` of the exact float64 inversion (safeguarded Newton from the generic start)."""
    import numpy as np
    import mitsuba as mi
    from ilstd.distributions.base import _visible_setup_of as visible_setup
    from ilstd.distributions.std import _reference
    from ilstd.distributions.std._constants import std_constants
    from ilstd.distributions.std._sampling_tables import solve_first_slopes
    k = std_constants(t64(gamma), t64, "exact")
    mu_n = np.sinh(eta)
    s = solve_first_slopes(t64(gamma), mu_n, p, mi.Float, steps=steps)
    cs, ss = t64(mu_n / np.sqrt(1 + mu_n ** 2)), t64(1 / np.sqrt(1 + mu_n ** 2))
    mu, _, log_phi = visible_setup(lambda c, s_: _reference.excess(k, c, s_), cs, ss)
    log_u = t64(-np.log1p(np.exp(-p)))
    _, df = _reference.visible_residual(k, s, mu, log_phi, log_u)
    return s.numpy(), (1 - 1 / (1 + np.exp(-p))) / df.numpy()


def _lagrange(y):
    y1, y2, y3 = y - 1, y - 2, y - 3
    return [-(y1 * y2 * y3) / 6, y * y2 * y3 / 2, -(y * y1 * y3) / 2, y * y1 * y2 / 6]


def _bicubic(nodes, ce, pe, eta, p):
    """4-point Lagrange interpolation in both variables of ``nodes`` on the grid ``ce × pe``."""
    import numpy as np
    hc, hp = ce[1] - ce[0], pe[1] - pe[0]
    fc, fp = (eta - ce[0]) / hc, (p - pe[0]) / hp
    ic, ip = np.floor(fc).astype(int) - 1, np.floor(fp).astype(int) - 1
    wc, wp = _lagrange(fc - ic), _lagrange(fp - ip)
    return sum(wc[a] * wp[b] * nodes[ic + a, ip + b] for a in range(4) for b in range(4))


def accuracy(dr, t64, gamma, grids, n=200000, sigma=0.3, h=0.05):
    """Rows of the accuracy table for one γ: today's float32 sampler, then each grid."""
    import numpy as np
    import mitsuba as mi
    from ilstd.distributions import STD
    rng = np.random.default_rng(1)
    cos = rng.uniform(0, 1, n)
    eta = np.minimum(np.arcsinh(cos / (sigma * np.maximum(np.sqrt(1 - cos ** 2), 1e-12))), 10)
    # inputs representable in float32, so that the float32 sampler sees the same problem;
    # three points p − h, p, p + h for the density, dξ/dp by their central difference
    eta = np.arcsinh(np.sinh(eta).astype(np.float32).astype(np.float64))
    p0 = np.log(1 / np.clip(rng.uniform(0, 1, n), 1e-7, 1 - 1e-5) - 1) * -1
    us = [(1 / (1 + np.exp(-(p0 + k * h)))).astype(np.float32).astype(np.float64) for k in (-1, 0, 1)]
    ps = [np.log(u / (1 - u)) for u in us]
    exact = [exact_first_slope(dr, t64, gamma, eta, p)[0] for p in ps]
    # lanes with |x̃| > 1e15 (normals within 1e-15 of the horizon) are left out: the float32
    # residual caps |x̃|/√a at 1e18 there (std._fast.visible_residual_fit)
    keep = (np.abs(exact[0]) < math.asinh(1e15)) & (np.abs(exact[2]) < math.asinh(1e15)) & \
        (exact[2] > exact[0])

    def row(label, nodes, xis):
        ev = np.abs(xis[1] - exact[1])[keep]
        ed = np.abs((xis[2] - xis[0]) / (exact[2] - exact[0]) - 1)[keep]
        print(f"| {gamma:g} | {label} | {nodes} | {ev.max():.1e} | {np.sqrt(np.mean(ev ** 2)):.1e} | "
              f"{ed.max():.1e} | {np.sqrt(np.mean(ed ** 2)):.1e} |", flush=True)

    d32 = STD(1.0, mi.Float(gamma))          # the float32 sampler of the checked-out code
    d32.prepare_sampling()
    mu = np.sinh(eta)
    cs, ss = mi.Float(mu / np.sqrt(1 + mu ** 2)), mi.Float(1 / np.sqrt(1 + mu ** 2))
    row("ilstd float32 sampler (the checked-out code)", "", [
        np.arcsinh(d32._sample_visible_slopes(cs, ss, mi.Float(u), mi.Float(0.5))[0].numpy()
                   .astype(np.float64)) for u in us])
    for hc, hp in grids:
        ce = np.arange(-3 * hc, 10 + 3 * hc + 1e-9, hc)
        pe = np.arange(-20 - 3 * hp, 17 + 3 * hp + 1e-9, hp)
        E, P = np.meshgrid(ce, pe, indexing="ij")
        nodes = exact_first_slope(dr, t64, gamma, E.ravel(), P.ravel())[0]
        nodes = nodes.reshape(E.shape).astype(np.float32).astype(np.float64)
        row(f"bicubic table, h_η = 1/{1 / hc:.0f}, h_p = 1/{1 / hp:.0f}", nodes.size,
            [_bicubic(nodes, ce, pe, eta, p) for p in ps])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gammas", default="1.6,4,30")
    args = ap.parse_args(argv)
    import drjit as dr
    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    print("| γ | first slope | nodes | ξ max err | ξ rms err | density max rel err | density rms |\n"
          "|---|---|---|---|---|---|---|")
    for g in (float(v) for v in args.gammas.split(",")):
        accuracy(dr, mi.Float64, g, [(1 / 8, 1 / 8), (1 / 16, 1 / 8), (1 / 16, 1 / 16)])
    return 0


if __name__ == "__main__":
    sys.exit(main())

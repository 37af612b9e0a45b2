"""Where the time of float32 STD visible-normal sampling goes.

Times, on one thread (``dr.set_thread_count(1)``, so that per-lane costs are compared) and
2^22 lanes of llvm_ad_rgb, Mitsuba's C++ GGX ``sample`` and ilstd's ``STD.sample(wi, u,
visible=True)`` (σ = 0.3, γ = 4, opaque, tables prepared), then the same sampler with one part
taken out at a time, and the parts alone:

- ``one Newton step``: a float32 Newton step after the per-γ table (which takes none; the
  sampler before the bicubic per-γ tables took one after a coarser start);
- ``no second slope``: the conditional slope replaced by 0;
- ``no pdf``: the returned pdf replaced by a trivial expression;
- the parts alone, on evaluated inputs: the setup (μ, σ_t, log Φ), the table start, one
  Newton residual, the conditional slope, the visible pdf, and ``eval`` for scale.

The differences are what each part costs inside the fused kernel.  The variants are made by
patching module attributes for the duration of one timing, never in library code.

Usage::

    python benchmarks/bench_visible_parts.py [--log2n 22] [--reps 9] [--threads 1]
"""
from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys


@contextlib.contextmanager
def _patched(obj, name, value):
    old = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield
    finally:
        setattr(obj, name, old)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log2n", type=int, default=22)
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)

    import drjit as dr
    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_distributions import _git_commit, _measure, build_inputs

    import ilstd._numerics.fastmath as fm
    from ilstd.distributions import STD
    from ilstd.distributions.std._sampling_tables import ShapeTables
    from ilstd.distributions.std._stencils import table_eta

    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.set_thread_count(args.threads)
    wi, m, _, u = build_inputs(mi, dr, 1 << args.log2n)
    sigma, gamma = dr.opaque(mi.Float, 0.3), dr.opaque(mi.Float, 4.0)
    cpp = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, sigma, True)
    std = STD(sigma, gamma)
    std.prepare_sampling()

    def timed(name, fn):
        _measure(fn)                                   # compile
        runs = [_measure(fn) for _ in range(args.reps)]
        wall = statistics.median(r[0] for r in runs)
        print(f"| {name} | {wall:.1f} | {runs[-1][2]} |", flush=True)
        return wall

    print(f"commit {_git_commit()}, {args.threads} thread(s), 2^{args.log2n} lanes, "
          f"load {os.getloadavg()[0]:.2f}\n")
    print("| kernel | ms (median) | IR ops |\n|---|---|---|")
    base = timed("C++ GGX sample (visible)", lambda: cpp.sample(wi, u))
    full = timed("STD sample (visible)", lambda: std.sample(wi, u, visible=True))
    with _patched(ShapeTables, "newton_steps", 1):
        timed("… plus one Newton step", lambda: std.sample(wi, u, visible=True))
    with _patched(STD, "_conditional_slope", lambda self, x, v: 0 * x):
        timed("… no second slope", lambda: std.sample(wi, u, visible=True))
    with _patched(STD, "_visible_pdf", lambda self, w, n, area, scale=1.0: n.z + area * scale):
        timed("… no pdf", lambda: std.sample(wi, u, visible=True))

    cos_s = mi.Float(wi.z)
    sin_s = dr.sqrt(dr.maximum(1 - cos_s * cos_s, 0))
    mu, area, log_phi = std._visible_setup(cos_s, sin_s)
    log_u = fm.log(u.x)
    eta = table_eta(mu)
    tab = std._tables(mi.Float)
    xi0 = tab.first_slope(gamma, eta, u.x)
    x0 = dr.sinh(xi0)
    m_s, _ = std.sample(wi, u, visible=True)
    dr.eval(sin_s, mu, area, log_phi, log_u, eta, xi0, x0, m_s)
    timed("setup (μ, σ_t, log Φ) alone", lambda: std._visible_setup(cos_s, sin_s))
    timed("table start alone", lambda: tab.first_slope(gamma, eta, u.x))
    timed("one Newton residual alone (AD only)", lambda: std._visible_residual(xi0, mu, log_phi, log_u))
    timed("second slope alone", lambda: std._conditional_slope(x0, u.y))
    timed("visible pdf alone", lambda: std._visible_pdf(wi, m_s, area, sin_s))
    timed("eval alone", lambda: std.eval(m))
    print(f"\nratio STD / C++: {full / base:.2f}×")
    return 0


if __name__ == "__main__":
    sys.exit(main())

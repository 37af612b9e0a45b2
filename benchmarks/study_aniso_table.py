"""Interpolation error of the anisotropic body table (``BodyAnisoTable``) against its own rule.

For one uniform (σu, σv, γ, ni) and masking: builds the 4-D table with the given grid
options (timed) and compares its ``B`` with the polar rule at ``--rule-nodes`` nodes
(converged: docs/accuracy.md#anisotropic-table) at ``--pairs`` random direction pairs up to
87°, half of them with both θ in 80–87° (uniform azimuths), or with ``--near-retro`` at pairs
near the grazing retro-reflection.  Prints the maximum and p95
relative error, the maximum over the pairs with both θ above 83°, and the worst pair.

Usage::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 \\
        .venv/bin/python benchmarks/study_aniso_table.py --sigma 0.05 0.4 --gamma 1.6 --ni 1.5 \\
        --gaf smith --grid '{}' --grid '{"n_theta": 64}'
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sigma", type=float, nargs=2, default=(0.05, 0.4), metavar=("SU", "SV"))
    ap.add_argument("--gamma", type=float, default=1.6)
    ap.add_argument("--ni", type=float, default=1.5)
    ap.add_argument("--gaf", default="smith", choices=("smith", "smith_separable", "vcavity"))
    ap.add_argument("--pairs", type=int, default=3000)
    ap.add_argument("--rule-nodes", type=int, default=3840)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--near-retro", action="store_true",
                    help="pairs near the grazing retro-reflection instead: θi in 80–84°, θo within 1° "
                         "of it, azimuths 3–15° apart (the V-cavity cone)")
    ap.add_argument("--grid", action="append", default=None,
                    help="JSON dict of BodyAnisoTable options (n_theta, n_delta, n_psi, phi_warp, "
                         "iso_theta, iso_phi, body_samples); repeat for several tables")
    args = ap.parse_args(argv)

    import drjit as dr
    from drjit.llvm.ad import Array3f, Float

    from ilstd.distributions import STD
    from ilstd.il import InterfacedLambertian
    from ilstd.il._body_aniso import BodyAnisoTable
    from ilstd.il._body_quadrature import PolarBodyRule

    rng = np.random.default_rng(args.seed)
    n = args.pairs
    if args.near_retro:
        ti = rng.uniform(80.0, 84.0, n)
        th = np.radians(np.stack([ti, ti + rng.uniform(-1.0, 1.0, n)], 1))
        pi = rng.uniform(0, 2 * np.pi, n)
        ph = np.stack([pi, pi + np.radians(rng.uniform(3.0, 15.0, n)) * rng.choice([-1.0, 1.0], n)], 1)
    else:
        lo = np.where(np.arange(n) % 2 == 0, 80.0, 0.0)
        th = np.radians(rng.uniform(lo[:, None], 87.0, (n, 2)))
        ph = rng.uniform(0, 2 * np.pi, (n, 2))
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)

    def vec(a):
        return Array3f(*[Float(np.ascontiguousarray(c)) for c in np.asarray(a, np.float32).T])
    wi, wo = vec(d[:, 0]), vec(d[:, 1])

    def params():
        return [dr.opaque(Float, x) for x in (*args.sigma, args.gamma, args.ni)]
    su, sv, g, ni = params()
    model = InterfacedLambertian(STD((su, sv), g), ni, 1.0, gaf=args.gaf, body=PolarBodyRule(args.rule_nodes))
    want = model.body_integral(wi, wo).numpy()
    both = th.min(1) > math.radians(83)
    dphi = np.degrees(np.abs((ph[:, 1] - ph[:, 0] + np.pi) % (2 * np.pi) - np.pi))
    print(f"# σ = {tuple(args.sigma)}, γ = {args.gamma}, ni = {args.ni}, {args.gaf}; {n} pairs; "
          f"reference: the {args.rule_nodes}-node rule")
    for options in args.grid or ["{}"]:
        kw = json.loads(options)
        t0 = time.perf_counter()
        table = BodyAnisoTable(*params(), gaf=args.gaf, **kw)
        got = table.eval(wi, wo).numpy()
        build = time.perf_counter() - t0
        rel = np.abs(got / want - 1)
        k = int(np.argmax(rel))
        print(f"{kw}: build {build:.1f} s; max {rel.max():.3%}, p95 {np.percentile(rel, 95):.3%}, "
              f"both θ > 83°: max {rel[both].max():.3%}; worst at θ = {np.degrees(th[k]).round(2)}, "
              f"|Δφ| = {dphi[k]:.1f}°", flush=True)
        del table


if __name__ == "__main__":
    main()

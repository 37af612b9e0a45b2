"""Accuracy and cost of the anisotropic stack (``BodyAnisoStack``) against the brute force.

For one masking and per-lane ranges of σu and σv: builds the stack (timed; tables built,
nodes projected), then at ``--lanes`` lanes, each with its own σu, σv (log-uniform in the
ranges) and a direction pair up to 87° (a third with both θ in 75–87°), compares ``B`` with
the independent float64 brute force of ``tests/bsdf_reference.py`` and, at ``--deriv-lanes``
of them, the per-lane elasticities ∂ log B/∂ log σu, ∂ log B/∂ log σv with its central
differences (docs/accuracy.md#anisotropic-stack).

Usage::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 \\
        .venv/bin/python benchmarks/study_aniso_stack.py --gaf smith --sigma-u 0.1 0.6 --sigma-v 0.1 0.6
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gaf", default="smith")
    ap.add_argument("--sigma-u", type=float, nargs=2, default=(0.1, 0.6))
    ap.add_argument("--sigma-v", type=float, nargs=2, default=(0.1, 0.6))
    ap.add_argument("--gamma", type=float, default=2.5)
    ap.add_argument("--ni", type=float, default=1.5)
    ap.add_argument("--lanes", type=int, default=120)
    ap.add_argument("--deriv-lanes", type=int, default=12)
    ap.add_argument("--seed", type=int, default=60)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--value-tol", type=float, default=None)
    ap.add_argument("--n-psi", type=int, default=None)
    args = ap.parse_args(argv)

    import drjit as dr
    dr.set_thread_count(args.threads)
    from drjit.llvm.ad import Float
    from ilstd.il._body_aniso_stack import BodyAnisoStack
    import test_body_anisotropic as T
    from test_body_stack import _directions

    kw = {k: v for k, v in (("value_tol", args.value_tol), ("n_psi", args.n_psi)) if v is not None}
    t0 = time.perf_counter()
    stack = BodyAnisoStack(tuple(args.sigma_u), tuple(args.sigma_v), dr.opaque(Float, args.gamma),
                           dr.opaque(Float, args.ni), args.gaf, **kw)
    dr.eval(stack.values)
    build = time.perf_counter() - t0
    print(f"# {args.gaf}, σu {args.sigma_u}, σv {args.sigma_v}, γ {args.gamma}, ni {args.ni}; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}, {args.threads} thread(s)")
    print(f"build {build:.1f} s: {stack.built} tables built, {stack.projected} nodes projected, "
          f"n_psi {stack.grid.n_psi}, value_tol {stack.value_tol:g}, "
          f"{dr.width(stack.values) * 4 / 1e6:.0f} MB of tables")

    rng = np.random.default_rng(args.seed)
    n = args.lanes
    (u0, u1), (v0, v1) = args.sigma_u, args.sigma_v
    su = np.exp(rng.uniform(math.log(u0), math.log(u1), n))
    sv = np.exp(rng.uniform(math.log(v0), math.log(v1), n))
    wi, wo = _directions(rng, n)
    p = dict(sigma_u=su, sigma_v=sv, gamma=np.full(n, args.gamma), ni=np.full(n, args.ni), wi=wi, wo=wo,
             gaf=np.full(n, args.gaf))
    want = np.array([T.reference_body(p, k) for k in range(n)])
    got = stack.eval(T._vec(wi), T._vec(wo), Float(su), Float(sv)).numpy()
    rel = np.abs(got / want - 1)
    graz = np.arange(n) % 3 == 0
    print(f"B: max {rel.max():.3%}, p95 {np.percentile(rel, 95):.3%}, max at grazing pairs {rel[graz].max():.3%}, "
          f"elsewhere {rel[~graz].max():.3%}")
    print(T._worst(p, got, want, 3))

    m = args.deriv_lanes
    q = T._subset(p, np.arange(m))
    fu, fv = Float(q["sigma_u"]), Float(q["sigma_v"])
    dr.enable_grad(fu, fv)
    worst = {}
    for name, x in (("sigma_u", fu), ("sigma_v", fv)):
        y = stack.eval(T._vec(q["wi"]), T._vec(q["wo"]), fu, fv)
        dr.forward_from(x, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        g = dr.grad(y).numpy()
        errs = []
        for k in range(m):
            value = T.reference_body(q, k)
            xv = q[name][k]
            h = 1e-3 * xv
            d = (T.reference_body(q, k, **{name: xv + h}) - T.reference_body(q, k, **{name: xv - h})) / (2 * h)
            scale = value / xv
            errs.append(abs(g[k] - d) / max(abs(d), scale))
        worst[name] = max(errs)
    print("elasticity misfit (relative, or absolute below 1): " +
          ", ".join(f"{k} {v:.3%}" for k, v in worst.items()))


if __name__ == "__main__":
    main()

"""Accuracy of the polar body rule on the 1200-point test grid, per node count and masking.

The grid and the independent brute-force reference are those of ``tests/test_bsdf.py``
(``_GRID``, ``_body_reference``); the error is the relative error of ``f_b`` of the float32
kernel at ``body_samples`` nodes (docs/accuracy.md#body-quadrature).

Usage::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 \\
        .venv/bin/python benchmarks/study_body_grid.py 80 120 180 320 360 480

``--no-vcavity-split``: the ablation without the splits of the circles at the V-cavity
switches (every node count integrates across them).
"""
from __future__ import annotations

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))


def main(argv=None):
    import test_bsdf as T
    args = list(argv if argv is not None else sys.argv[1:])
    if "--no-vcavity-split" in args:
        args.remove("--no-vcavity-split")
        from ilstd.il import _body_quadrature
        _body_quadrature.VCAVITY_MIN_NODES = 1 << 30
    counts = [int(a) for a in args] or [480]
    ref = T._body_reference(T._GRID)
    gafs = np.array([c[6] for c in T._GRID])
    print("| body_samples | max | p95 | mean | points > 0.5 % | Smith max | separable max | V-cavity max |")
    print("|---|---|---|---|---|---|---|---|")
    for n in counts:
        err = T._body_errors(T._GRID, ref, n)
        by = [err[gafs == g].max() for g in ("smith", "smith_separable", "vcavity")]
        print(f"| {n} | {err.max():.4f} | {np.percentile(err, 95):.4f} | {err.mean():.5f} | "
              f"{int(np.sum(err > 5e-3))} | " + " | ".join(f"{b:.4f}" for b in by) + " |", flush=True)


if __name__ == "__main__":
    main()

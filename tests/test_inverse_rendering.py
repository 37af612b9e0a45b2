"""Inverse rendering: σ, γ, ni and Kd of a sphere from rendered images.

``examples/inverse_rendering.py``: ``mi.ad.Adam`` + ``prb``, one sphere under a point light seen
from three phase angles (10°, 90°, 150°; one ``batch`` sensor), 3 × 24×24 pixels at 4 spp with a
fresh seed every iteration, against an independent 1024-spp reference (its own seed), relative
L2 loss (unbiased gradients), ``ITERATIONS`` = 150 iterations (the documented budget; ~4 min on
the loaded 2-core machine), iterate averaging over the last 30.  The start is ≥ 30 % off the
truth on every parameter.  The loss (at 256 spp, one fixed seed) must fall ≥ 100× and every
parameter must end within 5 % of the truth.
"""
import os
import sys

import pytest

mi = pytest.importorskip("mitsuba")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples"))


@pytest.mark.slow
def test_inverse_rendering_recovers_parameters():
    import inverse_rendering as ir
    t, s = ir.TRUTH, ir.START
    # The start is honest: every parameter at least 30 % off.
    for k in ("sigma", "gamma", "ni"):
        assert abs(s[k] / t[k] - 1) >= 0.3, k
    assert all(abs(a / b - 1) >= 0.3 for a, b in zip(s["kd"], t["kd"]))
    out = ir.run(log=None)
    assert len(out["loss_history"]) == ir.ITERATIONS
    assert out["loss_start"] >= 100 * out["loss_end"], (out["loss_start"], out["loss_end"])
    p = out["params"]
    for k in ("sigma", "gamma", "ni"):
        assert abs(p[k] / t[k] - 1) < 0.05, (k, p, t)
    for got, want in zip(p["kd"], t["kd"]):
        assert abs(got / want - 1) < 0.05, (p, t)

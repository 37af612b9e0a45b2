"""Inverse rendering (issue 4, point 4): σ, γ, ni and Kd of a sphere from a rendered image.

``examples/inverse_rendering.py``: ``mi.ad.Adam`` + ``prb`` on the preview sphere (no floor),
32×32, 8 spp per iteration, reference at 512 spp, fixed seeds, ``ITERATIONS`` = 150
iterations (the documented budget).  The loss (evaluated at the reference's spp and seed,
so that correlated sampling removes the Monte Carlo noise) must fall ≥ 100× and every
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
    out = ir.run(log=None)
    assert len(out["loss_history"]) == ir.ITERATIONS
    assert out["loss_start"] >= 100 * out["loss_end"], (out["loss_start"], out["loss_end"])
    p, t = out["params"], out["truth"]
    for k in ("sigma", "gamma", "ni"):
        assert abs(p[k] / t[k] - 1) < 0.05, (k, p, t)
    for got, want in zip(p["kd"], t["kd"]):
        assert abs(got / want - 1) < 0.05, (p, t)

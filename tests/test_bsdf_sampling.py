"""Sampling of the Mitsuba plugin ``ilstd``: χ², pdf and weight consistency.

* chi² goodness of fit of ``sample`` against ``pdf`` with ``mitsuba.chi2``
  (``BSDFAdapter('ilstd', dict, wi=...)``, ``SphericalDomain``, ``sample_dim=3``,
  ``ires=16``) over a grid of 27 configurations + extras: σ ∈ {0.05, 0.3, 0.9} ×
  θi ∈ {10°, 60°, 85°} × three (γ, ni, Kd, gaf) variants rotated so that each
  σ and θi meets each variant, covering γ ∈ {1.6, 2, 8}, ni ∈ {1, 1.5},
  Kd ∈ {0, 0.5, 1} and all three masking options.
* ``bs.weight == eval/pdf``, ``bs.pdf == pdf(wo)`` and ``eval_pdf == (eval, pdf)``
  (relative 1e-5 where pdf > 0), on vectorised queries.
* ``pdf`` and ``eval`` are zero below the horizon (for ``wo`` and for ``wi``).
* The sample weights are finite and bounded, and their mean (a Monte Carlo
  estimate of the directional albedo) is ≤ 1 + a few standard errors.

Harness notes (measured): chi² with ``res=101`` falsely rejects the very peaked
lobe σ = 0.05 at θi = 85° (PDF sum 0.9859 vs histogram sum 0.9736: the Simpson
integration of the pdf over 101×202 cells at ``ires=16`` cannot resolve a lobe
that is a few cells wide at the horizon); with ``res=201`` the PDF sum is
0.97350 and the test passes (p ≈ 0.78), and at ``res=401`` too.  So configurations
with σ = 0.05 use ``res=201``.  All use ``sample_count=1e6``.  ``ni = 1`` with
``Kd = 0`` is excluded: the BRDF is identically zero there.

The full chi² grid is marked ``slow`` (about 2-3 min on 2 cores); a three
configuration subset runs unmarked.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")
import drjit as dr  # noqa: E402

mi.set_variant("llvm_ad_rgb")
import ilstd  # noqa: E402

ilstd.register()

SIGMAS = (0.05, 0.3, 0.9)
THETAS = (10.0, 60.0, 85.0)
# (gamma, ni, kd, gaf): rotated over the (σ, θi) grid so each pair meets each one.
VARIANTS = (
    (1.6, 1.5, 0.5, "smith"),
    (2.0, 1.0, 1.0, "smith_separable"),
    (8.0, 1.5, 0.0, "vcavity"),
)
EXTRA = (
    # sigma, gamma, ni, kd, gaf, theta
    (0.3, 1.6, 1.0, 0.5, "vcavity", 45.0),
    (0.9, 1.6, 1.5, 1.0, "smith", 85.0),
    (0.05, 1.6, 1.5, 0.0, "smith", 30.0),
    (0.3, 40.0, 2.0, 0.5, "smith", 75.0),
    (0.3, 4.0, 1.5, 1.0, "smith_separable", 0.0),
    (0.3, 2.0, 1.5, 0.0, "smith", 60.0),      # γ = 2: closed-form GGX kernels, Kd = 0: P_s = 1
    (0.2, 2.0, 1.5, 0.5, "smith", 85.0),
)


def _grid():
    out = []
    for a, sigma in enumerate(SIGMAS):
        for b, theta in enumerate(THETAS):
            for k in range(3):
                gamma, ni, kd, gaf = VARIANTS[(a + b + k) % 3]
                out.append((sigma, gamma, ni, kd, gaf, theta))
    out.extend(EXTRA)
    return out


GRID = _grid()
QUICK = [(0.3, 1.6, 1.5, 0.5, "smith", 60.0), (0.9, 2.0, 1.0, 1.0, "smith_separable", 85.0),
         (0.05, 8.0, 1.5, 0.0, "vcavity", 10.0)]


def _id(c):
    sigma, gamma, ni, kd, gaf, theta = c
    return f"s{sigma}-g{gamma}-n{ni}-kd{kd}-{gaf}-t{theta:g}"


def _bsdf_dict(sigma, gamma, ni, kd, gaf, **extra):
    return {"type": "ilstd", "sigma": sigma, "gamma": gamma, "ni": ni,
            "kd": {"type": "rgb", "value": kd}, "gaf": gaf, **extra}


def _wi(theta_deg, phi_deg=0.0):
    """An *opaque* width-1 direction: a literal would give every θi its own kernel (~10 s compile)."""
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return mi.Vector3f(*(dr.opaque(mi.Float, c) for c in
                         (math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t))))


def run_chi2(sigma, gamma, ni, kd, gaf, theta, *, sample_count=1_000_000, res=None, seed=0):
    """Run the chi² test of one configuration; returns the ``ChiSquareTest``."""
    if res is None:
        res = 201 if sigma <= 0.05 else 101
    sample_func, pdf_func = mi.chi2.BSDFAdapter(
        "ilstd", _bsdf_dict(sigma, gamma, ni, kd, gaf), wi=_wi(theta))
    test = mi.chi2.ChiSquareTest(domain=mi.chi2.SphericalDomain(), sample_func=sample_func,
                                 pdf_func=pdf_func, sample_dim=3, sample_count=sample_count,
                                 res=res, ires=16, seed=seed)
    cwd = os.getcwd()
    try:   # on failure the harness writes chi2_data.py into the current directory
        os.chdir(os.environ.get("ILSTD_CHI2_DIR", "/tmp"))
        test.ok = test.run(significance_level=0.01, quiet=True)
    finally:
        os.chdir(cwd)
    return test


def _check(cfg):
    test = run_chi2(*cfg)
    assert test.ok, f"{_id(cfg)}: p = {test.p_value}\n{test.messages}"


@pytest.mark.parametrize("cfg", QUICK, ids=_id)
def test_chi2_quick(cfg):
    _check(cfg)


@pytest.mark.slow
@pytest.mark.parametrize("cfg", GRID, ids=_id)
def test_chi2_grid(cfg):
    _check(cfg)


def test_grid_covers_the_issue():
    assert len(GRID) >= 24
    cols = list(zip(*GRID))
    assert {0.05, 0.3, 0.9} <= set(cols[0])
    assert 1.6 in cols[1]
    assert {1.0, 1.5} <= set(cols[2])
    assert {0.0, 0.5, 1.0} <= set(cols[3])
    assert set(cols[4]) == {"smith", "smith_separable", "vcavity"}
    assert max(cols[5]) >= 85.0
    assert not any(ni == 1.0 and kd == 0.0 for _, _, ni, kd, _, _ in GRID)


# ------------------------------------------------------------------ consistency
CONSISTENCY = [
    (0.05, 1.6, 1.5, 0.5, "smith"),
    (0.3, 1.6, 1.5, 0.5, "smith"),
    (0.9, 2.0, 1.0, 1.0, "smith_separable"),
    (0.3, 8.0, 1.5, 0.0, "vcavity"),
    (0.3, 40.0, 2.0, 1.0, "vcavity"),
    (0.3, 2.0, 1.5, 0.0, "smith"),
]


def _queries(n, seed=1, below=False):
    """``n`` random (wi, wo) pairs in the upper hemisphere (wi up to ~89°), and uniform samples."""
    rng = np.random.default_rng(seed)
    ct = rng.uniform(0.02, 1.0, n)
    phi = rng.uniform(0, 2 * math.pi, n)
    st = np.sqrt(1 - ct * ct)
    wi = np.stack([st * np.cos(phi), st * np.sin(phi), ct])
    u = rng.uniform(0, 1, (3, n))
    v = rng.normal(size=(3, n))
    v /= np.linalg.norm(v, axis=0)
    v[2] = -np.abs(v[2]) if below else np.abs(v[2])
    return wi, u, v


def _f(x):
    """NumPy -> ``mi.Float`` through a kernel.

    ``mi.Float(ndarray)`` (and ``dr.copy`` of it) may be flagged unaligned,
    depending on the buffer's address; kernels reading it then get ``align 1``
    loads, a different hash, and a fresh ~20 s compile on every call.  An output
    of a (tiny) kernel is always aligned, so the big kernels are cached.
    """
    v = dr.fma(mi.Float(np.ascontiguousarray(x, np.float32)), dr.opaque(mi.Float, 1.0), 0.0)
    dr.eval(v)
    return v


def _si(wi):
    si = dr.zeros(mi.SurfaceInteraction3f, wi.shape[1])
    si.wi = mi.Vector3f(*[_f(x) for x in wi])
    si.n = mi.Vector3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(si.n)
    return si


def _load(cfg, **extra):
    return mi.load_dict(_bsdf_dict(*cfg, **extra))


def _rel(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return np.abs(a - b) / np.maximum(np.abs(b), 1e-30)


@pytest.mark.parametrize("cfg", CONSISTENCY, ids=lambda c: _id((*c, 0.0)))
def test_weight_is_eval_over_pdf(cfg):
    n = 1 << 16
    bsdf = _load(cfg)
    ctx = mi.BSDFContext()
    wi, u, _ = _queries(n)
    si = _si(wi)
    bs, weight = bsdf.sample(ctx, si, _f(u[0]), mi.Point2f(_f(u[1]), _f(u[2])))
    value = bsdf.eval(ctx, si, bs.wo)
    pdf = bsdf.pdf(ctx, si, bs.wo)
    value2, pdf2 = bsdf.eval_pdf(ctx, si, bs.wo)
    dr.eval(bs, weight, value, pdf, value2, pdf2)     # one kernel: one compile per configuration type
    weight, value, value2 = (np.array(x).reshape(3, -1) for x in (weight, value, value2))
    bpdf, pdf, pdf2 = (np.array(x) for x in (bs.pdf, pdf, pdf2))
    wo_z = np.array(bs.wo.z)
    ok = pdf > 0
    assert ok.mean() > 0.8, "too few valid samples"
    # eval_pdf == (eval, pdf), bitwise up to float32 evaluation-order noise
    assert np.all(_rel(value2, value)[:, ok] < 1e-5)
    assert np.all(_rel(pdf2[ok], pdf[ok]) < 1e-5)
    # bs.pdf == pdf(wo) and weight == eval/pdf where pdf > 0
    assert np.all(_rel(bpdf[ok], pdf[ok]) < 1e-5)
    assert np.all(_rel(weight[:, ok], value[:, ok] / pdf[ok]) < 1e-5)
    # invalid samples (below the horizon) carry zero weight and zero pdf
    assert np.all(weight[:, ~ok] == 0)
    assert np.all(bpdf[~ok] == 0)
    assert np.all(ok[wo_z > 1e-6] | (np.abs(value[:, wo_z > 1e-6]).max(axis=0) == 0))
    assert np.all(~ok[wo_z <= 0])
    assert np.isfinite(weight).all()
    # the sampled component and type match the lobe flags
    comp = np.array(bs.sampled_component)
    stype = np.array(bs.sampled_type)
    assert set(np.unique(comp[ok])) <= {0, 1}
    assert np.all(stype[ok & (comp == 0)] == int(+mi.BSDFFlags.GlossyReflection))
    assert np.all(stype[ok & (comp == 1)] == int(+mi.BSDFFlags.DiffuseReflection))


@pytest.mark.parametrize("cfg", CONSISTENCY[:2], ids=lambda c: _id((*c, 0.0)))
def test_zero_below_the_horizon(cfg):
    n = 1 << 14
    bsdf = _load(cfg)
    ctx = mi.BSDFContext()
    wi, u, wo_below = _queries(n, seed=2, below=True)
    si = _si(wi)
    wo = mi.Vector3f(*[_f(x) for x in wo_below])
    pdf, val = bsdf.pdf(ctx, si, wo), bsdf.eval(ctx, si, wo)
    v, p = bsdf.eval_pdf(ctx, si, wo)
    # wi below the horizon: nothing at all (one-sided BSDF)
    wi_below = wi.copy()
    wi_below[2] = -wi_below[2]
    si_b = _si(wi_below)
    wo_up = mi.Vector3f(*[_f(x) for x in (wo_below * [[1], [1], [-1]])])
    pdf_b, val_b = bsdf.pdf(ctx, si_b, wo_up), bsdf.eval(ctx, si_b, wo_up)
    bs, w = bsdf.sample(ctx, si_b, _f(u[0]), mi.Point2f(_f(u[1]), _f(u[2])))
    for x in ((pdf, val), (v, p), (pdf_b, val_b), (bs, w)):   # small kernels compile much faster
        dr.eval(x)
    assert np.all(np.array(pdf) == 0) and np.all(np.array(val) == 0)
    assert np.all(np.array(p) == 0) and np.all(np.array(v) == 0)
    assert np.all(np.array(pdf_b) == 0) and np.all(np.array(val_b) == 0)
    assert np.all(np.array(w) == 0) and np.all(np.array(bs.pdf) == 0)


ENERGY = [
    (0.05, 1.6, 1.5, 1.0, "smith"),
    (0.3, 1.6, 1.5, 1.0, "smith"),
    (0.9, 1.6, 1.0, 1.0, "smith"),
    (0.9, 2.0, 1.5, 1.0, "smith_separable"),
    (0.3, 8.0, 1.5, 1.0, "vcavity"),
    (0.9, 40.0, 2.0, 0.0, "smith"),
]


@pytest.mark.parametrize("cfg", ENERGY, ids=lambda c: _id((*c, 0.0)))
@pytest.mark.parametrize("theta", (pytest.param(0.0, marks=pytest.mark.slow),
                                   pytest.param(60.0, marks=pytest.mark.slow), 85.0))
def test_mean_weight_bounded(cfg, theta):
    """pbrt-style energy check: E[weight] = albedo(wi) ≤ 1, weights finite and bounded."""
    n = 1 << 18
    bsdf = _load(cfg)
    ctx = mi.BSDFContext()
    rng = np.random.default_rng(3)
    u = rng.uniform(0, 1, (3, n)).astype(np.float32)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = _wi(theta)
    si.n = mi.Vector3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(si.n)
    _, weight = bsdf.sample(ctx, si, _f(u[0]), mi.Point2f(_f(u[1]), _f(u[2])))
    weight = np.array(weight, np.float64).reshape(3, -1)
    assert np.isfinite(weight).all() and (weight >= 0).all()
    mean = weight.mean(axis=1)
    err = weight.std(axis=1) / math.sqrt(n)
    assert np.all(mean <= 1 + 1e-3 + 4 * err), (mean, err)
    # mixture sampling keeps the weights bounded (no fireflies): weight ≤ f cos / (P_lobe p_lobe)
    assert weight.max() < 20, weight.max()


def _main():
    """Print the chi² table of the full grid: ``python tests/test_bsdf_sampling.py``."""
    import time
    print("| σ | γ | ni | Kd | gaf | θi | res | p-value | PDF sum | pass | s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for cfg in GRID:
        t0 = time.time()
        test = run_chi2(*cfg)
        pdf_sum = [ln for ln in test.messages.splitlines() if "PDF sum" in ln]
        pdf_sum = pdf_sum[0].split("PDF sum = ")[1].split(" ")[0] if pdf_sum else "?"
        res = 201 if cfg[0] <= 0.05 else 101
        print(f"| {cfg[0]} | {cfg[1]} | {cfg[2]} | {cfg[3]} | {cfg[4]} | {cfg[5]:g}° | {res} | "
              f"{test.p_value:.3g} | {pdf_sum} | {'yes' if test.ok else 'NO'} | {time.time() - t0:.1f} |",
              flush=True)


if __name__ == "__main__":
    _main()

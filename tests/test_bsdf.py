"""The IL BSDF: brute-force agreement, Mitsuba oracles, reciprocity,
energy, robustness, load-time validation and a textured render.

Oracles, all independent of ``ilstd``'s implementation:

- ``tests/bsdf_reference.py``: a float64 NumPy/SciPy 2-D quadrature of seed
  Eq. 1 with its own D, Λ, Fresnel, r_i and G (checked here first against the
  independently computed reference tables (50-digit Λ, r_i, and single scattering by a quadrature converged to ~1e-9) and against normalisation identities);
- Mitsuba's C++ ``roughconductor`` (GGX, k = 0) and ``diffuse``;
- the flat-IL closed form and energy conservation (white furnace).

The kernel is evaluated in float32 (``llvm_ad_rgb``: ``mi.Vector3f``/``mi.Float``)
with every parameter as a per-lane array, so one kernel serves a whole grid.
Bigger sweeps are marked ``slow``.
"""
from __future__ import annotations

import itertools
import os
import sys
import math
import warnings

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

mi.set_variant("llvm_ad_rgb")
import ilstd  # noqa: E402  (registers the plugin for the variant)
from ilstd.distributions import STD  # noqa: E402
from ilstd.il import DEFAULT_BODY_SAMPLES, InterfacedLambertian  # noqa: E402

import bsdf_reference as R  # noqa: E402
from conftest import tiered  # noqa: E402

ilstd.register()

SIGMAS = [0.05, 0.2, 0.5, 0.9]
GAMMAS = [1.6, 2.0, 4.0, 8.0, 40.0]
NIS = [1.0, 1.33, 1.5, 2.0]
KDS = [0.0, 0.5, 1.0]
GAFS = ["smith", "smith_separable", "vcavity"]
# (θi, θo, Δφ) in degrees; wi sits at azimuth 17° so that nothing is axis-aligned.
DIRS = [(0, 0, 0), (30, 30, 180), (30, 60, 0), (45, 10, 90), (60, 60, 180), (60, 60, 0),
        (70, 20, 90), (80, 70, 180), (85, 85, 180), (85, 40, 45), (20, 85, 135), (85, 85, 0)]
PHI0 = 17.0

#: Node count at which the 0.5 % body accuracy criterion is tested: the plugin's default
#: (README table).
BODY_SAMPLES_ACCURATE = 480
FB_TOL = 5e-3
FS_TOL = 1e-4


# ---------------------------------------------------------------- helpers
def f32(v):
    """Round to float32 and back: the reference sees exactly the kernel's inputs."""
    return np.asarray(v, np.float32).astype(np.float64)


def vec3(rows):
    rows = np.asarray(rows, np.float32).reshape(-1, 3)
    return mi.Vector3f(mi.Float(rows[:, 0]), mi.Float(rows[:, 1]), mi.Float(rows[:, 2]))


def lanes(values):
    return mi.Float(np.asarray(values, np.float32))


def kernel(cases, gaf, body_samples=DEFAULT_BODY_SAMPLES, per_lane_gamma=False):
    """Evaluate (fs, fb) of the kernel class for ``cases`` = [(σ, γ, ni, kd, i, o)].

    σ, ni and Kd are per-lane arrays; γ is one opaque value per group of cases
    (``per_lane_gamma=True``: a per-lane array too, see test_per_lane_gamma)."""
    fs, fb = np.zeros(len(cases)), np.zeros(len(cases))
    groups = [list(range(len(cases)))] if per_lane_gamma else \
        [[j for j, c in enumerate(cases) if c[1] == g] for g in sorted({c[1] for c in cases})]
    for idx in groups:
        sub = [cases[j] for j in idx]
        col = lambda j: lanes([c[j] for c in sub])    # noqa: E731
        gamma = col(1) if per_lane_gamma else dr.opaque(mi.Float, sub[0][1])
        model = InterfacedLambertian(STD(col(0), gamma), col(2), col(3), gaf=gaf,
                                     body_samples=body_samples)
        wi, wo = vec3([c[4] for c in sub]), vec3([c[5] for c in sub])
        fs[idx] = np.array(model.specular(wi, wo), np.float64)
        fb[idx] = np.array(model.body(wi, wo), np.float64)
    return fs, fb


@pytest.mark.slow
def test_per_lane_gamma():
    """γ may vary per lane (a γ texture does this in the plugin): same values as grouped."""
    cases = [(0.3, g, 1.5, 0.5, *dir_pair(30, 60, 0)) for g in (1.6, 2.0, 4.0, 40.0)]
    fs1, fb1 = kernel(cases, "smith", per_lane_gamma=True)
    fs2, fb2 = kernel(cases, "smith")
    assert np.allclose(fs1, fs2, rtol=1e-6) and np.allclose(fb1, fb2, rtol=1e-6)


def dir_pair(ti, to, dphi):
    return f32(R.direction(ti, PHI0)), f32(R.direction(to, PHI0 + dphi))


def default_grid():
    """Every σ×γ pair × every gaf, with ni and Kd rotating, × the 12 direction pairs."""
    cases = []
    for k, (s, g, gaf) in enumerate(itertools.product(SIGMAS, GAMMAS, GAFS)):
        ni, kd = NIS[k % 4], KDS[1 + (k // 4) % 2]
        for d in DIRS:
            cases.append((s, g, ni, kd, *dir_pair(*d), gaf))
    return cases


def rel_err(a, b):
    return np.abs(a - b) / np.abs(b)


def make_si(wi):
    si = dr.zeros(mi.SurfaceInteraction3f, dr.width(wi))
    si.wi = wi
    si.n = mi.Normal3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(si.n)
    si.uv = mi.Point2f(0.5, 0.5)
    return si


# ------------------------------------------------- the reference checks itself
def test_reference_r_i_table():
    for n, ri in [(1.2, 0.336305740441), (1.33, 0.471949148793), (1.5, 0.596345759708),
                  (2.0, 0.790149159267), (3.0, 0.919578156666)]:
        assert R.r_internal(n) == pytest.approx(ri, abs=1e-11)


def test_reference_lambda_table_and_quadrature():
    table = {1.6: [6.972635291036e-02, 4.785471294230e-01, 1.084384392408e+00, 3.762864881583e+00],
             2.0: [2.493781056045e-03, 5.901699437495e-02, 2.071067811865e-01, 1.081138830084e+00],
             8.0: [4.514412737765e-11, 1.200586948961e-03, 3.570462567024e-02, 4.858506367079e-01],
             40.: [2.813162267893e-25, 3.477163365550e-04, 2.683013480983e-02, 4.465443048927e-01]}
    for g, row in table.items():
        for t, ref in zip([0.1, 0.5, 1, 3], row):
            c = 1 / math.sqrt(1 + t * t)
            assert float(R.std_lambda(c, 1.0, g)) == pytest.approx(ref, rel=1e-10)
            assert R.std_lambda_quad(c, 1.0, g) == pytest.approx(ref, rel=1e-10)


@pytest.mark.parametrize("sigma,gamma", [(0.05, 1.6), (0.9, 1.6), (0.2, 40.0), (0.5, 4.0)])
def test_reference_quadrature_identities(sigma, gamma):
    """∫ D cosθm dω = 1 and ∫ ⟨o,m⟩⁺ D dω / cosθo = 1 + Λ(o) (the χ⁺ split is exercised)."""
    i, o = R.direction(60, 0), R.direction(75, 130)
    one = R.body_integral_of(lambda m: m[..., 2], i, o, sigma, gamma, n_tau=10, n_phi=16)
    lam = R.body_integral_of(lambda m: np.maximum(np.sum(m * o, -1), 0) / o[2], i, o, sigma, gamma,
                             n_tau=10, n_phi=16)
    assert one == pytest.approx(1, abs=1e-9)
    assert lam == pytest.approx(1 + float(R.std_lambda(o[2], sigma, gamma)), rel=1e-9)


TABLE_75 = [  # σ, γ, Kd, θi, θo, φ, fs (corr, sep, V), fb (corr, sep, V)   (reference: a deterministic quadrature converged to ~1e-9)
    (0.3, 4, 0.6, 30, 30, 180, 4.895019e-02, 4.895019e-02, 4.895208e-02, 1.115493e-01, 1.115493e-01, 1.115536e-01),
    (0.3, 4, 0.6, 30, 0, 0, 1.830428e-02, 1.830428e-02, 1.830464e-02, 1.146451e-01, 1.146451e-01, 1.146466e-01),
    (0.3, 4, 0.6, 30, 60, 180, 4.564459e-02, 4.564459e-02, 4.588851e-02, 1.001222e-01, 1.001222e-01, 1.004839e-01),
    (0.3, 4, 0.6, 30, 60, 0, 6.652250e-04, 6.652249e-04, 4.895808e-04, 1.151826e-01, 1.151825e-01, 1.151117e-01),
    (0.3, 4, 0.6, 60, 60, 180, 3.121098e-01, 3.121010e-01, 3.154335e-01, 7.934389e-02, 7.934167e-02, 8.018883e-02),
    (0.3, 4, 0.6, 70, 20, 90, 2.668699e-03, 2.668699e-03, 1.824081e-03, 1.014909e-01, 1.014909e-01, 1.017266e-01),
    (0.7, 2.5, 0.8, 30, 30, 180, 8.793280e-03, 8.792191e-03, 8.991199e-03, 1.291643e-01, 1.291483e-01, 1.320716e-01),
    (0.7, 2.5, 0.8, 60, 60, 180, 4.380388e-02, 4.295863e-02, 5.793676e-02, 4.936085e-02, 4.840837e-02, 6.528663e-02),
    (0.7, 2.5, 0.8, 60, 60, 0, 5.399881e-03, 5.295684e-03, 3.571049e-03, 2.263904e-01, 2.220219e-01, 2.441646e-01),
    (0.7, 2.5, 0.8, 80, 70, 180, 2.749846e-01, 2.352983e-01, 6.846543e-01, 9.520833e-03, 8.146766e-03, 2.311088e-02),
    (0.7, 2.5, 0.8, 45, 10, 90, 7.216270e-03, 7.216152e-03, 7.560197e-03, 1.461394e-01, 1.461370e-01, 1.502467e-01),
]


def test_reference_matches_formulas_table():
    for s, g, kd, ti, to, ph, *vals in TABLE_75:
        i, o = R.direction(ti, 0), R.direction(to, ph)
        for k, gaf in enumerate(GAFS):
            assert R.specular(i, o, s, g, 1.5, gaf) == pytest.approx(vals[k], rel=2e-6)
            assert R.body(i, o, s, g, 1.5, kd, gaf, n_tau=10, n_phi=16) == pytest.approx(vals[3 + k], rel=2e-6)


# ------------------------------------------------------ 1. brute-force agreement
def _specular_cases(full=False):
    cases = []
    for k, (s, g) in enumerate(itertools.product(SIGMAS, GAMMAS)):
        nis = NIS if full else [NIS[k % 4], NIS[(k + 2) % 4]]
        for ni, d in itertools.product(nis, DIRS):
            cases.append((s, g, ni, 0.5, *dir_pair(*d)))
    return cases


def _check_specular(cases):
    for gaf in GAFS:
        fs, _ = kernel(cases, gaf, body_samples=1)
        ref = np.array([R.specular(c[4], c[5], c[0], c[1], c[2], gaf) for c in cases])
        # "non-negligible": above 1e-8 of the largest value of its parameter set and 1e-30 absolute
        big = (ref > 1e-30) & (ref > 1e-8 * np.array([max(r for r, c2 in zip(ref, cases) if c2[:3] == c[:3])
                                                       for c in cases]))
        assert np.all(fs[ref == 0] == 0), gaf
        err = np.where(big, rel_err(fs, np.where(ref > 0, ref, 1)), 0)
        j = int(np.argmax(err))
        assert err[j] < FS_TOL, (gaf, cases[j][:4], fs[j], ref[j])


def test_specular_bruteforce():
    _check_specular(_specular_cases())


@pytest.mark.slow
def test_specular_bruteforce_full():
    _check_specular(_specular_cases(full=True))


_BODY_REF = {}


def _body_reference(cases):
    """Brute-force f_b for a case list, computed once per list object (the list is kept
    alive beside its result, so its id cannot be reused by another list)."""
    key = id(cases)
    if key not in _BODY_REF:
        _BODY_REF[key] = (cases, np.array([R.body(c[4], c[5], c[0], c[1], c[2], c[3], c[6],
                                                  n_tau=10, n_phi=16) for c in cases]))
    return _BODY_REF[key][1]


_GRID = default_grid()
#: The fast tier's share of the grid: 9 of the σ×γ×gaf combinations (every σ, every γ and
#: every gaf among them), each at 3 of the direction pairs, all 12 pairs in rotation.
_GRID_FAST = [_GRID[k * len(DIRS) + (k + 4 * j) % len(DIRS)] for k in range(0, len(_GRID) // len(DIRS), 7)
              for j in range(3)]
#: The table test's grids: the whole grid (slow: its brute-force reference and one table per
#: configuration take minutes) and the share.
BODY_GRIDS = [pytest.param(_GRID, id="grid", marks=pytest.mark.slow), pytest.param(_GRID_FAST, id="fast-share")]

#: All σ×γ×ni×Kd(>0)×gaf at 4 direction pairs (the slow full-product tests).
_FULL_PRODUCT = [(s, g, ni, kd, *dir_pair(*d), gaf)
                 for s, g, ni, kd, gaf in itertools.product(SIGMAS, GAMMAS, NIS, KDS[1:], GAFS)
                 for d in [(30, 60, 0), (60, 60, 180), (85, 40, 45), (20, 85, 135)]]


def _body_errors(cases, ref, body_samples):
    err = np.zeros(len(cases))
    for gaf in GAFS:
        idx = [j for j, c in enumerate(cases) if c[6] == gaf]
        _, fb = kernel([cases[j][:6] for j in idx], gaf, body_samples)
        err[idx] = rel_err(fb, ref[idx])
    return err


@pytest.mark.slow
def test_body_bruteforce():
    """fb within 0.5 % of the reference at BODY_SAMPLES_ACCURATE nodes.
    (Slow: the kernels of that many nodes take minutes to compile; the fast tier checks the
    default body, the table, against the same reference in test_body_table_bruteforce.)"""
    ref = _body_reference(_GRID)
    err = _body_errors(_GRID, ref, BODY_SAMPLES_ACCURATE)
    j = int(np.argmax(err))
    c = _GRID[j]
    assert err[j] < FB_TOL, (f"max fb error {err[j]:.3g} at sigma={c[0]} gamma={c[1]} ni={c[2]} kd={c[3]} "
                             f"gaf={c[6]} theta_i={math.degrees(math.acos(c[4][2])):.0f} "
                             f"theta_o={math.degrees(math.acos(c[5][2])):.0f}; "
                             f"{np.mean(err > FB_TOL):.1%} of {len(err)} points above {FB_TOL}")


def test_body_kd_zero_and_directions_below():
    s, g = 0.3, 4.0
    i, o = dir_pair(40, 50, 120)
    _, fb = kernel([(s, g, 1.5, 0.0, i, o)], "smith")
    assert fb[0] == 0
    below = o * np.array([1, 1, -1])
    fs, fb = kernel([(s, g, 1.5, 0.5, i, below), (s, g, 1.5, 0.5, below, i)], "smith")
    assert np.all(fs == 0) and np.all(fb == 0)


@pytest.mark.slow
def test_body_bruteforce_full_product():
    """All σ×γ×ni×Kd(>0)×gaf at 4 direction pairs."""
    cases = _FULL_PRODUCT
    ref = _body_reference(cases)
    err = _body_errors(cases, ref, BODY_SAMPLES_ACCURATE)
    assert err.max() < FB_TOL, f"max fb error {err.max():.3g}; {np.mean(err > FB_TOL):.1%} above"


# ------------------------------------------------- 1b. the plugin's body table
def _plugin_body(cases, gaf, **extra):
    """f_b of the plugin (default ``body='table'``) for cases [(σ, γ, ni, kd, i, o)]: the
    diffuse component only (ctx.component = 1), divided by cos θo.  One plugin per gaf,
    σ, γ, ni and Kd changed in place (params.update() rebuilds the table)."""
    ctx = mi.BSDFContext()
    ctx.component = 1
    out = np.zeros(len(cases))
    groups = {}
    for j, c in enumerate(cases):
        groups.setdefault(tuple(c[:4]), []).append(j)
    bsdf = params = None
    for (s, g, ni, kd), idx in groups.items():
        if bsdf is None:
            bsdf = mi.load_dict({"type": "ilstd", "sigma": s, "gamma": g, "ni": ni, "kd": kd, "gaf": gaf,
                                 **extra})
            params = mi.traverse(bsdf)
        else:
            params["sigma"], params["gamma"], params["ni"] = mi.Float(s), mi.Float(g), mi.Float(ni)
            params["kd.value"] = mi.Float(kd)
            params.update()
        wi, wo = vec3([cases[j][4] for j in idx]), vec3([cases[j][5] for j in idx])
        val = np.array(bsdf.eval(ctx, make_si(wi), wo))[0]
        out[idx] = val / np.array([cases[j][5][2] for j in idx], np.float32)
    assert bsdf._table is not None or extra.get("body") == "quadrature"
    return out


def _table_errors(cases, ref):
    err = np.zeros(len(cases))
    for gaf in GAFS:
        idx = [j for j, c in enumerate(cases) if c[6] == gaf]
        fb = _plugin_body([cases[j][:6] for j in idx], gaf)
        err[idx] = rel_err(fb, ref[idx])
    return err


def _report(cases, err):
    j = int(np.argmax(err))
    c = cases[j]
    return (f"max fb error {err[j]:.3g} at sigma={c[0]} gamma={c[1]} ni={c[2]} kd={c[3]} gaf={c[6]} "
            f"theta_i={math.degrees(math.acos(c[4][2])):.0f} theta_o={math.degrees(math.acos(c[5][2])):.0f}; "
            f"{np.mean(err > FB_TOL):.1%} of {len(err)} points above {FB_TOL}")


@pytest.mark.parametrize("grid", BODY_GRIDS)
def test_body_table_bruteforce(grid):
    """The plugin's default body (the table) within 0.5 % of the brute-force reference
    over the 1200-point grid, with the default options."""
    ref = _body_reference(grid)
    err = _table_errors(grid, ref)
    assert err.max() < FB_TOL, _report(grid, err)


@pytest.mark.slow
def test_body_table_bruteforce_full_product():
    """Table: all σ×γ×ni×Kd(>0)×gaf at 4 direction pairs."""
    cases = _FULL_PRODUCT
    ref = _body_reference(cases)
    err = _table_errors(cases, ref)
    assert err.max() < FB_TOL, _report(cases, err)


def random_domain_grid(seed=2026, n_sets=30, n_pairs=10):
    """300 random points over the whole domain: 30 parameter sets (σ log-uniform in
    [0.01, 1.5], γ − 1.5 log-uniform in [0.05, 998.5], ni uniform in [1, 2.5], the three
    GAFs in turn), each at 10 direction pairs (cos θ uniform up to 87°, φ uniform)."""
    rng = np.random.default_rng(seed)
    gafs = ("smith", "smith_separable", "vcavity")
    cos_max = math.cos(math.radians(87.0))
    cases = []
    for k in range(n_sets):
        s = float(np.float32(math.exp(rng.uniform(math.log(0.01), math.log(1.5)))))
        g = float(np.float32(1.5 + math.exp(rng.uniform(math.log(0.05), math.log(998.5)))))
        ni = float(np.float32(rng.uniform(1.0, 2.5)))
        for _ in range(n_pairs):
            ti, to = np.degrees(np.arccos(rng.uniform(cos_max, 1.0, 2)))
            i, o = dir_pair(ti, to, rng.uniform(0, 360))
            cases.append((s, g, ni, 1.0, i, o, gafs[k % 3]))
    return cases


_RANDOM_GRID = random_domain_grid()


@pytest.mark.slow
def test_body_table_bruteforce_random_domain():
    """The plugin's body table within 0.5 % of the brute force at 300 random points over
    the whole domain (``random_domain_grid``), grazing included."""
    ref = _body_reference(_RANDOM_GRID)
    err = _table_errors(_RANDOM_GRID, ref)
    assert err.max() < FB_TOL, _report(_RANDOM_GRID, err)


@pytest.mark.parametrize("gaf", ["smith", pytest.param("vcavity", marks=pytest.mark.slow)])
def test_body_table_gradients_match_fd(gaf):
    """d Σ f_b / d(σ, γ, ni, Kd) through the table (AD, the path PRB uses) against central
    differences of the table path (each side rebuilds the table)."""
    base = {"sigma": 0.3, "gamma": 3.0, "ni": 1.5, "kd": 0.7}
    pairs = [dir_pair(20, 50, 30), dir_pair(60, 40, 150), dir_pair(75, 80, 10), dir_pair(5, 70, 100)]
    wi, wo = vec3([p[0] for p in pairs]), vec3([p[1] for p in pairs])
    ctx = mi.BSDFContext()
    ctx.component = 1

    def total(vals, grad=False):
        bsdf = mi.load_dict({"type": "ilstd", "gaf": gaf, **vals})
        params = mi.traverse(bsdf)
        keys = {"sigma": "sigma", "gamma": "gamma", "ni": "ni", "kd": "kd.value"}
        if grad:
            for k in keys.values():
                dr.enable_grad(params[k])
            params.update()
        y = dr.sum(bsdf.eval(ctx, make_si(wi), wo), axis=None)
        if not grad:
            return float(y[0] if dr.is_array_v(y) else y)
        dr.backward(y)
        return {name: float(dr.grad(params[k])[0]) for name, k in keys.items()}

    ad = total(base, grad=True)
    for name in base:
        h = 2e-3 * base[name]
        fd = (total({**base, name: base[name] + h}) - total({**base, name: base[name] - h})) / (2 * h)
        assert abs(ad[name] - fd) <= 1e-2 * abs(fd) + 1e-4, (name, ad[name], fd)


def test_body_table_reciprocal_and_flat_limit():
    """The table path is exactly reciprocal; at σ = 1e-4 it is the flat closed form
    (docs/theory/interfaced-lambertian.md#limits) within 1e-3; below the horizon it is 0."""
    rng = np.random.default_rng(3)
    a, b = _random_dirs(500, 21, 88), _random_dirs(500, 22, 88)
    ctx = mi.BSDFContext()
    ctx.component = 1
    for gaf in GAFS:
        bsdf = mi.load_dict({"type": "ilstd", "sigma": float(rng.choice(SIGMAS)), "gamma": 2.5, "ni": 1.33,
                             "kd": 0.8, "gaf": gaf})
        x = np.array(bsdf.eval(ctx, make_si(vec3(a)), vec3(b)))[0] / np.float32(b[:, 2])
        y = np.array(bsdf.eval(ctx, make_si(vec3(b)), vec3(a)))[0] / np.float32(a[:, 2])
        assert np.max(np.abs(x - y) / np.maximum(np.abs(x), 1e-30)) < 1e-5, gaf
    pairs = [dir_pair(a_, b_, c_) for a_, b_, c_ in [(0, 0, 0), (30, 45, 0), (60, 20, 90), (75, 80, 30),
                                                       (85, 50, 0), (10, 85, 170)]]
    cases = [(1e-4, 4.0, 1.5, 0.6, i, o) for i, o in pairs]
    below = [(1e-4, 4.0, 1.5, 0.6, pairs[1][0], pairs[1][1] * np.array([1, 1, -1]))]
    for gaf in GAFS:
        fb = _plugin_body(cases, gaf)
        ref = np.array([R.flat_body(i[2], o[2], 1.5, 0.6) for i, o in pairs])
        assert np.max(rel_err(fb, ref)) < 1e-3, gaf
        ctx0 = mi.BSDFContext()
        bsdf = mi.load_dict({"type": "ilstd", "sigma": 0.3, "gaf": gaf})
        v = np.array(bsdf.eval(ctx0, make_si(vec3([below[0][4]])), vec3([below[0][5]])))
        assert np.all(v == 0)


def test_body_table_fallback():
    """The table is used for uniform isotropic σ, γ (a uniform anisotropic σ has its own
    table, tests/test_body_aniso_table.py); textured σ/γ and ``body='quadrature'`` evaluate
    the quadrature (the same values within its accuracy)."""
    assert mi.load_dict({"type": "ilstd"})._table is not None
    assert mi.load_dict({"type": "ilstd", "body": "quadrature"})._table is None
    aniso = mi.load_dict({"type": "ilstd", "sigma_u": 0.2, "sigma_v": 0.3, "kd": 0.0})
    assert aniso._use_aniso_table and aniso._table is None      # Kd ≡ 0: no body term to build
    tex = {"type": "bitmap", "bitmap": mi.Bitmap(np.full((2, 2, 1), 3.0, np.float32)), "raw": True}
    assert mi.load_dict({"type": "ilstd", "gamma": tex})._table is None
    case = [(0.3, 2.0, 1.5, 0.5, *dir_pair(40, 60, 120))]
    t = _plugin_body(case, "smith")
    q = _plugin_body(case, "smith", body="quadrature", body_samples=480)
    assert rel_err(t, q)[0] < 5e-3


def test_plugin_eval_matches_reference():
    """The plugin's eval is f·cosθo (both lobes, RGB kd) at a few well-resolved points."""
    s, g, ni = 0.3, 4.0, 1.5
    kd = [0.2, 0.6, 1.0]
    bsdf = mi.load_dict({"type": "ilstd", "sigma": s, "gamma": g, "ni": ni,
                         "kd": {"type": "rgb", "value": kd}})     # default body_samples
    pairs = [dir_pair(30, 30, 180), dir_pair(30, 60, 0), dir_pair(45, 10, 90), dir_pair(60, 60, 180)]
    wi, wo = vec3([p[0] for p in pairs]), vec3([p[1] for p in pairs])
    val = np.array(bsdf.eval(mi.BSDFContext(), make_si(wi), wo)).T
    for k, (i, o) in enumerate(pairs):
        for ch in range(3):
            ref = (R.specular(i, o, s, g, ni) + R.body(i, o, s, g, ni, kd[ch])) * o[2]
            assert val[k, ch] == pytest.approx(ref, rel=FB_TOL)


# ------------------------------------------------------------ 2. Mitsuba oracles
def _random_dirs(n, seed, max_deg=85.0):
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(0, max_deg, n))
    ph = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)


@pytest.mark.parametrize("sigma,ni", [(0.05, 1.5), (0.2, 1.33), (0.5, 2.0), (0.9, 1.5)])
def test_kd0_gamma2_matches_roughconductor(sigma, ni):
    n = 4000
    wi_np, wo_np = _random_dirs(n, 1), _random_dirs(n, 2)
    # half of the queries near the mirror direction, where the values are large
    mir = wi_np * np.array([-1, -1, 1])
    wo_np[: n // 2] = mir[: n // 2] + 0.5 * sigma * (wo_np[: n // 2] - [0, 0, 1])
    wo_np[: n // 2] /= np.linalg.norm(wo_np[: n // 2], axis=1, keepdims=True)
    wo_np[:, 2] = np.abs(wo_np[:, 2])
    wi, wo = vec3(wi_np), vec3(wo_np)
    si = make_si(wi)
    ctx = mi.BSDFContext()
    ours = mi.load_dict({"type": "ilstd", "sigma": sigma, "gamma": 2.0, "ni": ni, "kd": 0.0,
                         "gaf": "smith_separable"})
    ref = mi.load_dict({"type": "roughconductor", "distribution": "ggx", "alpha": sigma,
                        "eta": ni, "k": 0.0, "sample_visible": True})
    e1, e2 = np.array(ours.eval(ctx, si, wo))[0], np.array(ref.eval(ctx, si, wo))[0]
    p1, p2 = np.array(ours.pdf(ctx, si, wo)), np.array(ref.pdf(ctx, si, wo))
    big = e2 > 1e-4 * e2.max()
    assert np.max(rel_err(e1[big], e2[big])) < FS_TOL
    bigp = p2 > 1e-4 * p2.max()
    assert np.max(rel_err(p1[bigp], p2[bigp])) < FS_TOL
    # the specular part of the kernel alone (no cos) is the same
    model = InterfacedLambertian(STD(sigma, 2.0), ni, 0.0, gaf="smith_separable")
    fs = np.array(model.specular(wi, wo)) * wo_np[:, 2].astype(np.float32)
    assert np.max(rel_err(fs[big], e2[big])) < FS_TOL


@pytest.mark.parametrize(*tiered("kd,gaf", [(0.0, "smith"), (0.6, "smith_separable"), (0.6, "vcavity")],
                                  fast=[(0.0, "smith")]))
def test_gamma2_closed_form_kernels_match_std(kd, gaf):
    """γ = 2 exactly (no gradient) runs the closed-form GGX kernels; eval and pdf equal those
    of the general STD kernels (γ one float32 ulp above 2) within 1e-4, and a gradient on γ
    switches back to STD."""
    n = 4000
    wi, wo = vec3(_random_dirs(n, 5)), vec3(_random_dirs(n, 6))
    si = make_si(wi)
    ctx = mi.BSDFContext()
    d = {"type": "ilstd", "sigma": 0.3, "ni": 1.5, "kd": kd, "gaf": gaf}
    fast = mi.load_dict({**d, "gamma": 2.0})
    gen = mi.load_dict({**d, "gamma": float(np.nextafter(np.float32(2), np.float32(3)))})
    assert type(fast._uniform_dist).__name__ == "GGX" and type(gen._uniform_dist).__name__ == "STD"
    e1, e2 = np.array(fast.eval(ctx, si, wo)), np.array(gen.eval(ctx, si, wo))
    p1, p2 = np.array(fast.pdf(ctx, si, wo)), np.array(gen.pdf(ctx, si, wo))
    big = e2 > 1e-4 * e2.max()
    assert np.max(rel_err(e1[big], e2[big])) < 1e-4
    assert np.max(rel_err(p1[p2 > 0], p2[p2 > 0])) < 1e-4
    params = mi.traverse(fast)
    dr.enable_grad(params["gamma"])
    params.update()
    assert type(fast._uniform_dist).__name__ == "STD"
    dr.disable_grad(params["gamma"])
    params.update()
    assert type(fast._uniform_dist).__name__ == "GGX"


def test_body_table_rebind_without_rebuild():
    """params.update() without a change of σ, γ or ni re-attaches the stored table (no
    rebuild) and gives the same gradients as a fresh build; a changed value rebuilds it."""
    wi, wo = vec3([dir_pair(30, 50, 40)[0]]), vec3([dir_pair(30, 50, 40)[1]])
    ctx = mi.BSDFContext()
    bsdf = mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": 3.0, "kd": 0.5})
    params = mi.traverse(bsdf)
    keys = ("sigma", "gamma", "ni")
    grads = []
    for _ in range(2):
        for k in keys:
            dr.enable_grad(params[k])
        params.update()
        dr.backward(dr.sum(bsdf.eval(ctx, make_si(wi), wo), axis=None))
        grads.append([float(dr.grad(params[k])[0]) for k in keys])
        for k in keys:
            dr.disable_grad(params[k])
        params.update()
        if not hasattr(bsdf, "_first_table"):
            bsdf._first_table = bsdf._table
    assert bsdf._table is bsdf._first_table
    assert grads[0] == grads[1] and all(g != 0 for g in grads[0])
    params["sigma"] = mi.Float(0.31)
    params.update()
    assert bsdf._table is not bsdf._first_table


def test_kd0_builds_no_table_until_kd_changes():
    """A constant Kd = 0 skips the body (and its table); setting Kd > 0 builds the table, and
    eval then equals that of a plugin loaded with that Kd."""
    wi, wo = vec3([dir_pair(30, 50, 40)[0]]), vec3([dir_pair(30, 50, 40)[1]])
    ctx = mi.BSDFContext()
    bsdf = mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": 3.0, "kd": 0.0})
    assert bsdf._table is None and bsdf._kd_zero
    params = mi.traverse(bsdf)
    params["kd.value"] = mi.Float(0.5)
    params.update()
    assert bsdf._table is not None
    ref = mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": 3.0, "kd": 0.5})
    assert np.allclose(np.array(bsdf.eval(ctx, make_si(wi), wo)), np.array(ref.eval(ctx, make_si(wi), wo)),
                       rtol=1e-6, atol=0)


@pytest.mark.parametrize("gamma", [2.0, 3.0])
def test_scalar_variant_point_queries(gamma):
    """scalar_rgb (a subprocess: the variant is per process here): eval, pdf and sample of one
    query are consistent (bs.pdf = pdf, weight = eval/pdf)."""
    import subprocess
    code = (
        "import mitsuba as mi, math\n"
        "mi.set_variant('scalar_rgb')\n"
        "import ilstd\n"
        "ctx = mi.BSDFContext()\n"
        "si = mi.SurfaceInteraction3f(); si.wi = mi.Vector3f(0.3, 0.0, math.sqrt(1 - 0.09))\n"
        "si.n = mi.Normal3f(0, 0, 1); si.sh_frame = mi.Frame3f(si.n)\n"
        f"for g in ({gamma!r},):\n"
        "    b = mi.load_dict({'type': 'ilstd', 'sigma': 0.3, 'gamma': g, 'kd': 0.5})\n"
        "    bs, w = b.sample(ctx, si, 0.3, mi.Point2f(0.4, 0.7))\n"
        "    v, p = b.eval(ctx, si, bs.wo), b.pdf(ctx, si, bs.wo)\n"
        "    assert p > 0 and abs(bs.pdf - p) <= 1e-5 * p, (bs.pdf, p)\n"
        "    assert all(abs(w[k] - v[k] / p) <= 1e-4 * abs(w[k]) for k in range(3)), (w, v, p)\n"
        "print('ok')\n")
    env = dict(os.environ)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-2000:]


def test_import_warns_when_registration_fails(monkeypatch):
    """``import ilstd`` with a variant set registers the plugin; a failure to register is a
    RuntimeWarning that names the exception's type and message (not silence)."""
    def broken():
        raise ValueError("plugin definition is broken")
    monkeypatch.setattr(ilstd, "register", broken)
    with pytest.warns(RuntimeWarning, match="ValueError: plugin definition is broken"):
        ilstd._auto_register()
    monkeypatch.undo()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ilstd._auto_register()                      # a working registration is silent
    assert mi.load_dict({"type": "ilstd"}) is not None


def test_ni1_smooth_matches_diffuse():
    n = 2000
    wi, wo = vec3(_random_dirs(n, 3)), vec3(_random_dirs(n, 4))
    si = make_si(wi)
    ctx = mi.BSDFContext()
    for kd in [0.3, 1.0]:
        ours = mi.load_dict({"type": "ilstd", "sigma": 1e-4, "gamma": 4.0, "ni": 1.0, "kd": kd})
        ref = mi.load_dict({"type": "diffuse", "reflectance": kd})
        e1, e2 = np.array(ours.eval(ctx, si, wo))[0], np.array(ref.eval(ctx, si, wo))[0]
        assert np.max(rel_err(e1, e2)) < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("ni", [1.2, 1.33, 1.5])
def test_flat_limit_closed_form(ni):
    """σ = 1e-3 against Kd (1 − F(θi))(1 − F(θo)) / (π ni² (1 − Kd r_i)), and an independent reference table
    (Kd = 0.6, θi = 0, θo = 0/30/60/80/89°)."""
    table = {1.2: [0.163422, 0.163328, 0.159276, 0.117675, 0.019817],
             1.33: [0.144638, 0.144482, 0.138871, 0.096394, 0.015343],
             1.5: [0.121814, 0.121620, 0.115572, 0.077694, 0.012158]}
    kd = 0.6
    ths = [0, 30, 60, 80, 89]
    for th, v in zip(ths, table[ni]):
        assert float(R.flat_body(1.0, math.cos(math.radians(th)), ni, kd)) == pytest.approx(v, abs=1.5e-6)
    pairs = [dir_pair(0, th, 40) for th in ths] + [dir_pair(a, b, c) for a, b, c in
                                                   [(30, 45, 0), (60, 20, 90), (75, 80, 30), (85, 50, 0)]]
    # At θo = 89° the σ = 1e-3 facets still tilt cosθo by ~6 %, which moves f_b by 2e-3
    # (the brute-force reference agrees); that point is taken at σ = 1e-4.
    cases = [(1e-4 if o[2] < 0.1 else 1e-3, 4.0, ni, kd, i, o) for i, o in pairs]
    for gaf in GAFS:
        _, fb = kernel(cases, gaf)
        ref = np.array([R.flat_body(i[2], o[2], ni, kd) for i, o in pairs])
        assert np.max(rel_err(fb, ref)) < 1e-3, gaf


# -------------------------------------------------------------- 3. reciprocity
@pytest.mark.parametrize("gaf", [GAFS[0]] + [pytest.param(g, marks=pytest.mark.slow) for g in GAFS[1:]])
def test_reciprocity(gaf):
    n = 1000
    rng = np.random.default_rng(5)
    wi_np, wo_np = _random_dirs(n, 6, 88), _random_dirs(n, 7, 88)
    s = rng.choice(SIGMAS, n)
    g = rng.choice(GAMMAS, n)
    ni = rng.choice(NIS, n)
    kd = rng.uniform(0.05, 1, n)
    model = InterfacedLambertian(STD(lanes(s), lanes(g)), lanes(ni), lanes(kd), gaf=gaf)
    a, b = vec3(wi_np), vec3(wo_np)
    for name in ("specular", "body", "eval"):
        f = getattr(model, name)
        x, y = np.array(f(a, b)), np.array(f(b, a))
        scale = np.maximum(np.abs(x), np.abs(y))
        ok = scale > 1e-30
        assert np.max(np.abs(x - y)[ok] / scale[ok]) < 1e-5, name


# ------------------------------------------------------------------- 4. energy
def _opaque_model(sigma, gamma, ni, kd, gaf="smith"):
    """Parameters as opaque Floats: one compiled kernel serves every configuration."""
    o = lambda v: dr.opaque(mi.Float, v)    # noqa: E731
    return InterfacedLambertian(STD(o(sigma), o(gamma)), o(ni), o(kd), gaf=gaf), (sigma, gamma)


def _albedo(model_and_params, theta_i, n_h=192, n_phi=96, n_mu=64, n_o_phi=64):
    """∫ f cosθo dωo = (specular, body).  The specular lobe is integrated over half
    vectors (dωo = 4 (o·h) dωh, h drawn by a Gauss rule in the STD radial CDF, so a
    near-delta lobe is resolved); the body lobe by Gauss–Legendre in (cosθo, φo)."""
    model, (s, g) = model_and_params
    i = R.direction(theta_i, 0.0)
    # specular: h by its radial CDF u = 1 − (1 + ρ²/a)^(1−γ), with u = 1 − v^k to resolve the tail
    a = g - 1
    k = 4.0
    v, wv = np.polynomial.legendre.leggauss(n_h)
    v, wv = 0.5 * (v + 1), 0.5 * wv
    one_minus_u = v ** k
    wu = wv * k * v ** (k - 1)
    rho2 = a * np.expm1(-np.log(one_minus_u) / a)
    tan_h = s * np.sqrt(rho2)
    ph = (np.arange(n_phi) + 0.5) / n_phi * 2 * np.pi
    T, P = np.meshgrid(tan_h, ph, indexing="ij")
    W = np.broadcast_to(wu[:, None] / n_phi, T.shape)
    ch = 1 / np.sqrt(1 + T * T)
    h = np.stack([T * ch * np.cos(P), T * ch * np.sin(P), ch], -1).reshape(-1, 3)
    ih = h @ i
    o = 2 * ih[:, None] * h - i
    wi = vec3(np.broadcast_to(i, o.shape))
    fs = np.array(model.specular(wi, vec3(o)), np.float64)
    dh = R.std_D(h, s, g)
    # ∫ q dωh = E_{D cos}[q / (D cos)],  q = fs cosθo 4 (o·h)
    q = np.where((o[:, 2] > 0) & (ih > 0), fs * o[:, 2] * 4 * ih / np.maximum(dh * h[:, 2], 1e-300), 0)
    spec = float(np.sum(q * W.ravel()))
    # body: Gauss–Legendre in μo ∈ (0, 1), midpoint in φo
    mu, wmu = np.polynomial.legendre.leggauss(n_mu)
    mu, wmu = 0.5 * (mu + 1), 0.5 * wmu
    po = (np.arange(n_o_phi) + 0.5) / n_o_phi * 2 * np.pi
    M, PO = np.meshgrid(mu, po, indexing="ij")
    so = np.sqrt(1 - M * M)
    o = np.stack([so * np.cos(PO), so * np.sin(PO), M], -1).reshape(-1, 3)
    wi = vec3(np.broadcast_to(i, o.shape))
    fb = np.array(model.body(wi, vec3(o)), np.float64)
    body = float(np.sum(fb * o[:, 2] * np.repeat(wmu, n_o_phi)) * 2 * np.pi / n_o_phi)
    return spec, body


@pytest.mark.parametrize(*tiered("sigma,gamma,ni,gaf", [(0.2, 2.0, 1.5, "smith"), (0.5, 4.0, 2.0, "smith_separable"),
                                                        (0.9, 8.0, 1.33, "vcavity"), (0.05, 40.0, 1.5, "smith"),
                                                        (0.9, 1.6, 1.0, "vcavity")],
                                  fast=[(0.2, 2.0, 1.5, "smith")]))
def test_albedo_at_most_one(sigma, gamma, ni, gaf):
    model = _opaque_model(sigma, gamma, ni, 1.0, gaf)
    for th in [0, 45, 70, 85]:
        spec, body = _albedo(model, th)
        assert spec + body <= 1 + 1e-3, (th, spec, body)


@pytest.mark.parametrize("ni", [pytest.param(1.0, marks=pytest.mark.slow), 1.5,
                                pytest.param(2.0, marks=pytest.mark.slow)])
def test_white_furnace_smooth(ni):
    """Kd = 1, σ = 1e-3: every photon leaves (albedo 1 within 1 %); the specular part
    is F(θi) (integrated over half vectors, not assumed)."""
    model = _opaque_model(1e-3, 4.0, ni, 1.0)
    for th in [0, 30, 60, 80]:
        spec, body = _albedo(model, th)
        assert spec == pytest.approx(float(R.fresnel(math.cos(math.radians(th)), ni)), abs=2e-3)
        assert spec + body == pytest.approx(1.0, abs=1e-2), (th, spec, body)


# --------------------------------------------------------------- 5. robustness
ROBUST_CONFIGS = [
    dict(sigma=1e-4, gamma=1.5 + 1e-6, ni=3.0, kd=1.0, gaf="smith"),
    dict(sigma=1e-4, gamma=40.0, ni=1.0, kd=0.0, gaf="smith_separable"),
    dict(sigma=2.0, gamma=1.5 + 1e-6, ni=1.0, kd=1.0, gaf="vcavity"),
    dict(sigma=0.05, gamma=200.0, ni=3.0, kd=0.5, gaf="smith"),
    dict(sigma=0.9, gamma=1.6, ni=1.0001, kd=0.999, gaf="vcavity"),
]
ROBUST_LANES = 200_000


def _robust_dirs(n, seed):
    """Random directions, a quarter grazing (|cos| < 1e-3), an eighth below the horizon,
    some exactly normal or exactly at the horizon."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(-0.2, 1, n)
    z[: n // 4] = rng.uniform(-1e-3, 1e-3, n // 4)
    z[n // 4: n // 4 + 100] = 1.0
    z[n // 4 + 100: n // 4 + 200] = 0.0
    ph = rng.uniform(0, 2 * np.pi, n)
    r = np.sqrt(np.maximum(1 - z * z, 0))
    d = np.stack([r * np.cos(ph), r * np.sin(ph), z], -1)
    rng.shuffle(d)
    return d


def _robust_setup(cfg, n, grad):
    bsdf = mi.load_dict({"type": "ilstd", "sigma": cfg["sigma"], "gamma": cfg["gamma"], "ni": cfg["ni"],
                         "kd": cfg["kd"], "gaf": cfg["gaf"], "body_samples": 16})
    params = mi.traverse(bsdf)
    keys = [k for k in params.keys() if k.split(".")[0] in ("sigma", "gamma", "ni", "kd")]
    assert {k.split(".")[0] for k in keys} == {"sigma", "gamma", "ni", "kd"}
    if grad:
        for k in keys:
            dr.enable_grad(params[k])
        params.update()
    rng = np.random.default_rng(11)
    wi, wo = vec3(_robust_dirs(n, 12)), vec3(_robust_dirs(n, 13))
    si = make_si(wi)
    ctx = mi.BSDFContext()
    val, pdf = bsdf.eval_pdf(ctx, si, wo)
    bs, weight = bsdf.sample(ctx, si, mi.Float(rng.random(n).astype(np.float32)),
                             mi.Point2f(*[mi.Float(rng.random(n).astype(np.float32)) for _ in range(2)]))
    return bsdf, params, keys, wo, val, pdf, bs, weight


def _assert_finite(**arrays):
    for name, x in arrays.items():
        arr = np.array(dr.detach(x))
        assert np.all(np.isfinite(arr)), f"{name}: {np.sum(~np.isfinite(arr))} of {arr.size} non-finite"


_CFG_ID = lambda c: f"s{c['sigma']}-g{c['gamma']}-n{c['ni']}-{c['gaf']}"   # noqa: E731


@pytest.mark.parametrize("cfg", ROBUST_CONFIGS, ids=_CFG_ID)
def test_robustness_no_nan(cfg):
    """eval, pdf and sample (weight, pdf, wo) are finite and sane on ROBUST_LANES random
    queries per configuration (5 configurations: 1e6 queries in all)."""
    _, _, _, wo, val, pdf, bs, weight = _robust_setup(cfg, ROBUST_LANES, grad=False)
    _assert_finite(eval=val, pdf=pdf, sample_weight=weight, sample_pdf=bs.pdf, sample_wo=bs.wo)
    assert np.all(np.array(pdf) >= 0) and np.all(np.array(val) >= 0)
    assert np.all(np.array(bs.pdf) >= 0)
    below = np.array(wo.z) <= 0
    assert np.all(np.array(pdf)[below] == 0) and np.all(np.array(val)[:, below] == 0)


GRAD_LANES = 20_000


@pytest.mark.parametrize("cfg", [ROBUST_CONFIGS[0]] + [pytest.param(c, marks=pytest.mark.slow)
                                                       for c in ROBUST_CONFIGS[1:]], ids=_CFG_ID)
def test_robustness_gradients_finite(cfg):
    """d(Σ eval + Σ pdf)/d(σ, γ, ni, Kd) is finite (GRAD_LANES queries).

    These are the derivatives a renderer uses (PRB differentiates eval; sample() runs
    detached).  The reparameterised derivatives of the samplers themselves are tested
    in test_distribution_gradients.py; here their reverse-mode kernels (Newton steps
    through continued fractions) took over ten minutes to build and are left out."""
    _, params, keys, _, val, pdf, bs, weight = _robust_setup(cfg, GRAD_LANES, grad=True)
    _assert_finite(weight=weight, bs_pdf=bs.pdf)
    dr.backward(dr.sum(val, axis=None) + dr.sum(pdf))
    for k in keys:
        g = np.array(dr.grad(params[k])).ravel()
        assert np.all(np.isfinite(g)), (k, g)


# ------------------------------------------------------------- 6. bad input
@pytest.mark.parametrize("props,pattern", [
    ({"gamma": 1.5}, r"gamma.*> 1\.5"),
    ({"gamma": 1.2}, r"gamma.*> 1\.5"),
    ({"sigma": 0.0}, r"sigma.*> 0"),
    ({"sigma": -0.1}, r"sigma.*> 0"),
    ({"ni": 0.9}, r"ni.*>= 1"),
    ({"kd": 1.2}, r"kd.*<= 1"),
    ({"kd": -0.1}, r"kd.*>= 0"),
    ({"foo": 1.0}, r"unknown.*foo"),
    ({"gaf": "torrance"}, r"gaf.*torrance"),
    ({"body_samples": 0}, r"body_samples.*integer"),
    ({"body_samples": 2.5}, r"body_samples.*integer"),
    ({"body": "tabel"}, r"body.*tabel"),
    ({"table_theta": 1}, r"table_theta.*integer"),
    ({"table_phi": 600}, r"table_phi.*integer"),
    ({"table_phi": 8.0}, r"table_phi.*integer"),
])
def test_bad_input_raises(props, pattern):
    with pytest.raises((ValueError, RuntimeError), match=r"(?s)ValueError.*" + pattern) as exc:
        mi.load_dict({"type": "ilstd", **props})
    assert exc.type in (ValueError, RuntimeError)


# -------------------------------------------------------------- 7. textured render
def test_textured_scene_renders_without_nan():
    rng = np.random.default_rng(0)
    kd_img = mi.Bitmap(rng.uniform(0, 1, (8, 8, 3)).astype(np.float32))
    sig_img = mi.Bitmap(rng.uniform(0.02, 0.8, (8, 8, 1)).astype(np.float32))
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 4},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, -4, 2], target=[0, 0, 0], up=[0, 0, 1]),
                   "film": {"type": "hdrfilm", "width": 32, "height": 32},
                   "sampler": {"type": "independent", "sample_count": 4}},
        "env": {"type": "constant", "radiance": 1.0},
        "light": {"type": "point", "position": [2, -2, 3], "intensity": 20.0},
        "sphere": {"type": "sphere", "bsdf": {
            "type": "ilstd", "gamma": 3.0, "ni": 1.5,
            "kd": {"type": "bitmap", "bitmap": kd_img},
            "sigma": {"type": "bitmap", "bitmap": sig_img, "raw": True}}},
        "floor": {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate([0, 0, -1]).scale(4),
                  "bsdf": {"type": "ilstd", "sigma": 0.3, "gamma": 8.0, "ni": 1.33, "kd": 0.4}},
    })
    img = np.array(mi.render(scene, spp=4, seed=1))
    assert np.all(np.isfinite(img)) and img.mean() > 0
    keys = list(mi.traverse(scene).keys())
    for name in ("sigma", "gamma", "ni", "kd"):
        assert any(k.startswith("sphere.bsdf." + name) for k in keys), (name, keys)
        assert any(k.startswith("floor.bsdf." + name) for k in keys), (name, keys)


def test_textured_sigma_uses_uniform_gamma_lambda_fit():
    """Textured σ, uniform γ: the plugin fits STD's float32 Λ once per γ (parameters_changed) and
    the per-lane STD rebuilt in eval/sample uses it (in a render, a symbolic scope, it could not
    make one); values equal those of the continued-fraction reference path.  Kd = 0: the
    specular term and the pdf are what use Λ per lane."""
    rng = np.random.default_rng(4)
    sig_img = mi.Bitmap(rng.uniform(0.02, 0.8, (8, 8, 1)).astype(np.float32))
    bsdf = mi.load_dict({"type": "ilstd", "gamma": 3.0, "ni": 1.5, "kd": 0.0,
                         "sigma": {"type": "bitmap", "bitmap": sig_img, "raw": True}})
    assert bsdf._uniform_dist is None and bsdf._std_shape._lambda_fit is not None
    n = 512
    wi = mi.Vector3f(*[mi.Float(x) for x in f32(np.stack([R.direction(t, p) for t, p in
                                                          zip(rng.uniform(0, 89, n), rng.uniform(0, 360, n))], 1))])
    wo = mi.Vector3f(*[mi.Float(x) for x in f32(np.stack([R.direction(t, p) for t, p in
                                                          zip(rng.uniform(0, 89, n), rng.uniform(0, 360, n))], 1))])
    si = make_si(wi)
    si.uv = mi.Point2f(mi.Float(rng.uniform(0, 1, n)), mi.Float(rng.uniform(0, 1, n)))
    ctx = mi.BSDFContext()
    fit_vals = np.array(bsdf.eval(ctx, si, wo), dtype=np.float64)
    fit_pdf = np.array(bsdf.pdf(ctx, si, wo), dtype=np.float64)
    from ilstd.distributions import STDShape
    # the reference path: a shape of per-lane γ (the same value), which has no Λ fit
    shape, bsdf._std_shape = bsdf._std_shape, STDShape(dr.full(mi.Float, 3.0, n), mi.Float)
    assert bsdf._std_shape._lambda_fit is None
    try:
        ref_vals = np.array(bsdf.eval(ctx, si, wo), dtype=np.float64)
        ref_pdf = np.array(bsdf.pdf(ctx, si, wo), dtype=np.float64)
    finally:
        bsdf._std_shape = shape
    # the fit is traced into the render's symbolic loop
    scene = mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": 3},
                          "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 16,
                                                                       "height": 16}},
                          "env": {"type": "constant"},
                          "shape": {"type": "rectangle", "bsdf": bsdf,
                                    "to_world": mi.ScalarTransform4f().translate([0, 0, -3])}})
    assert np.all(np.isfinite(np.array(mi.render(scene, spp=2))))
    assert np.all(np.isfinite(fit_vals)) and np.all(np.isfinite(fit_pdf))
    assert np.allclose(fit_vals, ref_vals, rtol=2e-5, atol=1e-7)
    assert np.allclose(fit_pdf, ref_pdf, rtol=2e-5, atol=1e-7)

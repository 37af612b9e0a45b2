"""Distributions: normalisation, Smith Λ, limits, Mitsuba agreement, robustness, validation.

Every reference is computed here, independently of the implementation:
quadrature in numpy/scipy (float64), a 50-digit reference table of Λ, or
Mitsuba's C++ ``MicrofacetDistribution``.
"""
import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
from scipy import integrate, special

from conftest import F32, F64, tiered
from ilstd.distributions import STD, GGX, Beckmann, vcavity_g1, vcavity_G


def op(T, v):
    """Opaque parameter(s) of type T: one compiled kernel serves every test case."""
    if isinstance(v, tuple):
        return tuple(dr.opaque(T.Float, x) for x in v)
    return dr.opaque(T.Float, v)


def STDo(T, sigma, gamma):
    return STD(op(T, sigma), op(T, gamma))


def GGXo(T, sigma):
    return GGX(op(T, sigma))


def Beckmanno(T, sigma):
    return Beckmann(op(T, sigma))


def vec(T, v):
    v = np.asarray(v, dtype=np.float64)
    return T.Array3f(T.Float(v[0]), T.Float(v[1]), T.Float(v[2]))


def direction(theta_deg, phi_deg=0.0):
    th, ph = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])


def gauss_legendre(a, b, n):
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (b - a) * x + 0.5 * (b + a), 0.5 * (b - a) * w


# ----------------------------------------------------------------- 1. normalisation
NORM_CASES = [(s, g) for s in (0.01, 0.1, 0.5, 1.5) for g in (1.55, 2.0, 4.0, 30.0, 200.0)]


def hemisphere_nodes(scale, n_s=3000, n_phi=64):
    """Nodes on the hemisphere with tanθ = scale·e^s (heavy tails become exponential in s).

    dω = sinθ dθ dφ and dθ = sinθ cosθ ds.  Returns (m, weights), m as 3×N."""
    s, ws = gauss_legendre(-30.0, 50.0, n_s)
    phi = np.arange(n_phi) * 2 * np.pi / n_phi
    S, P = np.meshgrid(s, phi, indexing='ij')
    W = np.outer(ws, np.full(n_phi, 2 * np.pi / n_phi))
    t = scale * np.exp(S)
    cos_t = 1 / np.sqrt(1 + t * t)
    sin_t = t * cos_t
    m = np.stack([sin_t * np.cos(P), sin_t * np.sin(P), cos_t]).reshape(3, -1)
    w = (W * sin_t * sin_t * cos_t).ravel()
    return m, w


@pytest.mark.parametrize(*tiered('sigma,gamma', NORM_CASES, fast=[(0.01, 1.55), (0.5, 4.0)]))
def test_normalisation_isotropic(sigma, gamma):
    m, w = hemisphere_nodes(sigma, n_phi=4)
    d = STDo(F64, sigma, gamma)
    D = np.array(d.eval(vec(F64, m)))
    assert abs(np.sum(D * m[2] * w) - 1) < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize('sigma,gamma', [((0.01, 0.05), 1.55), ((0.5, 0.1), 4.0), ((1.5, 0.3), 200.0),
                                         ((0.2, 1.0), 2.0)])
def test_normalisation_anisotropic(sigma, gamma):
    m, w = hemisphere_nodes(math.sqrt(sigma[0] * sigma[1]), n_s=4000, n_phi=256)
    for d in (STDo(F64, sigma, gamma), GGXo(F64, sigma), Beckmanno(F64, sigma)):
        D = np.array(d.eval(vec(F64, m)))
        assert abs(np.sum(D * m[2] * w) - 1) < 1e-4, d


# ----------------------------------------------------------------- 2. Smith Λ
def p2_log(q, gamma):
    """log of the unit-roughness 1-D marginal slope density P2 (docs/theory/std.md#marginal)."""
    a = gamma - 1
    log_k1 = special.gammaln(gamma - 0.5) - special.gammaln(gamma - 1) - 0.5 * np.log(np.pi * a)
    return log_k1 + (0.5 - gamma) * np.log1p(q * q / a)


def lambda_quad_log(mu, gamma):
    """log Λ = log[(1/μ) ∫_μ^∞ (q − μ) P2(q) dq] by scipy quad, scaled by P2(μ)."""
    l0 = p2_log(mu, gamma)
    f = lambda s: s * np.exp(p2_log(mu + s, gamma) - l0)
    # the integrand decays on the scale of the distance to the peak; split there
    scale = max(1.0, mu) / max(1.0, gamma - 1) + 1e-3
    i1 = integrate.quad(f, 0, scale, epsabs=0, epsrel=1e-12, limit=200)[0]
    # Beyond, the power-law tail (q − μ) P2 ~ q^(2 − 2γ) decays as slowly as q^(−1.1) at
    # γ = 1.55 (quad on [scale, ∞) then misses half of Λ at μ = 5700): integrate in
    # u = log s, where it decays like e^(−(2γ − 3) u) once q ≫ μ + √(γ − 1), up to where
    # that is below 1e-17 (a Gaussian-like decay, large γ, ends much earlier).
    u0 = np.log(scale)
    u1 = np.log(scale + mu + np.sqrt(gamma - 1) + 60) + 40 / (2 * gamma - 3) + 5
    g = lambda u: f(np.exp(u)) * np.exp(u)
    edges = np.linspace(u0, u1, 9)
    i2 = sum(integrate.quad(g, lo, hi, epsabs=0, epsrel=1e-12, limit=200)[0]
             for lo, hi in zip(edges[:-1], edges[1:]))
    return l0 + np.log(i1 + i2) - np.log(mu)


THETAS = [1.0, 10.0, 30.0, 45.0, 60.0, 75.0, 85.0, 89.0, 89.9]
LAMBDA_CASES = [(s, g) for s in (0.01, 0.1, 0.5, 1.5) for g in (1.55, 2.0, 4.0, 20.0, 200.0)]


@pytest.mark.parametrize('sigma,gamma', LAMBDA_CASES)
def test_lambda_vs_quadrature(sigma, gamma, ftypes):
    T = ftypes
    ws = np.stack([direction(t) for t in THETAS], axis=1)
    mu = 1 / (sigma * np.tan(np.radians(THETAS)))
    ref_log = np.array([lambda_quad_log(m_, gamma) for m_ in mu])
    lam = np.array(STDo(T, sigma, gamma).smith_lambda(vec(T, ws)), dtype=np.float64)
    floor = np.log(1e-250) if T.double else np.log(1e-30)
    ok = ref_log > floor
    rel = np.abs(lam[ok] / np.exp(ref_log[ok]) - 1)
    assert rel.max() <= (1e-4 if T.double else 1e-3), (rel, lam, np.exp(ref_log))
    assert np.all(lam[~ok] < 10 * np.exp(floor)) and np.all(lam >= 0)
    # normal incidence: exactly zero
    assert np.array(STDo(T, sigma, gamma).smith_lambda(vec(T, [0, 0, 1])))[0] == 0


def test_lambda_anisotropic_vs_quadrature(ftypes):
    T = ftypes
    su, sv, gamma = 0.2, 0.7, 3.0
    for th, ph in [(30, 20), (60, 45), (80, 110), (89, 250)]:
        w = direction(th, ph)
        s_w = math.hypot(su * math.cos(math.radians(ph)), sv * math.sin(math.radians(ph)))
        ref = math.exp(lambda_quad_log(1 / (s_w * math.tan(math.radians(th))), gamma))
        lam = np.array(STDo(T, (su, sv), gamma).smith_lambda(vec(T, w)))[0]
        assert abs(lam / ref - 1) < (1e-4 if T.double else 1e-3)


TABLE_T = [0.1, 0.5, 1.0, 3.0]
TABLE_LAMBDA = {
    1.6: [6.972635291036e-02, 4.785471294230e-01, 1.084384392408e+00, 3.762864881583e+00],
    2.0: [2.493781056045e-03, 5.901699437495e-02, 2.071067811865e-01, 1.081138830084e+00],
    3.0: [2.450920322053e-05, 1.031036307983e-02, 7.735026918963e-02, 6.470786693528e-01],
    8.0: [4.514412737765e-11, 1.200586948961e-03, 3.570462567024e-02, 4.858506367079e-01],
    40: [2.813162267893e-25, 3.477163365550e-04, 2.683013480983e-02, 4.465443048927e-01],
}
TABLE_G = [(1.55, 0.1, 30, 0.096530411209, 0.911967410824), (1.55, 0.5, 60, 1.88599727157, 0.346500674083),
           (1.55, 0.5, 89, 71.7048127753, 0.0137542476464), (2.0, 0.5, 60, 0.161437827766, 0.861001748086),
           (2.0, 0.1, 89, 2.40780832572, 0.293443734042), (4.0, 0.1, 60, 1.93720492505e-5, 0.999980628326),
           (4.0, 0.5, 60, 0.0353656941933, 0.965842316013), (4.0, 0.5, 89, 8.81217599686, 0.101914193174),
           (49.0, 0.1, 30, 2.68699643399e-45, 1.0), (49.0, 0.5, 60, 0.01413530173, 0.986061720062),
           (49.0, 0.5, 89, 7.65424249466, 0.115550263425)]


@pytest.mark.parametrize('gamma', sorted(TABLE_LAMBDA))
def test_lambda_table(gamma, ftypes):
    T = ftypes
    sigma = 0.5
    ws = np.stack([[sigma * 0 + np.sin(np.arctan(t / sigma)), 0, np.cos(np.arctan(t / sigma))]
                   for t in TABLE_T], axis=1)
    lam = np.array(STDo(T, sigma, gamma).smith_lambda(vec(T, ws)), dtype=np.float64)
    rel = np.abs(lam / np.array(TABLE_LAMBDA[gamma]) - 1)
    assert rel.max() < (1e-9 if T.double else 1e-4), rel


@pytest.mark.parametrize('gamma,sigma,theta,lam_ref,g1_ref', TABLE_G)
def test_lambda_g1_table(gamma, sigma, theta, lam_ref, g1_ref, ftypes):
    T = ftypes
    if not T.double and lam_ref < 1e-30:
        lam_ref_tol = 1e-30
    else:
        lam_ref_tol = 0
    w = vec(T, direction(theta))
    d = STDo(T, sigma, gamma)
    lam = np.array(d.smith_lambda(w))[0]
    g1 = np.array(d.smith_g1(w, vec(T, [0, 0, 1])))[0]
    tol = 1e-9 if T.double else 1e-4
    assert abs(lam - lam_ref) <= tol * lam_ref + lam_ref_tol
    assert abs(g1 - g1_ref) <= tol * g1_ref


def sphere_nodes_around(axis, scale, n_s=1500, n_phi=128):
    """Full-sphere nodes around ``axis``: tan(θ'/2) = scale·e^s, dω = sin²θ' ds dφ'."""
    s, ws = gauss_legendre(-25.0, 15.0, n_s)
    phi = np.arange(n_phi) * 2 * np.pi / n_phi
    S, P = np.meshgrid(s, phi, indexing='ij')
    W = np.outer(ws, np.full(n_phi, 2 * np.pi / n_phi))
    th = 2 * np.arctan(scale * np.exp(S))
    local = np.stack([np.sin(th) * np.cos(P), np.sin(th) * np.sin(P), np.cos(th)]).reshape(3, -1)
    z = axis / np.linalg.norm(axis)
    x = np.cross([0, 1, 0], z) if abs(z[1]) < 0.9 else np.cross([1, 0, 0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    dirs = x[:, None] * local[0] + y[:, None] * local[1] + z[:, None] * local[2]
    return dirs, (W * np.sin(th) ** 2).ravel()


@pytest.mark.parametrize(*tiered('theta_o,gamma,sigma', [(t, g, s) for t in (0.0, 45.0, 80.0) for g in (1.6, 4.0, 30.0)
                                                         for s in (0.1, 0.5, 1.0)],
                                  fast=[(0.0, 4.0, 0.5), (45.0, 30.0, 0.1), (80.0, 1.6, 1.0)]))
def test_weak_white_furnace(sigma, gamma, theta_o):
    """∫ D(h) G1(wo, h) / (4 |cos θo|) dωi = 1 over the whole sphere of wi.

    Integrated in the half vector: wi = 2 (wo·h) h − wo, dωi = 4 |wo·h| dωh, over the
    h hemisphere with wo·h > 0 (G1 = 0 elsewhere), on nodes tanθh = σ e^s that resolve
    the heavy tails.  A quadrature in wi around the mirror direction does not converge
    for γ < 2 (D ∝ cos^(2γ−4)θh is singular along the curve of wi where h reaches the
    horizon: 3–6 % off at γ = 1.6 whatever the node count), while this one is within
    1.2e-4 (γ = 1.6, θo = 80°, σ = 1; 3e-5 with 4× the nodes).
    """
    wo = direction(theta_o)
    h, w = hemisphere_nodes(sigma, n_s=1500, n_phi=128)
    d = STDo(F64, sigma, gamma)
    hm = vec(F64, h)
    woh = wo @ h
    val = np.array(d.eval(hm)) * np.array(d.smith_g1(vec(F64, np.repeat(wo[:, None], h.shape[1], 1)), hm))
    total = np.sum(val * 4 * np.maximum(woh, 0) * w) / (4 * abs(wo[2]))
    assert abs(total - 1) < 1e-3


# ----------------------------------------------------------------- 3. limits
def random_dirs(n, rng, upper=True, min_cos=1e-3):
    c = rng.uniform(min_cos, 1, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - c * c)
    v = np.stack([s * np.cos(phi), s * np.sin(phi), c])
    return v if upper else v * np.array([[1], [1], [-1]])


def evaluate_all(d, T, wi, wo, m):
    Wi, Wo, M = vec(T, wi), vec(T, wo), vec(T, m)
    out = {'D': d.eval(M), 'lambda': d.smith_lambda(Wi), 'G1': d.smith_g1(Wi, M),
           'G': d.G(Wi, Wo, M), 'Gsep': d.G(Wi, Wo, M, correlated=False),
           'pdf_vis': d.pdf(Wi, M, True), 'pdf': d.pdf(Wi, M, False)}
    return {k: np.array(v, dtype=np.float64) for k, v in out.items()}


@pytest.mark.parametrize('sigma', [0.05, 0.3, (0.2, 0.6)])
def test_std_gamma2_is_ggx(sigma, ftypes):
    T = ftypes
    rng = np.random.default_rng(3)
    wi, wo, m = (random_dirs(20000, rng) for _ in range(3))
    a = evaluate_all(STDo(T, sigma, 2.0), T, wi, wo, m)
    b = evaluate_all(GGXo(T, sigma), T, wi, wo, m)
    tol = 1e-6 if T.double else 1e-5
    for k in a:
        scale = np.maximum(np.abs(b[k]), 1e-30)
        assert np.max(np.abs(a[k] - b[k]) / scale) < tol, k


def test_std_large_gamma_is_beckmann():
    T = F64
    rng = np.random.default_rng(4)
    sigma = 0.3
    wi, wo, m = (random_dirs(20000, rng, min_cos=0.05) for _ in range(3))
    b = evaluate_all(Beckmann(sigma), T, wi, wo, m)
    d_n = np.array(Beckmann(sigma).eval(vec(T, [0, 0, 1])))[0]
    errs = {}
    for g in (1e3, 1e4, 1e6):
        a = evaluate_all(STDo(T, sigma, g), T, wi, wo, m)
        sel_d = b['D'] >= 1e-6 * d_n
        sel_l = b['lambda'] >= 1e-6
        e_d = np.max(np.abs(a['D'][sel_d] / b['D'][sel_d] - 1))
        e_l = np.max(np.abs(a['lambda'][sel_l] / b['lambda'][sel_l] - 1))
        errs[g] = (e_d, e_l)
    assert errs[1e6][0] < 1e-3 and errs[1e6][1] < 1e-3, errs
    for i in range(2):     # the difference shrinks like 1/γ
        for g1, g2 in ((1e3, 1e4), (1e4, 1e6)):
            ratio = errs[g1][i] / errs[g2][i]
            assert 0.5 * (g2 / g1) < ratio < 2 * (g2 / g1), errs


def test_gamma49_tails_differ_from_beckmann():
    """'γ > 40 is Beckmann' holds near the peak only: several-fold apart at tanθ = 4σ."""
    sigma = 0.3
    m = direction(math.degrees(math.atan(4 * sigma)))
    ratio = np.array(STD(sigma, 49.0).eval(vec(F64, m)))[0] / np.array(Beckmann(sigma).eval(vec(F64, m)))[0]
    assert ratio > 3


@pytest.mark.parametrize('kind', ['ggx', 'beckmann'])
@pytest.mark.parametrize('alpha', [0.05, 0.3, 0.8, (0.2, 0.5)])
def test_against_mitsuba(kind, alpha):
    rng = np.random.default_rng(5)
    n = 20000
    wi, wo = random_dirs(n, rng, min_cos=0.02), random_dirs(n, rng, min_cos=0.02)
    h = wi + wo
    h /= np.linalg.norm(h, axis=0)
    m = np.concatenate([h, random_dirs(n, rng, min_cos=0.02)], axis=1)
    wi2, wo2 = np.concatenate([wi, wi], 1), np.concatenate([wo, wo], 1)
    mt = mi.MicrofacetType.GGX if kind == 'ggx' else mi.MicrofacetType.Beckmann
    au, av = (alpha, alpha) if not isinstance(alpha, tuple) else alpha
    md = mi.MicrofacetDistribution(mt, au, av, sample_visible=True)
    mdn = mi.MicrofacetDistribution(mt, au, av, sample_visible=False)
    ours = (GGXo if kind == 'ggx' else Beckmanno)(F32, alpha)
    Wi, Wo, M = vec(F32, wi2), vec(F32, wo2), vec(F32, m)
    pairs = {'eval': (ours.eval(M), md.eval(M)),
             'pdf_vis': (ours.pdf(Wi, M, True), md.pdf(Wi, M)),
             'pdf': (ours.pdf(Wi, M, False), mdn.pdf(Wi, M)),
             'smith_g1': (ours.smith_g1(Wi, M), md.smith_g1(Wi, M)),
             'G': (ours.G(Wi, Wo, M, correlated=False), md.G(Wi, Wo, M))}
    # float32 conditioning of D: a relative rounding ε of r² = tan²θm/α² becomes r² ε in
    # e^{−r²} (Beckmann), so two correct float32 evaluations differ by up to ~r² ε.
    mm = np.array(M, dtype=np.float64)
    r2 = (mm[0] ** 2 / au ** 2 + mm[1] ** 2 / av ** 2) / mm[2] ** 2
    cond = 2 * 2.0 ** -23 * r2 if kind == 'beckmann' else 0 * r2
    for k, (a, b) in pairs.items():
        a, b = np.array(a, dtype=np.float64), np.array(b, dtype=np.float64)
        # Mitsuba's Beckmann smith_g1 is Walter et al. (2007)'s rational approximation,
        # G1 ≈ (3.535 a + 2.181 a²)/(1 + 2.276 a + 2.577 a²) for a = 1/(α tanθ) < 1.6, else 1,
        # documented as < 0.35 % relative error; it also enters Mitsuba's visible pdf and G.
        # Ours is exact (test_beckmann_lambda_vs_quadrature), so these three agree only to
        # the approximation's accuracy (twice for G = G1·G1).
        approx = kind == 'beckmann' and k in ('smith_g1', 'G', 'pdf_vis')
        tol = 3.5e-3 * (2 if k == 'G' else 1) if approx else 1e-5 + cond
        big = b > 1e-30 * b.max()
        err = np.abs(a[big] - b[big]) / np.abs(b[big])
        assert np.all(err < (tol[big] if np.ndim(tol) else tol)), (k, err.max())


def test_beckmann_lambda_vs_quadrature():
    """Our exact Beckmann Λ against (1/μ) ∫_μ^∞ (q − μ) e^{−q²}/√π dq."""
    sigma = 0.4
    for th in (10, 45, 70, 85, 89.9):
        mu = 1 / (sigma * math.tan(math.radians(th)))
        ref = integrate.quad(lambda s: s * math.exp(-(mu + s) ** 2) / math.sqrt(math.pi), 0, np.inf,
                             epsabs=0, epsrel=1e-12)[0] / mu
        lam = np.array(Beckmanno(F64, sigma).smith_lambda(vec(F64, direction(th))))[0]
        if ref > 1e-250:
            assert abs(lam / ref - 1) < 1e-8


def test_vcavity():
    rng = np.random.default_rng(6)
    v, m = random_dirs(1000, rng), random_dirs(1000, rng)
    g1 = np.array(vcavity_g1(vec(F64, v), vec(F64, m)))
    vm = np.sum(v * m, axis=0)
    ref = np.where(vm > 0, np.minimum(1, 2 * m[2] * v[2] / np.where(vm > 0, vm, 1)), 0)
    assert np.allclose(g1, ref, rtol=1e-12, atol=0)
    g2 = np.array(vcavity_G(vec(F64, v), vec(F64, v[::-1] * [[1], [1], [1]]), vec(F64, m)))
    assert np.all((g2 >= 0) & (g2 <= 1))


# ----------------------------------------------------------------- 6. robustness
def robust_inputs(n, rng):
    def dirs(upper):
        c = 10 ** rng.uniform(-7, 0, n)
        c = np.where(rng.random(n) < 0.1, rng.uniform(0, 1, n), c)
        phi = rng.uniform(0, 2 * np.pi, n)
        s = np.sqrt(1 - c * c)
        z = c if upper else np.where(rng.random(n) < 0.2, -c, c)
        return np.stack([s * np.cos(phi), s * np.sin(phi), z])
    sigma = 10 ** rng.uniform(-4, np.log10(1.5), n)
    gamma = 1.5 + 10 ** rng.uniform(-6, 6, n)
    return dirs(False), dirs(False), dirs(True), sigma, gamma, rng.random((2, n))


@pytest.mark.slow
@pytest.mark.parametrize('aniso', [False, True])
def test_no_nan_or_inf(ftypes, aniso):
    T = ftypes
    n = 1_000_000 if not aniso else 200_000
    rng = np.random.default_rng(7 + aniso)
    wi, wo, m, sigma, gamma, u = robust_inputs(n, rng)
    sig = T.Float(sigma)
    gam = T.Float(gamma)
    dr.enable_grad(sig, gam)
    sv = T.Float(sigma * 10 ** rng.uniform(-1, 1, n)) if aniso else None
    if aniso:
        dr.enable_grad(sv)
    d = STD((sig, sv) if aniso else sig, gam)
    Wi, Wo, M = vec(T, wi), vec(T, wo), vec(T, m)
    U = T.Array2f(T.Float(u[0]), T.Float(u[1]))
    outs = [d.eval(M), d.smith_lambda(Wi), d.smith_g1(Wi, M), d.G(Wi, Wo, M), d.G(Wi, Wo, M, correlated=False),
            d.pdf(Wi, M, True), d.pdf(Wi, M, False)]
    for vis in (True, False):
        ms, p = d.sample(Wi, U, vis)
        outs += [ms.x, ms.y, ms.z, p]
    total = 0
    for k, o in enumerate(outs):
        a = np.array(dr.detach(o))
        assert np.all(np.isfinite(a)), (k, np.sum(~np.isfinite(a)))
        # scale down to keep the sum finite; what matters is finite gradients
        total = total + dr.select(dr.isfinite(o), o / (1 + dr.abs(dr.detach(o))), 0)
    dr.backward(dr.sum(total))
    for p in ([sig, gam] + ([sv] if aniso else [])):
        g = np.array(dr.grad(p))
        assert np.all(np.isfinite(g)), np.sum(~np.isfinite(g))


# ----------------------------------------------------------------- 7. validation
@pytest.mark.parametrize('kwargs,match', [
    (dict(sigma=0.3, gamma=1.5), 'gamma.*> 1.5'),
    (dict(sigma=0.3, gamma=1.2), 'gamma.*> 1.5'),
    (dict(sigma=0.0, gamma=3.0), 'sigma.*> 0'),
    (dict(sigma=-0.1, gamma=3.0), 'sigma.*> 0'),
    (dict(sigma=float('nan'), gamma=3.0), 'sigma.*finite'),
    (dict(sigma=0.3, gamma=float('nan')), r'gamma.*number or \+inf'),
    (dict(sigma=0.3, gamma=float('-inf')), r'gamma.*number or \+inf'),
    (dict(sigma=(0.3, 0.2, 0.1), gamma=3.0), 'sigma.*pair'),
    (dict(sigma=(0.3, -0.2), gamma=3.0), 'sigma_v.*> 0'),
])
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        STD(**kwargs)


def test_bad_parameter_arrays():
    Float = F32.Float
    with pytest.raises(ValueError, match='gamma.*> 1.5'):
        STD(Float([0.3, 0.4]), Float([3.0, 1.4]))
    with pytest.raises(ValueError, match='mismatched shapes'):
        STD(Float([0.3, 0.4]), Float([3.0, 4.0, 5.0]))
    with pytest.raises(ValueError, match='mismatched shapes'):
        GGX((Float([0.3, 0.4]), Float([0.3, 0.4, 0.5])))
    for cls in (GGX, Beckmann):
        with pytest.raises(ValueError, match='sigma.*> 0'):
            cls(0.0)
        with pytest.raises(ValueError, match='sigma.*pair'):
            cls((0.1,))


# ----------------------------------------------------------------- 8. fast paths vs references
from ilstd.distributions.std import _fast, _reference  # noqa: E402
from ilstd.distributions.std._constants import std_constants  # noqa: E402


def _k(T, gamma):
    """The STD kernels' constants of γ for the float type of ``T``."""
    return std_constants(T.Float(gamma), T.Float)


# The float32 kernels use cheaper forms (continued fraction by the forward recurrence,
# power-form D, fewer-transcendental visible-slope CDF); each is compared here with the
# simple reference it replaced, evaluated in float64.
@pytest.mark.slow
def test_wallis_cf_matches_lentz():
    from ilstd._numerics.special import betacf, betacf_coefficients, betacf_wallis
    for g in (1.55, 2.0, 4.0, 30.0, 200.0):
        # the parameters and argument ranges of the kernels: Λ (branches A, B of
        # _fast.excess) and the t CDF (both branches of the marginal's betainc)
        for A, B, xmax in ((g, -0.5, 1 - 0.99 / (g + 1.5)), (0.5, g - 1, 0.99 / (g + 1.5)),
                           (g - 1, 0.5, g / (g + 1.5)), (0.5, g - 1, 1.5 / (g + 1.5))):
            x = np.linspace(0, xmax, 501)
            ref = np.array(betacf(F64.Float(A), F64.Float(B), F64.Float(x), steps=300))
            c = betacf_coefficients(A, B, 15)
            for T, tol in ((F64, 1e-6 if g <= 4 else 1e-4), (F32, 2e-6 if g <= 4 else 1e-4)):
                h = np.array(betacf_wallis(c[:13], T.Float(x), tail=c[13:]), dtype=np.float64)
                assert np.max(np.abs(h / ref - 1)) < tol, (g, A, B, T.name)


@pytest.mark.parametrize('gamma', [1.55, 2.0, 4.0, 20.0, 49.0, 200.0])
def test_fast_lambda_matches_exact(gamma):
    t = np.logspace(-3, 3.5, 2000)
    th = np.arctan(t)
    c, s = np.cos(th), np.sin(th)
    ref = np.array(_reference.excess(_k(F64, gamma), F64.Float(c), F64.Float(s)))
    fast = np.array(_fast.excess(_k(F32, gamma), F32.Float(c), F32.Float(s * s)), dtype=np.float64)
    ok = ref > 1e-30
    rel = np.abs(fast[ok] / ref[ok] - 1)
    # measured: 4e-6 (γ ≤ 4), 3e-5 (20), 5e-5 (49), 8e-5 (200)
    assert rel.max() < (1e-5 if gamma <= 4 else 2e-4), rel.max()
    assert np.all(fast[~ok] < 1e-29)


FIT_GAMMAS = [1.5 + 1e-6, 1.55, 2.0, 3.0, 4.0, 10.0, 30.0, 100.0, 200.0, 1000.0]


def _fit_inputs():
    """float32 (cos θ, s² = sin²θ) at σ tanθ = 1e-3 … 1e3 and θ = 90°, and the same values
    in float64 (the reference sees exactly the float32 inputs)."""
    t = np.logspace(-3, 3, 2001)
    th = np.arctan(t)
    c = np.append(np.cos(th), 0.0).astype(np.float32)
    s2 = np.append(np.sin(th) ** 2, 1.0).astype(np.float32)
    return c, s2, c.astype(np.float64), s2.astype(np.float64)


@pytest.mark.parametrize(*tiered('gamma', FIT_GAMMAS, fast=[1.5 + 1e-6, 4.0, 1000.0]))
def test_lambda_fit_matches_exact(gamma):
    """The float32 per-γ Chebyshev fit of A = cos θ · Λ (std/_lambda_fit.py) against the float64
    two-branch reference (150 continued-fraction steps: accurate to 1e-11 at γ = 1000).

    Where the exponent E = (γ − 1) log w of w^(γ−1) is small (|E| ≤ 2, Λ not exponentially
    small) the error is that of float32 arithmetic, measured ≤ 4.5e-7 (γ = 1000: 4.5e-7,
    γ = 3: 4.4e-7, γ ≤ 2: ≤ 2.7e-7).  Elsewhere the float32 rounding of w and of E, amplified
    by the exponent, adds up to ~3e-7 |E| (measured 1.6e-5 at γ = 100, |E| = 46, A ~ 1e-20).
    """
    c32, s2_32, c, s2 = _fit_inputs()
    g32 = float(np.float32(gamma))
    ref = np.array(_reference.excess(_k(F64, g32), F64.Float(c), F64.Float(np.sqrt(s2)), steps=150))
    d = STD(1.0, op(F32, gamma))
    assert d.shape._lambda_fit is not None
    fit = np.array(d._excess_sq(F32.Float(c32), F32.Float(s2_32)), dtype=np.float64)
    a = g32 - 1
    e = np.abs(a * np.log(a * s2 / (c * c + a * s2)))
    ok = ref > 1e-30
    rel = np.abs(fit[ok] / ref[ok] - 1)
    small = e[ok] <= 2
    assert rel[small].max() < 1.5e-6, rel[small].max()
    assert np.all(rel <= 1e-6 + 5e-7 * e[ok]), np.max(rel - 5e-7 * e[ok])
    assert np.all(fit[~ok] < 1e-29) and np.all(np.isfinite(fit))
    assert fit[-1] == pytest.approx(ref[-1], rel=1e-6)          # θ = 90°: c = 0


def _kernel_ops(fn):
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        dr.eval(fn())
        hist = dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    return [k for k in hist if k['type'] == dr.KernelType.JIT]


def test_lambda_fit_is_used():
    """Where the fit applies (float32 JIT, one γ ≤ 1000, outside a symbolic scope) Λ is the
    fit's value (bit for bit the fit evaluated directly, and not the continued fraction's
    rounding), elsewhere the reference paths run unchanged."""
    from ilstd._numerics.arrays import tiny
    from ilstd.distributions.std import _lambda_fit
    w = vec(F32, random_dirs(1000, np.random.default_rng(5)))
    d = STDo(F32, 0.3, 4.0)
    assert d.shape._lambda_fit is not None
    per_lane = STD(op(F32, 0.3), F32.Float(np.full(1000, 4.0)))        # per-lane γ: no fit
    assert per_lane.shape._lambda_fit is None
    lam_fit = np.array(d.smith_lambda(w), dtype=np.float64)
    lam_cf = np.array(per_lane.smith_lambda(w), dtype=np.float64)
    c = dr.abs(w.z)                                                    # w above the horizon
    direct = _lambda_fit.excess(d.shape._lambda_fit, d.shape.constants.a, c, d._stretched_sin2(w)) / \
        dr.maximum(c, tiny(F32.Float))
    assert np.array_equal(lam_fit, np.array(direct, dtype=np.float64))
    assert not np.array_equal(lam_fit, lam_cf)
    sel = lam_cf > 1e-20
    assert np.max(np.abs(lam_fit[sel] / lam_cf[sel] - 1)) < 2e-5
    for other in (STDo(F64, 0.3, 4.0), STD(0.3, 4.0), STDo(F32, 0.3, 2000.0)):
        assert other.shape._lambda_fit is None
    # inside a symbolic scope no fit is made (it could not be evaluated there)
    made = []

    def body(i, acc):
        dd = STD(op(F32, 0.3), op(F32, 4.0), validate=False)
        made.append(dd.shape._lambda_fit)
        return i + 1, acc + dd.smith_lambda(w)

    i, acc = dr.while_loop((dr.llvm.ad.UInt32(0), F32.Float(np.zeros(1000))),
                           lambda i, acc: i < 1, body)
    assert made and all(m is None for m in made)
    assert np.allclose(np.array(acc, dtype=np.float64), lam_cf, rtol=2e-6, atol=0)


def test_lambda_fit_no_recompile():
    """A new γ (also one with another fit scale k) compiles no new kernel: the coefficients and
    k² are opaque, and the float64 node kernel takes γ as an opaque value too (one node kernel
    per range of γ with its own continued-fraction steps, _lambda_fit.NODE_CF_STEPS)."""
    w = vec(F32, random_dirs(500, np.random.default_rng(6)))
    run = lambda g: _kernel_ops(lambda: (lambda d: (d.smith_lambda(w), d.smith_g1(w, w)))(
        STD(op(F32, 0.3), op(F32, g))))
    for g in (3.0, 40.0, 500.0):                    # warm: node, coefficient and Λ kernels
        run(g)
    for g in (2.5, 7.0, 100.0, 300.0, 1000.0):
        hist = run(g)
        assert hist and all(k['cache_hit'] for k in hist), (g, hist)


def test_gamma_tables_no_recompile():
    """Building the sampling tables of a new γ (STDShape.prepare_sampling: the fine first-slope
    table, the t quantile, the tail fit), then sampling, compiles no new kernel for a new
    opaque γ (a Python float is a literal in the sampling kernel itself, as everywhere in
    Dr.Jit)."""
    rng = np.random.default_rng(8)
    w = vec(F32, random_dirs(500, rng))
    u = F32.Array2f(F32.Float(rng.random(500)), F32.Float(rng.random(500)))

    def sample(d):
        assert d.prepare_sampling()
        return d.sample(w, u)
    run = lambda g: _kernel_ops(lambda: sample(STD(op(F32, 0.3), op(F32, g))))
    for g in (3.0, 40.0):                                        # warm, both tail scales k
        run(g)
    for g in (2.5, 7.0, 300.0):
        hist = run(g)
        assert hist and all(k['cache_hit'] for k in hist), (g, hist)


@pytest.mark.parametrize(*tiered('sigma,gamma', [(s, g) for s in (1e-4, 1.0) for g in (1.5 + 1e-6, 1000.0)],
                                  fast=[(1e-4, 1.5 + 1e-6)]))
def test_lambda_fit_extremes(gamma, sigma):
    """Finite values and σ, γ gradients at the extremes (σ = 1e-4, cos θ = 1e-7 and 0,
    γ = 1.5 + 1e-6 and 1000), values against the float64 reference."""
    cos_t = np.array([1.0, 0.999, 0.5, 1e-3, 1e-7, 0.0])
    w = np.stack([np.sqrt(1 - cos_t ** 2), np.zeros_like(cos_t), cos_t])
    sigma, gamma = float(np.float32(sigma)), float(np.float32(gamma))    # the float32 values
    ref = np.array(STDo(F64, sigma, gamma).projected_area(vec(F64, w.astype(np.float32))))
    for which in ('sigma', 'gamma'):
        for mode in ('forward', 'backward'):
            s, g = F32.Float(sigma), F32.Float(gamma)
            p = s if which == 'sigma' else g
            dr.enable_grad(p)
            d = STD(s, g)
            assert d.shape._lambda_fit is not None
            out = [d.projected_area(vec(F32, w)), d.smith_g1(vec(F32, w), vec(F32, [0, 0, 1])),
                   d.smith_lambda(vec(F32, w[:, :-1]))]
            vals = [np.array(o, dtype=np.float64) for o in out]
            assert all(np.all(np.isfinite(v)) for v in vals)
            sel = ref > 1e-30
            assert np.max(np.abs(vals[0][sel] / ref[sel] - 1)) < 1e-5
            if mode == 'forward':
                dr.forward(p)
                grads = [np.array(dr.grad(o), dtype=np.float64) for o in out]
            else:
                dr.backward(sum(dr.sum(o) for o in out))
                grads = [np.array(dr.grad(p), dtype=np.float64)]
            assert all(np.all(np.isfinite(gr)) for gr in grads), (which, mode, grads)


@pytest.mark.parametrize('gamma', [1.5 + 1e-6, 1.55, 2.0, 4.0, 200.0, 1e6])
def test_fast_eval_matches_log_space_reference(gamma):
    from ilstd.distributions.base import MicrofacetDistribution as Base
    rng = np.random.default_rng(12)
    n = 50000
    m = random_dirs(n, rng, min_cos=1e-7)
    for sigma in (0.01, 0.3, (0.2, 1.5)):
        ref = np.array(Base.eval(STDo(F64, sigma, gamma), vec(F64, m)))
        for T, tol in ((F64, 1e-12), (F32, 2e-5)):
            d = np.array(STDo(T, sigma, gamma).eval(vec(T, m)), dtype=np.float64)
            sel = ref > 1e-6 * ref.max()
            assert np.all(np.isfinite(d))
            assert np.max(np.abs(d[sel] / ref[sel] - 1)) < tol, (sigma, T.name)


@pytest.mark.parametrize(*tiered('form,gamma', [(f, g) for f in ('fraction', 'fit') for g in (1.6, 2.0, 4.0, 30.0, 200.0)],
                                  fast=[('fraction', 1.6), ('fit', 200.0)]))
def test_fast_visible_residual_matches_reference(gamma, form):
    """Both float32 residuals: the continued-fraction one (no tables) and the one with the
    per-γ tail fit (the default once γ's tables are cut, beyond |x̃| = 1e17 √(γ − 1) only
    finite: its w is capped there)."""
    from ilstd.distributions.base import MicrofacetDistribution as Base
    xi = np.linspace(-69, 69, 4001)
    if form == 'fit':
        d32 = STD(1.0, F32.Float(gamma))
        assert d32.prepare_sampling()
        residual = d32._visible_residual
    else:
        residual = lambda *args: _fast.visible_residual(_k(F32, gamma), *args)
    for mu in (-0.3, 1.0, 1e6):
        f64, df64 = (np.array(v) for v in Base._visible_residual(
            STD(1.0, F64.Float(gamma)), F64.Float(xi), F64.Float(mu), F64.Float(0.3), F64.Float(-1.0)))
        f32, df32 = (np.array(v, dtype=np.float64) for v in residual(
            F32.Float(xi), F32.Float(mu), F32.Float(0.3), F32.Float(-1.0)))
        assert np.all(np.isfinite(f32)) and np.all(np.isfinite(df32))
        ok = np.sinh(xi) < mu
        if form == 'fit':
            ok &= np.abs(np.sinh(xi)) < 1e17 * np.sqrt(gamma - 1)
        # log C to a few float32 ulp of its size (measured 1.5e-7 relative) plus the
        # truncation of the 13-term fraction (8e-5 relative in H at γ = 200, 2e-5 at 30;
        # test_wallis_cf_matches_lentz); d log C/dξ relative (measured 1.2e-4 at γ = 200)
        atol = 1e-5 if gamma <= 30 else 1e-4
        assert np.all(np.abs(f32[ok] - f64[ok]) <= atol + 1e-6 * np.abs(f64[ok]))
        sel = ok & (df64 > 1e-20)
        assert np.max(np.abs(df32[sel] / df64[sel] - 1)) < 3e-4


@pytest.mark.parametrize(*tiered('gamma', [1.5 + 1e-4, 1.55, 2.0, 4.0, 10.0, 30.0, 200.0, 1000.0],
                                  fast=[1.5 + 1e-4, 1000.0]))
def test_tail_fit_matches_exact_marginal(gamma):
    """The per-γ Chebyshev tail ``w^a T(z)/(2aB)`` (float32) against the float64 marginal."""
    from ilstd.distributions.std._tail_fit import TailFit
    x = np.concatenate([np.linspace(0, 3, 301), np.geomspace(3, 1e15, 300)])
    from ilstd._numerics.special import betainc
    a = gamma - 1
    w64 = a / (a + x * x)
    # tail = ½ I_w(a, ½), 200 continued-fraction steps (the float64 default 30 is 1e-6 off at 1000)
    ref = 0.5 * np.array(betainc(F64.Float(a), 0.5, F64.Float(w64), F64.Float(x * x / (a + x * x)), steps=200))
    fit = TailFit(F32.Float(gamma), F32.Float)
    w = w64
    got = np.exp(a * np.log(w)) * np.array(fit(F32.Float(x)), dtype=np.float64) * np.array(fit.inv_2ab)[0]
    sel = ref > 1e-30
    rel = np.abs(got[sel] / ref[sel] - 1)
    # measured: 3.2e-7 (γ = 30), 1.1e-6 (200), 5.3e-6 (1000, at a tail of 2e-20)
    assert rel.max() < (2e-6 if gamma <= 200 else 1e-5), rel.max()


@pytest.mark.slow
def test_fast_visible_sampling_matches_float64():
    rng = np.random.default_rng(13)
    n = 20000
    u = rng.random((2, n)).astype(np.float32).astype(np.float64)
    for gamma in (1.6, 2.0, 4.0, 30.0):
        for theta in (45.0, 80.0, 89.0):
            wi = direction(theta)[:, None] * np.ones(n)
            ref = np.array(STDo(F64, 0.3, gamma).sample(vec(F64, wi), F64.Array2f(*u), True)[0])
            m = np.array(STDo(F32, 0.3, gamma).sample(vec(F32, wi), F32.Array2f(*u), True)[0], dtype=np.float64)
            # measured ≤ 1e-4 (the previous 8-step float32 sampler: the same)
            assert np.max(np.linalg.norm(m - ref, axis=0)) < 3e-4, (gamma, theta)


@pytest.mark.parametrize(*tiered('gamma', [1.5 + 1e-3, 1.6, 2.0, 4.0, 30.0, 200.0], fast=[1.5 + 1e-3, 200.0]))
def test_conditional_slope_is_student_t_quantile(gamma):
    """ỹ | x̃ = √((γ − 1 + x̃²)/ν) · T⁻¹_ν(u), ν = 2γ − 1 (docs/theory/sampling.md#visible-normals), vs scipy."""
    from scipy import stats
    u = np.linspace(2e-7, 1 - 2e-7, 5001).astype(np.float32).astype(np.float64)
    nu = 2 * gamma - 1
    for x in (0.0, 3.0):
        ref = stats.t.ppf(u, nu) * np.sqrt((gamma - 1 + x * x) / nu)
        big = np.abs(ref) > 1e-3
        for T, tol in ((F64, 1e-10), (F32, 2e-4)):
            y = np.array(STD(1.0, T.Float(gamma))._conditional_slope(T.Float(np.full_like(u, x)), T.Float(u)),
                         dtype=np.float64)
            assert np.max(np.abs(y[big] / ref[big] - 1)) < tol, (T.name, x)
            assert np.max(np.abs(y[~big] - ref[~big])) < 1e-6


@pytest.mark.parametrize('gamma', [1.5 + 1e-6, 1.6, 4.0, 200.0, 1e6])
def test_fast_radial_sample_matches_reference(gamma):
    """The one-exp radial inverse CDF of D cos θ (§5.1) against the expm1 form it replaced."""
    u = np.concatenate([np.logspace(-30, 0, 3000), 1 - np.logspace(-7, -1, 300)])
    ref = np.array(_reference.sample_r(_k(F64, gamma), F64.Float(u)))
    for T, tol in ((F64, 1e-12), (F32, 3e-5)):
        uu = np.array(T.Float(u), dtype=np.float64)
        ref_t = np.array(_reference.sample_r(_k(F64, gamma), F64.Float(uu)))
        r = np.array(STD(0.3, T.Float(gamma))._sample_r(T.Float(uu)), dtype=np.float64)
        ok = ref_t > 0
        assert np.all(np.isfinite(r)) and np.max(np.abs(r[ok] / ref_t[ok] - 1)) < tol, T.name
    assert np.all(ref[u == 1] == 0)


def test_scalar_variant_kernels_return_scalars():
    """Mitsuba's scalar_rgb arrays (ScalarVector3f, non-JIT) are kernels of Python floats:
    D, Λ, pdf and sample return scalars equal to the float64 LLVM kernels (a subprocess:
    the variant is per process)."""
    import subprocess
    import sys
    code = (
        "import mitsuba as mi, drjit as dr\n"
        "mi.set_variant('scalar_rgb')\n"
        "from ilstd.distributions import STD\n"
        "d = STD(0.3, 3.0)\n"
        "m = dr.normalize(mi.Vector3f(0.1, 0.2, 0.97)); wi = dr.normalize(mi.Vector3f(0.3, 0.1, 0.8))\n"
        "out = [d.eval(m), d.smith_lambda(wi), d.pdf(wi, m)]\n"
        "mm, p = d.sample(wi, mi.Point2f(0.3, 0.6), True)\n"
        "out += [p, mm[0], mm[1], mm[2]]\n"
        "assert all(isinstance(v, float) for v in out), [type(v) for v in out]\n"
        "print(repr([float(v) for v in out]))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    vals = eval(res.stdout.strip().splitlines()[-1])
    d = STD(0.3, F64.Float(3.0))
    n = np.array([0.1, 0.2, 0.97]); n /= np.linalg.norm(n)
    w = np.array([0.3, 0.1, 0.8]); w /= np.linalg.norm(w)
    M, W = F64.Array3f(*map(float, n)), F64.Array3f(*map(float, w))
    mm, p = d.sample(W, F64.Array2f(0.3, 0.6), True)
    ref = [d.eval(M)[0], d.smith_lambda(W)[0], d.pdf(W, M)[0], p[0], mm.x[0], mm.y[0], mm.z[0]]
    # the scalar variant normalises its inputs in float32 (ScalarVector3f)
    assert np.allclose(vals, ref, rtol=1e-5, atol=1e-9), (vals, ref)

"""Checks of the anisotropic extension of the brute-force reference ``bsdf_reference``
(``sigma = (sigma_u, sigma_v)``), on the reference alone (no ilstd):

- ``(σ, σ)`` reproduces the isotropic code (body, specular, D, Λ);
- D is normalised (∫ D cos θm dω = 1) and ∫ D ⟨v·m⟩⁺ dω = (1 + Λ(v)) cos θv, by 2-D
  quadratures of their own (scipy ``dblquad``; a product rule in the polar coordinates of
  the unstretched slope, split at the kink v·m = 0);
- the symmetries: a 90° rotation swaps σu and σv, the mirrors φ → −φ and φ → π − φ,
  reciprocity;
- the body quadrature has converged at grazing pairs;
- the body agrees with a plain tensor-product trapezoid rule over the Cartesian slopes,
  within that rule's own error estimate (the difference from its half-resolution rule).
"""
import math

import numpy as np
import pytest
from scipy import integrate

import bsdf_reference as R

GAFS = ("smith", "smith_separable", "vcavity")


def _sph(theta, phi):
    return np.stack(np.broadcast_arrays(np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                                        np.cos(theta)), -1)


def _B(i, o, sigma, gamma, ni, gaf, **quad):
    return R.body_integral_of(R._body_h(i, o, sigma, gamma, ni, gaf), i, o, sigma, gamma, **quad)


# ------------------------------------------------------------------ 1. the isotropic limit
@pytest.mark.parametrize("gaf", GAFS)
def test_equal_pair_reproduces_the_scalar_sigma(gaf):
    rng = np.random.default_rng(1)
    for sigma, gamma, ni, (ti, pi_, to, po) in [(0.3, 2.0, 1.5, (80, 10, 85, 200)),
                                                (0.07, 1.7, 2.2, (86, 40, 60, 40)),
                                                (0.8, 30.0, 1.0, (20, 300, 87, 100))]:
        i, o = R.direction(ti, pi_), R.direction(to, po)
        pair = (sigma, sigma)
        b, bp = _B(i, o, sigma, gamma, ni, gaf), _B(i, o, pair, gamma, ni, gaf)
        assert abs(bp / b - 1) < 1e-10, (b, bp)
        s, sp = R.specular(i, o, sigma, gamma, ni, gaf), R.specular(i, o, pair, gamma, ni, gaf)
        assert abs(sp - s) <= 1e-10 * s, (s, sp)
        m = _sph(rng.uniform(0, 1.5, 50), rng.uniform(0, 2 * np.pi, 50))
        np.testing.assert_allclose(R.std_D(m, pair, gamma), R.std_D(m, sigma, gamma), rtol=1e-10)
        c = np.cos(rng.uniform(0, 1.55, 50))
        np.testing.assert_allclose(R.std_lambda(c, pair, gamma, rng.uniform(0, 2 * np.pi, 50)),
                                   R.std_lambda(c, sigma, gamma), rtol=1e-10, atol=1e-300)


def test_anisotropic_lambda_needs_the_azimuth():
    with pytest.raises(ValueError, match="azimuth"):
        R.std_lambda(0.5, (0.1, 0.2), 2.0)


# ------------------------------------------------------------------ 2. D and Λ
def test_D_is_normalised_dblquad():
    sigma, gamma = (0.4, 0.1), 20.0

    def f(p, t):
        return float(R.std_D(_sph(t, p), sigma, gamma)) * math.cos(t) * math.sin(t)
    v, err = integrate.dblquad(f, 0, math.pi / 2, 0, 2 * math.pi, epsabs=1e-10, epsrel=1e-8)
    assert abs(v - 1) < 1e-7, (v, err)


def _hemisphere_integral(fun, sigma, gamma, v=None, n_phi_panels=96, n_tau_panels=48, n_gl=10):
    """∫ fun(m) D(m) dω_m by a product Gauss–Legendre rule in the polar coordinates (r, φ)
    of the slope r = tan θm = s0 sinh τ of m itself (not stretched by σu, σv): the r range
    of every φ node is split where v·m = 0 (r = −cot θv / cos(φ − φv)), the φ circle at
    φv ± π/2, where that kink comes in from r = ∞."""
    s0 = min(sigma)
    tmax = math.asinh(math.sqrt(gamma - 1) * 10 / s0) + 60.0 / (2 * gamma - 3)
    x, w = np.polynomial.legendre.leggauss(n_gl)
    x, w = 0.5 * (x + 1), 0.5 * w
    edges = np.linspace(0, 2 * math.pi, n_phi_panels + 1)
    if v is not None:
        pv = math.atan2(v[1], v[0])
        edges = np.unique(np.concatenate([edges, np.mod([pv + math.pi / 2, pv - math.pi / 2], 2 * math.pi)]))
    phi = (edges[:-1, None] + np.diff(edges)[:, None] * x).ravel()
    wphi = (np.diff(edges)[:, None] * w).ravel()
    cuts = np.full(phi.shape, tmax)
    if v is not None:
        with np.errstate(divide="ignore"):
            rk = -v[2] / (math.hypot(v[0], v[1]) * np.cos(phi - pv))
        cuts = np.where(rk > 0, np.minimum(np.arcsinh(np.where(rk > 0, rk, 0) / s0), tmax), tmax)
    total = 0.0
    for lo, hi in ((np.zeros_like(cuts), cuts), (cuts, np.full_like(cuts, tmax))):
        pe = lo[:, None] + (hi - lo)[:, None] * np.linspace(0, 1, n_tau_panels + 1)
        tau = (pe[:, :-1, None] + np.diff(pe, axis=1)[..., None] * x).reshape(len(phi), -1)
        wt = (np.diff(pe, axis=1)[..., None] * w).reshape(len(phi), -1)
        r = s0 * np.sinh(tau)
        p = phi[:, None]
        nrm = np.hypot(1, r)
        m = np.stack(np.broadcast_arrays(r * np.cos(p) / nrm, r * np.sin(p) / nrm, 1 / nrm), -1)
        # dω = r dr dφ / (1 + r²)^(3/2), dr = s0 cosh τ dτ
        jac = r * s0 * np.cosh(tau) / nrm ** 3
        total += np.sum(fun(m) * R.std_D(m, sigma, gamma) * jac * wt * wphi[:, None])
    return total


@pytest.mark.parametrize("sigma,gamma", [((0.15, 0.6), 1.8), ((0.5, 0.08), 4.0), ((0.3, 0.9), 60.0)])
def test_D_normalisation_and_projected_area(sigma, gamma):
    norm = _hemisphere_integral(lambda m: m[..., 2], sigma, gamma)
    assert abs(norm - 1) < 1e-7, norm
    for th, ph in [(60, 30), (80, 120), (86, 250), (75, 0), (85, 90)]:
        v = R.direction(th, ph)
        area = _hemisphere_integral(lambda m: np.maximum(m @ v, 0), sigma, gamma, v)
        want = (1 + float(R.std_lambda(v[2], sigma, gamma, math.radians(ph)))) * v[2]
        assert abs(area / want - 1) < 1e-6, (th, ph, area, want)
        # the identity tells the projected roughness from σu alone
        iso = (1 + float(R.std_lambda(v[2], sigma[0], gamma))) * v[2]
        if ph not in (0, 180):
            assert abs(area / iso - 1) > 1e-3


def test_lambda_closed_form_matches_quadrature():
    for sigma, gamma in [((0.15, 0.6), 1.8), ((0.5, 0.08), 4.0)]:
        for th, ph in [(60, 30), (85, 250)]:
            c, p = math.cos(math.radians(th)), math.radians(ph)
            a = float(R.std_lambda(c, sigma, gamma, p))
            assert abs(a / R.std_lambda_quad(c, sigma, gamma, p) - 1) < 1e-8


# ------------------------------------------------------------------ 3. symmetries
def _rot(v, deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


SYM_CASES = [((0.1, 0.5), 2.0, 1.5, "smith", (80, 20, 70, 230)),
             ((0.6, 0.08), 1.7, 2.0, "vcavity", (86, 100, 84, 300)),
             ((0.03, 0.2), 9.0, 1.3, "smith_separable", (45, 60, 87, 160))]


@pytest.mark.parametrize("sigma,gamma,ni,gaf,angles", SYM_CASES)
def test_symmetries(sigma, gamma, ni, gaf, angles):
    ti, pi_, to, po = angles
    i, o = R.direction(ti, pi_), R.direction(to, po)
    su, sv = sigma
    quad = dict(n_tau=12, n_phi=16)          # within 1e-7 of the converged B (test below)
    b = _B(i, o, sigma, gamma, ni, gaf, **quad)
    s = R.specular(i, o, sigma, gamma, ni, gaf)
    cases = [((_rot(i, 90), _rot(o, 90)), (sv, su), "rotation by 90°"),
             ((i * [1, -1, 1], o * [1, -1, 1]), sigma, "φ → −φ"),
             ((i * [-1, 1, 1], o * [-1, 1, 1]), sigma, "φ → π − φ"),
             ((o, i), sigma, "reciprocity")]
    for (a, c), sig, what in cases:
        assert abs(_B(a, c, sig, gamma, ni, gaf, **quad) / b - 1) < 1e-7, what
        assert abs(R.specular(a, c, sig, gamma, ni, gaf) / s - 1) < 1e-10, what
    # the rotation does change B and f_s when σu ≠ σv (the test can fail)
    assert abs(_B(_rot(i, 90), _rot(o, 90), sigma, gamma, ni, gaf, **quad) / b - 1) > 1e-3
    assert abs(R.specular(_rot(i, 90), _rot(o, 90), sigma, gamma, ni, gaf) / s - 1) > 1e-3


# ------------------------------------------------------------------ 4. convergence
CONV_CASES = [((0.05, 0.4), 1.6, 1.5, "smith", (87, 30, 87, 30)),
              ((0.8, 0.1), 1.6, 2.5, "vcavity", (86, 95, 84, 270)),
              ((0.02, 0.16), 4.0, 1.2, "smith_separable", (80, 10, 85, 200)),
              ((0.3, 0.04), 1.55, 1.5, "vcavity", (83, 0, 87, 135))]


@pytest.mark.parametrize("sigma,gamma,ni,gaf,angles", CONV_CASES)
def test_body_quadrature_has_converged_at_grazing_pairs(sigma, gamma, ni, gaf, angles):
    ti, pi_, to, po = angles
    i, o = R.direction(ti, pi_), R.direction(to, po)
    fine = _B(i, o, sigma, gamma, ni, gaf, n_tau=24, n_phi=36)
    for quad in ({}, dict(n_tau=12, n_phi=16)):       # the default, and the rule of the ilstd tests
        assert abs(_B(i, o, sigma, gamma, ni, gaf, **quad) / fine - 1) < 1e-7, quad


# ------------------------------------------------------------------ 5. a plain brute force
def _cartesian_body(i, o, sigma, gamma, ni, gaf, n=1200, chunk=150):
    """B by the trapezoid rule over the Cartesian slopes (x̃, ỹ) = (σu sinh tx, σv sinh ty),
    m = (−x̃, −ỹ, 1)/√(1 + x̃² + ỹ²), dω = dx̃ dỹ / (1 + x̃² + ỹ²)^(3/2), with D from
    ``std_D``.  Returns the rule and its half-resolution rule (every other node)."""
    su, sv = sigma
    T = math.asinh(math.sqrt(gamma - 1)) + 25.0 / (2 * gamma - 3)
    t = np.linspace(-T, T, n + 1)
    h = t[1] - t[0]
    w = np.full(n + 1, h)
    w[[0, -1]] = h / 2
    wc = np.zeros(n + 1)
    wc[::2] = 2 * h
    wc[[0, -1]] = h
    hf = R._body_h(i, o, sigma, gamma, ni, gaf)
    sx, jx = su * np.sinh(t), su * np.cosh(t)
    sy, jy = sv * np.sinh(t), sv * np.cosh(t)
    fine = coarse = 0.0
    for k in range(0, n + 1, chunk):
        X, Y = sx[k:k + chunk, None], sy[None, :]
        nrm = np.sqrt(1 + X * X + Y * Y)
        m = np.stack(np.broadcast_arrays(-X / nrm, -Y / nrm, 1 / nrm), -1)
        f = hf(m) * R.std_D(m, sigma, gamma) / nrm ** 3 * jx[k:k + chunk, None] * jy[None, :]
        fine += w[k:k + chunk] @ f @ w
        coarse += wc[k:k + chunk] @ f @ wc
    return fine, coarse


@pytest.mark.parametrize("sigma,gamma,ni,gaf,angles", [
    ((0.3, 0.1), 2.5, 1.5, "smith", (80, 10, 60, 200)),
    ((0.1, 0.5), 4.0, 2.0, "vcavity", (85, 100, 82, 300)),
    ((0.6, 0.2), 10.0, 1.2, "smith_separable", (40, 45, 87, 45)),
    ((0.05, 0.3), 3.0, 1.5, "vcavity", (70, 170, 86, 0))])
def test_body_matches_cartesian_slope_trapezoid(sigma, gamma, ni, gaf, angles):
    ti, pi_, to, po = angles
    i, o = R.direction(ti, pi_), R.direction(to, po)
    fine, coarse = _cartesian_body(i, o, sigma, gamma, ni, gaf)
    ref = _B(i, o, sigma, gamma, ni, gaf)
    own_error = abs(coarse / fine - 1)
    assert abs(fine / ref - 1) <= own_error + 1e-9, (fine, coarse, ref)
    assert own_error < 1e-4

"""Fresnel reflectance and the diffuse reflectances of a flat interface.

Oracles, all independent of ``ilstd.fresnel``:

- ``F``: a per-polarisation (s and p amplitude) computation in NumPy with Snell's law,
  and Mitsuba's C++ ``mi.fresnel``;
- ``r_e``, ``r_i``: 1-D adaptive quadrature (scipy) of the definition ``2 ∫₀¹ F(μ) μ dμ``;
- an independent reference table of r_i;
- derivatives: central differences of the same functions in float64.
"""
from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest
from scipy.integrate import quad

from ilstd.fresnel import (diffuse_reflectance_external, diffuse_reflectance_internal,
                           fresnel_dielectric)

Float32 = dr.llvm.ad.Float
Float64 = dr.llvm.ad.Float64
TYPES = [dr.llvm.Float, dr.llvm.Float64, Float32, Float64]


# ------------------------------------------------------------------ oracles
def fresnel_sp(cos_i, eta):
    """F from the s and p amplitude coefficients, light arriving in the medium of index 1
    (cos_i ≥ 0) or eta (cos_i < 0, so the relative index is 1/eta)."""
    cos_i = np.asarray(cos_i, dtype=np.float64)
    eta = np.broadcast_to(np.asarray(eta, dtype=np.float64), cos_i.shape)
    n1 = np.where(cos_i >= 0, 1.0, eta)
    n2 = np.where(cos_i >= 0, eta, 1.0)
    ci = np.minimum(np.abs(cos_i), 1.0)
    sin_t = n1 / n2 * np.sqrt(np.maximum(1 - ci * ci, 0))
    tir = sin_t >= 1
    ct = np.sqrt(np.maximum(1 - sin_t * sin_t, 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
        rp = (n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)
    f = 0.5 * (rs * rs + rp * rp)
    return np.where(n1 == n2, 0.0, np.where(tir, 1.0, f))     # n1 = n2: no interface


def hemispherical_quad(eta):
    """``2 ∫₀¹ F(μ; eta) μ dμ`` by adaptive quadrature, splitting at the kinks."""
    if eta == 1:
        return 0.0
    # Break points: the critical angle (F = 1 below it) or, from outside, the grazing
    # peak of width ~ sqrt(2(η − 1)), which is very narrow for η close to 1.
    w = math.sqrt(1 - eta * eta) if eta < 1 else math.sqrt(2 * (eta - 1))
    pts = [p for p in w * np.array([0.01, 0.1, 0.3, 1, 3, 10, 30]) if p < 1]
    f = lambda mu: float(fresnel_sp(mu, eta)) * mu    # noqa: E731
    edges = [0.0] + sorted(pts) + [1.0]
    total = sum(quad(f, a, b, epsabs=1e-15, epsrel=1e-13, limit=400)[0]
                for a, b in zip(edges[:-1], edges[1:]))
    return 2 * total


# --------------------------------------------------------------- F, values
def _cos_eta_grid():
    cos = np.concatenate([np.linspace(-1, 1, 81), [-1e-7, 1e-7, 0.0, -0.3, 0.3]])
    eta = np.array([1.0, 1.0 + 1e-6, 1.001, 1.2, 1.33, 1.5, 2.0, 2.5, 3.0, 1 / 1.5, 0.9])
    c, e = np.meshgrid(cos, eta)
    return c.ravel(), e.ravel()


def test_fresnel_matches_sp_python_floats():
    c, e = _cos_eta_grid()
    ref = fresnel_sp(c, e)
    got = np.array([fresnel_dielectric(float(ci), float(ei)) for ci, ei in zip(c, e)])
    assert all(isinstance(fresnel_dielectric(0.3, 1.5), float) for _ in [0])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("t", TYPES, ids=lambda t: t.__module__ + "." + t.__name__)
def test_fresnel_matches_sp_drjit(t):
    c, e = _cos_eta_grid()
    got = fresnel_dielectric(t(c), t(e))
    assert type(got) is t
    ref = fresnel_sp(c, e)
    single = dr.type_v(t) == dr.VarType.Float32
    if single:        # compare with the oracle evaluated at the rounded inputs
        ref = fresnel_sp(c.astype(np.float32), e.astype(np.float32))
    # float32: F is ill-conditioned next to the critical angle (dF/dcos is infinite there),
    # e.g. 9e-6 absolute at cos = −0.05, η = 1.001 (critical |cos| 0.0447).
    tol = dict(rtol=1e-4, atol=2e-5) if single else dict(rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got.numpy(), ref, **tol)


def test_fresnel_total_internal_reflection_from_inside():
    # Inside glass (eta = 1.5 seen from outside), beyond the critical angle asin(1/1.5).
    crit = math.sqrt(1 - 1 / 1.5 ** 2)          # |cos| at the critical angle
    c = -np.linspace(0, crit * (1 - 1e-9), 50)
    got = fresnel_dielectric(Float64(c), 1.5).numpy()
    np.testing.assert_array_equal(got, 1.0)
    c2 = -np.linspace(crit * (1 + 1e-9), 1, 50)
    got2 = fresnel_dielectric(Float64(c2), 1.5).numpy()
    assert np.all(got2 < 1)
    # (1e-9 from the critical angle F is ill-conditioned: dF/dcos is infinite there)
    np.testing.assert_allclose(got2, fresnel_sp(c2, 1.5), rtol=1e-9)


def test_fresnel_reciprocity_across_the_interface():
    # T = 1 − F is the same on both sides for Snell-conjugate angles (docs/theory/fresnel.md).
    eta = 1.5
    ci = np.linspace(0.01, 1, 40)
    ct = np.sqrt(1 - (1 - ci ** 2) / eta ** 2)
    f_out = fresnel_dielectric(Float64(ci), eta).numpy()
    f_in = fresnel_dielectric(Float64(-ct), eta).numpy()
    np.testing.assert_allclose(f_out, f_in, rtol=1e-12, atol=1e-15)


def test_fresnel_matches_mitsuba():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("llvm_ad_rgb")
    c = np.linspace(-1, 1, 201)
    for eta in (1.2, 1.5, 2.4, 1 / 1.33):
        ref = mi.fresnel(mi.Float(c), mi.Float(eta))[0].numpy()
        got = fresnel_dielectric(mi.Float(c), mi.Float(eta)).numpy()
        # float32; 5e-6 next to the critical angle of eta = 1/1.33
        np.testing.assert_allclose(got, ref, atol=1e-5)


def test_fresnel_edge_values():
    assert fresnel_dielectric(1.0, 1.0) == 0.0
    assert fresnel_dielectric(0.0, 1.0) == 0.0
    assert fresnel_dielectric(0.0, 1.5) == pytest.approx(1.0)
    assert fresnel_dielectric(1.0, 1.5) == pytest.approx(0.04, abs=1e-15)
    assert fresnel_dielectric(-1.0, 1.5) == pytest.approx(0.04, abs=1e-15)
    # close to eta = 1 the reflectance keeps its relative accuracy (≈ (η − 1)²/4 at normal incidence)
    assert fresnel_dielectric(1.0, 1 + 1e-6) == pytest.approx(0.25e-12, rel=1e-5)


# -------------------------------------------------------------- r_e and r_i
TABLE = [  # independent reference values of r_i (docs/theory/fresnel.md#internal)
    (1.2, 0.044280266235, 0.336305740441),
    (1.33, 0.065930849299, 0.471949148793),
    (1.4, 0.076811545577, 0.528985482437),
    (1.5, 0.091777959342, 0.596345759708),
    (1.6, 0.106245567839, 0.650877174937),
    (2.0, 0.160596637070, 0.790149159267),
    (2.5, 0.221866573522, 0.875498651764),
    (3.0, 0.276203409998, 0.919578156666),
]


@pytest.mark.parametrize("n, re, ri", TABLE)
def test_table_values(n, re, ri):
    assert diffuse_reflectance_external(n) == pytest.approx(re, abs=1e-12)
    assert diffuse_reflectance_internal(n) == pytest.approx(ri, abs=1e-12)


ETAS = np.concatenate([[1.0, 1 + 1e-9, 1 + 1e-7, 1 + 1e-6, 1 + 1e-5, 1 + 1e-4, 1 + 1e-3, 1.01,
                        1.0999999, 1.1, 1.1000001], np.linspace(1, 3, 41)[1:]])


@pytest.mark.parametrize("n", ETAS)
def test_diffuse_reflectances_match_quadrature(n):
    re_q = hemispherical_quad(n)
    ri_q = hemispherical_quad(1 / n)
    re, ri = diffuse_reflectance_external(n), diffuse_reflectance_internal(n)
    assert abs(re - re_q) <= 1e-6 and abs(ri - ri_q) <= 1e-6
    # much tighter in fact: the closed forms and their series are accurate to ~1e-13
    assert re == pytest.approx(re_q, rel=1e-9, abs=1e-15)
    assert ri == pytest.approx(ri_q, rel=1e-9, abs=1e-15)


def test_reciprocity_relation_and_unit_index():
    n = np.linspace(1, 3, 201)
    re = diffuse_reflectance_external(Float64(n)).numpy()
    ri = diffuse_reflectance_internal(Float64(n)).numpy()
    np.testing.assert_allclose(1 - ri, (1 - re) / n ** 2, rtol=1e-14, atol=1e-15)
    assert diffuse_reflectance_external(1.0) == 0.0
    assert diffuse_reflectance_internal(1.0) == 0.0
    assert diffuse_reflectance_external(Float32(1.0))[0] == 0.0
    assert diffuse_reflectance_internal(Float32(1.0))[0] == 0.0


def test_near_unit_index_is_smooth_and_monotone():
    # The closed form's terms cancel near η = 1; the implementation must not.
    d = np.geomspace(1e-12, 0.5, 2000)
    re = diffuse_reflectance_external(Float64(1 + d)).numpy()
    assert np.all(re > 0) and np.all(np.diff(re) > 0)
    # leading behaviour r_e ≈ d/3 (docs/theory/fresnel.md#external, expanded at n = 1)
    d_exact = (1 + d) - 1            # the index actually represented
    np.testing.assert_allclose(re[d < 1e-9], d_exact[d < 1e-9] / 3, rtol=1e-7)
    # continuity across the switch between the series and the closed form
    lo, hi = diffuse_reflectance_external(1.1 - 1e-12), diffuse_reflectance_external(1.1 + 1e-12)
    assert abs(hi - lo) < 1e-12


@pytest.mark.parametrize("t", TYPES, ids=lambda t: t.__module__ + "." + t.__name__)
def test_diffuse_reflectance_types(t):
    n = np.array([1.0, 1.0001, 1.05, 1.33, 1.5, 2.0, 3.0])
    re = diffuse_reflectance_external(t(n))
    ri = diffuse_reflectance_internal(t(n))
    assert type(re) is t and type(ri) is t
    ref_e = np.array([diffuse_reflectance_external(float(x)) for x in t(n).numpy()])
    ref_i = np.array([diffuse_reflectance_internal(float(x)) for x in t(n).numpy()])
    single = dr.type_v(t) == dr.VarType.Float32
    tol = dict(rtol=1e-6, atol=1e-9) if single else dict(rtol=1e-14, atol=0)
    np.testing.assert_allclose(re.numpy(), ref_e, **tol)
    np.testing.assert_allclose(ri.numpy(), ref_i, **tol)


@pytest.mark.parametrize("bad", [0.99, 0.0, -1.0, float("nan"), float("inf")])
def test_bad_index_raises(bad):
    with pytest.raises(ValueError, match="eta"):
        diffuse_reflectance_external(bad)
    with pytest.raises(ValueError, match="eta"):
        diffuse_reflectance_internal(Float64([1.5, bad]))


# -------------------------------------------------------------- derivatives
def _forward(fn, t, x0):
    x = t(x0)
    dr.enable_grad(x)
    y = fn(x)
    dr.forward(x)
    return dr.grad(y).numpy()


def _backward(fn, t, x0):
    x = t(x0)
    dr.enable_grad(x)
    y = fn(x)
    dr.backward(dr.sum(y))
    return dr.grad(x).numpy()


def _central(fn, x0, h):
    return (fn(Float64(x0 + h)).numpy() - fn(Float64(x0 - h)).numpy()) / (2 * h)


@pytest.mark.parametrize("fn", [diffuse_reflectance_external, diffuse_reflectance_internal])
def test_diffuse_reflectance_derivative(fn):
    # Step h = δ^(1/3)·scale balances truncation (h²) and rounding (δ/h) errors of a central
    # difference; δ ≈ 1e-14 is the rounding noise of the closed form, and the scale is
    # η − 1 because r_e has a logarithmic singularity at η = 1.
    n = np.array([1 + 1e-3, 1.05, 1.0999, 1.1001, 1.2, 1.33, 1.5, 2.0, 2.7, 3.0])
    h = 2e-5 * np.minimum(n - 1, 1)
    fd = _central(fn, n, h)
    np.testing.assert_allclose(_forward(fn, Float64, n), fd, rtol=1e-7)
    np.testing.assert_allclose(_backward(fn, Float64, n), fd, rtol=1e-7)
    # float32 parameters: derivatives flow through the float64 evaluation
    np.testing.assert_allclose(_forward(fn, Float32, n), fd, rtol=1e-4)


def test_diffuse_reflectance_derivative_at_unit_index():
    # One-sided: r_e = d/3 + O(d² ln d), r_i = r_e + 2d + O(d²).
    g_e = _forward(diffuse_reflectance_external, Float64, np.array([1.0, 1 + 1e-7]))
    g_i = _forward(diffuse_reflectance_internal, Float64, np.array([1.0, 1 + 1e-7]))
    assert np.all(np.isfinite(g_e)) and np.all(np.isfinite(g_i))
    np.testing.assert_allclose(g_e, 1 / 3, rtol=1e-4)
    np.testing.assert_allclose(g_i, 7 / 3, rtol=1e-4)


def test_fresnel_derivative_in_eta():
    cos = np.array([1.0, 0.8, 0.5, 0.2, 0.05, -1.0, -0.9, -0.8])   # the last ones from inside, no TIR
    eta = 1.5
    fn = lambda e: fresnel_dielectric(Float64(cos), e)             # noqa: E731
    h = np.cbrt(np.finfo(np.float64).eps) * eta
    fd = (fn(Float64(eta + h)).numpy() - fn(Float64(eta - h)).numpy()) / (2 * h)
    x = Float64(eta)
    dr.enable_grad(x)
    y = fresnel_dielectric(Float64(cos), x)
    dr.forward(x)
    np.testing.assert_allclose(dr.grad(y).numpy(), fd, rtol=1e-7)
    # inside total internal reflection F = 1 and the derivative is 0
    x = Float64(eta)
    dr.enable_grad(x)
    y = fresnel_dielectric(Float64([-0.1, -0.5]), x)
    dr.forward(x)
    np.testing.assert_array_equal(dr.grad(y).numpy(), 0.0)


def test_fresnel_derivative_in_cos():
    c = np.array([0.9, 0.5, 0.1, -0.95, -0.9])
    h = 1e-6
    fd = (fresnel_dielectric(Float64(c + h), 1.5).numpy()
          - fresnel_dielectric(Float64(c - h), 1.5).numpy()) / (2 * h)
    np.testing.assert_allclose(_forward(lambda x: fresnel_dielectric(x, 1.5), Float64, c), fd,
                               rtol=1e-6)

"""Sampling: chi² tests (mitsuba.chi2, ires=16) for both modes, and pdf consistency.

The harness's default ``SphericalDomain`` (cos θ, φ) cannot resolve a σ = 0.05
lobe (it fails for Mitsuba's own GGX at α = 0.05: PDF sum 1.16), nor the
heavy tails of γ < 2, whose visible normals reach slopes of 1e7 and more.  The
tests therefore use a log-slope domain, (φ, y) with tan θ = σ·exp(logit(y)/κ),
and multiply the pdf by its Jacobian (written here, independently of the
library).  κ ≤ 2γ − 3 keeps the density bounded near the horizon, where D has
an integrable singularity for γ < 2.

Parameters are made opaque so that one compiled kernel serves every case.
The grid is run with the Šidák correction over its size (significance 1 %
for the whole grid).  Sample count: 10^6 per case (the harness default).
"""
import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from conftest import F32, F64, tiered
from ilstd.distributions import STD, GGX, Beckmann, SamplingTables, STDShape


class LogSlopeDomain:
    """(φ, y) ∈ [−π, π] × [0, 1] with tan θ = s·exp(logit(y)/κ)."""

    def __init__(self, s, kappa):
        self.s, self.k = s, kappa

    def bounds(self):
        return mi.ScalarBoundingBox2f([-dr.pi, 0], [dr.pi, 1])

    def aspect(self):
        return 2

    def map_forward(self, p):
        ell = (dr.log(p.y) - dr.log(1 - p.y)) / self.k
        t = self.s * dr.exp(ell)
        big = t > 1
        it = 1 / t
        cos_t = dr.select(big, it / dr.sqrt(1 + it * it), 1 / dr.sqrt(1 + t * t))
        sin_t = dr.select(big, 1 / dr.sqrt(1 + it * it), t / dr.sqrt(1 + t * t))
        sp, cp = dr.sincos(p.x)
        return mi.Vector3f(cp * sin_t, sp * sin_t, cos_t)

    def _ell(self, m):
        rho = dr.maximum(dr.sqrt(m.x * m.x + m.y * m.y), 1e-30)
        return dr.log(rho) - dr.log(dr.maximum(m.z, 1e-38)) - math.log(self.s), rho

    def map_backward(self, m):
        ell, _ = self._ell(m)
        return mi.Vector2f(dr.atan2(m.y, m.x), 1 / (1 + dr.exp(-self.k * ell)))

    def jacobian(self, m):
        """dω/(dφ dy) = sin²θ cosθ / (κ y (1 − y)),  1/(y(1 − y)) = 2 + 2 cosh(κℓ)."""
        ell, rho = self._ell(m)
        return rho * rho * m.z * (2 + 2 * dr.cosh(self.k * ell)) / self.k


def opaque(v):
    return dr.opaque(mi.Float, v)


def make(kind, sigma, gamma, prepared=True):
    """A distribution with opaque parameters; STD with its sampling tables (``prepared``) or
    sampling by Newton's method from generic starts."""
    sig = tuple(opaque(s) for s in sigma) if isinstance(sigma, tuple) else opaque(sigma)
    if kind == 'std':
        d = STD(sig, opaque(gamma))
        assert not prepared or d.prepare_sampling()
        return d
    return {'ggx': GGX, 'beckmann': Beckmann}[kind](sig)


@pytest.fixture(scope='module')
def shared_tables():
    """The parameter-free sampling tables of per-lane γ (built once, ~1 s)."""
    return SamplingTables(mi.Float)


def chi2(dist, theta, phi, visible, gamma, scale, test_count=1, n=1_000_000):
    th, ph = math.radians(theta), math.radians(phi)
    wi = mi.Vector3f(opaque(math.sin(th) * math.cos(ph)), opaque(math.sin(th) * math.sin(ph)),
                     opaque(math.cos(th)))
    kappa = min(1.0, (2 * gamma - 3) if visible else (2 * gamma - 2))
    dom = LogSlopeDomain(scale, kappa)
    test = mi.chi2.ChiSquareTest(
        domain=dom, sample_func=lambda s: dist.sample(wi, mi.Point2f(s.x, s.y), visible)[0],
        pdf_func=lambda m: dist.pdf(wi, m, visible) * dom.jacobian(m),
        sample_dim=2, ires=16, res=101, sample_count=n)
    ok = test.run(significance_level=0.01, test_count=test_count, quiet=True)
    return ok, test


SIGMAS = (0.05, 0.3, 0.8)
GAMMAS = (1.6, 2.0, 4.0, 30.0)
THETAS = (0.0, 45.0, 80.0, 89.0)
GRID = [(s, g, t, v) for s in SIGMAS for g in GAMMAS for t in THETAS for v in (True, False)]


@pytest.mark.slow
@pytest.mark.parametrize('sigma,gamma,theta,visible', GRID)
def test_chi2_std_grid(sigma, gamma, theta, visible):
    ok, test = chi2(make('std', sigma, gamma), theta, 30.0, visible, gamma, sigma, test_count=len(GRID))
    assert ok, test.messages


@pytest.mark.parametrize('sigma,gamma,theta,visible,prepared', [
    (0.3, 1.6, 45.0, True, True), (0.05, 30.0, 80.0, True, True), (0.8, 4.0, 89.0, True, True),
    (0.3, 1.6, 0.0, False, True), (0.3, 4.0, 80.0, True, False)])
def test_chi2_std_quick(sigma, gamma, theta, visible, prepared):
    ok, test = chi2(make('std', sigma, gamma, prepared), theta, 0.0, visible, gamma, sigma)
    assert ok, test.messages


@pytest.mark.parametrize('visible', [True, False])
@pytest.mark.parametrize('theta', [30.0, 80.0])
def test_chi2_std_anisotropic(visible, theta):
    ok, test = chi2(make('std', (0.15, 0.6), 3.0), theta, 35.0, visible, 3.0, math.sqrt(0.15 * 0.6))
    assert ok, test.messages


@pytest.mark.parametrize('kind', ['ggx', 'beckmann'])
@pytest.mark.parametrize('theta', [0.0, 45.0, 80.0, 89.0])
@pytest.mark.parametrize('visible', [True, False])
def test_chi2_ggx_beckmann(kind, theta, visible):
    gamma = 2.0 if kind == 'ggx' else 1e9
    ok, test = chi2(make(kind, 0.3, gamma), theta, 10.0, visible, gamma, 0.3, test_count=16)
    assert ok, test.messages


def test_harness_limit_reference():
    """The log-slope domain passes Mitsuba's own GGX at α = 0.05 (SphericalDomain does not)."""
    md = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, 0.05, sample_visible=True)
    wi = mi.Vector3f(math.sin(0.7), 0, math.cos(0.7))
    dom = LogSlopeDomain(0.05, 1.0)
    test = mi.chi2.ChiSquareTest(domain=dom, sample_func=lambda s: md.sample(wi, mi.Point2f(s.x, s.y))[0],
                                 pdf_func=lambda m: md.pdf(wi, m) * dom.jacobian(m),
                                 sample_dim=2, ires=16, res=101)
    assert test.run(0.01, quiet=True), test.messages


@pytest.mark.parametrize('T', [F32, pytest.param(F64, marks=pytest.mark.slow)], ids=['float32', 'float64'])
@pytest.mark.parametrize('kind,sigma,gamma', [('std', 0.3, 1.6), ('std', 0.05, 30.0), ('std', (0.1, 0.5), 4.0),
                                              ('ggx', 0.2, 2.0), ('beckmann', 0.4, 0.0)])
def test_returned_pdf_matches_pdf(T, kind, sigma, gamma):
    rng = np.random.default_rng(11)
    n = 50000
    c = 10 ** rng.uniform(-3, 0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - c * c)
    wi = T.Array3f(T.Float(s * np.cos(phi)), T.Float(s * np.sin(phi)), T.Float(c))
    u = T.Array2f(T.Float(rng.random(n)), T.Float(rng.random(n)))
    d = STD(sigma, gamma) if kind == 'std' else (GGX if kind == 'ggx' else Beckmann)(sigma)
    for vis in (True, False):
        m, p = d.sample(wi, u, vis)
        p2 = d.pdf(wi, m, vis)
        a, b = np.array(p, dtype=np.float64), np.array(p2, dtype=np.float64)
        assert np.all(np.isfinite(a)) and np.all(a >= 0)
        assert np.allclose(a, b, rtol=1e-12 if T.double else 1e-5, atol=0)
        mz = np.array(m.z)
        assert np.all(mz > 0)
        if vis:   # visible normals face wi
            assert np.all(np.array(dr.dot(wi, m)) > -1e-6)


def test_sampling_deterministic():
    d = STD(0.3, 1.6)
    wi = mi.Vector3f(0.6, 0, 0.8)
    u = mi.Point2f(mi.Float([0.1, 0.5, 0.9]), mi.Float([0.3, 0.7, 0.2]))
    a = np.array(d.sample(wi, u, True)[0])
    b = np.array(d.sample(wi, u, True)[0])
    assert np.array_equal(a, b)


# ----------------------------------------------------------------- table-started sampler
def _wi_grid(T, n, rng):
    c = 10 ** rng.uniform(-3, 0, n)
    c = np.where(rng.random(n) < 0.1, -c, c)          # some directions below the horizon
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - c * c)
    return T.Array3f(T.Float(s * np.cos(phi)), T.Float(s * np.sin(phi)), T.Float(c))


class _NewtonSTD(STD):
    """An STD sampled by Newton's method from the generic starts even where its shape has
    sampling tables (the residuals are those of the prepared shape)."""

    def _tables(self, t):
        return None


@pytest.mark.parametrize(*tiered('gamma', [1.6, 2.0, 4.0, 30.0, 200.0, 1000.0], fast=[1.6]))
def test_table_sampler_matches_reference(gamma):
    """float32 visible sampling from the tables of one γ (STD.prepare_sampling) agrees with the
    Newton reference from generic starts (with the same residuals) and with the float64 sampler, to
    the tolerance of test_fast_visible_sampling_matches_float64; its pdf is pdf(wi, m)."""
    rng = np.random.default_rng(21)
    n = 20000
    wi = _wi_grid(F32, n, rng)
    u = rng.random((2, n)).astype(np.float32)
    U = F32.Array2f(F32.Float(u[0]), F32.Float(u[1]))
    d = STD(0.3, F32.Float(gamma))
    assert d.prepare_sampling()
    m, p = d.sample(wi, U, True)
    d_ref = _NewtonSTD(0.3, d.shape)
    m_ref = np.array(d_ref.sample(wi, U, True)[0], dtype=np.float64)
    wi64 = F64.Array3f(*(F64.Float(np.array(c, dtype=np.float64)) for c in wi))
    m64 = np.array(STD(0.3, F64.Float(gamma)).sample(wi64, F64.Array2f(*u.astype(np.float64)), True)[0])
    a = np.array(m, dtype=np.float64)
    up = np.array(wi.z) > 0
    assert np.all(np.isfinite(a))
    # γ > 30: the float32 continued fraction's own error (2.6e-3 at γ = 1000, std.py) dominates
    tol = 3e-4 if gamma <= 30 else 3e-3
    assert np.max(np.linalg.norm(a - m64, axis=0)[up]) < tol
    assert np.max(np.linalg.norm(a - m_ref, axis=0)[up]) < tol
    # below the horizon: the CDF is resolved less well by both samplers; same normals
    assert np.quantile(np.linalg.norm(a - m64, axis=0)[~up], 0.99) < 1e-3
    pa, pb = np.array(p, dtype=np.float64), np.array(d.pdf(wi, m, True), dtype=np.float64)
    rel = np.where(pb > 0, np.abs(pa / np.where(pb > 0, pb, 1) - 1), 0)
    assert np.all(np.isfinite(pa)) and np.all((pa > 0) == (pb > 0))
    assert rel[up].max() < 1e-5
    # below the horizon σ_t(wi) = A(wi) is small and computed from differently scaled inputs
    # (sample: unit-roughness direction; pdf: wi), so only where it is a normal float32
    normal = ~up & (np.array(d.projected_area(wi)) > 1e-30)
    assert rel[normal].max() < 1e-4


@pytest.mark.parametrize('gamma,xi_tol,rms_tol', [(1.6, 4e-4, 1e-4), (4.0, 2e-5, 3e-5),
                                                   (30.0, 3e-5, 3e-5), (200.0, 5e-5, 3e-5)])
def test_table_first_slope_and_its_density(gamma, xi_tol, rms_tol):
    """The first visible slope of float32 sampling with one γ (the per-γ bicubic table, no
    Newton step) against the float64 safeguarded Newton inversion of the exact CDF: ξ, and the
    sampled density dξ/dp as a central difference over p ± 0.05 (p = logit u₁), on directions
    uniform on the upper hemisphere (σ = 0.3) and u₁ uniform in [1e-7, 1 − 1e-5].  Measured
    (benchmarks/study_table_only_first_slope.py): ξ within 1.5e-4 / 8e-7 / 8e-6 / 1.3e-5, density
    rms 3e-5 / 9e-6 / 9e-6 / 9e-6 at γ = 1.6 / 4 / 30 / 200; the bilinear start plus one
    float32 Newton step that this replaced failed it (ξ 1.3e-3 / 1.9e-3 / 8.8e-4, density rms
    5e-4, max 17 %)."""
    from ilstd.distributions.std._sampling_tables import solve_first_slopes
    rng = np.random.default_rng(11)
    n, h = 20000, 0.05
    cos = rng.uniform(0, 1, n)
    mu = np.minimum(cos / (0.3 * np.maximum(np.sqrt(1 - cos ** 2), 1e-12)), 1e4)
    mu = mu.astype(np.float32).astype(np.float64)
    p0 = -np.log(1 / rng.uniform(1e-7, 1 - 1e-5, n) - 1)
    us = [(1 / (1 + np.exp(-(p0 + k * h)))).astype(np.float32).astype(np.float64) for k in (-1, 0, 1)]
    d = STD(1.0, F32.Float(gamma))
    assert d.prepare_sampling()
    cs, ss = F32.Float(mu / np.sqrt(1 + mu * mu)), F32.Float(1 / np.sqrt(1 + mu * mu))
    got = [np.arcsinh(np.array(d._sample_visible_slopes(cs, ss, F32.Float(u), F32.Float(0.5))[0],
                               dtype=np.float64)) for u in us]
    ref = [np.array(solve_first_slopes(F64.Float(gamma), mu, np.log(u / (1 - u)), F32.Float))
           for u in us]
    keep = (np.abs(ref[0]) < 34) & (np.abs(ref[2]) < 34)     # |x̃| < 3e14: off the horizon
    err = np.abs(got[1] - ref[1])[keep]
    dens = ((got[2] - got[0]) / (ref[2] - ref[0]) - 1)[keep]
    assert err.max() < xi_tol, err.max()
    assert np.sqrt(np.mean(dens ** 2)) < rms_tol, np.sqrt(np.mean(dens ** 2))
    assert np.abs(dens).max() < 3e-3, np.abs(dens).max()


@pytest.mark.parametrize('which', ['shared', 'per-gamma'])
@pytest.mark.parametrize('gamma', [1.5001, 1.6, 2.0, 4.0, 30.0, 200.0, 999.0])
def test_table_t_quantile_density(gamma, which, shared_tables):
    """The density of the table-sampled conditional slope is the Student-t density that
    ``pdf`` assumes: ``dq/dz`` of the interpolated quantile (forward-mode AD through the
    table map), against scipy's t density at the returned ``z``; and the tail probability
    at ``z`` is ``q``.  (Bilinear interpolation failed this: a 0.5 % saw-tooth in the density
    and a 1e-3 tail bias; the bicubic leaves float32 noise, amplified by ν in the far tail.)
    Both the shared tables (ζ/λ over (1/ν, λ)) and a distribution's own cut (z/λ over λ)."""
    from scipy import stats
    from ilstd.distributions.std._sampling_tables import ShapeTables
    if which == 'shared':
        tab = shared_tables
    else:
        d = STD(0.3, F32.Float(gamma))
        assert d.prepare_sampling()
        tab = d._tables(F32.Float)
        assert isinstance(tab, ShapeTables)
    nu = 2 * gamma - 1
    qn = np.concatenate([np.geomspace(1e-7, 1e-3, 4000), np.linspace(1e-3, 0.4999, 8000)])
    q = F32.Float(qn)
    dr.enable_grad(q)
    z = tab.t_quantile(nu, q)
    dr.forward_from(q)
    zn = np.array(dr.detach(z), dtype=np.float64)
    ratio = np.abs(1 / (np.array(dr.grad(z), dtype=np.float64) * stats.t.pdf(zn, nu))) - 1
    tail = qn < 1e-3
    assert np.max(np.abs(ratio[~tail])) < 5e-4
    assert np.sqrt(np.mean(ratio[tail] ** 2)) < 4e-4
    assert np.max(np.abs(ratio[tail])) < 2e-3
    assert np.max(np.abs(stats.t.sf(zn, nu) / qn - 1)) < 5e-5


def test_prepare_sampling_builds_the_tables_explicitly():
    """A float32 STD of one γ gets its sampling tables from ``prepare_sampling`` only, not at
    construction (eval-only users, e.g. fits, do not pay for them) nor by sampling; a loop
    after ``prepare_sampling`` samples exactly as outside it, and the Newton fallback (before
    the build) is within the tolerance of the float64 sampler."""
    Float = mi.Float
    d = STD(opaque(0.3), opaque(3.3))
    assert not d.shape.sampling_prepared
    assert not STD(0.3, F64.Float(3.3)).prepare_sampling()
    rng = np.random.default_rng(8)
    n = 2048
    wi = _wi_grid(F32, n, rng)
    wi = mi.Vector3f(wi.x, wi.y, wi.z)
    u = mi.Point2f(Float(rng.random(n)), Float(rng.random(n)))

    def in_loop():
        def body(i, out):
            return i + 1, d.sample(wi, u, True)[0]
        return np.array(dr.while_loop((dr.zeros(mi.UInt32, n), dr.zeros(mi.Vector3f, n)),
                                      lambda i, out: i < 1, body)[1])

    fallback = in_loop()                             # traced before the build: Newton
    fallback_outside = np.array(d.sample(wi, u, True)[0])
    assert not d.shape.sampling_prepared              # sampling builds nothing
    assert np.allclose(fallback, fallback_outside, atol=1e-6)
    assert d.prepare_sampling() and d.shape.sampling_prepared
    fine_loop, outside = in_loop(), np.array(d.sample(wi, u, True)[0])
    assert np.allclose(fine_loop, outside, atol=1e-6)
    up = np.array(wi.z) > 0
    assert np.max(np.linalg.norm(fallback - outside, axis=0)[up]) < 3e-3
    assert not np.array_equal(fallback, outside)
    # inside a symbolic scope prepare_sampling builds nothing (and raises nothing)
    d2, built = STD(opaque(0.3), opaque(3.7)), []
    dr.while_loop((dr.zeros(mi.UInt32, 1),), lambda i: i < 1,
                  lambda i: (built.append(d2.prepare_sampling()), i + 1)[1:])
    assert built == [False] and not d2.shape.sampling_prepared


def test_table_sampler_in_symbolic_scope(shared_tables):
    """Inside a symbolic loop the prepared tables are used (same samples as outside); without
    them the sampler falls back to the Newton reference (no table built, no error).  A shape of
    per-lane γ with the shared tables samples the same inside a loop as outside, within the
    fallback's tolerance of the Newton reference.  Tables are built outside symbolic scopes
    only, and used with their own float type only."""
    from ilstd.distributions.std._sampling_tables import ShapeTables
    Float, UInt = mi.Float, mi.UInt32
    rng = np.random.default_rng(5)
    n = 4096
    wi = _wi_grid(F32, n, rng)
    wi = mi.Vector3f(wi.x, wi.y, wi.z)
    u = mi.Point2f(Float(rng.random(n)), Float(rng.random(n)))
    d = STD(opaque(0.3), opaque(2.5))
    assert d.prepare_sampling()

    def in_loop():
        i = dr.zeros(UInt, n)
        out = dr.zeros(mi.Vector3f, n)

        def body(i, out):
            m, _ = d.sample(wi, u, True)
            return i + 1, m
        _, out = dr.while_loop((i, out), lambda i, out: i < 1, body)
        return np.array(out)

    outside = np.array(d.sample(wi, u, True)[0])
    assert np.allclose(in_loop(), outside, atol=1e-6)
    assert isinstance(d._tables(Float), ShapeTables)               # γ = 2.5's own, kept
    d = STD(opaque(0.3), opaque(2.5))      # a new object: no tables
    loop_ref = in_loop()
    assert not d.shape.sampling_prepared and d._tables(Float) is None
    ref = np.array(d.sample(wi, u, True)[0])
    assert np.allclose(loop_ref, ref, atol=1e-6)
    # per-lane γ with the shared tables: the coarse start and one Newton step
    d = STD(opaque(0.3), STDShape(Float(np.full(n, 2.5)), tables=shared_tables))
    assert d._tables(Float) is shared_tables
    coarse = np.array(d.sample(wi, u, True)[0])
    assert np.allclose(in_loop(), coarse, atol=1e-6)
    up = np.array(wi.z) > 0
    assert np.max(np.linalg.norm(coarse - ref, axis=0)[up]) < 3e-3
    with pytest.raises(RuntimeError):            # (re-raised by dr.while_loop)
        dr.while_loop((dr.zeros(UInt, 1),), lambda i: i < 1,
                      lambda i: (SamplingTables(Float), i + 1)[1:])
    with pytest.raises(TypeError):
        STDShape(F64.Float(2.5), tables=shared_tables)
    with pytest.raises(TypeError):
        SamplingTables(F64.Float)
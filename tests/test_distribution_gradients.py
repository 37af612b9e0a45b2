"""Gradients of D, Λ, G1, pdf and sample() with respect to σ and γ (float64).

Forward (dr.forward) and reverse (dr.backward) mode against Richardson-extrapolated
central differences (relative step 1e-3, see :func:`fd`); tolerance 1e-5 relative (with a floor of 1e-5 of
the largest derivative of the batch, where a derivative crosses zero).
:func:`test_lambda_fit_gradients` checks the float32 Chebyshev-fit Λ (std/_lambda_fit.py) the
same way against the float64 reference (tolerance 1e-3).
:func:`test_float32_reverse_mode_at_render_scale_adjoints` checks every float32 kernel's
reverse mode with the tiny adjoints of a render against float64.
"""
import drjit as dr
import numpy as np
import pytest

from conftest import F32, F64, tiered
from ilstd.distributions import STD

T = F64


def vec(v):
    return T.Array3f(T.Float(v[0]), T.Float(v[1]), T.Float(v[2]))


def dirs(n, rng, min_cos=0.05):
    c = rng.uniform(min_cos, 1, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - c * c)
    return np.stack([s * np.cos(phi), s * np.sin(phi), c])


N = 64
rng = np.random.default_rng(21)
WI, WO = dirs(N, rng), dirs(N, rng)
H = WI + WO
H /= np.linalg.norm(H, axis=0)
U = rng.uniform(0.02, 0.98, (2, N))

#: each quantity of a distribution ``d``; ``v`` makes the direction arrays (float64 by default)
QUANTITIES = {
    'D': lambda d, v=vec: d.eval(v(H)),
    'lambda': lambda d, v=vec: d.smith_lambda(v(WI)),
    'G1': lambda d, v=vec: d.smith_g1(v(WI), v(H)),
    'G': lambda d, v=vec: d.G(v(WI), v(WO), v(H)),
    'pdf_vis': lambda d, v=vec: d.pdf(v(WI), v(H), True),
    'pdf': lambda d, v=vec: d.pdf(v(WI), v(H), False),
}


def build(sigma, gamma, which, value):
    s = T.Float(np.full(N, sigma))
    g = T.Float(np.full(N, gamma))
    p = s if which == 'sigma' else g
    if value is not None:
        p = T.Float(value)
    return (p, g) if which == 'sigma' else (s, p)


def fd(f, sigma, gamma, which):
    """Central differences with one Richardson step: (4 D(h/2) − D(h)) / 3, error O(h⁴).

    A plain central difference with a tiny step (1e-6 relative) is dominated by
    rounding where the value is ≈ 1 and its derivative small (G, G1 at σ = 0.1,
    γ = 4 or σ = 0.8, γ = 30: ~1e-16/1e-7 absolute, 1e-4 relative); with
    h = 1e-3 x₀ and extrapolation both truncation and rounding stay below 1e-8.
    """
    x0 = sigma if which == 'sigma' else gamma

    def central(h):
        vals = []
        for x in (x0 + h, x0 - h):
            s, g = (x, gamma) if which == 'sigma' else (sigma, x)
            vals.append(np.array(f(STD(T.Float(np.full(N, s)), T.Float(np.full(N, g)))), dtype=np.float64))
        return (vals[0] - vals[1]) / (2 * h)

    h = 1e-3 * x0
    return (4 * central(h / 2) - central(h)) / 3


def check(ad, ref, tol=1e-5):
    ad, ref = np.asarray(ad, np.float64), np.asarray(ref, np.float64)
    scale = np.maximum(np.abs(ref), 1e-5 * np.abs(ref).max() + 1e-300)
    err = np.abs(ad - ref) / scale
    assert err.max() < tol, (err.max(), ad[np.argmax(err)], ref[np.argmax(err)])


@pytest.mark.parametrize(*tiered('sigma,gamma', [(0.3, 1.6), (0.1, 4.0), (0.8, 30.0), (0.5, 2.0)],
                                  fast=[(0.3, 1.6), (0.8, 30.0)]))
@pytest.mark.parametrize('which', ['sigma', 'gamma'])
@pytest.mark.parametrize('qty', sorted(QUANTITIES))
@pytest.mark.parametrize('mode', ['forward', 'backward'])
def test_parameter_gradients(sigma, gamma, which, qty, mode):
    f = QUANTITIES[qty]
    ref = fd(f, sigma, gamma, which)
    s = T.Float(np.full(N, sigma))
    g = T.Float(np.full(N, gamma))
    p = s if which == 'sigma' else g
    dr.enable_grad(p)
    out = f(STD(s, g))
    if mode == 'forward':
        dr.forward(p)
        ad = dr.grad(out)
    else:
        dr.backward(dr.sum(out))      # per-lane parameters: the gradient is per lane
        ad = dr.grad(p)
    check(np.array(ad), ref)


@pytest.mark.parametrize('sigma,gamma', [(0.3, 1.6), (0.2, 4.0), ((0.2, 0.5), 8.0)])
@pytest.mark.parametrize('visible', [pytest.param(True, marks=pytest.mark.slow), False])
@pytest.mark.parametrize('which', ['sigma', 'gamma'])
def test_sample_gradients(sigma, gamma, visible, which):
    """d m / dθ of sample() (reparameterisation) against central differences of the sampled m."""
    wi = vec(WI)
    u = T.Array2f(T.Float(U[0]), T.Float(U[1]))
    aniso = isinstance(sigma, tuple)

    def make(sig_scale, gam):
        # per-lane arrays (not Python floats): one compiled kernel serves both FD points
        su, sv = sigma if aniso else (sigma, sigma)
        arr = lambda v: T.Float(np.full(N, v))
        return STD((arr(su * sig_scale), arr(sv * sig_scale)) if aniso else arr(su * sig_scale), arr(gam))

    x0 = 1.0 if which == 'sigma' else gamma
    h = 1e-6 * x0
    ms = []
    for x in (x0 + h, x0 - h):
        d = make(x, gamma) if which == 'sigma' else make(1.0, x)
        ms.append(np.array(d.sample(wi, u, visible)[0], dtype=np.float64))
    ref = (ms[0] - ms[1]) / (2 * h)
    p = T.Float(np.full(N, x0))
    dr.enable_grad(p)
    if which == 'sigma':
        d = STD((sigma[0] * p, sigma[1] * p) if aniso else sigma * p, T.Float(np.full(N, gamma)))
    else:
        d = STD((T.Float(np.full(N, sigma[0])), T.Float(np.full(N, sigma[1]))) if aniso
                else T.Float(np.full(N, sigma)), p)
    m, pdf = d.sample(wi, u, visible)
    # pdf depends on m, so m is an interior node of the AD graph: plain dr.forward(p)
    # (ADFlag.Default includes ClearInterior) would zero its gradient.  Keep it.
    dr.forward(p, flags=dr.ADFlag.ClearEdges)
    ad = np.array(dr.grad(m), dtype=np.float64)
    scale = np.maximum(np.abs(ref), 1e-5 * np.abs(ref).max())
    assert (np.abs(ad - ref) / scale).max() < 1e-4


# ------------------------------------------------------------ float32 Λ fit (std/_lambda_fit.py)

N32 = 200
_rng32 = np.random.default_rng(3)
_C32 = np.concatenate([_rng32.uniform(0.0, 1, N32 - 3), [1e-7, 0.0, 1.0]])
_P32 = _rng32.uniform(0, 2 * np.pi, N32)
_S32 = np.sqrt(1 - _C32 * _C32)
#: directions down to grazing (cos θ = 1e-7 and 0) and normal incidence, as float32 values
W32 = np.stack([_S32 * np.cos(_P32), _S32 * np.sin(_P32), _C32]).astype(np.float32).astype(np.float64)
WEIGHTS32 = _rng32.uniform(0, 1, N32)


def _area64(sigma, gamma):
    d = STD(F64.Float(sigma), F64.Float(gamma))
    return np.array(d.projected_area(F64.Array3f(*[F64.Float(x) for x in W32])))


def _fd64(sigma, gamma, which):
    """Richardson-extrapolated central differences of the float64 reference (width-1 σ, γ)."""
    x0 = sigma if which == 'sigma' else gamma
    h = 1e-3 * x0 if which == 'sigma' else min(1e-3 * x0, 0.02 * (x0 - 1.5))
    f = (lambda x: _area64(x, gamma)) if which == 'sigma' else (lambda x: _area64(sigma, x))
    central = lambda h: (f(x0 + h) - f(x0 - h)) / (2 * h)
    return (4 * central(h / 2) - central(h)) / 3


@pytest.mark.parametrize(*tiered('sigma,gamma', [(0.3, 1.6), (0.5, 2.0), (0.1, 4.0), (0.8, 30.0), (0.5, 200.0),
                                                  (0.5, 1000.0), (2.0, 1000.0), (1e-4, 1.5 + 1e-6), (0.3, 1.5 + 1e-6)],
                                  fast=[(0.3, 1.6), (2.0, 1000.0), (1e-4, 1.5 + 1e-6)]))
@pytest.mark.parametrize('which', ['sigma', 'gamma'])
@pytest.mark.parametrize('mode', ['forward', 'backward'])
def test_lambda_fit_gradients(sigma, gamma, which, mode):
    """d(cos θ + A)/dσ, /dγ of the float32 Chebyshev-fit Λ (width-1 σ and γ, the fit's case)
    against central differences of the float64 reference; forward per lane, reverse of a
    weighted sum.  Measured: ≤ 1e-5 (σ), ≤ 2e-4 (γ = 1000), against 0.2–1.4 for d/dγ of the
    continued-fraction path at γ = 1000 (float32 cancellation; the fit's w has its
    derivative written cancellation-free)."""
    sigma, gamma = float(np.float32(sigma)), float(np.float32(gamma))
    ref = _fd64(sigma, gamma, which)
    s, g = F32.Float(sigma), F32.Float(gamma)
    p = s if which == 'sigma' else g
    dr.enable_grad(p)
    d = STD(s, g)
    assert d.shape._lambda_fit is not None
    out = d.projected_area(F32.Array3f(*[F32.Float(x) for x in W32]))
    if mode == 'forward':
        dr.forward(p)
        ad = np.array(dr.grad(out), dtype=np.float64)
        assert np.all(np.isfinite(ad))
        scale = np.maximum(np.abs(ref), 1e-3 * np.abs(ref).max())
        assert (np.abs(ad - ref) / scale).max() < 1e-3
    else:
        dr.backward(dr.sum(out * F32.Float(WEIGHTS32)))
        ad = float(np.array(dr.grad(p))[0])
        assert abs(ad / np.sum(WEIGHTS32 * ref) - 1) < 1e-3


#: a render's adjoints: d(mean pixel)/d(sample value) ~ 1/(pixels · spp), here far smaller
ADJOINT = 2.0 ** -60


@pytest.mark.parametrize(*tiered('sigma,gamma', [(0.3, 1.8), (0.05, 4.0), ((0.2, 0.6), 30.0)], fast=[(0.3, 1.8)]))
@pytest.mark.parametrize(*tiered('qty,which', [(q, w) for q in sorted(QUANTITIES) + ['sample_vis', 'sample']
                                               for w in ('sigma', 'gamma')],
                                  fast=[(q, w) for q in sorted(QUANTITIES) + ['sample_vis', 'sample']
                                        for w in ('sigma', 'gamma') if (q, w) != ('sample_vis', 'gamma')]))
def test_float32_reverse_mode_at_render_scale_adjoints(sigma, gamma, which, qty):
    """float32 ``dr.backward`` of ``ADJOINT · Σ out`` with width-1 σ, γ (as in a scene; the
    fast float32 kernels and the Λ fit), divided by ``ADJOINT``, against the float64
    derivative of ``Σ out`` (forward mode), within 1e-3 of the largest one.

    An intermediate scaled up to keep it a normal float32 (the fast eval's ``2¹²⁰ x``) has an
    adjoint scaled down by as much, which flushes to zero below 2⁻¹²⁶: this caught a 13 %
    error in a rendered d/dσ that the unit-adjoint tests above did not see."""
    aniso = isinstance(sigma, tuple)

    def quantity(t, s, g):
        v = lambda a: t.Array3f(t.Float(a[0]), t.Float(a[1]), t.Float(a[2]))
        d = STD(tuple(s) if aniso else s[0], g)
        if qty.startswith('sample'):
            u = t.Array2f(t.Float(U[0]), t.Float(U[1]))
            return dr.sum(d.sample(v(WI), u, qty == 'sample_vis')[0])
        return QUANTITIES[qty](d, v)

    def params(t):
        s = [t.Float(x) for x in (sigma if aniso else (sigma,))]
        g = t.Float(gamma)
        p = s if which == 'sigma' else [g]
        for x in p:
            dr.enable_grad(x)
        return s, g, p

    # float64 forward mode (one parameter at a time) as the reference: its reverse mode with
    # width-1 γ reduces the adjoint of every broadcast use of γ in a kernel of its own
    # (80 kernels for the anisotropic visible sample, a minute of compilation)
    ref = []
    for k in range(2 if aniso and which == 'sigma' else 1):
        s, g, p = params(F64)
        o = quantity(F64, s, g)
        dr.forward(p[k], flags=dr.ADFlag.ClearEdges)
        ref.append(float(np.sum(np.array(dr.grad(o), dtype=np.float64))))
    ref = np.array(ref)
    s, g, p = params(F32)
    dr.backward(dr.sum(quantity(F32, s, g)) * ADJOINT)
    got = np.array([dr.grad(x)[0] for x in p], dtype=np.float64) / ADJOINT
    scale = np.abs(ref).max() + 1e-30
    assert np.all(np.isfinite(got))
    assert np.max(np.abs(got - ref)) < 1e-3 * scale + 1e-6, (got, ref)

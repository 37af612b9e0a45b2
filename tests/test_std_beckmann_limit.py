"""STD at γ = ∞ and at huge finite γ against the Beckmann class: every kernel, float32 and
float64, values and derivatives (docs/theory/std.md#the-beckmann-limit)."""
import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from conftest import F32, F64
from ilstd.distributions import STD, Beckmann
from ilstd.distributions.std import GAMMA_BECKMANN

GAMMAS = [math.inf, 1e7, 1e9, 1e12, 1e14, 1e30]
SIGMA = 0.3


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    dr.set_thread_count(1)


def _dirs(T, n, rng, min_cos=0.05):
    c = rng.uniform(min_cos, 1, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - c * c)
    return T.Array3f(T.Float(s * np.cos(phi)), T.Float(s * np.sin(phi)), T.Float(c))


def _all(d, T, wi, wo, m, u):
    """Every kernel of the distribution, as float64 NumPy arrays."""
    mv, pv = d.sample(wi, u, True)
    mn, pn = d.sample(wi, u, False)
    out = {"D": d.eval(m), "lambda": d.smith_lambda(wi), "G1": d.smith_g1(wi, m),
           "G": d.G(wi, wo, m), "Gsep": d.G(wi, wo, m, correlated=False),
           "area": d.projected_area(wi), "area_below": d.projected_area(T.Array3f(wi.x, wi.y, -wi.z)),
           "pdf_vis": d.pdf(wi, m, True), "pdf": d.pdf(wi, m, False),
           "sample_vis_x": mv.x, "sample_vis_z": mv.z, "sample_vis_pdf": pv,
           "sample_x": mn.x, "sample_z": mn.z, "sample_pdf": pn}
    return {k: np.array(v, dtype=np.float64) for k, v in out.items()}


def _tolerance(T, gamma, key):
    """Rounding of the kernels (the Newton inversions of sampling: their convergence) plus the
    1/γ distance of STD(γ) from Beckmann, ``~μ⁴/(2γ)`` relative on the directions of the test
    (μ = cot θ/σ ≤ 4 where the quantities are compared)."""
    if key.startswith("sample"):
        rounding = 1e-9 if T.double else 2e-4
    else:
        rounding = 1e-11 if T.double else 3e-5
    return rounding + 200.0 / gamma


@pytest.mark.parametrize("T", [F32, F64], ids=["float32", "float64"])
def test_all_kernels_match_beckmann(T):
    rng = np.random.default_rng(11)
    n = 4000
    wi, wo, m = (_dirs(T, n, rng) for _ in range(3))
    u = T.Array2f(T.Float(rng.uniform(0.02, 0.98, n)), T.Float(rng.uniform(0, 1, n)))
    ref = _all(Beckmann(T.Float(SIGMA)), T, wi, wo, m, u)
    mu = np.array(wi.z, dtype=np.float64) / (SIGMA * np.sqrt(1 - np.array(wi.z, dtype=np.float64) ** 2))
    d_peak = np.array(Beckmann(SIGMA).eval(F64.Array3f(0, 0, 1)))[0]
    for gamma in GAMMAS:
        got = _all(STD(dr.opaque(T.Float, SIGMA), dr.opaque(T.Float, gamma)), T, wi, wo, m, u)
        for k, b in ref.items():
            tol = _tolerance(T, gamma, k)
            a = got[k]
            assert np.all(np.isfinite(a)), (gamma, k)
            if k == "lambda":
                sel = (b > 1e-6) & (mu < 4)
            elif k in ("D", "pdf", "pdf_vis", "sample_vis_pdf", "sample_pdf"):
                sel = (b > 1e-4 * d_peak) & (mu < 4)
            else:
                sel = mu < 4
            err = np.abs(a[sel] - b[sel]) / np.maximum(np.abs(b[sel]), 1e-3)
            assert err.max() < tol, (gamma, k, err.max(), tol)


@pytest.mark.parametrize("T", [F32, F64], ids=["float32", "float64"])
def test_gamma_above_the_switch_is_exactly_beckmann_limit(T):
    """Above :data:`GAMMA_BECKMANN` every kernel returns the values of γ = ∞, bit for bit."""
    rng = np.random.default_rng(12)
    wi, wo, m = (_dirs(T, 500, rng) for _ in range(3))
    u = T.Array2f(T.Float(rng.uniform(0, 1, 500)), T.Float(rng.uniform(0, 1, 500)))
    g_b = GAMMA_BECKMANN[T.double]
    inf = _all(STD(dr.opaque(T.Float, SIGMA), dr.opaque(T.Float, math.inf)), T, wi, wo, m, u)
    for gamma in (g_b, 10 * g_b, 1e30):
        got = _all(STD(dr.opaque(T.Float, SIGMA), dr.opaque(T.Float, gamma)), T, wi, wo, m, u)
        for k in inf:
            np.testing.assert_array_equal(got[k], inf[k], err_msg=f"{gamma} {k}")


def test_smith_lambda_grazing_example():
    """σ = 0.3, v = normalize(0.9, 0, 0.1): Beckmann's Λ = 0.363811 for every huge γ."""
    for T in (F32, F64):
        v = dr.normalize(T.Array3f(0.9, 0, 0.1))
        ref = np.array(Beckmann(T.Float(SIGMA)).smith_lambda(v), dtype=np.float64)[0]
        for gamma in (1e6, 1e8, 1e9, 1e12, 1e14, 1e30, math.inf):
            lam = np.array(STD(T.Float(SIGMA), T.Float(gamma)).smith_lambda(v), dtype=np.float64)[0]
            assert abs(lam / ref - 1) < (2e-6 if not T.double else 1e-10 + 10 / gamma), (T.name, gamma, lam)


GRAD_CASES = [(F32, g) for g in (1e4, 1e7, 1e9, 1e12, 1e30, math.inf)] + \
    [(F64, g) for g in (1e7, 1e12, math.inf)]


@pytest.mark.parametrize("T,gamma", GRAD_CASES, ids=[f"{T.name}-{g:g}" for T, g in GRAD_CASES])
def test_gradients_finite(T, gamma):
    """∂/∂γ and ∂/∂σ of every kernel are finite at any γ; from GAMMA_BECKMANN on (γ = ∞
    included) ∂/∂γ = 0 and ∂/∂σ is Beckmann's; ∂Λ/∂γ is the expansion's ``−A₁/γ²``."""
    rng = np.random.default_rng(13)
    n = 300
    wi, wo, m = (_dirs(T, n, rng) for _ in range(3))
    u = T.Array2f(T.Float(rng.uniform(0.02, 0.98, n)), T.Float(rng.uniform(0, 1, n)))

    def grads(make, what):
        sigma, g = dr.opaque(T.Float, SIGMA), dr.opaque(T.Float, gamma)
        dr.enable_grad(sigma, g)
        d = make(sigma, g)
        if what == "lambda":
            total = dr.sum(d.smith_lambda(wi))
        else:
            mv, pv = d.sample(wi, u, True)
            mn, pn = d.sample(wi, u, False)
            total = dr.sum(d.eval(m) + d.smith_lambda(wi) + d.smith_g1(wi, m) + d.G(wi, wo, m)
                           + d.pdf(wi, m, True) + 1e-2 * (pv + pn) + mv.x + mv.z + mn.x)
        dr.backward(total)
        return float(dr.grad(sigma)[0]), float(dr.grad(g)[0])

    gs, gg = grads(lambda s, g: STD(s, g), "all")
    assert math.isfinite(gs) and math.isfinite(gg), (gs, gg)
    if gamma >= GAMMA_BECKMANN[T.double]:
        assert gg == 0
        bs, _ = grads(lambda s, g: Beckmann(s), "all")
        assert abs(gs / bs - 1) < (1e-9 if T.double else 1e-4), (gs, bs)
    elif gamma <= 1e9:
        # ∂/∂ log γ of quantities within O(1/γ) of Beckmann's: O(1/γ) (float32 rounding of
        # the derivative chains: ~1e-14 absolute, docs/accuracy.md)
        assert abs(gg) * gamma < 1e4 * n / gamma + 1e-13 * gamma * n, gg
    # Λ = Λ_B + Λ₁/(γ − 1): ∂Λ/∂γ = −Λ₁/(γ − 1)², Λ₁ from the finite difference γ ↔ ∞
    _, gl = grads(lambda s, g: STD(s, g), "lambda")
    if gamma < GAMMA_BECKMANN[T.double]:
        lam = lambda g: float(dr.sum(STD(dr.opaque(T.Float, SIGMA), dr.opaque(T.Float, g))
                                     .smith_lambda(dr.detach(wi)))[0])
        lam1 = (lam(1e4) - lam(math.inf)) * (1e4 - 1)
        np.testing.assert_allclose(gl, -lam1 / (gamma - 1) ** 2, rtol=2e-2 if not T.double else 1e-3)


def test_plugin_accepts_gamma_inf():
    import ilstd
    ilstd.register()
    rng = np.random.default_rng(14)
    wi = _dirs(F32, 200, rng, 0.1)
    wo = _dirs(F32, 200, rng, 0.1)
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(wi)
    ctx = mi.BSDFContext()
    vals = {}
    for gamma in (math.inf, 1e13, 1e7):
        b = mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": gamma, "ni": 1.5, "kd": 0.5})
        vals[gamma] = np.array(b.eval(ctx, si, mi.Vector3f(wo)), dtype=np.float64)
    assert np.all(np.isfinite(vals[math.inf])) and vals[math.inf].max() > 0
    np.testing.assert_allclose(vals[1e13], vals[math.inf], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(vals[1e7], vals[math.inf], rtol=1e-3, atol=1e-5)
    with pytest.raises((ValueError, RuntimeError), match="'gamma' must be a number or inf"):
        mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": float("nan")})

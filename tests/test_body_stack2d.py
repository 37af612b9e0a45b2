"""The σ × γ stack of the body term (σ and γ per lane at a uniform ni) against the
independent brute force of ``bsdf_reference``: values within 0.5 % per lane, derivatives
∂f_b/∂σ, ∂f_b/∂γ (per lane, reverse mode) and ∂f_b/∂ni (forward mode) within 1 % of central
differences of the reference (as elasticities ∂ log f_b/∂ log p: 1 %, or 0.01 where they
are below 1); reciprocity; the projected slices; and the plugin with σ and γ both textured
(body and ``multiscatter='compensate'``)."""
import math

import numpy as np
import pytest

import drjit as dr
import mitsuba as mi
from drjit.llvm.ad import Float

from test_body_stack import _directions, _eval, _ref_body, _vec, assert_elasticities_match
from ilstd.distributions import STD
from ilstd.il import InterfacedLambertian
from ilstd.il._body_stack2d import BodySigmaGammaStack
from ilstd.il._body_table import body_from_ratio

#: The small stack of the fast tier (4 × 4 slices), and the full ranges of the slow one.
SMALL = ("smith", 1.5, (0.28, 0.32), (2.4, 2.6))
FULL = [("smith", 1.5, (0.1, 0.6), (1.6, 4.0)), ("smith_separable", 1.0, (0.1, 0.6), (2.0, 30.0)),
        ("vcavity", 1.5, (0.1, 0.6), (1.6, 4.0))]
#: Largest θ of the test pairs: 87°; 85° with V-cavity masking, whose table is itself up to
#: 0.7 % off near (87°, 83°) at σ ≈ 0.6 (docs/accuracy.md#sigma-gamma-stack).
THETA_MAX = {"vcavity": 85.0}


@pytest.fixture(scope="module")
def stacks():
    cache = {}

    def get(gaf, ni, sigma_range, gamma_range, grad=False):
        key = (gaf, ni, sigma_range, gamma_range, grad)
        if key not in cache:
            n = dr.opaque(Float, ni)
            if grad:
                dr.enable_grad(n)
            cache[key] = (BodySigmaGammaStack(*sigma_range, *gamma_range, n, gaf), n)
        return cache[key]
    return get


def _lanes(rng, n, sigma_range, gamma_range):
    """σ log-uniform, γ − 3/2 log-uniform in the ranges (float32 values)."""
    s = np.exp(rng.uniform(*np.log(sigma_range), n))
    g = 1.5 + np.exp(rng.uniform(*np.log(np.asarray(gamma_range) - 1.5), n))
    return (np.asarray(s, np.float32).astype(np.float64), np.asarray(g, np.float32).astype(np.float64))


def _body(stack, wi, wo, sigma, gamma, ni, gaf):
    model = InterfacedLambertian(STD(sigma, gamma, validate=False), ni, 1.0, gaf=gaf, validate=False)
    return stack.integral(model, _vec(wi), _vec(wo))


def _pairs(rng, n, theta_max=87.0):
    """Direction pairs up to ``theta_max``, a third of them with both θ in 75°–``theta_max``."""
    lo = np.where(np.arange(n) % 3 == 0, 75.0, 0.0)
    th = np.radians(rng.uniform(lo[:, None], theta_max, (n, 2)))
    ph = rng.uniform(0, 2 * np.pi, (n, 2))
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    return d[:, 0], d[:, 1]


def _check_bruteforce(stack, ni_var, gaf, ni, sigma_range, gamma_range, n, seed):
    rng = np.random.default_rng(seed)
    wi, wo = _pairs(rng, n, THETA_MAX.get(gaf, 87.0))
    sigma, gamma = _lanes(rng, n, sigma_range, gamma_range)
    got = _body(stack, wi, wo, Float(sigma), Float(gamma), ni_var, gaf).numpy()
    ref = np.array([_ref_body(i, o, s, g, ni, gaf) for i, o, s, g in zip(wi, wo, sigma, gamma)])
    rel = np.abs(got / ref - 1)
    assert rel.max() < 5e-3, (rel.max(), np.argmax(rel), sigma[np.argmax(rel)], gamma[np.argmax(rel)])
    return rel


def test_sigma_gamma_stack_small_matches_bruteforce_per_lane(stacks):
    gaf, ni, sr, gr = SMALL
    stack, n = stacks(*SMALL)
    assert stack.projected > 0 and stack.built + stack.projected == stack.n_slices == 16
    _check_bruteforce(stack, n, gaf, ni, sr, gr, 16, 31)


@pytest.mark.slow
@pytest.mark.parametrize("gaf,ni,sigma_range,gamma_range", FULL)
def test_sigma_gamma_stack_matches_bruteforce_per_lane(stacks, gaf, ni, sigma_range, gamma_range):
    stack, n = stacks(gaf, ni, sigma_range, gamma_range)
    rel = _check_bruteforce(stack, n, gaf, ni, sigma_range, gamma_range, 45, 32)
    print(f"{gaf}: {stack.built} of {stack.n_slices} slices built; max {rel.max():.2e}")


def test_sigma_gamma_stack_is_reciprocal(stacks):
    gaf, ni, sr, gr = SMALL
    stack, n = stacks(*SMALL)
    rng = np.random.default_rng(33)
    wi, wo = _directions(rng, 500)
    sigma, gamma = (Float(x) for x in _lanes(rng, 500, (0.25, 0.35), (2.2, 2.8)))   # also beyond the ends
    a = _body(stack, wi, wo, sigma, gamma, n, gaf).numpy()
    b = _body(stack, wo, wi, sigma, gamma, n, gaf).numpy()
    np.testing.assert_allclose(a, b, rtol=2e-6)


@pytest.mark.slow
def test_sigma_gamma_stack_derivatives_match_reference_differences(stacks):
    """Per lane ∂B/∂σ and ∂B/∂γ (reverse mode through the bicubic weights) and ∂B/∂ni
    (forward mode through the slices' Jacobian columns, projected ones included) against
    central differences of the brute force, as elasticities."""
    gaf, ni, sr, gr = SMALL
    stack, nn = stacks(*SMALL, grad=True)
    assert stack.projected > 0
    rng = np.random.default_rng(34)
    n = 10
    wi, wo = _directions(rng, n)
    sigma0, gamma0 = _lanes(rng, n, sr, gr)
    y = _body(stack, wi, wo, Float(sigma0), Float(gamma0), nn, gaf)
    dr.forward_from(nn, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
    grads = {"ni": dr.grad(y).numpy()}
    sigma, gamma = Float(sigma0), Float(gamma0)
    dr.enable_grad(sigma, gamma)
    y = _body(stack, wi, wo, sigma, gamma, nn, gaf)
    dr.backward(dr.sum(y))
    grads["sigma"], grads["gamma"] = dr.grad(sigma).numpy(), dr.grad(gamma).numpy()
    for k in range(n):
        assert_elasticities_match(wi[k], wo[k], gaf, dict(sigma=sigma0[k], gamma=gamma0[k], ni=ni),
                                  {name: g[k] for name, g in grads.items()})


def _stepped(stack, ni):
    """``stack`` moved to a new AD variable of ``ni`` (an optimiser step)."""
    n = dr.opaque(Float, ni)
    dr.enable_grad(n)
    return stack.update(n), n


@pytest.mark.slow
def test_sigma_gamma_stack_steps_in_ni_interpolate_between_two_ends():
    """A step in ni makes a second end 0.1 further on (its slices projected), after which steps
    between the ends take the cubic Hermite interpolant of the two and evaluate no rule; at
    ni inside the segment the values per lane are within 0.5 % of the brute force and ∂B/∂ni
    (forward mode through the Hermite weights) matches its central differences; a step
    beyond the ends moves the segment on."""
    gaf, ni, sr, gr = SMALL
    stack = BodySigmaGammaStack(*sr, *gr, dr.opaque(Float, ni), gaf)
    nn = dr.opaque(Float, ni)
    dr.enable_grad(nn)
    stack.update(nn)                                   # the first pass with gradients: ni columns
    assert [e.ni for e in stack._ends] == [ni]
    stack, nn = _stepped(stack, 1.53)
    assert [round(e.ni, 6) for e in stack._ends] == [1.5, 1.6]
    ends = list(stack._ends)
    rule_calls = []
    exact = stack._exact
    stack._exact = lambda *a: rule_calls.append(a) or exact(*a)
    stack, nn = _stepped(stack, 1.565)
    assert stack._ends == ends and not rule_calls
    rng = np.random.default_rng(37)
    n = 10
    wi, wo = _pairs(rng, n, 85.0)
    sigma, gamma = _lanes(rng, n, sr, gr)
    y = _body(stack, wi, wo, Float(sigma), Float(gamma), nn, gaf)
    dr.forward_from(nn, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
    got, d_ni = y.numpy(), dr.grad(y).numpy()
    for k in range(n):
        ref = _ref_body(wi[k], wo[k], sigma[k], gamma[k], 1.565, gaf)
        assert abs(got[k] / ref - 1) < 5e-3, (k, got[k], ref)
        assert_elasticities_match(wi[k], wo[k], gaf, dict(sigma=sigma[k], gamma=gamma[k], ni=1.565),
                                  {"ni": d_ni[k]})
    stack, nn = _stepped(stack, 1.61)
    assert [round(e.ni, 6) for e in stack._ends] == [1.6, 1.7] and rule_calls


def test_sigma_gamma_stack_step_falls_back_to_an_end_at_the_new_ni(monkeypatch):
    """Where the segment's middle check fails at every width, or without AD in ni, or for a
    step wider than the segment, the step makes a single end at the new ni."""
    gaf, ni, sr, gr = SMALL
    nn = dr.opaque(Float, ni)
    dr.enable_grad(nn)
    stack = BodySigmaGammaStack(*sr, *gr, nn, gaf, n_theta=16, n_phi=16)
    tried = []
    monkeypatch.setattr(stack, "_segment_holds", lambda lo, hi: tried.append(hi.ni - lo.ni) or False)
    stack, nn = _stepped(stack, 1.51)
    assert [e.ni for e in stack._ends] == [pytest.approx(1.51)]
    assert tried == pytest.approx([0.1, 0.05, 0.025, 0.0125])       # halved down to the step
    stack, nn = _stepped(stack, 1.8)                                  # wider than the segment
    assert [e.ni for e in stack._ends] == [pytest.approx(1.8)] and len(tried) == 4
    stack.update(dr.opaque(Float, 1.81))                              # no AD in ni
    assert [e.ni for e in stack._ends] == [pytest.approx(1.81)] and stack._ends[0].column is None


#: A coarse stack over a wide γ range: 10 γ nodes (rows padded to 12; the first γ node of a
#: lane at every offset 0–3 within its packet of 4), on a 16³ table grid (cheap to build).
PACKED = ("smith", 1.5, (0.28, 0.32), (1.6, 3.0))


def _slice_interpolant(stack, wi, wo, sigma, gamma):
    """``B`` by the tensor Catmull-Rom of the stack's slices (at an ni without AD), each
    expanded to its full table and interpolated on its own (``_Grid.interp``), slice by slice:
    the interpolant the packed lookup evaluates, computed independently of its layout."""
    fs, ws = stack.sigma_nodes.weights(sigma)
    fg, wg = stack.gamma_nodes.weights(gamma)
    n_g = stack.gamma_nodes.n
    full_idx = stack.grid.nodes(Float)[2]
    per_slice = [stack.grid.interp(dr.gather(Float, stack.slice_half(k), full_idx), wi, wo)
                 for k in range(stack.n_slices)]
    log_r = 0
    for a, ca in enumerate(ws):
        for b, cb in enumerate(wg):
            k = (fs + a) * n_g + fg + b
            v = 0
            for j, p in enumerate(per_slice):
                v = dr.select(k == j, p, v)
            log_r = log_r + ca * cb * v
    return body_from_ratio(dr.exp(log_r), wi, wo, stack.ni)


def test_sigma_gamma_stack_packed_lookup_is_the_slice_interpolant():
    """The packed lookup (rows of γ slices padded to 4, two packet gathers per σ row and
    corner) against the slice-by-slice tensor Catmull-Rom, per lane, at σ and γ also beyond
    the ranges; and its per-lane ∂/∂σ, ∂/∂γ (reverse mode through the shifted γ weights)
    against central differences of that interpolant."""
    gaf, ni, sr, gr = PACKED
    nn = dr.opaque(Float, ni)
    stack = BodySigmaGammaStack(*sr, *gr, nn, gaf, n_theta=16, n_phi=16)
    assert stack.gamma_nodes.n == 10 and stack.row == 12
    rng = np.random.default_rng(36)
    n = 4000
    wi, wo = (_vec(d) for d in _pairs(rng, n))
    s0, g0 = _lanes(rng, n, (0.25, 0.36), (1.55, 3.4))
    first = stack.gamma_nodes.weights(Float(g0))[0].numpy()
    assert set(first % 4) == {0, 1, 2, 3}
    sigma, gamma = Float(s0), Float(g0)
    dr.enable_grad(sigma, gamma)
    got = stack.eval(wi, wo, sigma, gamma)
    dr.backward(dr.sum(got))
    want = _slice_interpolant(stack, wi, wo, Float(s0), Float(g0)).numpy()
    np.testing.assert_allclose(got.numpy(), want, rtol=2e-6, atol=1e-30)
    inside = (s0 > 1.002 * sr[0]) & (s0 < 0.998 * sr[1]) & (g0 > gr[0] + 2e-3) & (g0 < 0.998 * gr[1])   # not clamped
    for name, grad, h in (("sigma", dr.grad(sigma).numpy(), 1e-3 * s0), ("gamma", dr.grad(gamma).numpy(), 1e-3 * g0)):
        step = [h if name == "sigma" else 0, h if name == "gamma" else 0]
        hi = _slice_interpolant(stack, wi, wo, Float(s0 + step[0]), Float(g0 + step[1])).numpy()
        lo = _slice_interpolant(stack, wi, wo, Float(s0 - step[0]), Float(g0 - step[1])).numpy()
        fd = (hi - lo) / (2 * h)
        scale = want / np.where(name == "sigma", s0, g0)
        err = np.abs(grad - fd)[inside] / np.maximum(np.abs(fd), scale)[inside]
        assert err.max() < 1e-2, (name, err.max())


def test_sigma_gamma_stack_rejects_bad_ranges():
    with pytest.raises(ValueError, match="BodySigmaGammaStack: need 1.5 < min"):
        BodySigmaGammaStack(0.1, 0.5, 1.4, 3.0, dr.opaque(Float, 1.5))
    with pytest.raises(ValueError, match="BodySigmaGammaStack: need 0 < min"):
        BodySigmaGammaStack(0.5, 0.1, 2.0, 3.0, dr.opaque(Float, 1.5))
    with pytest.raises(ValueError, match="BodySigmaGammaStack: ni_segment must be > 0"):
        BodySigmaGammaStack(0.1, 0.5, 2.0, 3.0, dr.opaque(Float, 1.5), ni_segment=0.0)


# ------------------------------------------------------------------ the plugin
#: A coarse table grid for the plugin's per-texel test: it compares the textured plugin with
#: the uniform one on the same grid (the stack's interpolation in σ and γ, not the table's).
COARSE = {"table_theta": 16, "table_phi": 16}


def _tex(values):
    values = np.asarray(values, np.float32)
    return {"type": "bitmap", "bitmap": mi.Bitmap(values[..., None]), "raw": True, "filter_type": "nearest"}


def _plugin(sigma, gamma, **kw):
    return mi.load_dict({"type": "ilstd", "ni": 1.5, "sigma": sigma, "gamma": gamma, **kw})


SIGMAS = [[0.25, 0.35], [0.3, 0.27]]
GAMMAS = [[2.0, 2.8], [2.4, 2.2]]


def test_plugin_sigma_and_gamma_both_textured_use_the_sigma_gamma_stack():
    """σ and γ both textured: the plugin uses the σ × γ stack, and each texel's f (body,
    specular and multiscatter='compensate', for a Kd with one channel at 1) is within 0.5 %
    of the uniform plugin at that texel's σ and γ (nearest-texel lookup)."""
    rng = np.random.default_rng(35)
    n = 300
    wi, wo = _directions(rng, n)
    for kw in ({"kd": {"type": "rgb", "value": [0.7, 0.2, 1.0]}, "multiscatter": "compensate"},):
        kw.update(COARSE)
        both = _plugin(_tex(SIGMAS), _tex(GAMMAS), **kw)
        assert "(σ × γ stack)" in str(both)
        for (r, c), s in np.ndenumerate(np.asarray(SIGMAS, np.float32)):
            g = float(np.float32(GAMMAS[r][c]))
            uv = np.tile([(c + 0.5) / 2, (r + 0.5) / 2], (n, 1))
            got = _eval(both, wi, wo, uv)
            want = _eval(_plugin(float(s), g, **kw), wi, wo, uv)
            assert np.all(np.isfinite(got))
            rel = np.abs(got / want - 1)
            assert rel.max() < 5e-3, (kw, s, g, rel.max())


@pytest.mark.slow
def test_plugin_sigma_and_gamma_textured_compensate_white_furnace():
    """Kd = 1, ni = 1.5, multiscatter='compensate' with σ and γ both textured: per texel and
    incidence, the albedo ∫ f cos θo dωo (Gauss-Legendre in cos θo × φo) is 1 within 0.5 %."""
    sigmas, gammas = [[0.28, 0.32], [0.3, 0.29]], [[2.4, 2.6], [2.5, 2.45]]     # the SMALL ranges
    both = _plugin(_tex(sigmas), _tex(gammas), kd=1.0, multiscatter="compensate")
    x, w = np.polynomial.legendre.leggauss(96)
    mu, wmu = 0.5 * (x + 1), 0.5 * w
    ph, wph = np.pi * (x + 1), np.pi * w
    mo, po = np.meshgrid(mu, ph, indexing="ij")
    weight = np.outer(wmu, wph).ravel()
    so = np.sqrt(1 - mo.ravel() ** 2)
    wo = np.stack([so * np.cos(po.ravel()), so * np.sin(po.ravel()), mo.ravel()], -1)
    for th in (0.0, 45.0, 75.0):
        wi = np.tile([math.sin(math.radians(th)), 0.0, math.cos(math.radians(th))], (len(wo), 1))
        for (r, c), _ in np.ndenumerate(np.asarray(sigmas)):
            uv = np.tile([(c + 0.5) / 2, (r + 0.5) / 2], (len(wo), 1))
            f = np.asarray(_eval(both, wi, wo, uv))             # f cos θo (RGB, Kd = 1: equal)
            albedo = ((f[0] if f.ndim == 2 else f) * weight).sum()
            assert abs(albedo - 1) < 5e-3, (th, r, c, albedo)

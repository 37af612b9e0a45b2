"""The σ stack of the body term (a per-lane, textured σ at uniform γ and ni) and the γ stack
(a per-lane γ at uniform σ and ni) against the independent brute force of ``bsdf_reference``: values within 0.5 % per lane, derivatives
∂f_b/∂σ (per lane, reverse mode), ∂f_b/∂γ and ∂f_b/∂ni (forward mode) within 1 % of
central differences of the reference (as elasticities ∂ log f_b/∂ log p: 1 %, or 0.01
where they are below 1); reciprocity; and the plugin's textured σ."""
import math

import numpy as np
import pytest

import drjit as dr
import mitsuba as mi
from drjit.llvm.ad import Array3f, Float

import bsdf_reference as R
from conftest import tiered
from ilstd.distributions import STD
from ilstd.il import InterfacedLambertian
from ilstd.il._body_stack import BodyGammaStack, BodySigmaStack
from ilstd._bsdf_props import texture_range

SIGMA_RANGE = (0.1, 0.6)
CONFIGS = [("smith", 1.6, 1.5), ("smith_separable", 3.0, 1.0), ("vcavity", 8.0, 2.5),
           ("smith", 30.0, 2.5)]


def _directions(rng, n):
    """Direction pairs up to 87°, a third of them with both θ in 75–87°."""
    lo = np.where(np.arange(n) % 3 == 0, 75.0, 0.0)
    th = np.radians(rng.uniform(lo[:, None], 87.0, (n, 2)))
    ph = rng.uniform(0, 2 * np.pi, (n, 2))
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    return d[:, 0], d[:, 1]


def _vec(a):
    return Array3f(*[Float(np.ascontiguousarray(c)) for c in np.asarray(a, np.float32).T])


def _ref_body(i, o, sigma, gamma, ni, gaf):
    """B(i, o) = f_b / body factor, by the brute force."""
    return R.body_integral_of(R._body_h(i, o, sigma, gamma, ni, gaf), i, o, sigma, gamma)


def _stack_body(stack, wi, wo, sigma, gamma, ni, gaf):
    model = InterfacedLambertian(STD(sigma, gamma, validate=False), ni, 1.0, gaf=gaf, validate=False)
    return stack.integral(model, _vec(wi), _vec(wo))


@pytest.fixture(scope="module")
def stacks():
    """One stack per configuration, built on first use."""
    cache = {}

    def get(gaf, gamma, ni, grad=False):
        key = (gaf, gamma, ni, grad)
        if key not in cache:
            g, n = dr.opaque(Float, gamma), dr.opaque(Float, ni)
            if grad:
                dr.enable_grad(g, n)
            cache[key] = (BodySigmaStack(*SIGMA_RANGE, g, n, gaf), g, n)
        return cache[key]
    return get


@pytest.mark.parametrize(*tiered("gaf,gamma,ni", CONFIGS, fast=[("smith", 1.6, 1.5)]))
def test_sigma_stack_matches_bruteforce_per_lane(stacks, gaf, gamma, ni):
    rng = np.random.default_rng(11)
    n = 60
    wi, wo = _directions(rng, n)
    sigma = np.exp(rng.uniform(*np.log(SIGMA_RANGE), n))
    stack, g, nn = stacks(gaf, gamma, ni)
    got = _stack_body(stack, wi, wo, Float(sigma), g, nn, gaf).numpy()
    ref = np.array([_ref_body(i, o, s, gamma, ni, gaf) for i, o, s in zip(wi, wo, sigma)])
    rel = np.abs(got / ref - 1)
    assert rel.max() < 5e-3, (rel.max(), np.argmax(rel))


@pytest.mark.slow
def test_sigma_stack_derivatives_match_reference_differences(stacks):
    gaf, gamma, ni = "smith", 1.8, 1.5
    rng = np.random.default_rng(12)
    n = 16
    wi, wo = _directions(rng, n)
    sigma0 = np.exp(rng.uniform(*np.log((0.12, 0.5)), n))
    stack, g, nn = stacks(gaf, gamma, ni, grad=True)
    per_param = {}
    for name, p in (("gamma", g), ("ni", nn)):            # forward mode; edges kept
        y = _stack_body(stack, wi, wo, Float(sigma0), g, nn, gaf)
        dr.forward_from(p, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        per_param[name] = dr.grad(y).numpy()
    sigma = Float(sigma0)                                  # per lane: reverse mode
    dr.enable_grad(sigma)
    y = _stack_body(stack, wi, wo, sigma, g, nn, gaf)
    dr.backward(dr.sum(y))
    d_sigma = dr.grad(sigma).numpy()

    def fd(k, **kw):
        args = dict(sigma=sigma0[k], gamma=gamma, ni=ni)
        (name, h), = kw.items()
        lo, hi = dict(args), dict(args)
        lo[name] -= h
        hi[name] += h
        return (_ref_body(wi[k], wo[k], gaf=gaf, **hi) - _ref_body(wi[k], wo[k], gaf=gaf, **lo)) / (2 * h)
    for k in range(n):
        value = _ref_body(wi[k], wo[k], sigma0[k], gamma, ni, gaf)
        params = dict(sigma=sigma0[k], gamma=gamma, ni=ni)
        for name, got, h in (("sigma", d_sigma[k], 1e-3 * sigma0[k]), ("gamma", per_param["gamma"][k], 1e-3),
                             ("ni", per_param["ni"][k], 1e-3)):
            want = fd(k, **{name: h})
            # the elasticity ∂ log B/∂ log p within 1 %, or within 0.01 where it is below 1
            scale = value / params[name]
            assert abs(got - want) <= 0.01 * max(abs(want), scale), (name, k, got, want, scale)


@pytest.mark.slow
def test_sigma_stack_steps_in_gamma_and_ni_are_projected():
    """An optimiser's steps of 1 % in γ and ni move the slices by projection onto their
    stored tables and Jacobian columns: once the first steps have stored a second table in
    the slices, most slices of the next steps are projected.  B then stays within 0.5 % of
    the brute force per lane, and ∂B/∂γ, ∂B/∂ni within 1 % (elasticities) of its central
    differences."""
    gaf = "smith"

    def params(gamma, ni):
        g, n = dr.opaque(Float, gamma), dr.opaque(Float, ni)
        dr.enable_grad(g, n)
        return g, n
    stack = BodySigmaStack(0.2, 0.4, *params(1.8, 1.5), gaf)
    assert stack.built == stack.n_slices and stack.projected == 0
    for gamma in (1.818, 1.836):                  # warm-up: a second table in most slices
        stack.update(*params(gamma, 1.5))
    before = stack.projected
    for gamma, ni in ((1.854, 1.5), (1.854, 1.515)):
        g, nn = params(gamma, ni)
        stack.update(g, nn)
    assert stack.projected - before > stack.n_slices, stack.projected - before
    rng = np.random.default_rng(14)
    n = 8
    wi, wo = _directions(rng, n)
    sigma = np.exp(rng.uniform(*np.log((0.2, 0.4)), n))
    got = {}
    for name, p in (("gamma", g), ("ni", nn)):
        y = _stack_body(stack, wi, wo, Float(sigma), g, nn, gaf)
        dr.forward_from(p, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        got[name] = dr.grad(y).numpy()
        got["value"] = dr.detach(y).numpy()
    for k in range(n):
        value = _ref_body(wi[k], wo[k], sigma[k], gamma, ni, gaf)
        assert abs(got["value"][k] / value - 1) <= 5e-3, (k, got["value"][k], value)
        for name, x, h in (("gamma", gamma, 1e-3), ("ni", ni, 1e-3)):
            args = dict(sigma=sigma[k], gamma=gamma, ni=ni)
            hi, lo = dict(args, **{name: x + h}), dict(args, **{name: x - h})
            want = (_ref_body(wi[k], wo[k], gaf=gaf, **hi) - _ref_body(wi[k], wo[k], gaf=gaf, **lo)) / (2 * h)
            assert abs(got[name][k] - want) <= 0.01 * max(abs(want), value / x), (name, k, got[name][k], want)


def test_sigma_stack_is_reciprocal(stacks):
    rng = np.random.default_rng(13)
    wi, wo = _directions(rng, 500)
    sigma = Float(np.exp(rng.uniform(*np.log(SIGMA_RANGE), 500)))
    stack, g, nn = stacks("smith", 1.6, 1.5)
    a = _stack_body(stack, wi, wo, sigma, g, nn, "smith").numpy()
    b = _stack_body(stack, wo, wi, sigma, g, nn, "smith").numpy()
    np.testing.assert_allclose(a, b, rtol=2e-6)


def test_sigma_stack_rejects_bad_ranges():
    with pytest.raises(ValueError, match="BodySigmaStack: need 0 < min"):
        BodySigmaStack(0.5, 0.1, dr.opaque(Float, 2.0), dr.opaque(Float, 1.5))
    with pytest.raises(ValueError, match="step"):
        BodySigmaStack(0.1, 0.5, dr.opaque(Float, 2.0), dr.opaque(Float, 1.5), step=0.0)


def _plugin(sigma, **kw):
    return mi.load_dict({"type": "ilstd", "gamma": 1.8, "ni": 1.5, "kd": 0.6, "sigma": sigma, **kw})


def _eval(bsdf, wi, wo, uv):
    si = dr.zeros(mi.SurfaceInteraction3f, len(wi))
    si.uv = mi.Point2f(*[Float(c) for c in np.asarray(uv, np.float32).T])
    si.wi = _vec(wi)
    si.n = mi.Vector3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(si.n)
    return bsdf.eval(mi.BSDFContext(), si, _vec(wo)).numpy()


def test_plugin_constant_texture_equals_uniform_sigma():
    """A σ texture of one value gives the uniform table's f exactly (the stack's node at
    that σ is the uniform table)."""
    rng = np.random.default_rng(14)
    wi, wo = _directions(rng, 2000)
    uv = rng.uniform(0, 1, (2000, 2))
    tex = {"type": "bitmap", "bitmap": mi.Bitmap(np.full((4, 4, 1), 0.3, np.float32)), "raw": True}
    textured = _plugin(tex)
    assert "σ stack" in str(textured)
    np.testing.assert_allclose(_eval(textured, wi, wo, uv), _eval(_plugin(0.3), wi, wo, uv), rtol=2e-6)


def test_plugin_textured_sigma_follows_the_texture():
    """Per lane, the textured plugin's f at the texel's σ equals the uniform plugin at
    that σ within 0.5 % (nearest-texel lookup)."""
    rng = np.random.default_rng(15)
    values = np.array([[0.25, 0.3], [0.35, 0.4]], np.float32)
    tex = {"type": "bitmap", "bitmap": mi.Bitmap(values[..., None]), "raw": True,
           "filter_type": "nearest"}
    textured = _plugin(tex)
    n = 400
    wi, wo = _directions(rng, n)
    for (r, c), s in np.ndenumerate(values):
        uv = np.tile([(c + 0.5) / 2, (r + 0.5) / 2], (n, 1))
        got = _eval(textured, wi, wo, uv)
        want = _eval(_plugin(float(s)), wi, wo, uv)
        assert np.all(np.abs(got / want - 1) < 5e-3), (s, np.abs(got / want - 1).max())


def test_texture_range():
    tex = mi.load_dict({"type": "bitmap", "bitmap": mi.Bitmap(np.array([[[0.2]], [[0.7]]], np.float32)),
                        "raw": True})
    lo, hi = texture_range(tex)
    assert math.isclose(lo, 0.2, rel_tol=1e-6) and math.isclose(hi, 0.7, rel_tol=1e-6)


# ------------------------------------------------------------------ the γ stack
GAMMA_RANGE_FAST = (1.8, 3.0)
GAMMA_CONFIGS = [("smith", 0.3, 1.5, GAMMA_RANGE_FAST), ("vcavity", 0.15, 2.2, (1.6, 20.0)),
                 ("smith_separable", 0.8, 1.2, (3.0, 300.0))]


@pytest.fixture(scope="module")
def gamma_stacks():
    cache = {}

    def get(gaf, sigma, ni, gamma_range, grad=False):
        key = (gaf, sigma, ni, gamma_range, grad)
        if key not in cache:
            s, n = dr.opaque(Float, sigma), dr.opaque(Float, ni)
            if grad:
                dr.enable_grad(s, n)
            cache[key] = (BodyGammaStack(*gamma_range, s, n, gaf), s, n)
        return cache[key]
    return get


def _gamma_lanes(rng, n, gamma_range):
    lo, hi = np.log(np.asarray(gamma_range) - 1.5)
    return np.asarray(1.5 + np.exp(rng.uniform(lo, hi, n)), np.float32).astype(np.float64)


@pytest.mark.parametrize(*tiered("gaf,sigma,ni,gamma_range", GAMMA_CONFIGS, fast=GAMMA_CONFIGS[:1]))
def test_gamma_stack_matches_bruteforce_per_lane(gamma_stacks, gaf, sigma, ni, gamma_range):
    rng = np.random.default_rng(21)
    n = 60
    wi, wo = _directions(rng, n)
    gamma = _gamma_lanes(rng, n, gamma_range)
    stack, s, nn = gamma_stacks(gaf, sigma, ni, gamma_range)
    got = _stack_body(stack, wi, wo, s, Float(gamma), nn, gaf).numpy()
    ref = np.array([_ref_body(i, o, sigma, g, ni, gaf) for i, o, g in zip(wi, wo, gamma)])
    rel = np.abs(got / ref - 1)
    assert rel.max() < 5e-3, (rel.max(), np.argmax(rel))


@pytest.mark.slow
def test_gamma_stack_derivatives_match_reference_differences(gamma_stacks):
    """Per lane ∂B/∂γ (reverse mode through the weights) and ∂B/∂σ, ∂B/∂ni (forward mode
    through the slices' Jacobians) against central differences of the brute force, as
    elasticities (1 %, or 0.01 absolute where they are below 1)."""
    gaf, sigma, ni, gamma_range = GAMMA_CONFIGS[0]
    rng = np.random.default_rng(22)
    n = 12
    wi, wo = _directions(rng, n)
    gamma0 = _gamma_lanes(rng, n, (1.85, 2.9))
    stack, s, nn = gamma_stacks(gaf, sigma, ni, gamma_range, grad=True)
    per_param = {}
    for name, p in (("sigma", s), ("ni", nn)):
        y = _stack_body(stack, wi, wo, s, Float(gamma0), nn, gaf)
        dr.forward_from(p, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        per_param[name] = dr.grad(y).numpy()
    gamma = Float(gamma0)
    dr.enable_grad(gamma)
    y = _stack_body(stack, wi, wo, s, gamma, nn, gaf)
    dr.backward(dr.sum(y))
    per_param["gamma"] = dr.grad(gamma).numpy()
    for k in range(n):
        assert_elasticities_match(wi[k], wo[k], gaf, dict(sigma=sigma, gamma=gamma0[k], ni=ni),
                                  {name: g[k] for name, g in per_param.items()})


def assert_elasticities_match(wi, wo, gaf, params, got):
    """The derivatives ``got`` ({name: ∂B/∂p}) of the body at one direction pair against
    central differences (steps of 10⁻³ p) of the brute force at ``params`` (σ, γ, ni): the
    elasticity ∂ log B/∂ log p within 1 %, or within 0.01 where it is below 1."""
    value = _ref_body(wi, wo, gaf=gaf, **params)
    for name, g in got.items():
        h = 1e-3 * params[name]
        hi, lo = dict(params), dict(params)
        hi[name] += h
        lo[name] -= h
        want = (_ref_body(wi, wo, gaf=gaf, **hi) - _ref_body(wi, wo, gaf=gaf, **lo)) / (2 * h)
        scale = value / params[name]
        assert abs(g - want) <= 0.01 * max(abs(want), scale), (name, g, want, scale)


def test_gamma_stack_rejects_bad_ranges():
    with pytest.raises(ValueError, match="BodyGammaStack: need 1.5 < min"):
        BodyGammaStack(1.4, 3.0, dr.opaque(Float, 0.3), dr.opaque(Float, 1.5))


def _gamma_plugin(gamma):
    return mi.load_dict({"type": "ilstd", "sigma": 0.3, "ni": 1.5, "kd": 0.6, "gamma": gamma})


def test_plugin_textured_gamma_follows_the_texture():
    """A γ texture: the plugin uses the γ stack, a constant texture gives the uniform
    table's f exactly, and per texel the f follows the uniform plugin at that γ within
    0.5 % (nearest-texel lookup)."""
    rng = np.random.default_rng(23)
    n = 400
    wi, wo = _directions(rng, n)
    const = {"type": "bitmap", "bitmap": mi.Bitmap(np.full((2, 2, 1), 2.5, np.float32)), "raw": True}
    plugin = _gamma_plugin(const)
    assert "γ stack" in str(plugin)
    uv = rng.uniform(0, 1, (n, 2))
    np.testing.assert_allclose(_eval(plugin, wi, wo, uv), _eval(_gamma_plugin(2.5), wi, wo, uv), rtol=2e-6)
    values = np.array([[1.9, 2.2], [2.6, 2.9]], np.float32)
    tex = {"type": "bitmap", "bitmap": mi.Bitmap(values[..., None]), "raw": True, "filter_type": "nearest"}
    textured = _gamma_plugin(tex)
    for (r, c), g in np.ndenumerate(values):
        uv = np.tile([(c + 0.5) / 2, (r + 0.5) / 2], (n, 1))
        got = _eval(textured, wi, wo, uv)
        want = _eval(_gamma_plugin(float(g)), wi, wo, uv)
        assert np.all(np.abs(got / want - 1) < 5e-3), (g, np.abs(got / want - 1).max())


def test_plugin_sigma_and_gamma_both_textured_use_the_sigma_gamma_stack():
    """σ and γ both textured: the plugin interpolates the σ × γ stack; constant textures give
    the uniform plugin's f within the projection's check (1e-3 in log R) plus rounding, also
    after a change of ni (tests/test_body_stack2d.py covers varying textures)."""
    def const(v):
        return {"type": "bitmap", "bitmap": mi.Bitmap(np.full((2, 2, 1), v, np.float32)), "raw": True}
    rng = np.random.default_rng(24)
    wi, wo = _directions(rng, 64)
    uv = rng.uniform(0, 1, (64, 2))
    grid = {"table_theta": 16, "table_phi": 16}
    both = mi.load_dict({"type": "ilstd", "sigma": const(0.3), "gamma": const(2.5), "ni": 1.5, "kd": 0.6, **grid})
    assert "(σ × γ stack)" in str(both)
    want = mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": 2.5, "ni": 1.5, "kd": 0.6, **grid})
    np.testing.assert_allclose(_eval(both, wi, wo, uv), _eval(want, wi, wo, uv), rtol=1.5e-3)
    # a new ni rebuilds the stack, its projection basis started with the built slices
    params = mi.traverse(both)
    params["ni"] = 1.7
    params.update()
    assert both._stack.ni[0] == pytest.approx(1.7) and both._stack.built < both._stack.n_slices
    want = mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": 2.5, "ni": 1.7, "kd": 0.6, **grid})
    np.testing.assert_allclose(_eval(both, wi, wo, uv), _eval(want, wi, wo, uv), rtol=1.5e-3)

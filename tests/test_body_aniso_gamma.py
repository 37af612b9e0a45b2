"""The body term of a uniform anisotropic σu, σv with a textured γ (``BodyAnisoGammaStack``):
its nodes are the uniform 4-D tables, exact reciprocity, per-lane values and derivatives
against the independent brute force (``bsdf_reference`` with ``sigma=(σu, σv)``), steps in
the uniform parameters, and the plugin's use of it."""
import numpy as np
import pytest

import drjit as dr
import mitsuba as mi
from drjit.llvm.ad import Float

from ilstd.il._body_aniso import BodyAnisoTable
from ilstd.il._body_aniso_gamma import BodyAnisoGammaStack
from test_body_aniso_stack import _tex
from test_body_anisotropic import TOLERANCE, _derivative_mismatches, _vec, _worst, plugin_f, reference_body, reference_f
from test_body_stack import _directions

#: A small grid and rule for the structural tests.
SMALL = dict(n_theta=16, n_delta=16, n_psi=16, body_samples=240, iso_samples=240, iso_theta=24, iso_phi=24)
SIGMA_U, SIGMA_V, NI = 0.2, 0.35, 1.5
#: The plugin's γ texture (2 × 2, nearest texel) and its range.
GAMMA_TEX = [[2.2, 2.45], [2.8, 2.6]]
GAMMA_RANGE = (2.2, 2.8)


def _o(x):
    return dr.opaque(Float, x)


def _points(seed, n, gaf, gamma_range=GAMMA_RANGE):
    """``n`` lanes of random γ in ``gamma_range`` at the uniform σu, σv, ni, with direction
    pairs up to 87° (a third with both θ in 75–87°)."""
    rng = np.random.default_rng(seed)
    wi, wo = _directions(rng, n)
    return dict(sigma_u=np.full(n, SIGMA_U), sigma_v=np.full(n, SIGMA_V), gamma=rng.uniform(*gamma_range, n),
                ni=np.full(n, NI), wi=wi, wo=wo, gaf=np.full(n, gaf))


@pytest.fixture(scope="module")
def small_stack():
    return BodyAnisoGammaStack(1.8, 3.0, _o(SIGMA_U), _o(SIGMA_V), _o(NI), "smith", **SMALL)


def test_nodes_are_the_uniform_tables_and_lookups_are_reciprocal(small_stack):
    """At a γ node the stack is the uniform 4-D table of the same grid; between nodes it is
    within 0.1 % of the table at that γ (the cubic in log(γ − 3/2)); swapping the directions
    changes nothing."""
    stack = small_stack
    rng = np.random.default_rng(60)
    wi, wo = _directions(rng, 600)
    gammas = stack.iso.node_values()
    assert stack.n_slices == len(gammas) >= 4 and stack.built == stack.n_slices
    for gamma, tol in ((gammas[2], 1e-5), (2.4, 1e-3), (1.9, 1e-3)):
        table = BodyAnisoTable(_o(SIGMA_U), _o(SIGMA_V), _o(gamma), _o(NI), "smith", **SMALL)
        want = table.eval(_vec(wi), _vec(wo)).numpy()
        got = stack.eval(_vec(wi), _vec(wo), Float(np.full(600, gamma))).numpy()
        assert np.abs(got / want - 1).max() <= tol, gamma
    g = Float(rng.uniform(1.8, 3.0, 600))
    a = stack.eval(_vec(wi), _vec(wo), g).numpy()
    assert np.all(np.isfinite(a)) and np.all(a > 0)
    np.testing.assert_array_equal(a, stack.eval(_vec(wo), _vec(wi), g).numpy())


def test_a_step_matches_a_fresh_stack():
    """A 1 % step in σu and in ni (the tables re-attached, projected or built) gives the
    stack built afresh at the new values, within 0.1 %."""
    stack = BodyAnisoGammaStack(1.8, 3.0, _o(SIGMA_U), _o(SIGMA_V), _o(NI), "smith", **SMALL)
    stack.update(_o(SIGMA_U * 1.01), _o(SIGMA_V), _o(NI * 1.01))
    fresh = BodyAnisoGammaStack(1.8, 3.0, _o(SIGMA_U * 1.01), _o(SIGMA_V), _o(NI * 1.01), "smith", **SMALL)
    rng = np.random.default_rng(61)
    wi, wo = _directions(rng, 600)
    g = Float(rng.uniform(1.8, 3.0, 600))
    got, want = stack.eval(_vec(wi), _vec(wo), g).numpy(), fresh.eval(_vec(wi), _vec(wo), g).numpy()
    assert np.abs(got / want - 1).max() <= 1e-3


def test_bad_ranges_are_rejected():
    with pytest.raises(ValueError, match="1.5 < min <= max"):
        BodyAnisoGammaStack(1.4, 2.0, _o(SIGMA_U), _o(SIGMA_V), _o(NI), "smith", **SMALL)
    with pytest.raises(ValueError, match="min <= max"):
        BodyAnisoGammaStack(3.0, 2.0, _o(SIGMA_U), _o(SIGMA_V), _o(NI), "smith", **SMALL)


@pytest.fixture(scope="module")
def plugin():
    return mi.load_dict({"type": "ilstd", "sigma_u": SIGMA_U, "sigma_v": SIGMA_V, "gamma": _tex(GAMMA_TEX),
                         "ni": NI, "kd": 0.7})


@pytest.mark.slow
@pytest.mark.parametrize("gaf", ["smith", "vcavity"])
def test_stack_matches_reference_per_lane(gaf, plugin):
    """40 lanes, each with its own γ in the range: ``B`` (so f_b) within 0.5 % of the brute
    force, with the default grids (the plugin's stack for Smith masking)."""
    p = _points(62, 40, gaf)
    want = np.array([reference_body(p, k) for k in range(40)])
    if gaf == "smith":
        stack = plugin._stack
        assert stack.range == pytest.approx(GAMMA_RANGE)
    else:
        stack = BodyAnisoGammaStack(*GAMMA_RANGE, _o(SIGMA_U), _o(SIGMA_V), _o(NI), gaf)
    got = stack.eval(_vec(p["wi"]), _vec(p["wo"]), Float(p["gamma"])).numpy()
    rel = np.abs(got / want - 1)
    assert rel.max() <= TOLERANCE, _worst(p, got, want)


@pytest.mark.slow
def test_stack_derivatives_match_reference_differences():
    """Per-lane ∂B/∂γ (through the cubic's weights) and ∂B/∂σu, ∂B/∂σv, ∂B/∂ni (through the
    tables' and slices' Jacobian columns) of a stack built with σu, σv, ni carrying AD, at 8
    lanes: elasticities within 1 % of central differences of the brute force."""
    params = [_o(SIGMA_U), _o(SIGMA_V), _o(NI)]
    dr.enable_grad(*params)
    stack = BodyAnisoGammaStack(2.3, 2.6, *params, "smith")
    p = _points(63, 8, "smith", (2.3, 2.6))
    gamma = Float(p["gamma"])
    dr.enable_grad(gamma)
    bad = _derivative_mismatches(p, [params[0], params[1], gamma, params[2]],
                                 lambda: stack.eval(_vec(p["wi"]), _vec(p["wo"]), gamma))
    assert not bad, "\n".join(bad)


def test_plugin_uses_the_stack(plugin):
    """A uniform σu, σv with a textured γ takes the stack; the plugin's f at the four texels
    is within 0.5 % of the brute force."""
    assert "anisotropic γ stack" in str(plugin)
    rng = np.random.default_rng(64)
    n = 16
    wi, wo = _directions(rng, n)
    uv = np.array([[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]] * (n // 4))
    texel = np.array(GAMMA_TEX, np.float32).ravel()[[0, 1, 2, 3] * (n // 4)]
    p = dict(sigma_u=np.full(n, SIGMA_U), sigma_v=np.full(n, SIGMA_V), gamma=texel.astype(np.float64),
             ni=np.full(n, NI), wi=wi, wo=wo, gaf=np.full(n, "smith"))
    bodies = np.array([reference_body(p, k) for k in range(n)])
    got = plugin_f(p, bsdf=plugin, uv=uv)
    want = reference_f(p, bodies)
    rel = np.abs(got / want - 1)
    assert rel.max() <= TOLERANCE, _worst(p, got, want)

"""The body term of a textured anisotropic σu, σv (``BodyAnisoStack``): per-lane values and
derivatives against the independent brute force (``bsdf_reference`` with ``sigma=(σu, σv)``),
exact reciprocity, the σu ↔ σv rotation, the isotropic lanes, agreement with the uniform 4-D
table, and the plugin's use of it."""
import math

import numpy as np
import pytest

import drjit as dr
import mitsuba as mi
from drjit.llvm.ad import Float

from ilstd.il._body_aniso import BodyAnisoTable
from ilstd.il._body_aniso_stack import BodyAnisoStack, RhoNodes
from test_body_anisotropic import (TOLERANCE, _derivative_mismatches, _vec, _worst, plugin_f, reference_body,
                                   reference_f)
from test_body_stack import _directions

#: A small grid and rule for the structural tests (the symmetries hold at any grid).
SMALL = dict(n_theta=12, n_delta=12, n_psi=16, body_samples=120, iso_samples=120, iso_theta=16, iso_phi=16,
             value_tol=1e-2)
#: The texture ranges of the accuracy tests, per masking (module docstring).
RANGES = {"smith": ((0.15, 0.3), (0.2, 0.45)), "vcavity": ((0.2, 0.3), (0.25, 0.4))}
GAMMA, NI = 2.5, 1.5


@pytest.fixture(scope="module")
def stacks():
    made = {}

    def get(gaf, small=False, grad=False):
        key = (gaf, small, grad)
        if key not in made:
            made.pop(next((k for k in made if k[1] == small), None), None)   # one of each size at a time
            gamma, ni = dr.opaque(Float, GAMMA), dr.opaque(Float, NI)
            if grad:
                dr.enable_grad(gamma, ni)
            made[key] = BodyAnisoStack(*RANGES[gaf], gamma, ni, gaf, **(SMALL if small else {})), gamma, ni
        return made[key]
    return get


def _lanes(rng, n, ranges):
    """Per-lane σu, σv log-uniform in the ranges."""
    (u0, u1), (v0, v1) = ranges
    return (np.exp(rng.uniform(math.log(u0), math.log(u1), n)),
            np.exp(rng.uniform(math.log(v0), math.log(v1), n)))


def _points(seed, n, gaf):
    """``n`` lanes of random σu, σv in the masking's ranges and direction pairs up to 87° (a
    third with both θ in 75–87°), as the point dicts of ``test_body_anisotropic``."""
    rng = np.random.default_rng(seed)
    su, sv = _lanes(rng, n, RANGES[gaf])
    wi, wo = _directions(rng, n)
    return dict(sigma_u=su, sigma_v=sv, gamma=np.full(n, GAMMA), ni=np.full(n, NI), wi=wi, wo=wo,
                gaf=np.full(n, gaf))


# ------------------------------------------------------------------ structure (small grid)
def test_rho_nodes():
    nodes = RhoNodes.covering(0.45, 0.1)
    assert nodes.n == 7 and abs(nodes.step - 0.09) < 1e-12 and nodes.rows == 8
    k, w = nodes.weights(Float(0.0, 0.45, 9.0))
    assert list(k.numpy()) == [0, 4, 4]
    np.testing.assert_allclose([x.numpy()[0] for x in w], [0, 1, 0, 0], atol=1e-7)
    np.testing.assert_allclose([x.numpy()[1] for x in w], [0, 0, 1, 0], atol=1e-6)


def test_aniso_stack_is_reciprocal_and_symmetric(stacks):
    """Exact reciprocity; σu ↔ σv equals the directions rotated by 90° (the ψ shift of the
    lanes with σu < σv); a lane with σu = σv is the σ stack exactly."""
    stack, _, _ = stacks("smith", small=True)
    assert stack.built >= 2 and stack.projected > 0
    rng = np.random.default_rng(40)
    n = 1500
    wi, wo = _directions(rng, n)
    su, sv = _lanes(rng, n, RANGES["smith"])
    a = stack.eval(_vec(wi), _vec(wo), Float(su), Float(sv)).numpy()
    b = stack.eval(_vec(wo), _vec(wi), Float(su), Float(sv)).numpy()
    assert np.all(np.isfinite(a)) and np.all(a > 0)
    np.testing.assert_allclose(a, b, rtol=1e-6)

    def rot(d):
        return np.stack([-d[:, 1], d[:, 0], d[:, 2]], -1)
    swapped = stack.eval(_vec(rot(wi)), _vec(rot(wo)), Float(sv), Float(su)).numpy()
    np.testing.assert_allclose(swapped, a, rtol=2e-5)
    iso = stack.eval(_vec(wi), _vec(wo), Float(su), Float(su)).numpy()
    np.testing.assert_array_equal(iso, stack.iso.eval(_vec(wi), _vec(wo), Float(su)).numpy())


def test_aniso_stack_uniform_lanes_match_the_aniso_table(stacks):
    """Lanes of one (σu, σv) inside the ranges match the uniform 4-D table of the same grid
    and rule (the stack's interpolation between nodes and its projection).  σu > σv: the
    table of the swapped values differs from the rotated one by this coarse rule's own error
    (its nodes are not placed symmetrically under the rotation); the swap itself is tested
    above."""
    stack, gamma, ni = stacks("smith", small=True)
    rng = np.random.default_rng(41)
    wi, wo = _directions(rng, 600)
    grid = {k: v for k, v in SMALL.items() if k != "value_tol"}
    for su, sv in ((0.29, 0.2), (0.27, 0.22)):
        table = BodyAnisoTable(dr.opaque(Float, su), dr.opaque(Float, sv), gamma, ni, gaf="smith", **grid)
        want = table.eval(_vec(wi), _vec(wo)).numpy()
        got = stack.eval(_vec(wi), _vec(wo), Float(np.full(600, su)), Float(np.full(600, sv))).numpy()
        rel = np.abs(got / want - 1)
        assert rel.max() < 1e-2, (su, sv, rel.max())


def test_aniso_stack_rejects_bad_ranges():
    with pytest.raises(ValueError, match="BodyAnisoStack: need 0 < min"):
        BodyAnisoStack((0.3, 0.1), (0.2, 0.3), dr.opaque(Float, 2.0), dr.opaque(Float, 1.5))
    with pytest.raises(ValueError, match="n_psi even"):
        BodyAnisoStack((0.1, 0.3), (0.2, 0.3), dr.opaque(Float, 2.0), dr.opaque(Float, 1.5), n_psi=15)


# ------------------------------------------------------------------ against the brute force
@pytest.mark.slow
@pytest.mark.parametrize("gaf", ["smith", "vcavity"])
def test_aniso_stack_matches_reference_per_lane(stacks, gaf):
    """Three sets of 40 lanes, each lane its own σu, σv in the ranges: f_b (so ``B``) within
    0.5 % of the brute force."""
    stack, _, _ = stacks(gaf)
    for seed in (50, 51, 52):
        p = _points(seed, 40, gaf)
        want = np.array([reference_body(p, k) for k in range(40)])
        got = stack.eval(_vec(p["wi"]), _vec(p["wo"]), Float(p["sigma_u"]), Float(p["sigma_v"])).numpy()
        rel = np.abs(got / want - 1)
        assert rel.max() <= TOLERANCE, _worst(p, got, want)


@pytest.mark.slow
@pytest.mark.parametrize("gaf", ["smith", "vcavity"])
def test_aniso_stack_derivatives_match_reference_differences(stacks, gaf):
    """Per-lane ∂B/∂σu, ∂B/∂σv (through the interpolation weights) and ∂B/∂γ, ∂B/∂ni (the
    built tables' Jacobian columns) against central differences of the brute force, as
    elasticities: within 1 %, or 2 % for V-cavity masking, whose rule has its own
    derivative error at grazing pairs (docs/accuracy.md#anisotropic-table)."""
    stack, gamma, ni = stacks(gaf, grad=True)
    p = _points(53, 8, gaf)
    su, sv = Float(p["sigma_u"]), Float(p["sigma_v"])
    dr.enable_grad(su, sv)
    params = [su, sv, gamma, ni]
    bad = _derivative_mismatches(p, params, lambda: stack.eval(_vec(p["wi"]), _vec(p["wo"]), su, sv),
                                 tol=0.02 if gaf == "vcavity" else 0.01)
    assert not bad, "\n".join(bad)


# ------------------------------------------------------------------ the plugin
def _tex(values):
    values = np.asarray(values, np.float32)
    return {"type": "bitmap", "bitmap": mi.Bitmap(values[..., None]), "raw": True, "filter_type": "nearest"}


@pytest.mark.slow
def test_plugin_textured_aniso_matches_reference():
    """The plugin with σu and σv from 2 × 2 textures (nearest texel): the anisotropic stack,
    f = f_s + f_b within 0.5 % of the brute force at each texel's σu, σv."""
    sigma_u, sigma_v = [[0.16, 0.28], [0.22, 0.3]], [[0.4, 0.25], [0.2, 0.44]]
    bsdf = mi.load_dict({"type": "ilstd", "sigma_u": _tex(sigma_u), "sigma_v": _tex(sigma_v),
                         "gamma": GAMMA, "ni": NI, "kd": 0.7})
    assert "anisotropic stack" in str(bsdf)
    rng = np.random.default_rng(54)
    n = 6
    for (r, c), su in np.ndenumerate(np.asarray(sigma_u, np.float32)):
        sv = np.float32(sigma_v[r][c])
        wi, wo = _directions(rng, n)
        p = dict(sigma_u=np.full(n, float(su)), sigma_v=np.full(n, float(sv)), gamma=np.full(n, GAMMA),
                 ni=np.full(n, NI), wi=wi, wo=wo, gaf=np.full(n, "smith"))
        bodies = np.array([reference_body(p, k) for k in range(n)])
        uv = np.tile([(c + 0.5) / 2, (r + 0.5) / 2], (n, 1))
        got, want = plugin_f(p, bsdf=bsdf, uv=uv), reference_f(p, bodies)
        rel = np.abs(got / want - 1)
        assert rel.max() <= TOLERANCE, _worst(p, got, want)

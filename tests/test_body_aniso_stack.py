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
#: The texture ranges of the structural tests.
SMALL_RANGES = ((0.15, 0.3), (0.2, 0.45))
GAMMA, NI = 2.5, 1.5
#: The plugin's textures (2 × 2, nearest texel) of the tests against the brute force: its stack
#: (default grid and check) serves the per-lane tests too, over the textures' ranges
#: :data:`RANGES` (the accuracy over σu, σv ∈ [0.1, 0.6] and with V-cavity masking is in
#: docs/accuracy.md#anisotropic-stack).
SIGMA_U, SIGMA_V = [[0.21, 0.26], [0.24, 0.22]], [[0.34, 0.28], [0.3, 0.32]]
RANGES = ((0.21, 0.26), (0.28, 0.34))


@pytest.fixture(scope="module")
def small_stack():
    return BodyAnisoStack(*SMALL_RANGES, dr.opaque(Float, GAMMA), dr.opaque(Float, NI), "smith", **SMALL)


def _tex(values):
    values = np.asarray(values, np.float32)
    return {"type": "bitmap", "bitmap": mi.Bitmap(values[..., None]), "raw": True, "filter_type": "nearest"}


@pytest.fixture(scope="module")
def plugin():
    return mi.load_dict({"type": "ilstd", "sigma_u": _tex(SIGMA_U), "sigma_v": _tex(SIGMA_V), "gamma": GAMMA,
                         "ni": NI, "kd": 0.7})


def _lanes(rng, n, ranges):
    """Per-lane σu, σv log-uniform in the ranges."""
    (u0, u1), (v0, v1) = ranges
    return (np.exp(rng.uniform(math.log(u0), math.log(u1), n)),
            np.exp(rng.uniform(math.log(v0), math.log(v1), n)))


def _points(seed, n, gaf):
    """``n`` lanes of random σu, σv in :data:`RANGES` and direction pairs up to 87° (a third
    with both θ in 75–87°), as the point dicts of ``test_body_anisotropic``."""
    rng = np.random.default_rng(seed)
    su, sv = _lanes(rng, n, RANGES)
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


def test_aniso_stack_is_reciprocal_and_symmetric(small_stack):
    """Exact reciprocity; σu ↔ σv equals the directions rotated by 90° (the ψ shift of the
    lanes with σu < σv); a lane with σu = σv is the σ stack exactly."""
    stack = small_stack
    assert stack.built >= 2 and stack.projected > 0
    rng = np.random.default_rng(40)
    n = 1500
    wi, wo = _directions(rng, n)
    su, sv = _lanes(rng, n, SMALL_RANGES)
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


def test_aniso_stack_uniform_lanes_match_the_aniso_table(small_stack):
    """Lanes of one (σu, σv) inside the ranges match the uniform 4-D table of the same grid
    and rule (the stack's interpolation between nodes and its projection).  σu > σv: the
    table of the swapped values differs from the rotated one by this coarse rule's own error
    (its nodes are not placed symmetrically under the rotation); the swap itself is tested
    above."""
    stack = small_stack
    gamma, ni = dr.opaque(Float, GAMMA), dr.opaque(Float, NI)
    rng = np.random.default_rng(41)
    wi, wo = _directions(rng, 600)
    grid = {k: v for k, v in SMALL.items() if k != "value_tol"}
    for su, sv in ((0.29, 0.2), (0.27, 0.22)):
        table = BodyAnisoTable(dr.opaque(Float, su), dr.opaque(Float, sv), gamma, ni, gaf="smith", **grid)
        want = table.eval(_vec(wi), _vec(wo)).numpy()
        got = stack.eval(_vec(wi), _vec(wo), Float(np.full(600, su)), Float(np.full(600, sv))).numpy()
        rel = np.abs(got / want - 1)
        assert rel.max() < 1e-2, (su, sv, rel.max())


def _unrolled_lookup(stack, gamma, ni, wi, wo, su, sv):
    """``B`` of ``stack`` at per-lane ``su``, ``sv``, computed plainly: every coefficient and
    every tap gathered one value at a time from its own table attached to the AD graph of
    ``gamma`` and ``ni``, with derivatives by AD through all of it (the reference of the
    symbolic loops and their first-order attachment)."""
    from ilstd.il._body_table import body_from_ratio
    s = dr.sqrt(su * sv)
    rho = 0.5 * dr.log(su / sv)
    fs, ws = stack.iso.nodes.weights(s)
    fr, wr = stack.rho_nodes.weights(dr.abs(rho))
    width, rows = stack.width, stack.rho_nodes.rows
    stack.iso.rebind(gamma, ni)
    tables = [tab._attach([tab._key[0], tab._key[1], gamma, ni]) for tab in stack.tables]
    taps = stack.grid.taps(wi, wo, rho < 0)
    corr = 0
    for k, values in enumerate(tables):
        c = 0
        for a, wa in enumerate(ws):
            for b, wb in enumerate(wr):
                c = c + wa * wb * dr.gather(Float, stack.coefficients, ((fs + a) * rows + fr + b) * width + k)
        d = 0
        for idx, w in taps:
            d = d + w * dr.gather(Float, values, idx)
        corr = corr + c * d
        dr.eval(corr)          # one small kernel per table (a single one compiles for minutes)
    log_r = stack.iso.log_ratio(wi, wo, fs, ws) + corr
    return body_from_ratio(dr.exp(log_r), wi, wo, ni)


@pytest.mark.slow
def test_aniso_stack_loops_match_an_unrolled_lookup():
    """The lookup's symbolic loops on detached tables, with derivatives attached to first
    order: value and forward derivatives in the per-lane σu, σv and in γ and ni equal those of
    the plain lookup by AD through every gather."""
    gamma, ni = dr.opaque(Float, GAMMA), dr.opaque(Float, NI)
    dr.enable_grad(gamma, ni)
    stack = BodyAnisoStack(*SMALL_RANGES, gamma, ni, "smith", **SMALL)
    assert len(stack.tangents) == 2
    rng = np.random.default_rng(42)
    n = 200
    wi, wo = _vec(_directions(rng, n)[0]), _vec(_directions(rng, n)[1])
    su_np, sv_np = _lanes(rng, n, SMALL_RANGES)
    for name in ("value", "sigma_u", "sigma_v", "gamma", "ni"):
        results = []
        for fn in (lambda su, sv: stack.eval(wi, wo, su, sv),
                   lambda su, sv: _unrolled_lookup(stack, gamma, ni, wi, wo, su, sv)):
            su, sv = Float(su_np), Float(sv_np)
            dr.enable_grad(su, sv)
            out = fn(su, sv)
            if name != "value":
                source = {"sigma_u": su, "sigma_v": sv, "gamma": gamma, "ni": ni}[name]
                dr.forward_from(source, flags=dr.ADFlag.ClearVertices)
                out = dr.grad(out)
            results.append(dr.detach(out).numpy())
        got, want = results
        assert np.all(np.isfinite(got)) and np.any(got != 0), name
        np.testing.assert_allclose(got, want, rtol=2e-4, atol=2e-5 * np.abs(want).max(), err_msg=name)
    stack.rebind(gamma, ni)


def test_aniso_stack_rejects_bad_ranges():
    with pytest.raises(ValueError, match="BodyAnisoStack: need 0 < min"):
        BodyAnisoStack((0.3, 0.1), (0.2, 0.3), dr.opaque(Float, 2.0), dr.opaque(Float, 1.5))
    with pytest.raises(ValueError, match="n_psi even"):
        BodyAnisoStack((0.1, 0.3), (0.2, 0.3), dr.opaque(Float, 2.0), dr.opaque(Float, 1.5), n_psi=15)


# ------------------------------------------------------------------ against the brute force
@pytest.mark.slow
def test_aniso_stack_matches_reference_per_lane(plugin):
    """40 lanes, each with its own σu, σv in the ranges: ``B`` (so f_b) within 0.5 % of the
    brute force."""
    p = _points(50, 40, "smith")
    want = np.array([reference_body(p, k) for k in range(40)])
    stack = plugin._stack
    assert stack.sigma_u_range == pytest.approx(RANGES[0]) and stack.sigma_v_range == pytest.approx(RANGES[1])
    got = stack.eval(_vec(p["wi"]), _vec(p["wo"]), Float(p["sigma_u"]), Float(p["sigma_v"])).numpy()
    rel = np.abs(got / want - 1)
    assert rel.max() <= TOLERANCE, _worst(p, got, want)


def _params(gamma, ni):
    g, n = dr.opaque(Float, gamma), dr.opaque(Float, ni)
    dr.enable_grad(g, n)
    return g, n


def _stack_mismatches(stack, seed, gamma, ni):
    """Lines for the lanes whose ``B`` misses the brute force by more than 0.5 %, or whose
    derivatives in σu, σv, γ, ni miss its central differences by more than 1 % (elasticities):
    8 lanes of random σu, σv in :data:`RANGES` at the stack's ``gamma``, ``ni`` (its AD
    variables)."""
    p = dict(_points(seed, 8, "smith"), gamma=np.full(8, gamma.numpy()[0]), ni=np.full(8, ni.numpy()[0]))
    su, sv = Float(p["sigma_u"]), Float(p["sigma_v"])
    dr.enable_grad(su, sv)
    bad = _derivative_mismatches(p, [su, sv, gamma, ni],
                                 lambda: stack.eval(_vec(p["wi"]), _vec(p["wo"]), su, sv))
    got = dr.detach(stack.eval(_vec(p["wi"]), _vec(p["wo"]), su, sv)).numpy()
    want = np.array([reference_body(p, k) for k in range(8)])
    rel = np.abs(got / want - 1)
    return bad + ([_worst(p, got, want)] if rel.max() > TOLERANCE else [])


@pytest.mark.slow
def test_aniso_stack_derivatives_match_reference_differences():
    """Per-lane ∂B/∂σu, ∂B/∂σv (through the interpolation weights of the σ stack and of the
    coefficients) and ∂B/∂γ, ∂B/∂ni (through the Jacobian columns of the built tables, and
    their combinations at the projected nodes) of a stack built with γ and ni carrying AD,
    against central differences of the brute force: elasticities within 1 %.  Then an
    optimiser's steps of 1 % in γ and in ni: the first may store a second table at every
    built node, the next ones move every table by projection (none is built), and B and its
    derivatives stay within the same bounds."""
    params = _params(GAMMA, NI)
    stack = BodyAnisoStack(*RANGES, *params, "smith")
    assert stack.projected > 0
    bad = _stack_mismatches(stack, 53, *params)
    assert not bad, "\n".join(bad)
    n_tables = len(stack.tables)
    for gamma, ni in ((GAMMA * 1.01, NI), (GAMMA * 1.02, NI), (GAMMA * 1.02, NI * 1.01)):
        params = _params(gamma, ni)
        stack.update(*params)
    # at most one more table per node (the first step may store it), and the last two steps
    # projected every table
    assert len(stack.tables) == n_tables and stack.built <= 2 * n_tables
    assert stack.tables_projected >= 2 * n_tables
    bad = _stack_mismatches(stack, 55, *params)
    assert not bad, "\n".join(bad)


# ------------------------------------------------------------------ the plugin
@pytest.mark.slow
def test_plugin_textured_aniso_matches_reference(plugin):
    """The plugin with σu and σv from textures: the anisotropic stack (re-attached, not
    rebuilt, when nothing changed), and f = f_s + f_b within 0.5 % of the brute force at each
    texel's σu, σv."""
    bsdf = plugin
    assert "anisotropic stack" in str(bsdf)
    stack = bsdf._stack
    bsdf.parameters_changed([])
    assert bsdf._stack is stack
    rng = np.random.default_rng(54)
    n = 6
    for (r, c), su in np.ndenumerate(np.asarray(SIGMA_U, np.float32)):
        sv = np.float32(SIGMA_V[r][c])
        wi, wo = _directions(rng, n)
        p = dict(sigma_u=np.full(n, float(su)), sigma_v=np.full(n, float(sv)), gamma=np.full(n, GAMMA),
                 ni=np.full(n, NI), wi=wi, wo=wo, gaf=np.full(n, "smith"))
        bodies = np.array([reference_body(p, k) for k in range(n)])
        uv = np.tile([(c + 0.5) / 2, (r + 0.5) / 2], (n, 1))
        got, want = plugin_f(p, bsdf=bsdf, uv=uv), reference_f(p, bodies)
        rel = np.abs(got / want - 1)
        assert rel.max() <= TOLERANCE, _worst(p, got, want)

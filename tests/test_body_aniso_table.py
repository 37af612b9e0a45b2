"""The 4-D body table of a uniform anisotropic STD (``BodyAnisoTable``): exact reciprocity,
the distribution's mirror symmetries and the 90° rotation, the isotropic limit, and the
plugin's use of it.  Its values and derivatives against the independent brute force are in
``tests/test_body_anisotropic.py``."""
import numpy as np
import pytest

import drjit as dr
import mitsuba as mi
from drjit.llvm.ad import Float

from ilstd.distributions import STD
from ilstd.il import InterfacedLambertian
from ilstd.il._body_aniso import BodyAnisoTable, default_n_psi
from ilstd.il._body_basis import AnisoTableBasis
from ilstd.il._body_quadrature import PolarBodyRule
from ilstd.il._body_table import BodyTable
from test_body_stack import _directions, _vec

CONFIG = dict(sigma_u=0.12, sigma_v=0.36, gamma=2.5, ni=1.5, gaf="smith")


def _rule_body(wi, wo, sigma_u, sigma_v, gamma, ni, gaf, nodes=960):
    model = InterfacedLambertian(STD((Float(sigma_u), Float(sigma_v)), Float(gamma), validate=False),
                                 Float(ni), 1.0, gaf=gaf, body=PolarBodyRule(nodes), validate=False)
    return model.body_integral(_vec(wi), _vec(wo)).numpy()


#: A small grid and rule for the structural tests (symmetries hold at any grid).
SMALL = dict(n_theta=16, n_delta=16, n_psi=16, body_samples=120, iso_theta=24, iso_phi=24, iso_samples=120)


@pytest.fixture(scope="module")
def small_table():
    c = CONFIG
    return BodyAnisoTable(*(Float(c[k]) for k in ("sigma_u", "sigma_v", "gamma", "ni")), gaf="vcavity", **SMALL)


def test_aniso_table_is_exactly_reciprocal(small_table):
    tab = small_table
    rng = np.random.default_rng(3)
    wi, wo = _directions(rng, 2000)
    # pairs at equal θ (the diagonal of the table) and one direction along the normal
    wo[:200] = np.stack([wo[:200, 0], wo[:200, 1], wi[:200, 2]], -1)
    wo[:200, :2] *= (np.sqrt(1 - wi[:200, 2] ** 2) / np.linalg.norm(wo[:200, :2], axis=1))[:, None]
    wi[200:250] = (0.0, 0.0, 1.0)
    a = dr.detach(tab.eval(_vec(wi), _vec(wo))).numpy()
    b = dr.detach(tab.eval(_vec(wo), _vec(wi))).numpy()
    assert np.all(np.isfinite(a)) and np.all(a > 0)
    np.testing.assert_allclose(a, b, rtol=1e-6)


def test_aniso_table_mirror_symmetries(small_table):
    """``B`` is unchanged by the mirrors y → −y and x → −x of both directions."""
    tab = small_table
    rng = np.random.default_rng(4)
    wi, wo = _directions(rng, 1000)
    base = dr.detach(tab.eval(_vec(wi), _vec(wo))).numpy()
    for flip in (np.array([1, -1, 1]), np.array([-1, 1, 1]), np.array([-1, -1, 1])):
        got = dr.detach(tab.eval(_vec(wi * flip), _vec(wo * flip))).numpy()
        np.testing.assert_allclose(got, base, rtol=2e-5)


def test_aniso_table_rotation_swaps_the_axes():
    """A 90° rotation of the directions equals swapping σu and σv.  The two tables are built
    independently; the rotation maps the ψ nodes onto ψ nodes, so they differ by the rule's
    own error at their entries (its nodes are not placed symmetrically under the rotation) —
    and a table that mixed up its axes would differ by far more."""
    rng = np.random.default_rng(5)
    wi, wo = _directions(rng, 1500)
    su, sv, g, ni = 0.3, 0.12, 4.0, 1.33
    grid = {**SMALL, "body_samples": 960}
    tab = BodyAnisoTable(Float(su), Float(sv), Float(g), Float(ni), gaf="smith_separable", **grid)
    swapped = BodyAnisoTable(Float(sv), Float(su), Float(g), Float(ni), gaf="smith_separable", **grid)

    def rot(a):
        return np.stack([-a[:, 1], a[:, 0], a[:, 2]], -1)
    got = tab.eval(_vec(wi), _vec(wo)).numpy()
    got_rot = swapped.eval(_vec(rot(wi)), _vec(rot(wo))).numpy()
    np.testing.assert_allclose(got_rot, got, rtol=3e-3)
    unrotated = swapped.eval(_vec(wi), _vec(wo)).numpy()
    assert np.abs(unrotated / got - 1).max() > 0.05


def test_aniso_table_isotropic_limit():
    """σu = σv: the anisotropic table is the isotropic one (its correction is the rule's
    difference from the isotropic table's interpolation, which is small)."""
    rng = np.random.default_rng(6)
    wi, wo = _directions(rng, 1000)
    s, g, ni = 0.25, 3.0, 1.5
    grid = dict(n_theta=16, n_delta=16, n_psi=16, body_samples=240, iso_samples=240)
    tab = BodyAnisoTable(Float(s), Float(s), Float(g), Float(ni), **grid)
    iso = BodyTable(Float(s), Float(g), Float(ni), body_samples=240)
    a, b = tab.eval(_vec(wi), _vec(wo)).numpy(), iso.eval(_vec(wi), _vec(wo)).numpy()
    rel = np.abs(a / b - 1)
    assert rel.max() < 3e-3, rel.max()


def test_default_n_psi():
    assert default_n_psi(0.1, 0.4) == 32 and default_n_psi(0.4, 0.1) == 32
    assert default_n_psi(0.05, 0.4) == 64


def test_aniso_table_rejects_bad_grids():
    with pytest.raises(ValueError, match="n_psi"):
        BodyAnisoTable(Float(0.1), Float(0.2), Float(2.0), Float(1.5), n_psi=2)
    with pytest.raises(TypeError, match="JIT"):
        BodyAnisoTable(0.1, 0.2, 2.0, 1.5)


@pytest.mark.slow
def test_aniso_basis_projects_small_steps():
    """An optimiser's 1 % steps in σu and γ: steps are projected onto the stored tables
    where that reproduces the rule at the check entries, and the projected table and its
    derivatives match a table built at the same values.  (V-cavity masking: its Jacobian
    columns are the rule's at every node, so the comparison tests the projection alone;
    Smith's come from a coarser grid.)"""
    grid = dict(n_theta=12, n_delta=12, n_psi=16)
    basis = AnisoTableBasis("vcavity", 480, 24, 24, grid=grid, iso_samples=480)
    rng = np.random.default_rng(9)
    wi, wo = _directions(rng, 800)
    values = [0.12, 0.3, 3.0, 1.5]
    for step in range(5):
        params = [dr.opaque(Float, v) for v in values]
        dr.enable_grad(*params)
        table = basis.table(*params)
        values[0] *= 1.01
        values[2] *= 1.01
    assert basis.projected >= 2 and len(basis.snapshots) <= 3
    assert table not in basis.snapshots            # the last step was projected
    built = BodyAnisoTable(*params, gaf="vcavity", body_samples=480, iso_theta=24, iso_phi=24,
                           iso_samples=480, **grid)
    for p in params:
        got = table.eval(_vec(wi), _vec(wo))
        want = built.eval(_vec(wi), _vec(wo))
        np.testing.assert_allclose(dr.detach(got).numpy(), dr.detach(want).numpy(), rtol=2e-3)
        dr.forward_from(p, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        g, h = dr.grad(got).numpy(), dr.grad(want).numpy()
        # the elasticities p ∂ log B/∂p, as the projection's acceptance check measures them:
        # rms within 1 % of max(rms, 1), and every lane within 0.05
        b, x = dr.detach(want).numpy(), float(dr.detach(p)[0])
        e_got, e_want = g * x / b, h * x / b
        rms = lambda a: float(np.sqrt(np.mean(np.square(a))))     # noqa: E731
        assert rms(e_got - e_want) <= 0.01 * max(rms(e_want), 1.0), (rms(e_got - e_want), rms(e_want))
        assert np.abs(e_got - e_want).max() <= 0.05, np.abs(e_got - e_want).max()


@pytest.mark.slow
def test_aniso_basis_projects_the_correction_over_a_large_ni_step():
    """A 6 % step in ni from a single stored table is projected: the basis projects the
    correction of the 4-D table to its isotropic table, which depends on ni much less than
    log R does (docs/theory/interfaced-lambertian.md#anisotropic-table), and the projected
    table and its ni derivative match a table built at the new values."""
    grid = dict(n_theta=12, n_delta=12, n_psi=16)
    basis = AnisoTableBasis("vcavity", 480, 24, 24, grid=grid, iso_samples=480)
    rng = np.random.default_rng(10)
    wi, wo = _directions(rng, 800)
    for ni in (1.5, 1.5 * 1.06):
        params = [dr.opaque(Float, v) for v in (0.22, 0.33, 2.0, ni)]
        dr.enable_grad(params[3])
        table = basis.table(*params)
    assert (basis.built, basis.projected) == (1, 1)
    built = BodyAnisoTable(*params, gaf="vcavity", body_samples=480, iso_theta=24, iso_phi=24,
                           iso_samples=480, **grid)
    got, want = table.eval(_vec(wi), _vec(wo)), built.eval(_vec(wi), _vec(wo))
    b = dr.detach(want).numpy()
    np.testing.assert_allclose(dr.detach(got).numpy(), b, rtol=2e-3)
    dr.forward_from(params[3], flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
    e_got, e_want = (dr.grad(x).numpy() * 1.59 / b for x in (got, want))
    assert np.abs(e_want).max() > 0.05
    assert np.abs(e_got - e_want).max() <= 0.01, np.abs(e_got - e_want).max()


def test_plugin_uses_the_aniso_table():
    mi.set_variant("llvm_ad_rgb")
    import ilstd
    ilstd.register()
    c = CONFIG
    bsdf = mi.load_dict({"type": "ilstd", "sigma_u": c["sigma_u"], "sigma_v": c["sigma_v"],
                         "gamma": c["gamma"], "ni": c["ni"], "kd": 1.0})
    assert "anisotropic table" in str(bsdf)
    rng = np.random.default_rng(8)
    wi, wo = _directions(rng, 500)
    si = dr.zeros(mi.SurfaceInteraction3f, len(wi))
    si.wi = mi.Vector3f(*[mi.Float(np.ascontiguousarray(x)) for x in wi.astype(np.float32).T])
    ctx = mi.BSDFContext()
    ctx.type_mask = mi.BSDFFlags.DiffuseReflection
    got = bsdf.eval(ctx, si, mi.Vector3f(*[mi.Float(np.ascontiguousarray(x))
                                           for x in wo.astype(np.float32).T])).numpy()[0]
    # f_b cos θo = Kd/(π ni² (1 − Kd r_i)) · B · cos θo
    model = InterfacedLambertian(STD((Float(c["sigma_u"]), Float(c["sigma_v"])), Float(c["gamma"])),
                                 Float(c["ni"]), 1.0)
    ref = model.body_factor().numpy()[0] * wo[:, 2] * \
        _rule_body(wi, wo, c["sigma_u"], c["sigma_v"], c["gamma"], c["ni"], "smith")
    rel = np.abs(got / ref - 1)
    assert rel.max() < 5e-3, (rel.max(), np.argmax(rel))
    # a textured σu: the anisotropic stack (tests/test_body_aniso_stack.py; not built while Kd ≡ 0),
    # and with a textured γ too the per-eval quadrature; a uniform σu, σv with a textured γ the
    # anisotropic γ stack (tests/test_body_aniso_gamma.py)
    tex = {"type": "bitmap", "bitmap": mi.Bitmap(np.full((2, 2, 1), 0.2, np.float32)), "raw": True}
    textured = mi.load_dict({"type": "ilstd", "sigma_u": tex, "sigma_v": 0.3, "kd": 0.0})
    assert textured._use_aniso_stack and textured._stack is None and "none: Kd = 0" in str(textured)
    both = mi.load_dict({"type": "ilstd", "sigma_u": tex, "sigma_v": 0.3, "gamma": {**tex, "bitmap": mi.Bitmap(
        np.full((2, 2, 1), 2.5, np.float32))}, "kd": 0.5})
    assert "quadrature" in str(both)
    gamma_only = mi.load_dict({"type": "ilstd", "sigma_u": 0.2, "sigma_v": 0.3, "gamma": {**tex, "bitmap": mi.Bitmap(
        np.full((2, 2, 1), 2.5, np.float32))}, "kd": 0.0})
    assert gamma_only._use_aniso_gamma_stack and gamma_only._stack is None and "none: Kd = 0" in str(gamma_only)

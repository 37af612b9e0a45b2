"""Body tables at moving parameters (``BodyTableBasis``): a projection onto stored tables
against a table built at the same parameters and against the independent brute force of
``bsdf_reference`` (values within 0.5 %, derivatives within 1 % of central differences
of the reference, as elasticities like tests/test_body_stack.py), its rejection where
the stored tables do not span the new parameters, and the plugin's optimiser steps."""
import math

import numpy as np
import pytest

import drjit as dr
import mitsuba as mi
from drjit.llvm.ad import Array3f, Float

import bsdf_reference as R
from conftest import tiered
from ilstd.il._body_basis import BodyTableBasis
from ilstd.il._body_table import BodyTable

#: (gaf, σ, γ, ni) of the stored table; each test steps from there
CONFIGS = [("smith", 0.3, 3.0, 1.5), ("vcavity", 0.15, 1.8, 2.2), ("smith_separable", 0.6, 12.0, 1.2)]
FAST = [("smith", 0.3, 3.0, 1.5)]
#: Derivative tolerance (elasticities: relative, or absolute below 1), for every masking.  A
#: V-cavity rule that integrated across its switches missed ∂B/∂γ by 0.015 at θ ≈ 80°
#: (docs/accuracy.md#reduced-basis).
ELASTICITY_TOL = {"smith": 0.01, "smith_separable": 0.01, "vcavity": 0.01}
#: a step that the first stored table (value and Jacobian) spans to the tolerances
SMALL_STEP = 2e-3


def _params(values, grad=(0, 1, 2)):
    ps = [dr.opaque(Float, v) for v in values]
    for k in grad:
        dr.enable_grad(ps[k])
    return ps


def _vec(a):
    return Array3f(*[Float(np.ascontiguousarray(c)) for c in np.asarray(a, np.float32).T])


def _directions(n, seed):
    """Direction pairs up to 87°, a third of them with both θ in 75–87°."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.arange(n) % 3 == 0, 75.0, 0.0)
    th = np.radians(rng.uniform(lo[:, None], 87.0, (n, 2)))
    ph = rng.uniform(0, 2 * np.pi, (n, 2))
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    return np.asarray(d, np.float32).astype(np.float64)[:, 0], np.asarray(d, np.float32).astype(np.float64)[:, 1]


def _ref_body(i, o, values, gaf):
    s, g, n = values
    return R.body_integral_of(R._body_h(i, o, s, g, n, gaf), i, o, s, g)


def _stepped(values, k, step):
    out = list(values)
    out[k] = float(np.float32(out[k] * (1 + step)))
    return out


@pytest.fixture(scope="module")
def bases():
    """One basis per configuration with its first table (AD in σ, γ, ni), on first use."""
    cache = {}

    def get(gaf, *values):
        key = (gaf, *values)
        if key not in cache:
            basis = BodyTableBasis(gaf)
            basis.table(*_params(values))
            cache[key] = basis
        return cache[key]
    return get


def _theta_of_entries(table):
    grid = table.grid
    a, b = np.triu_indices(grid.n_theta)
    th = np.degrees(np.asarray(grid.theta_nodes()))
    return np.repeat(th[b], grid.n_phi)          # the larger θ of each half-table entry


@pytest.mark.parametrize(*tiered("gaf,sigma,gamma,ni", CONFIGS, fast=FAST))
def test_projection_matches_a_built_table(bases, gaf, sigma, gamma, ni):
    """A small step in each parameter is projected (no table built), and its half table
    and Jacobian columns match a table built at the new values."""
    basis = bases(gaf, sigma, gamma, ni)
    for k in range(3):
        values = _stepped((sigma, gamma, ni), k, SMALL_STEP)
        n_snap, n_proj = len(basis.snapshots), basis.projected
        table = basis.table(*_params(values))
        assert (len(basis.snapshots), basis.projected) == (n_snap, n_proj + 1), \
            f"parameter {k}: the step was not projected"
        built = BodyTable(*_params(values), gaf)
        keep = _theta_of_entries(built) <= 87.0
        err = np.abs(np.asarray(dr.detach(table._base)) - np.asarray(built._base))
        assert err[keep].max() < 1e-3, f"parameter {k}: max |Δ log R| {err[keep].max():.2e}"
        for j, col in built._cols.items():
            # the elasticity columns ∂ log R/∂ log p: rms error ≤ 2 % of max(rms, 1)
            a, b = values[j] * np.asarray(table._cols[j]), values[j] * np.asarray(col)
            err = np.sqrt(np.mean((a - b) ** 2))
            scale = max(np.sqrt(np.mean(b ** 2)), 1.0)
            assert err < 0.02 * scale, f"step in {k}: Jacobian column {j}: rms error {err:.3g}"


def test_curvature_vectors_reach_a_larger_step():
    """A slice of a stack (σ fixed, AD in γ and ni; the stacks' threshold 5e-3): a step of
    +5 % in γ and +6.7 % in ni together is projected when the snapshot also holds the change
    of its columns over 1 % steps (``curvature``), and the projection matches a table built
    there (log R within 1e-3 up to 87°, elasticity columns within 2 %); without them the same
    step builds a table."""
    start, step = (0.21, 2.0, 1.5), (0.21, 2.1, 1.6)
    counts = {}
    for curvature in (False, True):
        basis = BodyTableBasis("smith", max_snapshots=2, jacobian_tol=5e-3, curvature=curvature)
        basis.table(*_params(start, grad=(1, 2)))
        table = basis.table(*_params(step, grad=(1, 2)))
        counts[curvature] = (basis.built, basis.projected)
    assert counts == {False: (2, 0), True: (1, 1)}, counts
    built = BodyTable(*_params(step, grad=(1, 2)), "smith")
    keep = _theta_of_entries(built) <= 87.0
    err = np.abs(np.asarray(dr.detach(table._base)) - np.asarray(built._base))
    assert err[keep].max() < 1e-3, err[keep].max()
    for j, col in built._cols.items():
        a, b = step[j] * np.asarray(table._cols[j]), step[j] * np.asarray(col)
        assert np.sqrt(np.mean((a - b) ** 2)) < 0.02 * max(np.sqrt(np.mean(b ** 2)), 1.0), j


@pytest.mark.parametrize(*tiered("gaf,sigma,gamma,ni", CONFIGS, fast=FAST))
def test_projected_table_matches_bruteforce(bases, gaf, sigma, gamma, ni):
    """The projected table's B(i, o) within 0.5 % of the brute force, and its
    derivatives in σ, γ and ni within 1 % of central differences of the brute force
    (elasticities ∂ log B/∂ log p, or 0.01 absolute where they are below 1)."""
    basis = bases(gaf, sigma, gamma, ni)
    values = _stepped(_stepped((sigma, gamma, ni), 0, -SMALL_STEP), 2, SMALL_STEP / 2)
    ps = _params(values)
    table = basis.table(*ps)
    wi, wo = _directions(12, seed=7)
    b = table.eval(_vec(wi), _vec(wo))
    ref = np.array([_ref_body(i, o, values, gaf) for i, o in zip(wi, wo)])
    err = np.abs(np.asarray(dr.detach(b)) / ref - 1)
    assert err.max() < 5e-3, f"max error {err.max():.3%}"
    for k, name in enumerate(("sigma", "gamma", "ni")):
        dr.forward_from(ps[k], flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        grad = np.asarray(dr.grad(b), np.float64)
        dr.clear_grad(b)
        h = 1e-3 * values[k]
        up = np.array([_ref_body(i, o, _stepped(values, k, 1e-3), gaf) for i, o in zip(wi, wo)])
        dn = np.array([_ref_body(i, o, _stepped(values, k, -1e-3), gaf) for i, o in zip(wi, wo)])
        h = (_stepped(values, k, 1e-3)[k] - _stepped(values, k, -1e-3)[k])
        fd = (up - dn) / h
        el, el_ref = grad * values[k] / ref, fd * values[k] / ref
        tol = ELASTICITY_TOL[gaf]
        bad = np.abs(el - el_ref) > np.maximum(tol * np.abs(el_ref), tol)
        assert not bad.any(), (f"∂B/∂{name}: elasticity {el[bad][0]:.4f} vs reference "
                               f"{el_ref[bad][0]:.4f}")


def test_large_step_builds_a_table(bases):
    """A step the stored tables cannot represent builds a table, identical to one built
    directly; the basis keeps at most ``max_snapshots`` tables."""
    basis = BodyTableBasis("smith", max_snapshots=2)
    basis.table(*_params((0.3, 3.0, 1.5)))
    for n, values in enumerate([(0.45, 3.0, 1.5), (0.45, 6.0, 1.5)]):
        table = basis.table(*_params(values))
        assert basis.projected == 0 and len(basis.snapshots) == min(n + 2, 2)
        built = BodyTable(*_params(values), "smith")
        np.testing.assert_array_equal(np.asarray(dr.detach(table._base)), np.asarray(built._base))
    # the same values again re-attach the stored table
    again = basis.table(*_params((0.45, 6.0, 1.5)))
    assert again is basis.snapshots[-1] and basis.projected == 0


def test_projected_table_is_reciprocal(bases):
    basis = bases(*FAST[0])
    table = basis.table(*_params(_stepped(FAST[0][1:], 1, SMALL_STEP), grad=()))
    wi, wo = _directions(64, seed=3)
    a = np.asarray(table.eval(_vec(wi), _vec(wo)))
    b = np.asarray(table.eval(_vec(wo), _vec(wi)))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("kwargs", [{"check_entries": 0}, {"max_snapshots": 0}, {"value_tol": 0},
                                    {"jacobian_tol": -1.0}])
def test_basis_rejects_bad_settings(kwargs):
    with pytest.raises(ValueError, match="BodyTableBasis"):
        BodyTableBasis("smith", **kwargs)


def test_plugin_optimiser_steps_project():
    """An optimiser's steps (σ, γ and ni with gradients) in the plugin: the first builds
    the table with its Jacobian (the loaded one has none), the next ones are projected,
    and the value after the steps matches a plugin loaded at the final values."""
    values = {"sigma": 0.3, "gamma": 3.0, "ni": 1.5}
    bsdf = mi.load_dict({"type": "ilstd", **values, "kd": 0.7})
    params = mi.traverse(bsdf)
    for step in range(4):
        key = ("sigma", "gamma", "ni", "sigma")[step]
        values[key] = float(np.float32(values[key] * (1 + SMALL_STEP)))
        params[key] = mi.Float(values[key])
        for k in values:
            dr.enable_grad(params[k])
        params.update()
        for k in values:
            dr.disable_grad(params[k])
        params.update()          # the same values without AD: the last table, re-attached
    assert (bsdf._tables.projected, len(bsdf._tables.snapshots)) == (3, 2)
    params.update()
    ctx = mi.BSDFContext()
    ctx.component = 1
    wi, wo = _directions(200, seed=11)
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = _vec(wi)
    got = np.asarray(bsdf.eval(ctx, si, _vec(wo)))
    fresh = mi.load_dict({"type": "ilstd", **values, "kd": 0.7})
    want = np.asarray(fresh.eval(ctx, si, _vec(wo)))
    assert np.max(np.abs(got / want - 1)) < 1e-3
    assert math.isfinite(float(np.sum(got)))


def test_plugin_at_the_beckmann_limit_with_gradients():
    """γ = ∞ with gradients enabled: finite values (the table's AD attachment at γ = ∞ is
    a zero, not ∞ − ∞), finite gradients, the values of γ = 10¹³."""
    bsdf = mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": math.inf, "kd": 0.5})
    params = mi.traverse(bsdf)
    for k in ("sigma", "gamma", "ni"):
        dr.enable_grad(params[k])
    params.update()
    wi, wo = _directions(64, seed=4)
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = _vec(wi)
    value = bsdf.eval(mi.BSDFContext(), si, _vec(wo))
    dr.backward(dr.sum(value, axis=None))
    grads = [float(dr.grad(params[k])[0]) for k in ("sigma", "gamma", "ni")]
    assert all(math.isfinite(g) for g in grads) and grads[1] == 0
    near = mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": 1e13, "kd": 0.5})
    np.testing.assert_allclose(np.asarray(dr.detach(value)),
                               np.asarray(near.eval(mi.BSDFContext(), si, _vec(wo))), rtol=1e-6)

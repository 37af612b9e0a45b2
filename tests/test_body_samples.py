"""The body term at a fit's fixed directions for moving parameters (``BodySampleBasis``):
a projected iterate against the polar rule evaluated at all directions (values, and
forward-mode derivatives as elasticities), the rule where the stored iterates do not span
the new parameters, and small problems that store nothing."""
import numpy as np
import pytest

import drjit as dr
from drjit.llvm.ad import Array3f, Float

from ilstd.distributions import STD
from ilstd.il import InterfacedLambertian
from ilstd.il._body_quadrature import PolarBodyRule
from ilstd.il._body_samples import BodySampleBasis

N, M = 4096, 256
P0 = (0.25, 2.5, 1.5)


def _directions(n, seed=5):
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(0, 87.0, (n, 2)))
    ph = rng.uniform(0, 2 * np.pi, (n, 2))
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).astype(np.float32)
    vec = lambda a: Array3f(*[Float(np.ascontiguousarray(c)) for c in a.T])   # noqa: E731
    return vec(d[:, 0]), vec(d[:, 1])


def _params(values, grad=(0, 1, 2)):
    ps = [dr.opaque(Float, v) for v in values]
    for k in grad:
        dr.enable_grad(ps[k])
    return ps


def _model(ps, body, gaf="smith"):
    return InterfacedLambertian(STD(ps[0], ps[1], validate=False), ps[2], 1.0, gaf=gaf, body=body,
                                validate=False)


def _value_and_derivatives(ps, body, wi, wo):
    """B and its forward-mode derivatives in σ, γ, ni (NumPy)."""
    b = _model(ps, body).body_integral(wi, wo)
    out = [np.asarray(dr.detach(b), np.float64)]
    for p in ps:
        dr.forward_from(p, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        out.append(np.asarray(dr.grad(b), np.float64))
        dr.clear_grad(b)
    return out


@pytest.fixture(scope="module")
def setup():
    wi, wo = _directions(N)
    basis = BodySampleBasis(wi, wo, check_samples=M)
    basis.at(*_params(P0))          # the first iterate: a snapshot
    return basis, wi, wo


def test_small_step_is_projected_and_matches_the_rule(setup):
    basis, wi, wo = setup
    values = (P0[0] * 1.003, P0[1] * 0.998, P0[2] * 1.002)
    ps = _params(values)
    n_proj = basis.projected
    got = _value_and_derivatives(ps, basis.at(*ps), wi, wo)
    assert basis.projected == n_proj + 1 and len(basis.snapshots) == 1
    want = _value_and_derivatives(_params(values), PolarBodyRule(480), wi, wo)
    assert np.max(np.abs(got[0] / want[0] - 1)) < 1e-3
    for k in range(3):
        el, el_ref = values[k] * got[k + 1] / want[0], values[k] * want[k + 1] / want[0]
        rms = np.sqrt(np.mean((el - el_ref) ** 2))
        assert rms < 0.01 * max(np.sqrt(np.mean(el_ref ** 2)), 1), f"parameter {k}: rms {rms:.3g}"


def test_large_step_evaluates_the_rule(setup):
    basis, wi, wo = setup
    values = (0.5, 6.0, 1.3)
    ps = _params(values, grad=())
    n_snap = len(basis.snapshots)
    got = np.asarray(basis.at(*ps).integral(None, wi, wo))
    assert len(basis.snapshots) == n_snap + 1
    want = np.asarray(_model(_params(values, grad=()), PolarBodyRule(480)).body_integral(wi, wo))
    np.testing.assert_allclose(got, want, rtol=2e-6)


def test_other_directions_are_refused(setup):
    basis, wi, wo = setup
    body = basis.at(*_params(P0, grad=()))
    with pytest.raises(ValueError, match="other directions"):
        body.integral(None, wo, wi)


def test_small_problems_use_the_rule():
    wi, wo = _directions(3 * M)
    basis = BodySampleBasis(wi, wo, check_samples=M)
    assert isinstance(basis.at(*_params(P0)), PolarBodyRule) and not basis.snapshots


@pytest.mark.parametrize("kwargs", [{"check_samples": 0}, {"max_snapshots": 0}, {"value_tol": 0.0}])
def test_rejects_bad_settings(kwargs):
    wi, wo = _directions(8)
    with pytest.raises(ValueError, match="BodySampleBasis"):
        BodySampleBasis(wi, wo, **kwargs)

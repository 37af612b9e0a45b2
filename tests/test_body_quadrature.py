"""The polar body rule evaluated as one wide array (nodes as lanes, block sums) against
the same rule with its rings unrolled in the trace: the same nodes, so the same sum to
rounding, for both precisions, uniform and per-lane parameters, every masking option,
and the same forward- and reverse-mode derivatives.  Also: the wide form's trace does not
grow with the node count, and the rule inside a symbolic loop takes the unrolled form."""
import numpy as np
import pytest

import drjit as dr

from conftest import tiered
from ilstd.distributions import STD
from ilstd.il import InterfacedLambertian
from ilstd.il._body_quadrature import PolarBodyRule

GAFS = ("smith", "smith_separable", "vcavity")
NODES = 80          # the unrolled form's kernel stays quick to compile


def _dirs(rng, n, ft):
    th = np.radians(rng.uniform(0, 87, n))
    ph = rng.uniform(0, 2 * np.pi, n)
    return ft.Array3f(ft.Float(np.sin(th) * np.cos(ph)), ft.Float(np.sin(th) * np.sin(ph)),
                      ft.Float(np.cos(th)))


def _params(rng, n, ft, per_lane):
    if per_lane:
        return (ft.Float(rng.uniform(0.01, 1.5, n)), ft.Float(rng.uniform(1.55, 40.0, n)),
                ft.Float(rng.uniform(1.0, 2.5, n)))
    return dr.opaque(ft.Float, 0.4), dr.opaque(ft.Float, 1.8), dr.opaque(ft.Float, 1.5)


def _model(sigma, gamma, ni, gaf="smith"):
    return InterfacedLambertian(STD(sigma, gamma, validate=False), ni, 1.0, gaf=gaf,
                                validate=False)


@pytest.mark.parametrize(*tiered("gaf,per_lane", [(g, p) for g in GAFS for p in (False, True)],
                                 fast=[("smith", True), ("vcavity", False)]))
def test_wide_equals_unrolled(ftypes, gaf, per_lane):
    rng = np.random.default_rng(5)
    n = 400
    wi, wo = _dirs(rng, n, ftypes), _dirs(rng, n, ftypes)
    model = _model(*_params(rng, n, ftypes, per_lane), gaf=gaf)
    rule = PolarBodyRule(NODES)
    wide = rule.integral_wide(model, wi, wo).numpy()
    unrolled = rule.integral_unrolled(model, wi, wo).numpy()
    assert np.all(np.isfinite(wide)) and np.all(wide >= 0) and wide.max() > 0
    tol = 1e-13 if ftypes.double else 2e-6
    np.testing.assert_allclose(wide, unrolled, rtol=tol, atol=tol * np.abs(unrolled).max())


@pytest.mark.parametrize("name", ["sigma", "gamma", "ni"])
def test_wide_forward_derivatives_equal_unrolled(f32, name):
    rng = np.random.default_rng(6)
    wi, wo = _dirs(rng, 300, f32), _dirs(rng, 300, f32)
    grads = []
    for form in ("integral_wide", "integral_unrolled"):
        ps = dict(zip(("sigma", "gamma", "ni"), _params(rng, 1, f32, per_lane=False)))
        dr.enable_grad(ps[name])
        y = getattr(PolarBodyRule(NODES), form)(_model(ps["sigma"], ps["gamma"], ps["ni"]), wi, wo)
        dr.forward_from(ps[name])
        grads.append(dr.grad(y).numpy())
    scale = np.abs(grads[1]).max()
    assert scale > 0 and np.all(np.isfinite(grads[0]))
    np.testing.assert_allclose(grads[0], grads[1], rtol=0, atol=2e-5 * scale)


def test_wide_reverse_derivatives_per_lane_equal_unrolled(f32):
    rng = np.random.default_rng(7)
    n = 300
    wi, wo = _dirs(rng, n, f32), _dirs(rng, n, f32)
    sigma0 = rng.uniform(0.05, 1.0, n)
    grads = []
    for form in ("integral_wide", "integral_unrolled"):
        sigma = f32.Float(sigma0)
        dr.enable_grad(sigma)
        y = getattr(PolarBodyRule(NODES), form)(_model(sigma, dr.opaque(f32.Float, 3.0), 1.5), wi, wo)
        dr.backward(dr.sum(y))
        grads.append(dr.grad(sigma).numpy())
    np.testing.assert_allclose(grads[0], grads[1], rtol=2e-4, atol=1e-6 * np.abs(grads[1]).max())


def test_wide_trace_does_not_grow_with_nodes(f32):
    """The traced kernels of the wide form have the same operation count at 80 and 480
    nodes; the unrolled form's grows with the nodes."""
    rng = np.random.default_rng(8)
    wi, wo = _dirs(rng, 64, f32), _dirs(rng, 64, f32)
    model = _model(*_params(rng, 1, f32, per_lane=False))

    def ops(nodes, form):
        dr.kernel_history()                  # clear
        with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
            dr.eval(getattr(PolarBodyRule(nodes), form)(model, wi, wo))
            hist = dr.kernel_history()
        return sum(k.get("operation_count", 0) for k in hist if k["type"] == dr.KernelType.JIT)

    assert ops(80, "integral_wide") == ops(480, "integral_wide")
    assert ops(180, "integral_unrolled") > 1.5 * ops(80, "integral_unrolled")


def test_integral_in_symbolic_loop_is_unrolled(f32):
    """Inside a symbolic loop (as in a render) ``integral`` takes the unrolled form and
    gives the same values as outside it."""
    rng = np.random.default_rng(9)
    n = 100
    wi, wo = _dirs(rng, n, f32), _dirs(rng, n, f32)
    model = _model(*_params(rng, 1, f32, per_lane=False))
    rule = PolarBodyRule(NODES)
    outside = rule.integral(model, wi, wo).numpy()
    state = (dr.zeros(dr.uint32_array_t(f32.Float), n), dr.zeros(f32.Float, n))
    _, acc = dr.while_loop(state, lambda i, acc: i < 1,
                           lambda i, acc: (i + 1, acc + rule.integral(model, wi, wo)),
                           mode="symbolic")
    inside = acc.numpy()
    np.testing.assert_allclose(inside, outside, rtol=2e-6, atol=1e-7)

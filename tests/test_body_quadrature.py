"""The polar body rule evaluated as one wide array (nodes as lanes, block sums) and as a
symbolic loop over its rings, against the same rule with its rings unrolled in the trace:
the same nodes, so the same sum to rounding, for both precisions, uniform and per-lane
parameters, every masking option, and the same forward- and reverse-mode derivatives (the
loop's attached to its result, also inside an enclosing symbolic loop, as in PRB).  Also:
neither form's trace grows with the node count as the unrolled one does, and the rule
inside a symbolic loop takes the looped form."""
import numpy as np
import pytest

import drjit as dr

from conftest import tiered
from ilstd.distributions import STD
from ilstd.il import InterfacedLambertian
from ilstd.il._body_quadrature import PolarBodyRule

GAFS = ("smith", "smith_separable", "vcavity")
NODES = 80          # the unrolled form's kernel stays quick to compile
FORMS = ("integral_wide", "integral_looped")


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


@pytest.mark.parametrize(*tiered("form,gaf,per_lane", [(f, g, p) for f in FORMS for g in GAFS for p in (False, True)],
                                 fast=[(FORMS[0], "smith", True), (FORMS[0], "vcavity", False),
                                       (FORMS[1], "smith", False), (FORMS[1], "vcavity", True)]))
def test_form_equals_unrolled(ftypes, form, gaf, per_lane):
    rng = np.random.default_rng(5)
    n = 400
    wi, wo = _dirs(rng, n, ftypes), _dirs(rng, n, ftypes)
    model = _model(*_params(rng, n, ftypes, per_lane), gaf=gaf)
    rule = PolarBodyRule(NODES)
    value = getattr(rule, form)(model, wi, wo).numpy()
    unrolled = rule.integral_unrolled(model, wi, wo).numpy()
    assert np.all(np.isfinite(value)) and np.all(value >= 0) and value.max() > 0
    tol = 1e-13 if ftypes.double else 2e-6
    np.testing.assert_allclose(value, unrolled, rtol=tol, atol=tol * np.abs(unrolled).max())


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("name", ["sigma", "gamma", "ni"])
def test_forward_derivatives_equal_unrolled(f32, form, name):
    rng = np.random.default_rng(6)
    wi, wo = _dirs(rng, 300, f32), _dirs(rng, 300, f32)
    grads = []
    for f in (form, "integral_unrolled"):
        ps = dict(zip(("sigma", "gamma", "ni"), _params(rng, 1, f32, per_lane=False)))
        dr.enable_grad(ps[name])
        y = getattr(PolarBodyRule(NODES), f)(_model(ps["sigma"], ps["gamma"], ps["ni"]), wi, wo)
        dr.forward_from(ps[name])
        grads.append(dr.grad(y).numpy())
    scale = np.abs(grads[1]).max()
    assert scale > 0 and np.all(np.isfinite(grads[0]))
    np.testing.assert_allclose(grads[0], grads[1], rtol=0, atol=2e-5 * scale)


@pytest.mark.parametrize("form", FORMS)
def test_reverse_derivatives_per_lane_equal_unrolled(f32, form):
    rng = np.random.default_rng(7)
    n = 300
    wi, wo = _dirs(rng, n, f32), _dirs(rng, n, f32)
    sigma0 = rng.uniform(0.05, 1.0, n)
    grads = []
    for f in (form, "integral_unrolled"):
        sigma = f32.Float(sigma0)
        dr.enable_grad(sigma)
        y = getattr(PolarBodyRule(NODES), f)(_model(sigma, dr.opaque(f32.Float, 3.0), 1.5), wi, wo)
        dr.backward(dr.sum(y))
        grads.append(dr.grad(sigma).numpy())
    np.testing.assert_allclose(grads[0], grads[1], rtol=2e-4, atol=1e-6 * np.abs(grads[1]).max())


@pytest.mark.parametrize("gaf", ["smith", "vcavity"])
def test_looped_reverse_derivatives_inside_a_loop(f32, gaf):
    """Reverse mode through the looped form inside an enclosing symbolic loop, as PRB's
    adjoint pass runs it (``dr.backward_from`` in the loop body): the per-lane gradients in
    σu, σv, γ (anisotropic, per lane) and the uniform ni equal the wide form's."""
    rng = np.random.default_rng(10)
    n = 64
    wi, wo = _dirs(rng, n, f32), _dirs(rng, n, f32)
    values = [rng.uniform(0.1, 0.6, n), rng.uniform(0.1, 0.6, n), rng.uniform(1.6, 4.0, n), np.full(1, 1.5)]

    def model_of(ps):
        return InterfacedLambertian(STD((ps[0], ps[1]), ps[2], validate=False), ps[3], 1.0, gaf=gaf,
                                    validate=False)
    rule = PolarBodyRule(NODES)
    looped = [f32.Float(v) for v in values]
    dr.enable_grad(*looped)

    def body(i):
        with dr.resume_grad():
            dr.backward_from(rule.integral(model_of(looped), wi, wo))
        return (i + 1,)
    dr.while_loop((dr.zeros(dr.uint32_array_t(f32.Float), n),), lambda i: i < 1, body, mode="symbolic")
    wide = [f32.Float(v) for v in values]
    dr.enable_grad(*wide)
    dr.backward(rule.integral_wide(model_of(wide), wi, wo))
    for a, b in zip(looped, wide):
        got, want = dr.grad(a).numpy(), dr.grad(b).numpy()
        assert np.all(np.isfinite(got)) and np.abs(want).max() > 0
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5 * np.abs(want).max())


def test_trace_does_not_grow_with_nodes(f32):
    """The traced kernels of the wide form have the same operation count at 80 and 480
    nodes; the looped form's kernel holds one ring (at 480 nodes it is smaller than the
    unrolled form's at 80), and the unrolled form's grows with the nodes."""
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
    assert ops(480, "integral_looped") < ops(80, "integral_unrolled")
    assert ops(180, "integral_unrolled") > 1.5 * ops(80, "integral_unrolled")


def test_integral_in_symbolic_loop_is_looped(f32):
    """Inside a symbolic loop (as in a render) ``integral`` takes the looped form and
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


@pytest.mark.parametrize("form", FORMS)
def test_vcavity_gradients_are_finite_where_the_ratios_coincide(f32, form):
    """Under V-cavity masking the circles are split where the two ratios are equal; for
    ``i ∥ o`` (retro-reflection, and the normal) they are equal everywhere, and that split is
    dropped.  Reverse-mode gradients in σu, σv, γ and ni there are finite and equal the
    forward-mode ones."""
    th, ph = np.radians([30.0, 60.0, 85.0, 0.0]), np.radians([10.0, 200.0, 90.0, 0.0])
    w = f32.Array3f(f32.Float(np.sin(th) * np.cos(ph)), f32.Float(np.sin(th) * np.sin(ph)), f32.Float(np.cos(th)))
    rule = PolarBodyRule(480)
    assert rule.vcavity_rule is not None

    def body(ps):
        model = InterfacedLambertian(STD((ps[0], ps[1]), ps[2], validate=False), ps[3], 1.0, gaf="vcavity",
                                     validate=False)
        return getattr(rule, form)(model, w, w)
    values = (0.3, 0.5, 2.0, 1.5)
    ps = [f32.Float(v) for v in values]
    dr.enable_grad(*ps)
    y = body(ps)
    dr.backward(dr.sum(y))
    reverse = np.array([dr.grad(p).numpy()[0] for p in ps])
    forward = []
    for k in range(4):
        qs = [f32.Float(v) for v in values]
        dr.enable_grad(qs[k])
        y = body(qs)
        dr.forward_from(qs[k])
        forward.append(dr.grad(y).numpy().sum())
    assert np.all(np.isfinite(reverse)) and np.all(np.isfinite(y.numpy()))
    np.testing.assert_allclose(reverse, forward, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("per_lane", [False, True])
def test_vcavity_split_forms_agree(f32, per_lane):
    """With the circles split at the V-cavity switches (from 330 nodes on; 80 nodes do not
    split), the wide and the looped forms sum the same nodes, and fewer nodes than that fall
    back to the two allowed arcs."""
    rng = np.random.default_rng(12)
    n = 200
    wi, wo = _dirs(rng, n, f32), _dirs(rng, n, f32)
    model = _model(*_params(rng, n, f32, per_lane), gaf="vcavity")
    rule = PolarBodyRule(480)
    assert rule.splits(model) and not PolarBodyRule(320).splits(model)
    assert rule.nodes_per_pair(True) == rule.nodes_per_pair(False) == 480
    wide, looped = rule.integral_wide(model, wi, wo).numpy(), rule.integral_looped(model, wi, wo).numpy()
    assert np.all(np.isfinite(wide)) and wide.max() > 0
    np.testing.assert_allclose(looped, wide, rtol=2e-6, atol=2e-6 * wide.max())


def test_vcavity_pieces_split_at_the_switches():
    """The six pieces of a circle under V-cavity masking tile the allowed arcs exactly,
    and the masking ``min(1, ratio_i, ratio_o)`` has no kink inside any piece: at 25 points
    of each piece it is one smooth branch (1, ratio_i or ratio_o) throughout.  The two
    allowed pieces alone have kinks on many of the same circles."""
    from drjit.llvm.ad import Array3f64, Float64
    from ilstd.il._body_arcs import VCAVITY_PIECES, allowed_arc, allowed_pieces, vcavity_pieces

    rng = np.random.default_rng(11)
    n = 2000
    th = np.radians(rng.uniform(40, 89, (n, 2)))
    ph = rng.uniform(0, 2 * np.pi, (n, 2))
    su, sv = rng.uniform(0.1, 1.5, n), rng.uniform(0.1, 1.5, n)
    r = np.exp(rng.uniform(np.log(0.05), np.log(50), n))
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    wi, wo = (Array3f64(*[Float64(d[:, j, c]) for c in range(3)]) for j in (0, 1))
    SU, SV, Rr = Float64(su), Float64(sv), Float64(r)
    arcs = []
    for v in (wi, wo):
        x, y = SU * v.x, SV * v.y
        arcs.append(allowed_arc(dr.atan2(y, x), dr.sqrt(x * x + y * y) * Rr, v.z))
    two = allowed_pieces(*arcs)
    six = vcavity_pieces(two, *arcs, SU, SV, wi, wo)
    assert len(six) == VCAVITY_PIECES
    np.testing.assert_allclose(sum(p[1].numpy() for p in six), sum(p[1].numpy() for p in two), atol=1e-9)
    x = np.linspace(0.02, 0.98, 25)

    def circles_with_kinks(pieces):
        bad = np.zeros(n, bool)
        for start, length in pieces:
            s0, ln = start.numpy(), length.numpy()
            phi = s0[:, None] + ln[:, None] * x[None]
            dots = []
            for j in (0, 1):   # v·m for m ∝ (−σu r cos φ, −σv r sin φ, 1)
                v = d[:, j]
                dots.append(v[:, 2, None] - r[:, None] * (su[:, None] * v[:, 0, None] * np.cos(phi) +
                                                          sv[:, None] * v[:, 1, None] * np.sin(phi)))
            used = ln > 1e-6
            assert np.all(dots[0][used] > -1e-9) and np.all(dots[1][used] > -1e-9)   # allowed
            ratios = [2 * d[:, j, 2, None] / np.maximum(dots[j], 1e-300) for j in (0, 1)]
            branch = np.argmin(np.stack([np.ones_like(ratios[0])] + ratios), 0)
            bad |= used & np.any(branch != branch[:, :1], axis=1)
        return bad.sum()
    assert circles_with_kinks(six) == 0
    assert circles_with_kinks(two) > n // 10

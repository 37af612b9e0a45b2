"""The bit-split float32 log2 / exp2 of ilstd._numerics.fastmath, against float64 NumPy."""
import drjit as dr
import numpy as np
import pytest

from conftest import F32, F64
from ilstd._numerics import fastmath as fm

F = F32.Float


def _f64(x):
    return np.array(x, dtype=np.float64)


def test_log2_accuracy():
    rng = np.random.default_rng(1)
    x = np.concatenate([10 ** rng.uniform(-37.9, 38.5, 300000), rng.uniform(0.5, 2.0, 300000),
                        [1.0, 2.0, 0.5, np.sqrt(0.5), np.sqrt(2.0), 3.4e38, 1.2e-38]]).astype(np.float32)
    ref = np.log2(x.astype(np.float64))
    err = np.abs(_f64(fm.log2(F(x))) - ref) / np.maximum(np.abs(ref), 1)
    # measured 7.9e-8 (Dr.Jit's dr.log2: 6.4e-8)
    assert err.max() < 1.5e-7, err.max()
    assert _f64(fm.log2(F([1.0, 2.0, 0.5, 1024.0]))).tolist() == [0.0, 1.0, -1.0, 10.0]


def test_log2_1m_keeps_the_precision_of_y():
    """``x = fl(1 − y)`` has lost most digits of ``y``; log2_1m must not."""
    rng = np.random.default_rng(2)
    y = 10 ** rng.uniform(-12, -0.001, 300000)
    y32 = y.astype(np.float32)
    x32 = (1 - y).astype(np.float32)
    got = _f64(fm.log2_1m(F(x32), F(y32)))
    ref = np.where(y32 < 0.29, np.log1p(-y32.astype(np.float64)), np.log(x32.astype(np.float64))) / np.log(2)
    rel = np.abs(got / ref - 1)
    assert rel.max() < 3e-7, rel.max()          # measured 1.7e-7
    # the plain log2 of the rounded x is far off for small y: the test can fail
    naive = _f64(fm.log2(F(x32)))
    assert np.max(np.abs(naive / ref - 1)) > 1e-2


def test_exp2_accuracy():
    rng = np.random.default_rng(3)
    p = np.concatenate([rng.uniform(-126, 127, 300000), rng.uniform(-1, 1, 100000)]).astype(np.float32)
    ref = 2.0 ** p.astype(np.float64)
    got = _f64(fm.exp2(F(p)))
    rel = np.abs(got / ref - 1)
    assert rel.max() < 1.5e-7, rel.max()        # measured 6.6e-8
    assert _f64(fm.exp2(F([0.0, 1.0, -1.0, 10.0]))).tolist() == [1.0, 2.0, 0.5, 1024.0]
    edge = _f64(fm.exp2(F([-127.0, -200.0, 200.0, 127.0])))
    assert edge[0] == 0 and edge[1] == 0 and np.isfinite(edge[2]) and edge[2] == edge[3] > 1e38



def test_log2_1m_shifted_argument_and_the_exponent_boundaries():
    """``x`` passed as ``2^120 (1 − y)`` gives ``log2(1 − y)``, across the whole float32 range
    and at the edges ``√½``, ``√2`` of the split's zero exponent (where ``f = −y`` takes over)."""
    rng = np.random.default_rng(5)
    x = np.concatenate([10 ** rng.uniform(-36, 0, 200000), rng.uniform(0.70, 0.72, 100000),
                        rng.uniform(1.40, 1.43, 100000), np.sqrt([0.5, 2.0])]).astype(np.float64)
    y = 1 - x
    ref = np.log2(x)
    for shift in (0, 120):
        xs = (x * 2.0 ** shift).astype(np.float32)
        got = _f64(fm.log2_1m(F(xs), F(y.astype(np.float32)), shift=shift))
        err = np.abs(got - ref) / np.maximum(np.abs(ref), 1)
        assert err.max() < 1.5e-7, (shift, err.max())      # measured 1.2e-7


def test_exp2_without_the_upper_clamp():
    p = np.concatenate([np.linspace(-200, 127, 100001), [0.0, -126.5]]).astype(np.float32)
    assert np.array_equal(_f64(fm.exp2(F(p), clip_high=False)), _f64(fm.exp2(F(p))))


@pytest.mark.parametrize('fn,deriv', [
    (lambda x: fm.log2(x), lambda x: 1 / (x * np.log(2))),
    (lambda x: fm.log2_1m(x, 1 - x), lambda x: 1 / (x * np.log(2))),
    (lambda x: fm.exp2(x), lambda x: 2 ** x * np.log(2)),
])
def test_derivatives_forward_and_reverse(fn, deriv):
    xs = np.array([0.01, 0.3, 0.9, 0.999], dtype=np.float32)
    x = F(xs)
    dr.enable_grad(x)
    y = fn(x)
    dr.backward(y)
    rev = _f64(dr.grad(x))
    x2 = F(xs)
    dr.enable_grad(x2)
    dr.set_grad(x2, 1.0)
    fwd = _f64(dr.forward_to(fn(x2)))
    ref = deriv(xs.astype(np.float64))
    np.testing.assert_allclose(rev, ref, rtol=1e-6)
    np.testing.assert_allclose(fwd, ref, rtol=1e-6)


def test_other_types_use_drjit_functions():
    x = F64.Float([0.25, 3.0])
    assert not fm.fast_path(x) and fm.fast_path(F([1.0]))
    np.testing.assert_allclose(_f64(fm.log2(x)), np.log2([0.25, 3.0]), rtol=1e-15)
    np.testing.assert_allclose(_f64(fm.exp2(x)), [2 ** 0.25, 8.0], rtol=1e-15)
    np.testing.assert_allclose(_f64(fm.log2_1m(F64.Float([1 - 1e-10]), F64.Float([1e-10]))),
                               np.log1p(-1e-10) / np.log(2), rtol=1e-14)
    assert fm.log2(8.0) == 3.0 and fm.exp2(3.0) == 8.0


def test_log1p_and_asinh_accuracy():
    rng = np.random.default_rng(4)
    v = np.concatenate([10 ** rng.uniform(-30, 30, 200000), -rng.uniform(0, 0.999, 100000)]).astype(np.float32)
    rel = np.abs(_f64(fm.log1p(F(v))) / np.log1p(v.astype(np.float64)) - 1)
    assert rel.max() < 5e-7, rel.max()                              # measured 3.0e-7
    x = np.concatenate([10 ** rng.uniform(-30, 30, 200000), -10 ** rng.uniform(-30, 30, 200000),
                        rng.uniform(-3, 3, 200000), [0.0]]).astype(np.float32)
    ref = np.arcsinh(x.astype(np.float64))
    got = _f64(fm.asinh(F(x)))
    rel = np.abs(got - ref) / np.maximum(np.abs(ref), 1e-38)
    assert rel.max() < 5e-7, rel.max()                              # measured 3.0e-7 (Dr.Jit 2.3e-7)
    xa = F([0.5, -2.0])
    dr.enable_grad(xa)
    dr.backward(fm.asinh(xa))
    np.testing.assert_allclose(_f64(dr.grad(xa)), 1 / np.sqrt(1 + np.array([0.25, 4.0])), rtol=1e-6)


def test_sampler_sinh():
    """``x̃ = sinh ξ`` of the visible sampler (distributions.base._sinh_slope) by the fast exp:
    absolute precision near 0, relative ~|ξ| · 1.8e-7 above, finite over the sampler's range."""
    from ilstd.distributions.base import _sinh_slope
    xi = np.concatenate([np.linspace(-69.07, 35, 400001), np.linspace(-1, 1, 100001)]).astype(np.float32)
    got = _f64(_sinh_slope(F(xi)))
    ref = np.sinh(xi.astype(np.float64))
    small = np.abs(xi) < 1
    assert np.all(np.isfinite(got))
    assert np.max(np.abs(got - ref)[small]) < 3e-7
    assert np.max(np.abs(got[~small] / ref[~small] - 1) / np.abs(xi[~small])) < 2.5e-7
    # its derivative is cosh ξ, finite up to the clamp (the chain rule through 1/e overflowed)
    x = F(np.array([-69.0, -50.0, -1.0, 0.0, 2.0, 35.0], dtype=np.float32))
    dr.enable_grad(x)
    dr.backward(dr.sum(_sinh_slope(x)))
    d = _f64(dr.grad(x))
    assert np.all(np.isfinite(d))
    assert np.allclose(d, np.cosh(_f64(dr.detach(x))), rtol=1e-5)

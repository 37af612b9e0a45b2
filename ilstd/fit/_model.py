"""Parameter vector ↔ physical parameters, and the residuals of the IL-STD model in Dr.Jit.

The solvers work on an unconstrained vector ``p``; the physical parameters follow by
reparameterisation, so every bound holds by construction:

    σ = exp(p_σ),   γ = 1.5 + exp(p_γ),   ni = 1 + exp(p_ni),   Kd_c = sigmoid(p_c)  (c = R, G, B).

:class:`Model` evaluates :class:`ilstd.InterfacedLambertian` with :class:`ilstd.distributions.STD`
on all samples at once, in ``drjit.llvm.ad`` float32, from a list of width-1 ``Float`` parameters
(made opaque by the caller, so new values never recompile kernels).
"""
from __future__ import annotations

import math

import drjit as dr
import numpy as np
from drjit.llvm.ad import Array3f, Float

from ..distributions import STD
from ..il import GAF_OPTIONS, InterfacedLambertian

__all__ = ["PARAM_NAMES", "LOSSES", "to_physical", "to_unconstrained", "Model"]

#: Names of the entries of the full parameter vector, in order.
PARAM_NAMES = ("sigma", "gamma", "ni", "kd_r", "kd_g", "kd_b")
#: Residual definitions.
LOSSES = ("l2", "log_cos")

_GAMMA_MIN = 1.5
_NI_MIN = 1.0


def _sigmoid(x):
    return 1 / (1 + dr.exp(-x))


def to_physical(name, p):
    """Map one unconstrained value (float or Dr.Jit array) to its physical value."""
    exp = dr.exp if dr.is_array_v(p) else math.exp
    if name == "sigma":
        return exp(p)
    if name == "gamma":
        return _GAMMA_MIN + exp(p)
    if name == "ni":
        return _NI_MIN + exp(p)
    if name.startswith("kd"):
        return _sigmoid(p) if dr.is_array_v(p) else 1 / (1 + math.exp(-p))
    raise ValueError(f"unknown parameter {name!r}")


def to_unconstrained(name, v):
    """Inverse of :func:`to_physical` for a Python float (raises ValueError out of bounds)."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name!r} must be finite, got {v!r}")
    if name == "sigma":
        if v <= 0:
            raise ValueError(f"'sigma' must be > 0, got {v!r}")
        return math.log(v)
    if name == "gamma":
        if v <= _GAMMA_MIN:
            raise ValueError(f"'gamma' must be > 1.5, got {v!r}")
        return math.log(v - _GAMMA_MIN)
    if name == "ni":
        if v <= _NI_MIN:
            raise ValueError(f"'ni' must be > 1 (for a free fit), got {v!r}")
        return math.log(v - _NI_MIN)
    if name.startswith("kd"):
        if not 0 < v < 1:
            raise ValueError(f"{name!r} must be in (0, 1) (for a free fit), got {v!r}")
        return math.log(v / (1 - v))
    raise ValueError(f"unknown parameter {name!r}")


def make_brdf(sigma, gamma, ni, kd, *, gaf="smith", body_samples=32):
    """The IL-STD BRDF for physical parameters (``kd`` a 3-sequence or ``Array3f``)."""
    kd = kd if isinstance(kd, Array3f) else Array3f(*[Float(k) if not dr.is_array_v(k) else k
                                                        for k in kd])
    dist = STD(sigma, gamma, validate=False)
    return InterfacedLambertian(dist, ni, kd, gaf=gaf, body_samples=body_samples, validate=False)


def eval_brdf(wi, wo, sigma, gamma, ni, kd, *, gaf="smith", body_samples=32):
    """NumPy convenience: f_r (N×3, no cosine) of IL-STD at NumPy directions ``wi``, ``wo``."""
    wi_d = Array3f(*[Float(np.ascontiguousarray(c, dtype=np.float32)) for c in np.asarray(wi).T])
    wo_d = Array3f(*[Float(np.ascontiguousarray(c, dtype=np.float32)) for c in np.asarray(wo).T])
    args = [dr.opaque(Float, float(v)) for v in (sigma, gamma, ni)]
    kd_d = Array3f(*[dr.opaque(Float, float(k)) for k in kd])
    with dr.suspend_grad():
        f = make_brdf(*args, kd_d, gaf=gaf, body_samples=body_samples).eval(wi_d, wo_d)
        return np.asarray(f.numpy(), dtype=np.float64).T.reshape(-1, 3)


class Model:
    """Residuals ``r(p)`` (3N values, channel-major) of IL-STD against the data.

    ``free``: names (a subset of :data:`PARAM_NAMES`, in order) of the entries of ``p``;
    ``fixed``: {name: physical value} for the others.
    """

    def __init__(self, wi, wo, f, *, free, fixed, loss="log_cos", gaf="smith", body_samples=32):
        if loss not in LOSSES:
            raise ValueError(f"'loss' must be one of {LOSSES}, got {loss!r}")
        if gaf not in GAF_OPTIONS:
            raise ValueError(f"'gaf' must be one of {GAF_OPTIONS}, got {gaf!r}")
        self.free = tuple(free)
        self.fixed = dict(fixed)
        self.loss = loss
        self.gaf = gaf
        self.body_samples = body_samples
        self.n = wi.shape[0]
        self.n_out = 3 * self.n
        as_f = lambda c: Float(np.ascontiguousarray(c, dtype=np.float32))  # noqa: E731
        self.wi = Array3f(*[as_f(c) for c in wi.T])
        self.wo = Array3f(*[as_f(c) for c in wo.T])
        cos_o = np.clip(wo[:, 2], 0, None)
        self._cos_o = as_f(cos_o)
        if loss == "log_cos":
            target = np.log1p(np.clip(f, 0, None) * cos_o[:, None])
        else:
            target = f
        self.target = Array3f(*[as_f(c) for c in np.asarray(target).T])
        dr.eval(self.wi, self.wo, self._cos_o, self.target)

    def physical(self, ps):
        """{name: physical value (Dr.Jit Float)} from the free list ``ps``."""
        vals = {}
        for name, p in zip(self.free, ps):
            vals[name] = to_physical(name, p)
        for name, v in self.fixed.items():
            vals[name] = dr.opaque(Float, float(v))
        return vals

    def brdf(self, ps):
        v = self.physical(ps)
        kd = Array3f(v["kd_r"], v["kd_g"], v["kd_b"])
        return make_brdf(v["sigma"], v["gamma"], v["ni"], kd, gaf=self.gaf,
                         body_samples=self.body_samples)

    def residual(self, ps):
        """``Array3f`` of residuals (one lane per sample, one component per channel)."""
        fm = self.brdf(ps).eval(self.wi, self.wo)
        if self.loss == "log_cos":
            fm = dr.log(1 + dr.maximum(fm, 0) * self._cos_o)
        return fm - self.target

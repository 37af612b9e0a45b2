"""Parameter vector ↔ physical parameters, and the residuals of the IL-STD model in Dr.Jit.

The solvers work on an unconstrained vector ``p``; the physical parameters follow by
reparameterisation, so every bound holds by construction:

    σ = exp(p_σ),   γ = 1 + 1/u,  u = u_max (1 + sin p_γ)/2,   ni = 1 + sinh²(p_ni),
    Kd_c = (1 + sin p_c)/2

(c = R, G, B; u_max = 1/(γ_min − 1), γ_min = 1.5 + 10⁻³).  γ lives in ``u = 1/(γ − 1) ∈ [0,
u_max]``, which includes the Beckmann limit u = 0 (γ = ∞, reported as ``math.inf``).  The
bounds γ_min, γ = ∞, ni = 1, Kd = 0 and Kd = 1 are reached at *finite* p (with zero slope
there, as MINUIT's transforms), and sinh² grows like e^{2p}/4, so large ni keeps a
logarithmic scale.

The *regular* coordinates ``q = (σ, u, ni, Kd)`` (:func:`regular`) are those in which the
model is smooth with a non-zero derivative at every bound: the Jacobian is taken in them
(Dr.Jit forward mode) and chained to ``p`` by ``dq/dp``, and the covariance of the fit is
computed in them (docs/theory/fitting.md#standard-errors).  Measured optima often sit on a bound (the vinyl
film: γ → 1.5, Kd_b → 0, Kd_r → 1); with exp/sigmoid maps p ran off to ±∞ there and
Levenberg–Marquardt's step-size test never passed (≈ 160 steps on cg_sunflower).

:class:`Model` evaluates :class:`ilstd.InterfacedLambertian` with :class:`ilstd.distributions.STD`
on all samples at once, in ``drjit.llvm.ad`` float32, from a list of width-1 ``Float`` parameters
(made opaque by the caller, so new values never recompile kernels).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import drjit as dr
import numpy as np
import numpy.typing as npt
from drjit.llvm.ad import Array3f, Float

from ..distributions import STD
from ..il import DEFAULT_BODY_SAMPLES, GAF_OPTIONS, InterfacedLambertian
from ..il._body_samples import BodySampleBasis

#: Parameters that enter the kernels nonlinearly (Jacobian columns by forward-mode AD); the
#: Kd columns are analytic, see :meth:`Model.value_and_jacobian`.
_NONLINEAR = ("sigma", "gamma", "ni")

__all__ = ["PARAM_NAMES", "LOSSES", "GAMMA_MIN", "U_MAX", "U_JACOBIAN", "to_physical", "d_physical",
           "to_unconstrained", "regular", "Model"]

#: Names of the entries of the full parameter vector, in order.
PARAM_NAMES = ("sigma", "gamma", "ni", "kd_r", "kd_g", "kd_b")
#: Residual definitions.
LOSSES = ("l2", "log_cos")

#: Smallest γ a fit can reach (the STD is normalisable for γ > 1.5 only).
GAMMA_MIN = 1.5 + 1e-3
_GAMMA_MIN = GAMMA_MIN
_NI_MIN = 1.0
#: Largest ``u = 1/(γ − 1)`` (γ = γ_min); u = 0 is γ = ∞.
U_MAX = 1 / (GAMMA_MIN - 1)
#: The γ column of the Jacobian is taken at ``max(u, U_JACOBIAN)`` (γ ≤ 10⁴ + 1).  Near u = 0
#: the model is ``r₀ + r₁ u + O(u²)`` (the expansion around Beckmann,
#: docs/theory/std.md#the-beckmann-limit), so the slope there is that at 0 to O(10⁻⁴), while
#: the float32 rounding of ∂r/∂γ (~1e-16 absolute) times ``dγ/du = −1/u²`` would swamp it
#: below ~10⁻⁶.
U_JACOBIAN = 1e-4


def _gamma_of_u(u):
    """γ = 1 + 1/u (``math.inf`` at u = 0)."""
    return math.inf if u <= 0 else 1 + 1 / u


def to_physical(name, p, ni_max=None):
    """Map one unconstrained value (float or Dr.Jit array) to its physical value.

    ``ni_max``: optional upper bound of ni; then ni = 1 + (ni_max − 1)(1 + sin p)/2."""
    arr = dr.is_array_v(p)
    exp, sinh, sin = (dr.exp, dr.sinh, dr.sin) if arr else (math.exp, math.sinh, math.sin)
    if name == "ni" and ni_max is not None:
        return _NI_MIN + (ni_max - _NI_MIN) * 0.5 * (1 + sin(p))
    if name == "sigma":
        return exp(p)
    if name == "gamma":
        u = U_MAX * 0.5 * (1 + sin(p))
        # u = 0: γ = ∞ (STD clamps γ to its Beckmann switch, so a huge finite value is the same)
        return 1 + 1 / dr.maximum(u, 1e-30) if arr else _gamma_of_u(u)
    if name == "ni":
        return _NI_MIN + dr.square(sinh(p)) if arr else _NI_MIN + sinh(p) ** 2
    if name.startswith("kd"):
        return 0.5 * (1 + sin(p))
    raise ValueError(f"unknown parameter {name!r}")


def d_physical(name, p, ni_max=None):
    """d(physical)/dp of :func:`to_physical` for a Python float or NumPy array (γ:
    ``−(du/dp)/u²``, ``−inf`` at u = 0)."""
    p = np.asarray(p, dtype=np.float64)
    if name == "ni" and ni_max is not None:
        return (ni_max - _NI_MIN) * 0.5 * np.cos(p)
    if name == "sigma":
        return np.exp(p)
    if name == "gamma":
        u = U_MAX * 0.5 * (1 + np.sin(p))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(u > 0, -(U_MAX * 0.5 * np.cos(p)) / np.square(np.maximum(u, 1e-300)), -np.inf)
    if name == "ni":
        return np.sinh(2 * p)
    if name.startswith("kd"):
        return 0.5 * np.cos(p)
    raise ValueError(f"unknown parameter {name!r}")


def to_unconstrained(name, v, ni_max=None):
    """Inverse of :func:`to_physical` for a Python float (raises ValueError out of bounds)."""
    v = float(v)
    if name == "ni" and ni_max is not None:
        if not _NI_MIN <= v <= ni_max:
            raise ValueError(f"'ni' must be in [1, {ni_max}], got {v!r}")
        return math.asin(2 * (v - _NI_MIN) / (ni_max - _NI_MIN) - 1)
    if name == "gamma" and v == math.inf:
        return -math.pi / 2
    if not math.isfinite(v):
        raise ValueError(f"{name!r} must be finite, got {v!r}")
    if name == "sigma":
        if v <= 0:
            raise ValueError(f"'sigma' must be > 0, got {v!r}")
        return math.log(v)
    if name == "gamma":
        if v <= 1.5:
            raise ValueError(f"'gamma' must be > 1.5, got {v!r}")
        u = min(1 / (v - 1), U_MAX)
        return math.asin(min(max(2 * u / U_MAX - 1, -1.0), 1.0))
    if name == "ni":
        if v < _NI_MIN:
            raise ValueError(f"'ni' must be >= 1, got {v!r}")
        return math.asinh(math.sqrt(v - _NI_MIN))
    if name.startswith("kd"):
        if not 0 <= v <= 1:
            raise ValueError(f"{name!r} must be in [0, 1], got {v!r}")
        return math.asin(2 * v - 1)
    raise ValueError(f"unknown parameter {name!r}")


def regular(name, p, ni_max=None):
    """``(q, dq/dp)``: the regular coordinate of one parameter at the unconstrained ``p`` (a
    Python float): σ, ``u = 1/(γ − 1)``, ni, Kd (all physical except γ's ``u``)."""
    p = float(p)
    if name == "gamma":
        return U_MAX * 0.5 * (1 + math.sin(p)), U_MAX * 0.5 * math.cos(p)
    return float(to_physical(name, p, ni_max)), float(d_physical(name, p, ni_max))


def _from_regular(name, q):
    """The physical value (Dr.Jit) of a regular coordinate ``q`` (Dr.Jit)."""
    return 1 + 1 / dr.maximum(q, 1e-30) if name == "gamma" else q


def make_brdf(sigma, gamma, ni, kd, *, gaf="smith", body_samples=DEFAULT_BODY_SAMPLES, body=None):
    """The IL-STD BRDF for physical parameters (``kd`` a 3-sequence or ``Array3f``;
    ``body``: its body evaluator, default the polar rule)."""
    kd = kd if isinstance(kd, Array3f) else Array3f(*[Float(k) if not dr.is_array_v(k) else k
                                                        for k in kd])
    dist = STD(sigma, gamma, validate=False)
    return InterfacedLambertian(dist, ni, kd, gaf=gaf, body_samples=body_samples, body=body,
                                validate=False)


def eval_brdf(wi: npt.ArrayLike, wo: npt.ArrayLike, sigma: float, gamma: float, ni: float,
              kd: Sequence[float], *, gaf: str = "smith", body_samples: int = DEFAULT_BODY_SAMPLES) -> np.ndarray:
    """NumPy convenience: f_r (N×3, no cosine) of IL-STD at NumPy directions ``wi``, ``wo``."""
    wi_d = Array3f(*[Float(np.ascontiguousarray(c, dtype=np.float32)) for c in np.asarray(wi).T])
    wo_d = Array3f(*[Float(np.ascontiguousarray(c, dtype=np.float32)) for c in np.asarray(wo).T])
    sigma_d, gamma_d, ni_d = (dr.opaque(Float, float(v)) for v in (sigma, gamma, ni))
    kd_d = Array3f(*[dr.opaque(Float, float(k)) for k in kd])
    with dr.suspend_grad():
        f = make_brdf(sigma_d, gamma_d, ni_d, kd_d, gaf=gaf, body_samples=body_samples).eval(wi_d, wo_d)
        return np.asarray(f.numpy(), dtype=np.float64).T.reshape(-1, 3)


class Model:
    """Residuals ``r(p)`` (3N values, channel-major) of IL-STD against the data.

    ``free``: names (a subset of :data:`PARAM_NAMES`, in order) of the entries of ``p``;
    ``fixed``: {name: physical value} for the others.
    """

    def __init__(self, wi, wo, f, *, free, fixed, loss="log_cos", gaf="smith", body_samples=DEFAULT_BODY_SAMPLES,
                 ni_max=None):
        if loss not in LOSSES:
            raise ValueError(f"'loss' must be one of {LOSSES}, got {loss!r}")
        if gaf not in GAF_OPTIONS:
            raise ValueError(f"'gaf' must be one of {GAF_OPTIONS}, got {gaf!r}")
        self.free = tuple(free)
        self.fixed = dict(fixed)
        self.loss = loss
        self.gaf = gaf
        self.body_samples = body_samples
        self.ni_max = ni_max
        self.n = wi.shape[0]
        self.n_out = 3 * self.n
        self.wi_np, self.wo_np, self.f_np = wi, wo, np.asarray(f, dtype=np.float64)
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
        # float64 copies for the NumPy side of value_and_jacobian (the float32 rounding of the
        # Dr.Jit copies is kept, so both paths give the same residuals)
        self._cos_np = np.asarray(self._cos_o.numpy(), dtype=np.float64)
        self._target_np = np.asarray(self.target.numpy(), dtype=np.float64).reshape(3, -1)
        dr.eval(self.wi, self.wo, self._cos_o, self.target)
        self.body = BodySampleBasis(self.wi, self.wo, gaf, body_samples)

    def physical(self, ps):
        """{name: physical value (Dr.Jit Float)} from the free list ``ps``."""
        vals = {}
        for name, p in zip(self.free, ps):
            vals[name] = to_physical(name, p, self.ni_max)
        for name, v in self.fixed.items():
            vals[name] = dr.opaque(Float, float(v))
        return vals

    def brdf(self, ps):
        v = self.physical(ps)
        kd = Array3f(v["kd_r"], v["kd_g"], v["kd_b"])
        return make_brdf(v["sigma"], v["gamma"], v["ni"], kd, gaf=self.gaf,
                         body_samples=self.body_samples)

    def _parts(self, v):
        """Kd-free pieces of the model: specular ``f_s`` (N), body integral ``B`` (N) and
        ``r_i`` (width 1), so that ``f_c = f_s + B Kd_c / (π ni² (1 − Kd_c r_i))``.  ``B``
        comes from the fit's :class:`~ilstd.il._body_samples.BodySampleBasis` (the rule,
        or a projection onto the rule's values at earlier iterates)."""
        body = self.body.at(v["sigma"], v["gamma"], v["ni"])
        il = make_brdf(v["sigma"], v["gamma"], v["ni"], (0.5, 0.5, 0.5), gaf=self.gaf,
                       body_samples=self.body_samples, body=body)
        return il.specular(self.wi, self.wo), il.body_integral(self.wi, self.wo), il.r_i

    def _combine(self, fs, b, ri, ni, kd):
        """NumPy float64: model ``f`` (3, N), and the pieces the Jacobian needs."""
        kd = np.asarray(kd, dtype=np.float64)[:, None]
        a = math.pi * ni * ni
        den = 1 - kd * ri                          # (3, 1)
        bf = kd / (a * den)                        # body factor per channel
        f = fs[None, :] + b[None, :] * bf
        return f, bf, den, a

    def _residual_np(self, f):
        """Residuals (3, N) and dr/df (3, N) from the model f (3, N)."""
        if self.loss == "log_cos":
            fp = np.maximum(f, 0)
            c = self._cos_np[None, :]
            r = np.log1p(fp * c) - self._target_np
            drdf = np.where(f > 0, c / (1 + fp * c), 0.0)
        else:
            r = f - self._target_np
            drdf = np.ones_like(f)
        return r, drdf

    def _y_full(self, theta):
        y = dict(zip(self.free, (float(t) for t in np.asarray(theta, dtype=np.float64))))
        return y

    def value(self, theta):
        """Residuals (3N,), channel-major, at the unconstrained free vector ``theta``."""
        return self.value_and_jacobian(theta, jacobian=False)[0]

    def value_and_jacobian(self, theta, jacobian=True, dtype=np.float64, coords="solver"):
        """Residuals ``r`` (3N,) and Jacobian ``J`` (3N × n_free) at ``theta``.

        ``coords``: ``"solver"`` (``theta`` unconstrained, ``J = ∂r/∂p``) or ``"regular"``
        (``theta`` the regular coordinates of :func:`regular`, ``J = ∂r/∂q``).

        One Dr.Jit evaluation of the Kd-free pieces (:meth:`_parts`, scalar per sample) and
        one forward-mode pass per free nonlinear parameter (σ, u, ni in regular coordinates;
        parameters enter as opaque values, so no kernel is recompiled when they change); the
        γ column is taken at ``max(u, U_JACOBIAN)`` (a second, value-only evaluation where
        ``u`` is below it).  The Kd columns are analytic:
        ``∂f_c/∂Kd_c = B / (π ni² (1 − Kd_c r_i)²)``.  The residual transform and the chain
        rule ``∂r/∂p = ∂r/∂q · dq/dp`` are applied in NumPy float64.
        """
        y = self._y_full(theta)
        if coords == "solver":
            q = {n: regular(n, y[n], self.ni_max) for n in self.free}
        elif coords == "regular":
            q = {n: (y[n], 1.0) for n in self.free}
        else:
            raise ValueError(f"'coords' must be 'solver' or 'regular', got {coords!r}")
        v, ps = {}, {}
        value_pass = not jacobian
        for name in _NONLINEAR:
            if name in q:
                qv = q[name][0]
                q_ad = max(qv, U_JACOBIAN) if (name == "gamma" and jacobian) else qv
                value_pass |= q_ad != qv
                ps[name] = dr.opaque(Float, q_ad)
                v[name] = _from_regular(name, ps[name])
            else:
                v[name] = dr.opaque(Float, float(self.fixed[name]))
        kd = [q[c][0] if c in q else float(self.fixed[c]) for c in ("kd_r", "kd_g", "kd_b")]
        grads = {}
        if jacobian and ps:
            for p in ps.values():
                dr.enable_grad(p)
            v = {n: (_from_regular(n, ps[n]) if n in ps else v[n]) for n in _NONLINEAR}
            outs = self._parts(v)
            dr.eval(*outs)
            for name, p in ps.items():
                dr.forward_from(p, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
                grads[name] = [np.asarray(dr.grad(o).numpy(), dtype=np.float64) for o in outs]
                for o in outs:
                    dr.clear_grad(o)
            outs = [dr.detach(o) for o in outs]
        if value_pass:
            with dr.suspend_grad():
                vv = {n: (_from_regular(n, dr.opaque(Float, q[n][0])) if n in q else v[n])
                      for n in _NONLINEAR}
                outs = self._parts(vv)
                dr.eval(*outs)
        fs, b, ri = [np.asarray(o.numpy(), dtype=np.float64) for o in outs]
        ri = float(ri.ravel()[0])
        ni = q["ni"][0] if "ni" in q else float(self.fixed["ni"])
        f, bf, den, a = self._combine(fs, b, ri, ni, kd)
        r, drdf = self._residual_np(f)
        if not jacobian:
            return r.ravel(), None
        jac = np.zeros((3, self.n, len(self.free)), dtype)
        kdv = np.asarray(kd, dtype=np.float64)[:, None]
        for j, name in enumerate(self.free):
            if name in grads:
                dfs, db, dri = grads[name]
                dri = float(np.ravel(dri)[0])
                dni = 1.0 if name == "ni" else 0.0
                # d bf_c = bf_c (−2 dni/ni) + Kd_c² dri / (π ni² den_c²)
                dbf = bf * (-2 * dni / ni) + kdv * kdv * dri / (a * den * den)
                df = dfs[None, :] + db[None, :] * bf + b[None, :] * dbf
            else:
                c = ("kd_r", "kd_g", "kd_b").index(name)
                df = np.zeros((3, self.n))
                df[c] = b / (a * den[c, 0] ** 2)
            jac[:, :, j] = drdf * df * q[name][1]
        return r.ravel(), jac.reshape(3 * self.n, -1)

    def residual(self, ps):
        """``Array3f`` of residuals (one lane per sample, one component per channel)."""
        fm = self.brdf(ps).eval(self.wi, self.wo)
        if self.loss == "log_cos":
            fm = dr.log(1 + dr.maximum(fm, 0) * self._cos_o)
        return fm - self.target

"""``fit_brdf``: optimistix solvers over the Dr.Jit IL-STD model."""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
import numpy.typing as npt

from ..il import DEFAULT_BODY_SAMPLES, GAF_OPTIONS
from ._metrics import log_cos_rmse, relative_l2_cos
from ._model import GAMMA_MIN, LOSSES, PARAM_NAMES, U_MAX, Model, eval_brdf, to_physical, to_unconstrained
from ._uncertainty import standard_errors

__all__ = ["fit_brdf", "FitResult", "SOLVERS", "initial_guess"]

#: Solver names ("adam": ``mi.ad.Adam`` / ``drjit.opt.Adam`` directly on the Dr.Jit model).
SOLVERS = ("lm", "dogleg", "bfgs", "adam")
#: Keys accepted in ``init`` and ``fixed``.
PUBLIC_NAMES = ("sigma", "gamma", "ni", "kd")

#: A fitted ``u = 1/(γ − 1)`` below this (γ > ~10⁶) is moved to u = 0 (γ = ∞, Beckmann) when the
#: loss there is no larger (to 1e-6 relative plus ``_SNAP_ATOL`` per residual, the float32
#: rounding of the model): the float32
#: model cannot tell such γ from ∞ (docs/theory/fitting.md#the-beckmann-limit).
U_SNAP = 1e-6
_SNAP_RTOL = 1e-6
#: Per residual: ½ (3e-7)², the float32 rounding of a residual of order 1, for fits whose loss is
#: at the rounding level itself (noise-free targets).
_SNAP_ATOL = 5e-14

_R_I_15 = 0.5963        # internal diffuse reflectance r_i of ni = 1.5
_BODY_C = 0.92 / 2.25   # typical T_i T_o / ni² at ni = 1.5


@dataclasses.dataclass(frozen=True)
class FitResult:
    """Result of :func:`fit_brdf`.

    - ``params``: {'sigma', 'gamma', 'ni': float, 'kd': (r, g, b)};
    - ``loss``: ``½ Σ r²`` over all samples and channels at ``params``;
    - ``loss_per_channel``: the same sum per RGB channel (sums to ``loss``);
    - ``steps``: solver steps; ``status``: optimistix result name (``"successful"``, ...);
      ``message``: readable; ``success``: ``status == "successful"``;
    - ``history``: ``½ Σ r²`` at every model evaluation, in order (the first is the
      initial guess, the last the final parameters; LM/dogleg evaluations of rejected
      trial steps are included; for Adam, the loss of every step's iterate);
    - ``solver``, ``loss_kind``, ``init`` (the starting parameters), ``fixed`` (names held fixed),
      ``time_s``;
    - ``stderr``: standard errors with the keys of ``params`` ('kd' a 3-tuple), physical
      units, from the Gauss–Newton covariance ``s² (JᵀJ)⁺`` at the optimum,
      ``s² = 2 loss/(N_res − N_free)`` (docs/theory/fitting.md#standard-errors); ``math.inf``
      for a parameter at a bound (γ = ∞ included) or undetermined, 0.0 for a fixed one;
    - ``metrics``: {'log_cos_rmse': :func:`~ilstd.fit.log_cos_rmse`, 'rel_l2_cos':
      :func:`~ilstd.fit.relative_l2_cos`} of the fitted model on the data.

    γ at the Beckmann limit is ``math.inf``.
    """

    params: dict[str, Any]
    loss: float
    loss_per_channel: tuple[float, ...]
    steps: int
    status: str
    message: str
    history: tuple[float, ...]
    solver: str
    loss_kind: str
    init: dict[str, Any]
    fixed: tuple[str, ...]
    time_s: float
    stderr: dict[str, Any] = dataclasses.field(default_factory=dict)
    metrics: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def success(self) -> bool:
        """``status == "successful"``."""
        return self.status == "successful"


def _check_dirs(name: str, a: npt.ArrayLike) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0:
        raise ValueError(f"{name!r} must have shape (N, 3) with N > 0, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name!r} must be finite")
    return a


def _split_public(d, what):
    """{'sigma', 'gamma', 'ni', 'kd'} -> {internal name: float}."""
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise ValueError(f"{what!r} must be a dict, got {type(d).__name__}")
    out = {}
    for k, v in d.items():
        if k not in PUBLIC_NAMES:
            raise ValueError(f"unknown parameter {k!r} in {what!r}; expected {PUBLIC_NAMES}")
        if k == "kd":
            kd = np.broadcast_to(np.asarray(v, dtype=np.float64), (3,)) if np.ndim(v) == 0 \
                else np.asarray(v, dtype=np.float64)
            if kd.shape != (3,):
                raise ValueError(f"{what}['kd'] must be a float or 3 floats, got shape {kd.shape}")
            for c, kv in zip(("kd_r", "kd_g", "kd_b"), kd):
                out[c] = float(kv)
        else:
            try:
                out[k] = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"{what}[{k!r}] must be a number, got {v!r}") from None
    return out


def _check_physical(name, v):
    if name == "gamma" and v == math.inf:
        return
    if not math.isfinite(v):
        raise ValueError(f"{name!r} must be finite, got {v!r}")
    lim = {"sigma": (0, None, False), "gamma": (1.5, None, False), "ni": (1.0, None, True)}
    if name in lim:
        lo, _, incl = lim[name]
        if v < lo or (v == lo and not incl):
            raise ValueError(f"{name!r} must be {'>=' if incl else '>'} {lo}, got {v!r}")
    elif not 0 <= v <= 1:
        raise ValueError(f"{name!r} must be in [0, 1], got {v!r}")


def initial_guess(wi: np.ndarray, wo: np.ndarray, f: np.ndarray) -> dict[str, float]:
    """A simple, robust starting point from the data.

    Kd per channel: the median of ``π f`` over samples far from the mirror direction
    (``h`` more than 35° from the normal, or failing that the lower half of the summed
    values), turned into Kd by inverting the flat body term at ni = 1.5; clipped to [0.02, 0.95].
    σ: from the spread of ``tan θh`` of the brightest samples (the specular peak),
    clipped to [0.03, 1]; γ = 3; ni = 1.5.
    """
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True) + 1e-30
    cos_h = np.clip(h[:, 2], 1e-6, 1)
    fs = np.clip(f, 0, None)
    far = cos_h < math.cos(math.radians(35))
    tot = fs.sum(1)
    if far.sum() < 10:
        far = tot <= np.median(tot)
    # invert the flat body term π f = Kd c / (1 − Kd r_i) at ni = 1.5 (c = T_i T_o / ni²)
    y = np.median(math.pi * fs[far], axis=0)
    kd = y / (_BODY_C + y * _R_I_15)
    kd = np.clip(kd, 0.02, 0.95)
    # specular peak width: weighted RMS of tan θh among samples above the diffuse level
    excess = np.clip(tot - np.median(tot[far]) * 1.5, 0, None)
    if excess.sum() > 0:
        tan2 = (1 - cos_h**2) / cos_h**2
        sigma = math.sqrt(float(np.sum(excess * tan2) / excess.sum()))
    else:
        sigma = 0.3
    sigma = float(np.clip(sigma, 0.03, 1.0)) if math.isfinite(sigma) else 0.3
    return {"sigma": sigma, "gamma": 3.0, "ni": 1.5, "kd_r": float(kd[0]),
            "kd_g": float(kd[1]), "kd_b": float(kd[2])}


def fit_brdf(wi: npt.ArrayLike, wo: npt.ArrayLike, f: npt.ArrayLike, *,
             init: dict[str, Any] | None = None, fixed: dict[str, Any] | None = None,
             solver: str = "lm", loss: str = "log_cos", gaf: str = "smith",
             body_samples: int = DEFAULT_BODY_SAMPLES, max_steps: int | None = None,
             rtol: float = 1e-6, atol: float = 1e-6, x64: bool = False,
             lr: float | dict[str, float] = 0.05, lr_decay: float = 1e-2,
             ni_max: float | None = None) -> FitResult:
    """Fit σ, γ, ni and Kd (RGB) of IL-STD to BRDF samples.

    - ``wi``, ``wo``: N×3 unit directions in the local frame; ``f``: N×3 RGB f_r (no cosine).
    - ``init``: {'sigma', 'gamma', 'ni', 'kd'} (any subset); the rest from :func:`initial_guess`.
    - ``fixed``: {name: value} held fixed, e.g. ``{'gamma': 2.0}`` (GGX) or
      ``{'gamma': math.inf}`` (Beckmann).
    - ``solver``: ``"lm"`` (optimistix Levenberg–Marquardt), ``"dogleg"`` or ``"bfgs"``
      (optx.minimise of ½‖r‖²), or ``"adam"``: ``mi.ad.Adam`` on the unconstrained
      parameters (Dr.Jit reverse-mode AD of ½‖r‖², no JAX), for many-parameter problems.
    - ``max_steps``: solver step limit (default 200 for the optimistix solvers, 1500 for Adam).
    - ``rtol``/``atol``: optimistix step tolerances; for Adam, the fit stops ("successful")
      once the best loss improved by less than ``rtol`` (relative) over the last 100 steps.
    - ``lr``: Adam learning rate on the unconstrained parameters, a float or a dict
      {'sigma', 'gamma', 'ni', 'kd': float} (per-parameter rates); it decays geometrically to
      ``lr · lr_decay`` at ``max_steps``.  Adam returns the best parameters it visited.
    - ``loss``: ``"log_cos"`` (``log(1 + f cos θo)`` residuals) or ``"l2"`` (``f_model − f``).
    - ``body_samples``: quadrature nodes of the body term during the fit (default: the
      0.5 % rule, evaluated as one wide array per step).
    - ``ni_max``: optional upper bound of a free ni (ni = 1 + (ni_max − 1)(1 + sin p)/2), for
      materials whose data cannot identify ni (docs/fitting-results.md#paper-and-ni).
    - ``x64``: run the solver in float64 JAX (the Dr.Jit model stays float32). This turns on
      ``jax_enable_x64`` globally (pure_callback results are cast by the callback thread's
      global setting, so a local ``jax.enable_x64`` context is not enough).
    """
    from .._optional import require
    jax = require("jax", "jax>=0.10", "ilstd.fit.fit_brdf")
    optx = require("optimistix", "optimistix>=0.1.0", "ilstd.fit.fit_brdf")

    from ._bridge import make_residual_fn

    wi_a = _check_dirs("wi", wi)
    wo_a = _check_dirs("wo", wo)
    f_a = _check_dirs("f", f)
    if not (wi_a.shape[0] == wo_a.shape[0] == f_a.shape[0]):
        raise ValueError(f"wi, wo and f must have the same length, got "
                         f"{wi_a.shape[0]}, {wo_a.shape[0]}, {f_a.shape[0]}")
    if solver not in SOLVERS:
        raise ValueError(f"'solver' must be one of {SOLVERS}, got {solver!r}")
    if loss not in LOSSES:
        raise ValueError(f"'loss' must be one of {LOSSES}, got {loss!r}")
    if gaf not in GAF_OPTIONS:
        raise ValueError(f"'gaf' must be one of {GAF_OPTIONS}, got {gaf!r}")
    if not isinstance(body_samples, int) or isinstance(body_samples, bool) or body_samples < 1:
        raise ValueError(f"'body_samples' must be a positive integer, got {body_samples!r}")
    if ni_max is not None:
        ni_max = _float_above("'ni_max'", ni_max, 1, "a number > 1")
    if max_steps is None:
        max_steps = 1500 if solver == "adam" else 200
    if not isinstance(max_steps, int) or isinstance(max_steps, bool) or max_steps < 1:
        raise ValueError(f"'max_steps' must be a positive integer, got {max_steps!r}")

    fixed_v = _split_public(fixed, "fixed")
    init_v = _split_public(init, "init")
    for k, v in {**init_v, **fixed_v}.items():
        _check_physical(k, v)
    start = initial_guess(wi_a, wo_a, f_a)
    start.update(init_v)
    start.update(fixed_v)
    free = tuple(n for n in PARAM_NAMES if n not in fixed_v)
    if not free:
        raise ValueError("every parameter is fixed: nothing to fit")
    # keep free starting values off their bounds (the maps have zero slope there)
    for n in free:
        v = start[n]
        if n.startswith("kd"):
            start[n] = min(max(v, 0.01), 0.99)
        elif n == "ni":
            start[n] = max(v, 1.01)
            if ni_max is not None:
                start[n] = min(start[n], 1 + 0.99 * (ni_max - 1))
        elif n == "gamma":
            start[n] = min(max(v, GAMMA_MIN + 0.01), 1e3)

    lr_v = _check_lr(lr, lr_decay) if solver == "adam" else None

    model = Model(wi_a, wo_a, f_a, free=free, fixed=fixed_v, loss=loss, gaf=gaf,
                  body_samples=body_samples, ni_max=ni_max)
    history: list[float] = []
    t0 = time.perf_counter()
    if solver == "adam":
        p0 = [to_unconstrained(n, start[n], ni_max) for n in free]
        y, status, steps = _adam(model, free, p0, lr_v, lr_decay, max_steps, rtol, history)
        return _finish(model, free, fixed_v, y, status, steps, history, solver, loss, start, t0)
    if x64 and not getattr(jax.config, "jax_enable_x64"):
        jax.config.update("jax_enable_x64", True)
    with jax.enable_x64(bool(x64)):
        import jax.numpy as jnp
        dt = np.float64 if x64 else np.float32
        r_fn = make_residual_fn(model, on_eval=history.append, dtype=dt)
        y0 = jnp.asarray(np.array([to_unconstrained(n, start[n], ni_max) for n in free], dtype=dt))
        sol: Any
        if solver == "lm":
            sol = optx.least_squares(lambda y, _: r_fn(y), optx.LevenbergMarquardt(rtol, atol),
                                     y0, max_steps=max_steps, throw=False)
        elif solver == "dogleg":
            sol = optx.least_squares(lambda y, _: r_fn(y), optx.Dogleg(rtol, atol), y0,
                                     max_steps=max_steps, throw=False)
        else:
            sol = optx.minimise(lambda y, _: 0.5 * jnp.sum(r_fn(y) ** 2), optx.BFGS(rtol, atol),
                                y0, max_steps=max_steps, throw=False)
        y = np.asarray(sol.value, dtype=np.float64)
        status = _result_name(optx, sol.result)
        steps = int(sol.stats.get("num_steps", -1))
    return _finish(model, free, fixed_v, y, status, steps, history, solver, loss, start, t0)


def _finish(model, free, fixed_v, y, status, steps, history, solver, loss, start, t0):
    y = np.array(y, dtype=np.float64)
    r = model.value(y)
    total = 0.5 * float(np.dot(r, r))
    if "gamma" in free:
        # the Beckmann limit: a γ the float32 model cannot tell from ∞ is reported as ∞
        i = free.index("gamma")
        if U_MAX * 0.5 * (1 + math.sin(y[i])) < U_SNAP:
            y_b = y.copy()
            y_b[i] = -math.pi / 2
            r_b = model.value(y_b)
            if 0.5 * float(np.dot(r_b, r_b)) <= total * (1 + _SNAP_RTOL) + _SNAP_ATOL * r.size:
                y, r, total = y_b, r_b, 0.5 * float(np.dot(r_b, r_b))
    # final loss at the returned parameters (also the last history entry)
    r = r.reshape(3, -1)
    per_ch = tuple(float(0.5 * np.dot(rc, rc)) for rc in r)
    total = float(sum(per_ch))
    history.append(total)

    phys = dict(fixed_v)
    for n, v in zip(free, y):
        phys[n] = float(to_physical(n, float(v), model.ni_max))
    se, _ = standard_errors(model, free, y, total)
    se_all = {n: 0.0 for n in PARAM_NAMES}
    se_all.update(se)
    params = _public(phys)
    f_fit = eval_brdf(model.wi_np, model.wo_np, params["sigma"], params["gamma"], params["ni"], params["kd"],
                      gaf=model.gaf, body_samples=model.body_samples)
    metrics = {"log_cos_rmse": log_cos_rmse(model.wi_np, model.wo_np, model.f_np, f_fit),
               "rel_l2_cos": relative_l2_cos(model.wi_np, model.wo_np, model.f_np, f_fit)}
    elapsed = time.perf_counter() - t0
    return FitResult(params=params, loss=total, loss_per_channel=per_ch, steps=steps,
                     status=status, message=_MESSAGES.get(status, status), history=tuple(history),
                     solver=solver, loss_kind=loss, init=_public(start),
                     fixed=tuple(k for k in PUBLIC_NAMES if k in fixed_v
                                 or (k == "kd" and "kd_r" in fixed_v)),
                     time_s=elapsed, stderr=_public(se_all), metrics=metrics)


def _float_above(name, v, lo, what):
    """``float(v)``, which must be finite and > ``lo``; else ValueError "name must be what"."""
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what}, got {v!r}") from None
    if not (math.isfinite(v) and v > lo):
        raise ValueError(f"{name} must be {what}, got {v!r}")
    return v


def _check_lr(lr, lr_decay):
    """{'sigma', 'gamma', 'ni', 'kd'} -> positive float learning rates."""
    def pos(name, v):
        return _float_above(name, v, 0, "a positive number")
    if isinstance(lr, dict):
        bad = set(lr) - set(PUBLIC_NAMES)
        if bad:
            raise ValueError(f"unknown parameter(s) {sorted(bad)} in 'lr'; expected {PUBLIC_NAMES}")
        out = {k: pos(f"lr[{k!r}]", lr.get(k, 0.05)) for k in PUBLIC_NAMES}
    else:
        v = pos("'lr'", lr)
        out = {k: v for k in PUBLIC_NAMES}
    d = pos("'lr_decay'", lr_decay)
    if d > 1:
        raise ValueError(f"'lr_decay' must be in (0, 1], got {lr_decay!r}")
    return out


_ADAM_WINDOW = 100


def _adam(model, free, y0, lr, lr_decay, max_steps, rtol, history):
    """``mi.ad.Adam`` (``drjit.opt.Adam``) on ½‖r‖² of the unconstrained parameters.

    The gradient Jᵀr is assembled from Dr.Jit forward-mode AD (one pass per parameter)
    and handed to the optimizer with ``dr.set_grad``.

    The learning rate of step t is ``lr · lr_decay^(t / max_steps)`` (geometric decay);
    returns the best parameters visited, the status and the number of steps.
    """
    import drjit as dr
    from drjit.llvm.ad import Float
    from drjit.opt import Adam      # what ``mi.ad.Adam`` is in Mitsuba 3.9

    from ._bridge import value_and_jacobian

    opt = Adam(lr=1.0)
    keys = [f"p_{n}" for n in free]
    base = {}
    for k, n, v in zip(keys, free, y0):
        opt[k] = dr.opaque(Float, float(v))
        base[k] = lr["kd" if n.startswith("kd") else n]
    best, best_y = math.inf, list(y0)
    status = "max_steps_reached"
    steps = 0
    for t in range(max_steps):
        cur = [float(opt[k].numpy()[0]) for k in keys]
        # ∇(½‖r‖²) = Jᵀ r with J from forward-mode AD: the same kernels as the LM bridge
        # (Dr.Jit caches them across runs; the reverse-mode kernel of the body quadrature
        # takes minutes to compile on a 2-core machine)
        r, jac = value_and_jacobian(model, cur)
        grads = [float(g) for g in jac.T @ r]
        val = 0.5 * float(np.dot(r, r))
        if not (math.isfinite(val) and all(map(math.isfinite, grads))):
            status = "nonfinite"
            break
        history.append(val)
        if val < best:
            best, best_y = val, cur
        scale = lr_decay ** (t / max_steps)
        opt.set_learning_rate({k: base[k] * scale for k in keys})
        for k, g in zip(keys, grads):
            dr.set_grad(opt[k], Float(g))
        opt.step()
        steps = t + 1
        if t >= 2 * _ADAM_WINDOW:
            old = min(history[:-_ADAM_WINDOW])
            if old - best <= rtol * abs(old):
                status = "successful"
                break
    return np.array(best_y, dtype=np.float64), status, steps


def _public(d):
    return {"sigma": d["sigma"], "gamma": d["gamma"], "ni": d["ni"],
            "kd": (d["kd_r"], d["kd_g"], d["kd_b"])}


_MESSAGES = {
    "successful": "converged: the step met the rtol/atol criterion",
    "max_steps_reached": "stopped: max_steps reached before convergence",
    "nonlinear_max_steps_reached": "stopped: max_steps reached before convergence",
    "nonlinear_divergence": "failed: the solver diverged",
    "nonfinite": "failed: non-finite values in the model or its Jacobian",
    "nonfinite_input": "failed: non-finite input",
    "singular": "failed: singular linear system (a parameter may be unidentifiable)",
    "breakdown": "failed: linear solver breakdown",
    "stagnation": "failed: linear solver stagnation",
    "conlim": "failed: linear solver condition limit",
}


def _result_name(optx, result):
    for name in _MESSAGES:
        try:
            if bool(result == getattr(optx.RESULTS, name)):
                return name
        except AttributeError:
            continue
    return str(result)

"""Benchmark: LM fit of 6 parameters to cg_sunflower, ilstd vs SciPy.

* ilstd: ``ilstd.fit.fit_brdf`` (optimistix Levenberg–Marquardt over the Dr.Jit model,
  forward-mode AD Jacobian), all samples of ``cg_sunflower_rgb.bsdf``, log-cosine loss.
* peer: ``scipy.optimize.least_squares(method="lm")`` (MINPACK, 2-point finite-difference
  Jacobian) on :func:`numpy_ilstd`, a vectorised NumPy/SciPy implementation of the same model
  (seed Eq. 1–5: STD D, Smith Λ, Fresnel, r_i from ``tests/bsdf_reference.py``; the body
  integral by a fixed slope-polar product rule), same residuals, same reparameterisation,
  same starting point.

Both run in the same process, one after the other; the wall times, their ratio, the final
losses and the load average go to ``benchmarks/RESULTS.md`` (section "Fitting").

Also, in the same run: Dr.Jit kernel launches and compilations during the ilstd fit
(``dr.JitFlag.KernelHistory``), and the body-node trade-off: the same ilstd fit at
``--body-compare`` node counts (none by default), to compare cheaper or finer rules with
the fit's default (the 480-node 0.5 % rule).

    python benchmarks/bench_fit.py [--stride 1] [--no-write] [--body-compare 180 ...]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tests"))
DATA = os.path.join(ROOT, "..", "shared", "data", "rgl", "cg_sunflower_rgb.bsdf")
SECTION = "## Fitting (benchmarks/bench_fit.py)"


def _commit():
    """The short hash of the checkout's HEAD (``unknown`` outside a git checkout)."""
    import subprocess
    try:
        return subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _body_nodes(sigma, gamma, n_tau, n_phi):
    """Slope-polar product rule for ∫ h(m) D(m) dω_m: nodes m (K, 3) and weights (K,)."""
    a = gamma - 1.0
    core = math.asinh(math.sqrt(a)) + 4.0
    tmax = max(core + 2, math.asinh(math.sqrt(a)) + 40.0 / (2 * gamma - 3) + 2.0)
    x, wx = np.polynomial.legendre.leggauss(n_tau)
    edges = np.array([0.0, 0.5 * core, core, tmax])
    lo, hi = edges[:-1], edges[1:]
    tau = (0.5 * (hi - lo)[:, None] * (x + 1) + lo[:, None]).ravel()
    wtau = (0.5 * (hi - lo)[:, None] * wx).ravel()
    rho = np.sinh(tau)
    tan_m = sigma * rho
    cos_m = 1 / np.sqrt(1 + tan_m * tan_m)
    sin_m = tan_m * cos_m
    radial = np.exp(-gamma * np.log1p(rho * rho / a)) * rho * np.cosh(tau) / cos_m / math.pi
    phi = (np.arange(n_phi) + 0.5) * 2 * math.pi / n_phi
    m = np.stack([np.outer(sin_m, np.cos(phi)), np.outer(sin_m, np.sin(phi)),
                  np.outer(cos_m, np.ones(n_phi))], -1).reshape(-1, 3)
    w = np.outer(radial * wtau, np.full(n_phi, 2 * math.pi / n_phi)).ravel()
    return m, w


def numpy_ilstd(wi, wo, sigma, gamma, ni, kd, n_tau=8, n_phi=32, chunk=1024):
    """f_r (N×3) of IL-STD (Smith GAF) in NumPy: specular (seed Eq. 2) + body (Eq. 1, 4)."""
    import bsdf_reference as ref
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    kd = np.asarray(kd, float)
    ci, co = wi[:, 2], wo[:, 2]
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    spec = (ref.fresnel(np.sum(wi * h, 1), ni) * ref.std_D(h, sigma, gamma)
            * ref.G2(wi, wo, h, sigma, gamma, "smith") / (4 * ci * co))
    li = ref.std_lambda(ci, sigma, gamma)
    lo = ref.std_lambda(co, sigma, gamma)
    g = 1 / (1 + li + lo)
    m, w = _body_nodes(sigma, gamma, n_tau, n_phi)
    B = np.empty(len(wi))
    for s in range(0, len(wi), chunk):
        im = np.maximum(wi[s:s + chunk] @ m.T, 0)
        om = np.maximum(wo[s:s + chunk] @ m.T, 0)
        tt = (1 - ref.fresnel(im, ni)) * (1 - ref.fresnel(om, ni))
        B[s:s + chunk] = (tt * im * om) @ w
    B *= g / (ci * co)
    fac = kd / (math.pi * ni * ni * (1 - kd * ref.r_internal(ni)))
    out = spec[:, None] + B[:, None] * fac[None, :]
    return np.where(((ci > 0) & (co > 0))[:, None], out, 0.0)


def _phys(y):
    return (math.exp(y[0]), 1.5 + math.exp(y[1]), 1 + math.exp(y[2]), 1 / (1 + np.exp(-y[3:6])))


class _TimeUp(Exception):
    pass


def scipy_fit(wi, wo, f, start, time_limit=None, **kw):
    """MINPACK LM on the NumPy model; with ``time_limit`` (s) the fit is stopped at the first
    evaluation past it (``status`` says so; ``loss``/``params``: the best evaluation so far)."""
    from scipy.optimize import least_squares
    cos_o = np.clip(wo[:, 2], 0, None)
    target = np.log1p(np.clip(f, 0, None) * cos_o[:, None])
    evals = [0]
    best = [math.inf, None]
    t0 = time.perf_counter()

    def res(y):
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            raise _TimeUp
        evals[0] += 1
        s, g, n, kd = _phys(y)
        fm = numpy_ilstd(wi, wo, s, g, n, kd)
        r = (np.log1p(np.maximum(fm, 0) * cos_o[:, None]) - target).T.ravel()
        val = 0.5 * float(r @ r)
        if val < best[0]:
            best[:] = [val, np.array(y)]
        return r

    y0 = np.array([math.log(start["sigma"]), math.log(start["gamma"] - 1.5),
                   math.log(start["ni"] - 1)] + [math.log(k / (1 - k)) for k in start["kd"]])
    t = time.perf_counter()
    try:
        sol = least_squares(res, y0, method="lm", **kw)
        x, loss, msg, done = sol.x, 0.5 * float(sol.fun @ sol.fun), sol.message, True
    except _TimeUp:
        x, loss, done = best[1], best[0], False
        msg = f"stopped at the {time_limit:.0f} s limit, not converged"
    dt = time.perf_counter() - t
    s, g, n, kd = _phys(x)
    return {"params": {"sigma": s, "gamma": g, "ni": n, "kd": tuple(kd)},
            "loss": loss, "time_s": dt, "evals": evals[0], "status": msg, "converged": done}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--body-compare", type=int, nargs="*", default=[])
    ap.add_argument("--scipy-limit", type=float, default=1200.0,
                    help="stop SciPy after this many seconds (the ratio is then a lower bound)")
    a = ap.parse_args(argv)
    import drjit as dr
    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    from ilstd.data import load_rgl
    from ilstd.fit import fit_brdf, initial_guess
    from ilstd.il import DEFAULT_BODY_SAMPLES
    d = load_rgl(DATA)
    wi, wo, f = d.wi[::a.stride], d.wo[::a.stride], d.f[::a.stride]
    load0 = os.getloadavg()
    # warm-up (kernel compilation/cache load) on a few samples, not timed
    fit_brdf(wi[:64], wo[:64], f[:64], max_steps=2)
    from ilstd.fit._model import Model
    prof = {"calls": 0, "time": 0.0, "kernels": 0, "compiled": 0, "disk": 0, "exec": 0.0}
    orig = Model.value_and_jacobian

    def timed(self, *args, **kw):
        # Dr.Jit flags are per thread and JAX runs the callbacks on its own threads
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        t1 = time.perf_counter()
        out = orig(self, *args, **kw)
        prof["time"] += time.perf_counter() - t1
        hist = [k for k in dr.kernel_history() if "cache_hit" in k]    # JIT kernels (no memsets)
        dr.set_flag(dr.JitFlag.KernelHistory, False)
        prof["calls"] += 1
        prof["kernels"] += len(hist)
        prof["compiled"] += sum(1 for k in hist if not k["cache_hit"] and not k["cache_disk"])
        prof["disk"] += sum(1 for k in hist if not k["cache_hit"] and k["cache_disk"])
        prof["exec"] += sum(k.get("execution_time", 0.0) for k in hist) / 1e3
        return out

    Model.value_and_jacobian = timed
    t = time.perf_counter()
    try:
        res = fit_brdf(wi, wo, f, solver="lm", max_steps=200)
    finally:
        Model.value_and_jacobian = orig
    t_ilstd = time.perf_counter() - t
    body = []
    for bs in a.body_compare:
        fit_brdf(wi[:64], wo[:64], f[:64], max_steps=2, body_samples=bs)   # compile, untimed
        t = time.perf_counter()
        rb = fit_brdf(wi, wo, f, solver="lm", max_steps=200, body_samples=bs)
        body.append((bs, time.perf_counter() - t, rb))
    g0 = initial_guess(wi, wo, f)
    start = {"sigma": g0["sigma"], "gamma": g0["gamma"], "ni": g0["ni"],
             "kd": (g0["kd_r"], g0["kd_g"], g0["kd_b"])}
    sp = scipy_fit(wi, wo, f, start, time_limit=a.scipy_limit)
    load1 = os.getloadavg()
    ratio = sp["time_s"] / t_ilstd
    fmt = lambda p: (f"σ {p['sigma']:.4f}, γ {p['gamma']:.3f}, ni {p['ni']:.4f}, Kd ("  # noqa: E731
                     + ", ".join(f"{k:.4f}" for k in p["kd"]) + ")")
    lines = [SECTION, "",
             f"Command: `python benchmarks/bench_fit.py{' --stride %d' % a.stride if a.stride > 1 else ''}`"
             f" ({len(f)} samples of cg_sunflower_rgb, 6 free parameters, log-cosine loss); "
             f"machine: {os.cpu_count()} cores shared with other jobs, load average "
             f"{load0[0]:.1f} before / {load1[0]:.1f} after; commit {_commit()}.", "",
             "| implementation | wall time (s) | steps / evals | final loss | parameters |",
             "|---|---|---|---|---|",
             f"| ilstd `fit_brdf` (optimistix LM, Dr.Jit forward AD) | {t_ilstd:.1f} | {res.steps} steps"
             f" ({res.status}) | {res.loss:.6g} | {fmt(res.params)} |",
             f"| `scipy.optimize.least_squares` (MINPACK LM, FD Jacobian) on NumPy model | "
             f"{sp['time_s']:.1f} | {sp['evals']} evals ({sp['status']}) | {sp['loss']:.6g} | {fmt(sp['params'])} |",
             "", f"Ratio SciPy / ilstd wall time: **{'≥ ' if not sp['converged'] else ''}{ratio:.2f}×**. "
             f"ilstd within 60 s: **{'yes' if t_ilstd <= 60 else 'no'}**.", "",
             f"ilstd profile: {prof['calls']} model calls (residuals, plus the Jacobian by 3 "
             f"forward-mode passes for σ, γ, ni, Kd columns analytic) took {prof['time']:.1f} s of "
             f"the {t_ilstd:.1f} s: {prof['kernels']} Dr.Jit kernel launches, {prof['compiled']} of "
             f"them compiled, {prof['disk']} loaded from the disk cache, {prof['exec']:.1f} s "
             f"kernel execution (the "
             f"rest of a call is Python tracing of the model); the remaining "
             f"{t_ilstd - prof['time']:.1f} s are JAX/optimistix.", ""]
    if body:
        lines += ["Body-node trade-off (the same LM fit, ilstd only):", "",
                  "| body nodes | wall time (s) | steps | final loss | parameters |",
                  "|---|---|---|---|---|",
                  f"| {DEFAULT_BODY_SAMPLES} (fit default) | {t_ilstd:.1f} | {res.steps} | {res.loss:.6g} | {fmt(res.params)} |"]
        for bs, tb, rb in body:
            lines.append(f"| {bs} | {tb:.1f} | {rb.steps} | {rb.loss:.6g} | {fmt(rb.params)} |")
        lines.append("")
    text = "\n".join(lines)
    print(text)
    if not a.no_write:
        path = os.path.join(HERE, "RESULTS.md")
        old = open(path).read() if os.path.exists(path) else ""
        if SECTION in old:
            head, rest = old.split(SECTION, 1)
            nxt = rest.find("\n## ")
            old = head + (rest[nxt + 1:] if nxt >= 0 else "")
        with open(path, "w") as fh:
            fh.write(old.rstrip("\n") + "\n\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Inverse rendering: recover σ, γ, ni and Kd of a sphere from rendered reference images.

Scene (:func:`scene_dict`): one unit sphere with the ``ilstd`` BSDF, one small bright point
light and ``VIEWS`` cameras, rendered together every iteration (one batch, one loss):

* a camera beside the light (phase angle ~10°): the highlight sits in the middle of the disc and
  the half-vector angle θh runs from 0 to ~85° across it, so the image holds the highlight's
  peak *and* its far tail (γ), over a body region (Kd);
* a camera at 90° to the light: the highlight at mid-disc, θd ≈ 45°;
* a camera opposite the light (phase angle 150°): a lit crescent whose specular reflection is
  at θd ≈ 75°, where the Fresnel factor depends strongly on ni and the body is dim (ni apart
  from Kd and σ).

No environment: with only a point light, the ``prb`` image is noise-free up to the pixel jitter.
Rendering: ``prb``, ``max_depth`` 2, variant ``llvm_ad_rgb``, the default body term (the
table; after the first step the plugin projects each step's table onto the tables it has
built where that reproduces the body rule, and builds one otherwise: large early steps build,
later ones project).

Reference: an independent render of the truth at ``REF_SPP`` = 1024 spp with its own seed
(a stand-in for a photograph: nothing of its noise is shared with the optimisation).

Loss: a relative L2, ``mean(w · (img − ref)²)`` with fixed per-pixel weights
``w = 1/(ref + 0.05)²`` taken from the reference (they balance the highlight against the tails
and the body, as a log would). The loss is quadratic in the image, so with a fresh primal seed
and a different adjoint seed (``seed_grad``) every iteration, ``prb``'s gradient is an unbiased
estimate of the gradient of the expected loss. A log loss of a noisy image is biased: with the
same independent reference, ``log(1 + img)`` at 2 spp ended σ 49 % and ni 9 % off, with γ
running to 220. (Correlated sampling, i.e. rendering every iteration with the reference's own
seed, hides that bias and recovers the truth to 0.2 %; it is not what a photograph allows.)
The loss reported at the start and at the end (``loss_start``, ``loss_end``) is evaluated at
``EVAL_SPP`` = 256 spp with one fixed seed, so that its noise floor is far below the start.

Optimisation: ``mi.ad.Adam`` on unconstrained parameters (σ = e^p, γ = 1.5 + e^p,
ni = 1 + e^p, Kd = sigmoid(p), as in :mod:`ilstd.fit`), per-parameter learning rates ``LR``,
decaying geometrically to ``DECAY`` × the start over the budget.

Iteration budget (documented): ``ITERATIONS`` = 150 iterations, 3 views of ``RESOLUTION``² =
24×24 pixels at ``SPP`` = 4 spp (one ``batch`` sensor: one render per iteration).
The truth and the start (every parameter ≥ 30 % off) are ``TRUTH`` and ``START``; the
result is the mean of the unconstrained parameters over the last ``AVERAGE`` = 30 iterations.
Measured: see the README ("Inverse rendering") and ``tests/test_inverse_rendering.py``.

    python examples/inverse_rendering.py [--iterations N] [--resolution R] [--spp S]
"""
from __future__ import annotations

import argparse
import math
import sys
import time

TRUTH = {"sigma": 0.25, "gamma": 3.0, "ni": 1.6, "kd": (0.6, 0.35, 0.2)}
# Every parameter >= 30 % off the truth (σ +60 %, γ +67 %, ni +31 %, Kd -33 %, +71 %, +100 %).
START = {"sigma": 0.4, "gamma": 5.0, "ni": 2.1, "kd": (0.4, 0.6, 0.4)}
ITERATIONS, RESOLUTION, SPP = 150, 24, 4
REF_SPP, EVAL_SPP = 1024, 256
SEED, REF_SEED, EVAL_SEED = 12345, 999, 7
# The result is the mean of the parameters over the last AVERAGE iterations.
AVERAGE = 30
# Per-parameter Adam learning rates (on the unconstrained parameters) and their decay.
LR = {"sigma": 0.1, "gamma": 0.15, "ni": 0.1, "kd": 0.1}
DECAY = 0.05
# Phase angles (degrees between the directions to the light and to the camera, seen from the
# sphere) of the views.
VIEWS = (10.0, 90.0, 150.0)


def _bsdf(p):
    return {"type": "ilstd", "sigma": p["sigma"], "gamma": p["gamma"], "ni": p["ni"],
            "kd": {"type": "rgb", "value": list(p["kd"])}}


def scene_dict(p, resolution=RESOLUTION, spp=SPP, views=VIEWS):
    """The sphere, the point light at (0, -5, 0)·R(elevation 20°) and one sensor per view."""
    import mitsuba as mi
    light_dir = (0.0, -math.cos(math.radians(20)), math.sin(math.radians(20)))
    scene = {
        "type": "scene",
        "integrator": {"type": "prb", "max_depth": 2},
        "light": {"type": "point", "position": [6 * c for c in light_dir],
                  "intensity": {"type": "rgb", "value": 300.0}},
        "sphere": {"type": "sphere", "bsdf": _bsdf(p)},
    }
    batch = {"type": "batch",
             "film": {"type": "hdrfilm", "width": resolution * len(views), "height": resolution,
                      "rfilter": {"type": "box"}, "pixel_format": "rgb"},
             "sampler": {"type": "independent", "sample_count": spp}}
    for i, phase in enumerate(views):
        # Rotate the light direction about the vertical axis by the phase angle.
        a = math.radians(phase)
        x, y, z = light_dir
        d = (x * math.cos(a) - y * math.sin(a), x * math.sin(a) + y * math.cos(a), z)
        batch[f"view{i}"] = {
            "type": "perspective", "fov": 26,
            "to_world": mi.ScalarTransform4f().look_at(origin=[4.8 * c for c in d],
                                                       target=[0, 0, 0], up=[0, 0, 1])}
    scene["sensor"] = batch
    return scene


def _keys(params):
    out = {}
    for k in params.keys():
        for name, suffix in (("sigma", ".sigma"), ("gamma", ".gamma"), ("ni", ".ni"),
                             ("kd", ".kd.value")):
            if k.endswith(suffix) and k.startswith("sphere"):
                out[name] = k
    missing = {"sigma", "gamma", "ni", "kd"} - set(out)
    if missing:
        raise RuntimeError(f"scene parameters {sorted(missing)} not found in {list(params.keys())}")
    return out


def run(iterations=ITERATIONS, resolution=RESOLUTION, spp=SPP,
        truth=TRUTH, start=START, lr=LR, decay=DECAY, views=VIEWS, log=print):
    """Returns {'params', 'loss_history' (per iteration, before its step, at ``spp``),
    'loss_start', 'loss_end' (the loss at the start and at the final parameters, at
    ``EVAL_SPP``), 'truth', 'time_s'}."""
    import drjit as dr
    import mitsuba as mi
    if not mi.variant() or "_ad_" not in mi.variant():
        mi.set_variant("llvm_ad_rgb")
    import ilstd
    ilstd.register()
    t0 = time.time()
    scene = mi.load_dict(scene_dict(truth, resolution, spp, views))
    ref = dr.detach(mi.render(scene, spp=REF_SPP, seed=REF_SEED))
    weight = 1 / dr.square(ref + 0.05)
    dr.eval(ref, weight)
    params = mi.traverse(scene)
    keys = _keys(params)
    opt = mi.ad.Adam(lr=lr["sigma"])
    opt["sigma"] = mi.Float(math.log(start["sigma"]))
    opt["gamma"] = mi.Float(math.log(start["gamma"] - 1.5))
    opt["ni"] = mi.Float(math.log(start["ni"] - 1))
    opt["kd"] = mi.Color3f(*[math.log(k / (1 - k)) for k in start["kd"]])

    def physical():
        return {"sigma": dr.exp(opt["sigma"]), "gamma": 1.5 + dr.exp(opt["gamma"]),
                "ni": 1 + dr.exp(opt["ni"]), "kd": 1 / (1 + dr.exp(-opt["kd"]))}

    def set_params(grad):
        for name, v in physical().items():
            params[keys[name]] = v if grad else dr.detach(v)
        params.update()

    def loss_of(img):
        return dr.mean(weight * dr.square(img - ref), axis=None)

    def eval_loss():
        with dr.suspend_grad():
            set_params(False)
            return float(loss_of(mi.render(scene, params, spp=EVAL_SPP, seed=EVAL_SEED)).numpy().ravel()[0])

    loss_start = eval_loss()
    history = []
    avg = {k: dr.zeros(type(opt[k])) for k in ("sigma", "gamma", "ni", "kd")}
    for it in range(iterations):
        s = decay ** (it / max(iterations - 1, 1))
        opt.set_learning_rate({k: v * s for k, v in lr.items()})
        set_params(True)
        # fresh primal and adjoint seeds: an unbiased gradient of the expected loss
        img = mi.render(scene, params, spp=spp, seed=SEED + 2 * it, seed_grad=SEED + 2 * it + 1)
        loss = loss_of(img)
        dr.backward(loss)
        opt.step()
        history.append(float(loss.numpy().ravel()[0]))
        if log and (it % 10 == 0 or it == iterations - 1):
            p = _to_float(physical())
            log(f"{it:4d} loss {history[-1]:.3e}  σ {p['sigma']:.4f} γ {p['gamma']:.3f} "
                f"ni {p['ni']:.4f} kd {tuple(round(k, 4) for k in p['kd'])}  {time.time() - t0:.0f} s")
        if it >= iterations - AVERAGE:
            for k in avg:
                avg[k] = avg[k] + dr.detach(opt[k]) / AVERAGE
    # Iterate averaging (Polyak): the mean of the unconstrained parameters over the last
    # AVERAGE iterations, whose noise Adam's normalised steps do not damp.
    for k in avg:
        opt[k] = type(opt[k])(avg[k])
    loss_end = eval_loss()
    return {"params": _to_float(physical()), "loss_history": history, "truth": truth,
            "loss_start": loss_start, "loss_end": loss_end, "time_s": time.time() - t0}


def _to_float(p):
    import numpy as np
    return {k: (tuple(float(x) for x in np.array(v).ravel()) if k == "kd"
                else float(np.array(v).ravel()[0])) for k, v in p.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=ITERATIONS)
    ap.add_argument("--resolution", type=int, default=RESOLUTION)
    ap.add_argument("--spp", type=int, default=SPP)
    a = ap.parse_args(argv)
    out = run(a.iterations, a.resolution, a.spp)
    p, t = out["params"], out["truth"]
    l0, l1 = out["loss_start"], out["loss_end"]
    print(f"loss {l0:.3e} -> {l1:.3e} ({l0 / max(l1, 1e-30):.0f}x) in {out['time_s']:.0f} s")
    for k in ("sigma", "gamma", "ni"):
        print(f"  {k}: {p[k]:.4f} (truth {t[k]}, {100 * abs(p[k] / t[k] - 1):.2f} %)")
    print("  kd:", tuple(round(x, 4) for x in p["kd"]), "truth", t["kd"],
          [f"{100 * abs(a / b - 1):.2f} %" for a, b in zip(p["kd"], t["kd"])])
    return 0


if __name__ == "__main__":
    sys.exit(main())

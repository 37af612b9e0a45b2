"""Inverse rendering: recover σ, γ, ni and Kd of a sphere from a rendered reference image.

Scene: :func:`ilstd.preview.preview_scene` without the floor (a sphere under the procedural
environment with a small sun, plus a point light), so the image holds a highlight, a body
region and grazing rims: the highlight fixes σ/γ and ni (its Fresnel weight), the rims
separate ni from Kd.  Rendering: ``prb``, ``max_depth`` 2, variant ``llvm_ad_rgb``.

Optimisation: ``mi.ad.Adam`` on unconstrained parameters (σ = e^p, γ = 1.5 + e^p,
ni = 1 + e^p, Kd = sigmoid(p), as in :mod:`ilstd.fit`), L2 image loss, a fresh sampler
seed every iteration (unbiased gradients), learning rate ``LR`` (γ: ``LR_GAMMA``, its
gradient is the weakest) decaying geometrically by ``DECAY`` over the budget.

Iteration budget (documented): ``ITERATIONS`` = 150 at 32×32, 8 spp per iteration,
reference at 512 spp.  Measured (one run, loaded 2-core machine, 829 s): σ 0.2339 (−6.4 %),
γ 3.70 (+23 %), ni 1.5475 (−3.3 %), Kd (0.579, 0.339, 0.197) (< 4 %); the per-iteration
8-spp loss fell only 2× (noise floor).  The goals (5 %, 100×) are not met yet: γ needs more
iterations/spp or a scene with more highlight coverage (several lights or views).

    python examples/inverse_rendering.py [--iterations 150] [--resolution 32]
"""
from __future__ import annotations

import argparse
import math
import sys
import time

TRUTH = {"sigma": 0.25, "gamma": 3.0, "ni": 1.6, "kd": (0.6, 0.35, 0.2)}
START = {"sigma": 0.4, "gamma": 5.0, "ni": 1.35, "kd": (0.4, 0.4, 0.4)}
ITERATIONS, RESOLUTION, SPP, REF_SPP = 150, 32, 8, 512
LR, LR_GAMMA, DECAY = 0.05, 0.1, 0.1


def _bsdf(p):
    return {"type": "ilstd", "sigma": p["sigma"], "gamma": p["gamma"], "ni": p["ni"],
            "kd": {"type": "rgb", "value": list(p["kd"])}}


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


def run(iterations=ITERATIONS, resolution=RESOLUTION, spp=SPP, ref_spp=REF_SPP, truth=TRUTH,
        start=START, lr=LR, lr_gamma=LR_GAMMA, decay=DECAY, log=print):
    """Returns {'params', 'loss_history' (per-iteration noisy loss), 'loss_start', 'loss_end'
    (noise-free evaluation loss before/after, see ``eval_loss``), 'truth', 'time_s'};
    the loss is the mean squared pixel error."""
    import drjit as dr
    import mitsuba as mi
    if not mi.variant() or "_ad_" not in mi.variant():
        mi.set_variant("llvm_ad_rgb")
    import ilstd
    from ilstd.preview import preview_scene
    ilstd.register()
    t0 = time.time()
    scene = mi.load_dict(preview_scene(_bsdf(truth), resolution=resolution, spp=spp,
                                       integrator="prb", max_depth=2, floor=False))
    ref = dr.detach(mi.render(scene, spp=ref_spp, seed=12345))
    dr.eval(ref)
    params = mi.traverse(scene)
    keys = _keys(params)
    opt = mi.ad.Adam(lr=lr)
    opt["sigma"] = mi.Float(math.log(start["sigma"]))
    opt["gamma"] = mi.Float(math.log(start["gamma"] - 1.5))
    opt["ni"] = mi.Float(math.log(start["ni"] - 1))
    opt["kd"] = mi.Color3f(*[math.log(k / (1 - k)) for k in start["kd"]])

    def physical():
        return {"sigma": dr.exp(opt["sigma"]), "gamma": 1.5 + dr.exp(opt["gamma"]),
                "ni": 1 + dr.exp(opt["ni"]), "kd": 1 / (1 + dr.exp(-opt["kd"]))}

    def eval_loss():
        """Image loss at the reference's spp and seed: correlated sampling cancels the
        Monte Carlo noise, so it measures the parameter error (0 at the truth)."""
        with dr.suspend_grad():
            for name, v in physical().items():
                params[keys[name]] = dr.detach(v)
            params.update()
            img = mi.render(scene, params, spp=ref_spp, seed=12345)
            return float(dr.mean(dr.square(img - ref), axis=None).numpy().ravel()[0])

    loss_start = eval_loss()
    history = []
    for it in range(iterations):
        s = decay ** (it / iterations)
        opt.set_learning_rate({"sigma": lr * s, "gamma": lr_gamma * s, "ni": lr * s, "kd": lr * s})
        for name, v in physical().items():
            params[keys[name]] = v
        params.update()
        img = mi.render(scene, params, spp=spp, seed=it, seed_grad=100000 + it)
        loss = dr.mean(dr.square(img - ref), axis=None)
        dr.backward(loss)
        opt.step()
        history.append(float(loss.numpy().ravel()[0]) if hasattr(loss, "numpy") else float(loss))
        if log and (it % 10 == 0 or it == iterations - 1):
            p = _to_float(physical())
            log(f"{it:4d} loss {history[-1]:.3e}  σ {p['sigma']:.4f} γ {p['gamma']:.3f} "
                f"ni {p['ni']:.4f} kd {tuple(round(k, 4) for k in p['kd'])}")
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
    print("  kd:", tuple(round(x, 4) for x in p["kd"]), "truth", t["kd"])
    return 0


if __name__ == "__main__":
    sys.exit(main())

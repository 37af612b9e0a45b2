"""Gradients through a render: AD against central differences of rendered images.

Scene (``benchmarks/scene.py``): a unit sphere on a floor, both with the
material under test, a procedural bitmap sky envmap and a point light; 32×32,
``prb`` with ``max_depth=3``, variant ``llvm_ad_rgb``.

For each parameter p of ``ilstd`` (σ, γ, ni, and a common shift of the three
Kd channels) the derivative of the mean pixel value is computed

* by AD: ``dr.enable_grad`` on the ``mi.traverse`` parameters, ``params.update()``,
  ``mi.render(scene, params, spp=SPP, seed=s)``, ``dr.backward(dr.mean(img, axis=None))``;
* by central finite differences with step ``h = 1e-2 · p`` and the *same* seeds
  (correlated sampling keeps the FD noise far below 1 %),

each averaged over the same ``len(SEEDS)`` seeds, and they must agree within 3 %.
The standard error of the FD estimate across seeds is checked to be < 1 %.

The same measurement for Mitsuba's C++ ``roughplastic`` (GGX, d/dα) is recorded
but not asserted: its AD drops the α-dependence of its transmittance tables
(a known trap of Python BSDFs in Mitsuba 3), so it comes out several times too small.

The same comparison runs for an anisotropic σu, σv with ``body='quadrature'`` (480 nodes): the
per-eval rule, a symbolic loop over its rings inside the render, whose derivatives in σu, σv, γ and
ni are attached to its result (docs/theory/interfaced-lambertian.md#polar-quadrature).

Run as a script for the table: ``python tests/test_render_gradients.py``.
"""
from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")
import drjit as dr  # noqa: E402

mi.set_variant("llvm_ad_rgb")
import ilstd  # noqa: E402

ilstd.register()
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from benchmarks.scene import make_scene  # noqa: E402

RES, MAX_DEPTH = 32, 3
SPP = 128
SEEDS = (11, 12, 13, 14)
REL_STEP = 1e-2
KD = (0.6, 0.45, 0.3)

ILSTD = {"type": "ilstd", "sigma": 0.3, "gamma": 1.8, "ni": 1.5,
         "kd": {"type": "rgb", "value": list(KD)}}
#: The per-eval rule at 480 nodes: AD and finite differences of the same rule are compared,
#: and the plugin's default for anisotropic roughness (960 nodes) doubles every render.
ANISO_QUADRATURE = {"type": "ilstd", "sigma_u": 0.2, "sigma_v": 0.45, "gamma": 1.8, "ni": 1.5,
                    "body": "quadrature", "body_samples": 480, "kd": {"type": "rgb", "value": list(KD)}}
ANISO_KEYS = ("mat.sigma_u", "mat.sigma_v", "mat.gamma", "mat.ni")
ROUGHPLASTIC = {"type": "roughplastic", "distribution": "ggx", "alpha": 0.3, "int_ior": 1.5,
                "diffuse_reflectance": {"type": "rgb", "value": list(KD)}}


def _scene(bsdf):
    return make_scene(bsdf, res=RES, integrator="prb", max_depth=MAX_DEPTH, env="sky",
                      point_light=True)


def _get(params, key):
    v = params[key]
    return [float(x) for x in np.array(v).ravel()]


def _set(params, key, values):
    t = type(params[key])
    params[key] = t(*values) if len(values) > 1 else t(values[0])


def ad_gradients(scene, keys, spp=SPP, seeds=SEEDS):
    """d(mean image)/dp by PRB for each key (vector keys: summed over channels), per seed."""
    params = mi.traverse(scene)
    out = {k: [] for k in keys}
    for s in seeds:
        for k in keys:
            dr.enable_grad(params[k])
        params.update()
        img = mi.render(scene, params, spp=spp, seed=s, seed_grad=s + 1000)
        dr.backward(dr.mean(img, axis=None))
        for k in keys:
            out[k].append(float(np.sum(np.array(dr.grad(params[k])))))
            dr.disable_grad(params[k])
        params.update()
    return {k: np.array(v) for k, v in out.items()}


def fd_gradients(scene, keys, spp=SPP, seeds=SEEDS, rel_step=REL_STEP):
    """Central finite differences of the mean image with the same seeds, per seed."""
    params = mi.traverse(scene)
    out = {k: [] for k in keys}
    for k in keys:
        base = _get(params, k)
        h = rel_step * float(np.mean(base))
        for s in seeds:
            vals = []
            for sign in (1, -1):
                _set(params, k, [b + sign * h for b in base])
                params.update()
                with dr.suspend_grad():
                    img = mi.render(scene, params, spp=spp, seed=s)
                    vals.append(float(dr.mean(img, axis=None).array[0]))
            out[k].append((vals[0] - vals[1]) / (2 * h))
        _set(params, k, base)
        params.update()
    return {k: np.array(v) for k, v in out.items()}


def measure(bsdf, keys, spp=SPP, seeds=SEEDS):
    scene = _scene(bsdf)
    ad = ad_gradients(scene, keys, spp, seeds)
    fd = fd_gradients(scene, keys, spp, seeds)
    rows = []
    for k in keys:
        a, f = ad[k].mean(), fd[k].mean()
        f_err = fd[k].std(ddof=1) / math.sqrt(len(seeds)) if len(seeds) > 1 else float("nan")
        a_err = ad[k].std(ddof=1) / math.sqrt(len(seeds)) if len(seeds) > 1 else float("nan")
        rows.append(dict(key=k, ad=a, ad_err=a_err, fd=f, fd_err=f_err,
                         rel=(a - f) / abs(f) if f != 0 else float("inf")))
    return rows


ILSTD_KEYS = ("mat.sigma", "mat.gamma", "mat.ni", "mat.kd.value")


@pytest.fixture(scope="module")
def ilstd_rows():
    return {r["key"]: r for r in measure(ILSTD, ILSTD_KEYS)}


@pytest.fixture(scope="module")
def aniso_quadrature_rows():
    return {r["key"]: r for r in measure(ANISO_QUADRATURE, ANISO_KEYS, spp=2 * SPP)}


def _check_row(r):
    print(f"{r['key']}: AD {r['ad']:.6g} ± {r['ad_err']:.2g}, FD {r['fd']:.6g} ± {r['fd_err']:.2g}, "
          f"rel {r['rel']:+.3%}")
    assert r["fd"] != 0 and np.isfinite(r["ad"])
    assert r["fd_err"] < 0.01 * abs(r["fd"]), "finite differences too noisy"
    assert abs(r["rel"]) < 0.03


@pytest.mark.slow
@pytest.mark.parametrize("key", ILSTD_KEYS)
def test_prb_gradient_matches_fd(ilstd_rows, key, record_property):
    record_property("row", ilstd_rows[key])
    _check_row(ilstd_rows[key])


@pytest.mark.slow
@pytest.mark.parametrize("key", ANISO_KEYS)
def test_prb_gradient_of_per_eval_quadrature_matches_fd(aniso_quadrature_rows, key, record_property):
    record_property("row", aniso_quadrature_rows[key])
    _check_row(aniso_quadrature_rows[key])


@pytest.mark.slow
def test_roughplastic_alpha_gradient_recorded(record_property):
    """Demonstration only: C++ roughplastic's d/dα (not asserted, see the module docstring)."""
    rows = measure(ROUGHPLASTIC, ("mat.alpha", "mat.diffuse_reflectance.value"))
    for r in rows:
        record_property(r["key"], r)
        print(f"roughplastic {r['key']}: AD {r['ad']:.6g}, FD {r['fd']:.6g} ± {r['fd_err']:.2g}, "
              f"AD/FD {r['ad'] / r['fd']:.3f}")
        assert np.isfinite(r["ad"]) and np.isfinite(r["fd"])


def _main():
    import time
    for name, bsdf, keys in (("ilstd", ILSTD, ILSTD_KEYS), ("ilstd anisotropic quadrature", ANISO_QUADRATURE, ANISO_KEYS),
                             ("roughplastic", ROUGHPLASTIC, ("mat.alpha", "mat.diffuse_reflectance.value"))):
        t0 = time.time()
        rows = measure(bsdf, keys)
        print(f"## {name} ({time.time() - t0:.1f} s; {RES}x{RES}, prb, max_depth {MAX_DEPTH}, "
              f"spp {SPP}, seeds {SEEDS}, FD step {REL_STEP:g} relative)")
        print("| parameter | AD | FD | FD std. error | (AD − FD)/FD |")
        print("|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['key']} | {r['ad']:.6g} | {r['fd']:.6g} | {r['fd_err']:.2g} | {r['rel']:+.2%} |")


if __name__ == "__main__":
    _main()

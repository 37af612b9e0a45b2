"""ilstd.fit: recovery of synthetic IL-STD parameters (seeds 0–9: noise-free targets of
the model within 1e-3, targets of the independent brute-force reference within 0.5 %,
1 % noise within 5 %), fixed γ, other solvers, bad inputs.  Every fit uses the default
body rule."""
import math

import numpy as np
import pytest

pytest.importorskip("jax")
pytest.importorskip("optimistix")

from conftest import measured_data_file  # noqa: E402
from ilstd.fit import FitResult, eval_brdf, fit_brdf  # noqa: E402

THETA_I = (15.0, 35.0, 55.0, 70.0)


def sample_dirs(rng, n_per=400, thetas=THETA_I):
    """Realistic gonio sampling: a few incidence slices (φi = 0), wo cosine-distributed."""
    wi, wo = [], []
    for t in np.radians(thetas):
        u = rng.random((n_per, 2))
        ct = np.sqrt(1 - 0.99 * u[:, 0])           # cos θo in (0.1, 1]: up to ~84°
        st = np.sqrt(1 - ct * ct)
        ph = 2 * np.pi * u[:, 1]
        wo.append(np.stack([st * np.cos(ph), st * np.sin(ph), ct], 1))
        wi.append(np.tile([np.sin(t), 0.0, np.cos(t)], (n_per, 1)))
    return np.concatenate(wi), np.concatenate(wo)


def random_params(rng):
    return {"sigma": float(rng.uniform(0.08, 0.5)), "gamma": float(rng.uniform(1.8, 10.0)),
            "ni": float(rng.uniform(1.3, 1.8)), "kd": tuple(float(k) for k in rng.uniform(0.1, 0.8, 3))}


def synth(wi, wo, p):
    return eval_brdf(wi, wo, p["sigma"], p["gamma"], p["ni"], p["kd"])


def rel_errors(got, truth):
    out = {k: abs(got[k] / truth[k] - 1) for k in ("sigma", "gamma", "ni")}
    for c, (g, t) in enumerate(zip(got["kd"], truth["kd"])):
        out[f"kd{c}"] = abs(g / t - 1)
    return out


@pytest.fixture(scope="module")
def dirs():
    return sample_dirs(np.random.default_rng(1234))


N_FAST = 1
N_TOTAL = 10
SEEDS = [pytest.param(s, marks=() if s < N_FAST else pytest.mark.slow) for s in range(N_TOTAL)]


@pytest.mark.parametrize("seed", SEEDS)
def test_recovery_noise_free(dirs, seed):
    wi, wo = dirs
    truth = random_params(np.random.default_rng(seed))
    res = fit_brdf(wi, wo, synth(wi, wo, truth), solver="lm")
    assert isinstance(res, FitResult)
    assert res.success, res.message
    err = rel_errors(res.params, truth)
    assert max(err.values()) < 1e-3, (truth, res.params, err)
    assert res.loss < 1e-8 and res.history[0] > res.loss and res.history[-1] == res.loss
    assert math.isclose(sum(res.loss_per_channel), res.loss, rel_tol=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_recovery_of_bruteforce_targets(seed):
    """Noise-free targets of the brute-force reference (not of ilstd): every parameter
    within 0.5 %.  104 samples (four incidence slices) keep the reference quick."""
    import bsdf_reference as ref
    wi, wo = sample_dirs(np.random.default_rng(100 + seed), n_per=26)
    truth = random_params(np.random.default_rng(seed))
    f = ref.brdf_rgb(wi, wo, truth["sigma"], truth["gamma"], truth["ni"], truth["kd"])
    res = fit_brdf(wi, wo, f, solver="lm")
    assert res.success, res.message
    err = rel_errors(res.params, truth)
    assert max(err.values()) < 5e-3, (truth, res.params, err)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(N_TOTAL))
def test_recovery_noisy(dirs, seed):
    """1 % multiplicative Gaussian noise: every parameter within 5 %."""
    wi, wo = dirs
    truth = random_params(np.random.default_rng(seed))
    noise = np.random.default_rng(100 + seed).standard_normal((wi.shape[0], 3))
    f = synth(wi, wo, truth) * (1 + 0.01 * noise)
    res = fit_brdf(wi, wo, f)
    assert res.success, res.message
    err = rel_errors(res.params, truth)
    assert max(err.values()) < 0.05, (truth, res.params, err)
    assert res.loss < res.history[0]


@pytest.mark.slow
def test_fixed_gamma_ggx(dirs):
    wi, wo = dirs
    truth = {"sigma": 0.2, "gamma": 5.0, "ni": 1.5, "kd": (0.3, 0.5, 0.6)}
    f = synth(wi, wo, truth)
    free = fit_brdf(wi, wo, f)
    ggx = fit_brdf(wi, wo, f, fixed={"gamma": 2.0})
    assert ggx.params["gamma"] == 2.0
    assert ggx.fixed == ("gamma",)
    assert ggx.loss >= free.loss
    assert ggx.loss > 10 * free.loss           # γ = 5 data is measurably not GGX


@pytest.mark.slow
def test_other_solvers_reduce_loss(dirs):
    wi, wo = dirs
    wi, wo = wi[::4], wo[::4]
    truth = {"sigma": 0.3, "gamma": 3.0, "ni": 1.5, "kd": (0.3, 0.4, 0.5)}
    f = synth(wi, wo, truth)
    for solver in ("dogleg", "bfgs"):
        res = fit_brdf(wi, wo, f, solver=solver, max_steps=60)
        assert res.solver == solver
        assert res.loss < 1e-2 * res.history[0], (solver, res.history[0], res.loss, res.message)


@pytest.mark.slow
def test_adam_recovers(dirs):
    """``solver="adam"`` (mi.ad.Adam): same result object, parameters within 5 % (γ 10 %)."""
    wi, wo = dirs
    wi, wo = wi[::8], wo[::8]
    truth = {"sigma": 0.3, "gamma": 3.5, "ni": 1.6, "kd": (0.25, 0.45, 0.65)}
    res = fit_brdf(wi, wo, synth(wi, wo, truth), solver="adam",
                   max_steps=600, lr={"gamma": 0.1})
    assert isinstance(res, FitResult) and res.solver == "adam"
    assert res.status in ("successful", "max_steps_reached") and res.message
    assert 0 < res.steps <= 600 and len(res.history) == res.steps + 1
    assert res.loss < 1e-3 * res.history[0]
    assert math.isclose(sum(res.loss_per_channel), res.loss, rel_tol=1e-9)
    err = rel_errors(res.params, truth)
    assert err.pop("gamma") < 0.10, res.params
    assert max(err.values()) < 0.05, (res.params, err)


def test_bad_inputs(dirs):
    wi, wo = dirs
    f = np.ones_like(wi) * 0.1
    bad = [
        dict(wi=wi[:, :2]), dict(wo=wo[:-1]), dict(f=f[:, 0]), dict(f=np.full_like(f, np.nan)),
        dict(solver="newton"), dict(loss="l1"), dict(fixed={"alpha": 0.2}),
        dict(init={"roughness": 0.2}), dict(fixed={"gamma": 1.2}), dict(init={"kd": (0.1, 0.2)}),
        dict(gaf="beckmann"), dict(body_samples=0), dict(max_steps=0),
        dict(fixed={"sigma": 0.1, "gamma": 2, "ni": 1.5, "kd": 0.5}),
        dict(solver="adam", lr=-1.0), dict(solver="adam", lr={"alpha": 0.1}),
        dict(solver="adam", lr_decay=2.0), dict(ni_max=1.0), dict(ni_max="high"),
    ]
    for kw in bad:
        args = {"wi": wi, "wo": wo, "f": f}
        args.update({k: kw.pop(k) for k in ("wi", "wo", "f") if k in kw})
        with pytest.raises(ValueError):
            fit_brdf(args["wi"], args["wo"], args["f"], **kw)


def test_eval_brdf_matches_numpy_oracle():
    """``eval_brdf`` against the independent NumPy model of ``benchmarks/bench_fit.py``
    (itself checked against the brute-force ``bsdf_reference.brdf``) at a fine body quadrature."""
    import os
    import sys
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))
    import bsdf_reference as ref
    from bench_fit import numpy_ilstd
    wi, wo = sample_dirs(np.random.default_rng(5), n_per=3)
    p = (0.3, 3.0, 1.5, (0.2, 0.5, 0.8))
    a = numpy_ilstd(wi, wo, *p)
    b = eval_brdf(wi, wo, *p, body_samples=256)
    assert np.max(np.abs(a / b - 1)) < 2e-3, (a, b)
    for k in range(2):
        r = [ref.brdf(wi[k], wo[k], *p[:3], kd) for kd in p[3]]
        np.testing.assert_allclose(a[k], r, rtol=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("material", ["cg_sunflower_rgb", "colodur_napoli_4f_rgb", "paper_white_rgb"])
def test_measured_gamma_free_beats_fixed(material):
    """Every 8th sample of each RGL material, with ``fit_measured``'s per-material options
    (paper: ni ≤ 1.8): γ free ≤ γ = 2 and γ = 100; ni in [1.3, 1.8] and Kd in [0, 1]."""
    import os
    import sys
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    path = str(measured_data_file(material))
    sys.path.insert(0, os.path.join(root, "examples"))
    from fit_measured import MATERIAL_OPTIONS, fit_material
    fits, _ = fit_material(path, stride=8, max_steps=60, log=None,
                           **MATERIAL_OPTIONS.get(material, {}))
    free = fits["free"]
    assert free.loss <= min(fits["ggx"].loss, fits["g100"].loss) * (1 + 1e-6), \
        {k: r.loss for k, r in fits.items()}
    p = free.params
    assert 1.3 <= p["ni"] <= 1.8, p
    assert all(0 <= k <= 1 for k in p["kd"]), p
    if material == "cg_sunflower_rgb":
        assert p["kd"][0] > p["kd"][2], p   # yellow base
    assert fits["ggx"].params["gamma"] == 2.0 and fits["g100"].params["gamma"] == 100.0


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["log_cos", "l2"])
def test_jacobian_fast_path_matches_forward_ad_and_fd(dirs, loss):
    """The fit's Jacobian (forward AD for σ, γ, ni on the Kd-free pieces, analytic Kd columns,
    chain rule in NumPy) against forward AD through the whole residual and central differences;
    also with some parameters fixed."""
    from ilstd.fit._bridge import value_and_jacobian_generic
    from ilstd.fit._model import PARAM_NAMES, Model, to_unconstrained
    wi, wo = dirs
    wi, wo = wi[::10], wo[::10]
    truth = {"sigma": 0.3, "gamma": 3.0, "ni": 1.5, "kd": (0.3, 0.5, 0.7)}
    f = synth(wi, wo, truth) * 1.1
    vals = dict(zip(PARAM_NAMES, (0.25, 4.0, 1.6, 0.35, 0.45, 0.8)))
    for free in (PARAM_NAMES, ("sigma", "ni", "kd_g")):
        fixed = {n: v for n, v in vals.items() if n not in free}
        m = Model(wi, wo, f, free=free, fixed=fixed, loss=loss)
        y = np.array([to_unconstrained(n, vals[n]) for n in free])
        r1, j1 = m.value_and_jacobian(y)
        r2, j2 = value_and_jacobian_generic(m, y)
        scale = np.max(np.abs(j2), axis=0)
        np.testing.assert_allclose(r1, r2, atol=1e-5 * np.max(np.abs(r2)))
        assert np.all(np.max(np.abs(j1 - j2), axis=0) < 1e-4 * scale), (free, j1 - j2)
        h = 1e-2
        for k in range(len(free)):
            e = np.zeros(len(free))
            e[k] = h
            fd = (m.value(y + e) - m.value(y - e)) / (2 * h)
            assert np.linalg.norm(j1[:, k] - fd) < 2e-3 * np.linalg.norm(fd), (free[k], loss)


@pytest.mark.slow
def test_ni_max_bounds_ni(dirs):
    """``ni_max`` holds ni below it (here below the truth, so the bound is active) and the
    unbounded fit still recovers the truth's ni."""
    wi, wo = dirs
    wi, wo = wi[::8], wo[::8]
    truth = {"sigma": 0.25, "gamma": 3.0, "ni": 1.6, "kd": (0.3, 0.5, 0.7)}
    f = synth(wi, wo, truth)
    res = fit_brdf(wi, wo, f, ni_max=1.4)
    assert 1.35 < res.params["ni"] <= 1.4, res.params
    assert res.loss > 1e-6
    free = fit_brdf(wi, wo, f, init={"ni": 1.3})
    assert abs(free.params["ni"] / 1.6 - 1) < 1e-3 and free.loss < res.loss

"""ilstd.fit: standard errors against an independent finite-difference covariance, their
growth on poorly sampled targets, γ at the Beckmann limit, the fit metrics against their
formulas, and the message of a missing optional package."""
import math

import drjit as dr
import numpy as np
import pytest

pytest.importorskip("jax")
pytest.importorskip("optimistix")

from ilstd.fit import eval_brdf, fit_brdf, log_cos_rmse, relative_l2_cos  # noqa: E402

TRUTH = {"sigma": 0.2, "gamma": 3.0, "ni": 1.5, "kd": (0.4, 0.3, 0.2)}


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    dr.set_thread_count(1)


def _dirs(rng, n, theta_i=(20.0, 50.0), min_angle_to_mirror=0.0):
    """n directions pairs on a few incidence slices; wo cosine-distributed, optionally only
    those whose half vector is more than ``min_angle_to_mirror`` degrees off the normal."""
    wi, wo = [], []
    per = n // len(theta_i)
    for t in np.radians(theta_i):
        got = []
        while sum(len(g) for g in got) < per:
            u = rng.random((4 * per, 2))
            ct = np.sqrt(1 - 0.99 * u[:, 0])
            st = np.sqrt(1 - ct * ct)
            ph = 2 * np.pi * u[:, 1]
            o = np.stack([st * np.cos(ph), st * np.sin(ph), ct], 1)
            i = np.array([np.sin(t), 0.0, np.cos(t)])
            h = o + i
            h /= np.linalg.norm(h, axis=1, keepdims=True)
            got.append(o[np.degrees(np.arccos(h[:, 2])) > min_angle_to_mirror])
        wo.append(np.concatenate(got)[:per])
        wi.append(np.tile([np.sin(t), 0.0, np.cos(t)], (per, 1)))
    return np.concatenate(wi), np.concatenate(wo)


def _f(wi, wo, p):
    return eval_brdf(wi, wo, p["sigma"], p["gamma"], p["ni"], p["kd"])


def _flat(p):
    return np.array([p["sigma"], p["gamma"], p["ni"], *p["kd"]])


def _unflat(x):
    return {"sigma": x[0], "gamma": x[1], "ni": x[2], "kd": tuple(x[3:6])}


def test_stderr_matches_finite_difference_covariance():
    """stderr against C = s² (JᵀJ)⁻¹ with J by central differences of the log-cosine residual
    in the physical parameters (float64 formulas written here)."""
    rng = np.random.default_rng(5)
    wi, wo = _dirs(rng, 180)
    f0 = _f(wi, wo, TRUTH)
    f = f0 * (1 + 0.02 * rng.standard_normal(f0.shape))
    res = fit_brdf(wi, wo, f)
    assert res.success, res.message
    p = _flat(res.params)
    cos_o = np.clip(wo[:, 2], 0, None)[:, None]

    def resid(x):
        return (np.log1p(np.clip(_f(wi, wo, _unflat(x)), 0, None) * cos_o)
                - np.log1p(np.clip(f, 0, None) * cos_o)).T.ravel()

    h = np.abs(p) * np.array([2e-3, 2e-3, 2e-3, 2e-3, 2e-3, 2e-3])
    jac = np.stack([(resid(p + h[i] * e) - resid(p - h[i] * e)) / (2 * h[i])
                    for i, e in enumerate(np.eye(6))], 1)
    r = resid(p)
    s2 = float(r @ r) / (r.size - 6)
    se_fd = np.sqrt(np.diag(s2 * np.linalg.inv(jac.T @ jac)))
    se = _flat(res.stderr)
    assert np.all(np.isfinite(se)) and np.all(se > 0), res.stderr
    np.testing.assert_allclose(se, se_fd, rtol=0.1)
    # the 2 % noise is recovered: the residual scale s of the log-cosine residuals
    assert abs(math.sqrt(2 * res.loss / (r.size - 6)) / math.sqrt(s2) - 1) < 1e-3
    # and the truth lies within a few standard errors
    assert np.all(np.abs(p - _flat(TRUTH)) < 5 * se), (res.params, res.stderr)


def test_stderr_grows_far_from_the_specular_peak():
    rng = np.random.default_rng(6)
    wi, wo = _dirs(rng, 180)
    wi_far, wo_far = _dirs(rng, 180, min_angle_to_mirror=40.0)
    out = {}
    for key, (a, b) in {"good": (wi, wo), "far": (wi_far, wo_far)}.items():
        f0 = _f(a, b, TRUTH)
        f = f0 * (1 + 0.01 * np.random.default_rng(7).standard_normal(f0.shape))
        out[key] = fit_brdf(a, b, f, init={"sigma": 0.2, "gamma": 3.0})
    # measured: σ 22×, γ 6.5× (the tails far from the peak still carry γ)
    for k, factor in (("sigma", 10), ("gamma", 4)):
        assert out["far"].stderr[k] >= factor * out["good"].stderr[k], (k, out["good"].stderr, out["far"].stderr)


def test_beckmann_target_gives_gamma_inf():
    """A Beckmann target (STD(σ, ∞) in the IL model) is fitted with γ = inf and stderr inf;
    fixed γ = ∞ (Beckmann) and γ = 2 (GGX) fits work."""
    rng = np.random.default_rng(8)
    wi, wo = _dirs(rng, 150)
    truth = dict(TRUTH, gamma=math.inf)
    f = _f(wi, wo, truth)
    res = fit_brdf(wi, wo, f, init={"gamma": 20.0})
    assert res.params["gamma"] == math.inf, res.params
    assert res.stderr["gamma"] == math.inf
    assert abs(res.params["sigma"] / truth["sigma"] - 1) < 2e-3, res.params
    assert math.isfinite(res.stderr["sigma"])

    fixed = fit_brdf(wi, wo, f, fixed={"gamma": math.inf})
    assert fixed.params["gamma"] == math.inf and fixed.stderr["gamma"] == 0.0
    assert abs(fixed.params["sigma"] / truth["sigma"] - 1) < 1e-3, fixed.params
    assert fixed.metrics["log_cos_rmse"] < 1e-4

    ggx = fit_brdf(wi, wo, _f(wi, wo, dict(TRUTH, gamma=2.0)), fixed={"gamma": 2.0})
    assert ggx.params["gamma"] == 2.0 and abs(ggx.params["sigma"] / 0.2 - 1) < 1e-3, ggx.params


def test_metrics_against_formulas():
    rng = np.random.default_rng(9)
    wi, wo = _dirs(rng, 60)
    f = _f(wi, wo, TRUTH)
    assert log_cos_rmse(wi, wo, f, f) == 0 and relative_l2_cos(wi, wo, f, f) == 0
    # scaled fit: f_fit = k f
    k = 1.3
    ci, co = wi[:, 2:3], wo[:, 2:3]
    e = math.sqrt(np.mean((np.log(1 + ci * f) - np.log(1 + ci * k * f)) ** 2))
    assert math.isclose(log_cos_rmse(wi, wo, f, k * f), e, rel_tol=1e-12)
    assert math.isclose(relative_l2_cos(wi, wo, f, k * f), k - 1, rel_tol=1e-12)
    # one sample off by d: ‖co d‖ / ‖co f‖
    g = f.copy()
    g[3, 1] += 0.5
    assert math.isclose(relative_l2_cos(wi, wo, f, g),
                        co[3, 0] * 0.5 / math.sqrt(np.sum((co * f) ** 2)), rel_tol=1e-12)
    with pytest.raises(ValueError, match="same shape"):
        relative_l2_cos(wi, wo, f, f[:, :2])


def test_fit_result_metrics_and_stderr_keys():
    rng = np.random.default_rng(10)
    wi, wo = _dirs(rng, 100)
    f = _f(wi, wo, TRUTH)
    res = fit_brdf(wi, wo, f, fixed={"ni": 1.5})
    assert set(res.stderr) == set(res.params) and len(res.stderr["kd"]) == 3
    assert res.stderr["ni"] == 0.0
    f_fit = _f(wi, wo, res.params)
    assert math.isclose(res.metrics["log_cos_rmse"], log_cos_rmse(wi, wo, f, f_fit), rel_tol=1e-9)
    assert math.isclose(res.metrics["rel_l2_cos"], relative_l2_cos(wi, wo, f, f_fit), rel_tol=1e-9)
    assert res.metrics["rel_l2_cos"] < 1e-3


@pytest.mark.parametrize("module,pip", [("jax", "pip install 'jax>=0.10'"),
                                        ("optimistix", "pip install 'optimistix>=0.1.0'")])
def test_missing_solver_package_names_pip(monkeypatch, module, pip):
    import sys
    monkeypatch.setitem(sys.modules, module, None)      # makes `import module` fail
    wi = np.array([[0.0, 0.0, 1.0]] * 4)
    with pytest.raises(ImportError, match=pip.replace("(", r"\(").replace(")", r"\)")):
        fit_brdf(wi, wi, np.ones((4, 3)))


@pytest.mark.parametrize("module", ["tqdm", "matplotlib"])
def test_cli_missing_package_names_pip(monkeypatch, tmp_path, capsys, module):
    import sys

    from ilstd import cli
    data = tmp_path / "m.bsdf"
    data.write_bytes(b"not read")
    monkeypatch.setitem(sys.modules, module, None)
    assert cli.main(["fit", str(data), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and module in err[0] and "pip install 'ilstd[report]'" in err[0], err


def test_gamma_coordinate_round_trip_and_jacobian():
    """γ = 1 + 1/u, u = u_max (1 + sin p)/2: round trip (∞ included), d_physical and regular()
    against central differences."""
    from ilstd.fit._model import U_MAX, d_physical, regular, to_physical, to_unconstrained
    assert to_unconstrained("gamma", math.inf) == -math.pi / 2
    assert to_physical("gamma", -math.pi / 2) == math.inf
    for g in (1.6, 2.0, 4.0, 50.0, 1e4):
        p = to_unconstrained("gamma", g)
        assert math.isclose(to_physical("gamma", p), g, rel_tol=1e-9)
        h = 1e-6
        fd = (to_physical("gamma", p + h) - to_physical("gamma", p - h)) / (2 * h)
        assert math.isclose(float(d_physical("gamma", p)), fd, rel_tol=1e-5)
        u, du = regular("gamma", p)
        assert math.isclose(u, 1 / (g - 1), rel_tol=1e-9)
        fd_u = (regular("gamma", p + h)[0] - regular("gamma", p - h)[0]) / (2 * h)
        assert math.isclose(du, fd_u, rel_tol=1e-6, abs_tol=1e-12)
    assert to_unconstrained("gamma", 1.5005) == math.pi / 2          # below γ_min: at u_max
    assert regular("gamma", math.pi / 2)[0] == U_MAX


def test_covariance_of_a_large_fit():
    """``covariance`` of 200 000 residuals (a full measured file has ~65 000): the normal
    equations' ``s² (JᵀJ)⁻¹`` of a well-conditioned Jacobian, in memory of the order of J
    itself (no N × N factor)."""
    from ilstd.fit._uncertainty import covariance
    rng = np.random.default_rng(3)
    jac = rng.normal(size=(200_000, 6)) * np.array([1.0, 10.0, 0.1, 3.0, 1.0, 0.5])
    loss = 123.0
    cov, undetermined = covariance(jac, loss, 6)
    want = 2 * loss / (jac.shape[0] - 6) * np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(cov, want, rtol=1e-8, atol=0)
    assert not undetermined.any()

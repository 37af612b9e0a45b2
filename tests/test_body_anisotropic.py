"""ilstd's anisotropic body term against the independent brute force of ``bsdf_reference``
(its anisotropic extension is checked in ``tests/test_reference_anisotropic.py``).

Random points (:func:`anisotropic_points`): σu, σv log-uniform in [0.02, 1] with
σv/σu within 1/8 … 8, γ in [1.55, 1000] (log-uniform in γ − 3/2), ni in [1, 2.5],
θi, θo ≤ 87° (a third of the pairs with both in 75–87°), uniform azimuths, the three
masking functions.

- the kernel-level polar rule (:func:`ilstd_body`: ``InterfacedLambertian(...).body_integral``
  with :func:`body_evaluator`, float32, at the 960 nodes of the anisotropic table's entries)
  within 0.5 % of the reference ``B``, and its forward-mode derivatives in σu, σv, γ and ni
  within 1 % of central differences of the reference, as elasticities ∂ log B/∂ log p (or
  0.01 where they are below 1);
- the anisotropic body table (``BodyAnisoTable``, the plugin's default for a uniform
  anisotropic STD) at a few parameter sets (:func:`anisotropic_configs`, one table each, 40
  direction pairs), values within 0.5 % and derivatives within 1 % as above;
- the plugin ``ilstd`` with ``sigma_u``/``sigma_v`` (:func:`plugin_f`) within 0.5 % of the
  reference ``f = f_s + f_b``: its default (the table) and the per-eval quadrature.
"""
import math

import numpy as np
import pytest

import drjit as dr
import mitsuba as mi
from drjit.llvm.ad import Array3f, Float

import bsdf_reference as R
from conftest import tiered
from ilstd.distributions import STD
from ilstd.il import InterfacedLambertian
from ilstd.il._body_aniso import DEFAULT_ANISO_SAMPLES, BodyAnisoTable
from ilstd.il._body_quadrature import PolarBodyRule

GAFS = ("smith", "smith_separable", "vcavity")
#: The reference's body rule here: within 1e-7 of its converged value
#: (``test_reference_anisotropic.py::test_body_quadrature_has_converged_at_grazing_pairs``).
REF_QUAD = dict(n_tau=12, n_phi=16)
TOLERANCE = 5e-3
KD = 0.7


def anisotropic_points(seed, n):
    """``n`` random points: a dict of arrays ``sigma_u``, ``sigma_v``, ``gamma``, ``ni``,
    ``wi``, ``wo`` (n × 3) and ``gaf`` (strings), drawn as in the module docstring.  Every
    third point (from the first) has both θ in 75–87°; the GAF cycles every three points."""
    rng = np.random.default_rng(seed)
    lo, hi = math.log(0.02), math.log(1.0)
    su, sv = np.empty(n), np.empty(n)
    for k in range(n):
        while True:
            a, b = np.exp(rng.uniform(lo, hi, 2))
            if max(a, b) / min(a, b) <= 8.0:
                break
        su[k], sv[k] = a, b
    gamma = 1.5 + np.exp(rng.uniform(math.log(0.05), math.log(998.5), n))
    ni = rng.uniform(1.0, 2.5, n)
    tlo = np.where(np.arange(n) % 3 == 0, 75.0, 0.0)
    th = np.radians(rng.uniform(tlo[:, None], 87.0, (n, 2)))
    ph = rng.uniform(0, 2 * np.pi, (n, 2))
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    gaf = np.array([GAFS[(k // 3) % 3] for k in range(n)])
    return dict(sigma_u=su, sigma_v=sv, gamma=gamma, ni=ni, wi=d[:, 0], wo=d[:, 1], gaf=gaf)


def _subset(points, sel):
    return {k: v[sel] for k, v in points.items()}


def _vec(a):
    return Array3f(*[Float(np.ascontiguousarray(c)) for c in np.asarray(a, np.float32).T])


def body_evaluator():
    """The kernel-level evaluator under test: the polar rule at the anisotropic table's
    node count."""
    return PolarBodyRule(DEFAULT_ANISO_SAMPLES)


def _ilstd_body_of_one_gaf(p, gaf, params=None):
    """``B`` of the points ``p`` (all of masking ``gaf``) as a Dr.Jit array; ``params``: the
    per-lane Dr.Jit parameters ``(su, sv, gamma, ni)`` (default: from ``p``)."""
    if params is None:
        params = [Float(p[k]) for k in ("sigma_u", "sigma_v", "gamma", "ni")]
    su, sv, g, ni = params
    model = InterfacedLambertian(STD((su, sv), g), ni, 1.0, gaf=gaf, body=body_evaluator())
    return model.body_integral(_vec(p["wi"]), _vec(p["wo"]))


def ilstd_body(points):
    """ilstd's ``B(i, o) = f_b / body factor`` at the points (NumPy array, in order)."""
    out = np.empty(len(points["gaf"]))
    for gaf in GAFS:
        sel = points["gaf"] == gaf
        if sel.any():
            out[sel] = _ilstd_body_of_one_gaf(_subset(points, sel), gaf).numpy()
    return out


def reference_body(points, k, **change):
    """The reference ``B`` of point ``k``, with parameters replaced by ``change``."""
    args = dict(sigma=(points["sigma_u"][k], points["sigma_v"][k]), gamma=points["gamma"][k],
                ni=points["ni"][k])
    for name, v in change.items():
        if name in ("sigma_u", "sigma_v"):
            su, sv = args["sigma"]
            args["sigma"] = (v, sv) if name == "sigma_u" else (su, v)
        else:
            args[name] = v
    i, o, gaf = points["wi"][k], points["wo"][k], points["gaf"][k]
    return R.body_integral_of(R._body_h(i, o, args["sigma"], args["gamma"], args["ni"], gaf), i, o,
                              args["sigma"], args["gamma"], **REF_QUAD)


def _describe(points, k, got, want):
    i, o = points["wi"][k], points["wo"][k]
    th = np.degrees(np.arccos([i[2], o[2]]))
    ph = np.degrees(np.arctan2([i[1], o[1]], [i[0], o[0]])) % 360
    return (f"σu={points['sigma_u'][k]:.4g} σv={points['sigma_v'][k]:.4g} γ={points['gamma'][k]:.4g} "
            f"ni={points['ni'][k]:.3f} {points['gaf'][k]} θi={th[0]:.2f}° φi={ph[0]:.1f}° "
            f"θo={th[1]:.2f}° φo={ph[1]:.1f}°: {got:.6g} vs {want:.6g} ({got / want - 1:+.2%})")


def _worst(points, got, want, count=5):
    rel = np.abs(got / want - 1)
    order = np.argsort(rel)[::-1][:count]
    return (f"max {rel.max():.3%}, p95 {np.percentile(rel, 95):.3%}; worst:\n  " +
            "\n  ".join(_describe(points, k, got[k], want[k]) for k in order))


_REFERENCE = {}


def reference_bodies(seed, n):
    """The points of ``(seed, n)`` and their reference ``B`` (computed once per session)."""
    if (seed, n) not in _REFERENCE:
        points = anisotropic_points(seed, n)
        _REFERENCE[seed, n] = points, np.array([reference_body(points, k) for k in range(n)])
    return _REFERENCE[seed, n]


# ------------------------------------------------------------------ the kernel-level evaluator
@pytest.mark.parametrize("seed,n", [(20, 60), pytest.param(21, 240, marks=pytest.mark.slow)])
def test_body_matches_reference(seed, n):
    points, want = reference_bodies(seed, n)
    got = ilstd_body(points)
    rel = np.abs(got / want - 1)
    assert rel.max() <= TOLERANCE, _worst(points, got, want)


def test_points_cover_the_ranges():
    p = anisotropic_points(20, 300)
    ratio = p["sigma_v"] / p["sigma_u"]
    assert p["sigma_u"].min() >= 0.02 and p["sigma_v"].max() <= 1.0
    assert ratio.max() <= 8 and ratio.min() >= 1 / 8 and ratio.max() > 5 and ratio.min() < 1 / 5
    assert 1.55 <= p["gamma"].min() < 1.7 and p["gamma"].max() > 100
    th = np.degrees(np.arccos(np.stack([p["wi"][:, 2], p["wo"][:, 2]])))
    assert th.max() <= 87 and np.all(th[:, ::3] >= 75)
    assert set(p["gaf"]) == set(GAFS)


@pytest.mark.slow
@pytest.mark.parametrize("gaf", GAFS)
def test_body_derivatives_match_reference_differences(gaf):
    """The 8 points of masking ``gaf`` among 24 points."""
    points = anisotropic_points(22, 24)
    points = _subset(points, points["gaf"] == gaf)
    points["ni"] = np.maximum(points["ni"], 1.002)      # room for the central difference
    params = [Float(points[k]) for k in ("sigma_u", "sigma_v", "gamma", "ni")]
    dr.enable_grad(*params)
    bad = _derivative_mismatches(points, params, lambda: _ilstd_body_of_one_gaf(points, gaf, params))
    assert not bad, "\n".join(bad)


def _derivative_mismatches(points, params, body, tol=0.01):
    """The forward-mode derivatives of ``body()`` in ``params`` (σu, σv, γ, ni, one at a
    time) against central differences of the reference at every point: a line for each one
    whose elasticity ∂ log B/∂ log p misses by more than ``tol`` (1 %; absolute where it is
    below 1)."""
    names = ("sigma_u", "sigma_v", "gamma", "ni")
    got = {}
    for name, x in zip(names, params):
        y = body()
        dr.forward_from(x, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        got[name] = dr.grad(y).numpy()
    bad = []
    for k in range(len(points["gaf"])):
        value = reference_body(points, k)
        for name in got:
            x = points[name][k]
            h = 1e-3 * (x if name.startswith("sigma") else min(1.0, x - 1.5) if name == "gamma" else 1.0)
            want = (reference_body(points, k, **{name: x + h}) - reference_body(points, k, **{name: x - h})) / (2 * h)
            scale = value / x
            if abs(got[name][k] - want) > tol * max(abs(want), scale):
                bad.append(f"{name}: elasticity {got[name][k] / scale:.5f} vs {want / scale:.5f} at "
                           + _describe(points, k, value, value))
    return bad


# ------------------------------------------------------------------ the anisotropic table
def anisotropic_configs(seed, n_configs, n_dirs=40):
    """``n_configs`` parameter sets (those of the first points of :func:`anisotropic_points`,
    so the GAF cycles every three), each with ``n_dirs`` direction pairs (a third of them
    with both θ in 75–87°): a list of point dicts of uniform parameters."""
    params = anisotropic_points(seed, 3 * n_configs)
    out = []
    for c in range(n_configs):
        k = 3 * c + c % 3          # GAF c % 3 (every third config starts a grazing triple)
        dirs = anisotropic_points(seed + 1000 + c, n_dirs)
        p = {name: np.full(n_dirs, params[name][k]) for name in ("sigma_u", "sigma_v", "gamma", "ni")}
        p.update(wi=dirs["wi"], wo=dirs["wo"], gaf=np.full(n_dirs, params["gaf"][k]))
        out.append(p)
    return out


def _config_params(p, grad=False):
    params = [dr.opaque(Float, float(p[k][0])) for k in ("sigma_u", "sigma_v", "gamma", "ni")]
    if grad:
        dr.enable_grad(*params)
    return params


def _table_of(p, params):
    return BodyAnisoTable(*params, gaf=str(p["gaf"][0]))


def _config(sigma_u, sigma_v, gamma, ni, gaf, seed, n_dirs=40):
    """One parameter set with the direction pairs of :func:`anisotropic_configs`."""
    dirs = anisotropic_points(seed, n_dirs)
    p = dict(sigma_u=sigma_u, sigma_v=sigma_v, gamma=gamma, ni=ni)
    p = {k: np.full(n_dirs, float(v)) for k, v in p.items()}
    p.update(wi=dirs["wi"], wo=dirs["wo"], gaf=np.full(n_dirs, gaf))
    return p


def _near_retro_config(sigma_u, sigma_v, gamma, ni, gaf, seed, n_dirs=40):
    """One parameter set with ``n_dirs`` grazing pairs near the retro-reflection: θi in
    80–84°, θo within 1° of it, azimuths 3–15° apart.  With V-cavity masking ``B`` has a
    rounded crease there (where the two directions' masking ratios swap for most microfacets),
    which the table's θ nodes must resolve (docs/accuracy.md#anisotropic-table)."""
    rng = np.random.default_rng(seed)
    ti = np.radians(rng.uniform(80.0, 84.0, n_dirs))
    to = ti + np.radians(rng.uniform(-1.0, 1.0, n_dirs))
    pi = rng.uniform(0, 2 * np.pi, n_dirs)
    po = pi + np.radians(rng.uniform(3.0, 15.0, n_dirs)) * rng.choice([-1.0, 1.0], n_dirs)
    p = _config(sigma_u, sigma_v, gamma, ni, gaf, seed, n_dirs)
    for key, th, ph in (("wi", ti, pi), ("wo", to, po)):
        p[key] = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    return p


#: Six random parameter sets (anisotropy ratios 1.2–4.4), the strongest anisotropy of the
#: domain, ratio 8 at γ near 3/2, and V-cavity masking at ratio 6 near the retro-reflection.
_CONFIGS = anisotropic_configs(30, 6) + [_config(0.05, 0.4, 1.6, 1.5, "smith", 2000),
                                         _near_retro_config(0.1, 0.6, 2.0, 1.5, "vcavity", 2001)]


@pytest.mark.parametrize(*tiered("config", list(range(len(_CONFIGS))), fast=[0]))
def test_table_matches_reference(config):
    p = _CONFIGS[config]
    want = np.array([reference_body(p, k) for k in range(len(p["gaf"]))])
    table = _table_of(p, _config_params(p))
    got = table.eval(_vec(p["wi"]), _vec(p["wo"])).numpy()
    rel = np.abs(got / want - 1)
    assert rel.max() <= TOLERANCE, _worst(p, got, want)


@pytest.mark.slow
@pytest.mark.parametrize("config", [1, 2])
def test_table_derivatives_match_reference_differences(config):
    """Forward-mode derivatives of the table (its Jacobian columns and the isotropic table's)
    at 8 of the configuration's direction pairs (1: Smith separable, 2: V-cavity masking)."""
    p = _subset(_CONFIGS[config], np.arange(8))
    p["ni"] = np.maximum(p["ni"], 1.002)
    params = _config_params(p, grad=True)
    table = _table_of(p, params)
    bad = _derivative_mismatches(p, params, lambda: table.eval(_vec(p["wi"]), _vec(p["wo"])))
    assert not bad, "\n".join(bad)


# ------------------------------------------------------------------ the plugin
def plugin_f(points, kd=KD, bsdf=None, uv=None, **props):
    """The plugin's ``f = eval / cos θo`` (the first channel; ``kd`` grey) at the points, with
    the extra plugin properties ``props``; one BSDF per run of equal parameters, or ``bsdf``
    for all of them at the texture coordinates ``uv`` (n × 2)."""
    if bsdf is not None:
        return _eval_f(bsdf, points["wi"], points["wo"], uv)
    out = np.empty(len(points["gaf"]))
    keys = ("sigma_u", "sigma_v", "gamma", "ni", "gaf")
    k = 0
    while k < len(out):
        end = k + 1
        while end < len(out) and all(points[n][end] == points[n][k] for n in keys):
            end += 1
        bsdf = mi.load_dict({"type": "ilstd", "sigma_u": float(points["sigma_u"][k]),
                             "sigma_v": float(points["sigma_v"][k]), "gamma": float(points["gamma"][k]),
                             "ni": float(points["ni"][k]), "kd": kd, "gaf": str(points["gaf"][k]), **props})
        out[k:end] = _eval_f(bsdf, points["wi"][k:end], points["wo"][k:end])
        k = end
    return out


def _eval_f(bsdf, wi, wo, uv=None):
    """``f = eval / cos θo`` (the first channel) of ``bsdf`` at the direction pairs."""
    si = dr.zeros(mi.SurfaceInteraction3f, len(wi))
    si.wi = _vec(wi)
    si.n = mi.Vector3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(si.n)
    if uv is not None:
        si.uv = mi.Point2f(*[mi.Float(np.ascontiguousarray(c)) for c in np.asarray(uv, np.float32).T])
    f = bsdf.eval(mi.BSDFContext(), si, _vec(wo))
    return f.numpy()[0] / wo[:, 2]


def reference_f(points, bodies, kd=KD):
    """The reference ``f = f_s + f_b`` from the reference bodies ``B``."""
    out = np.empty(len(bodies))
    for k in range(len(out)):
        ni = points["ni"][k]
        fac = kd / (math.pi * ni * ni * (1 - kd * R.r_internal(ni)))
        spec = R.specular(points["wi"][k], points["wo"][k], (points["sigma_u"][k], points["sigma_v"][k]),
                          points["gamma"][k], ni, points["gaf"][k])
        out[k] = spec + fac * bodies[k]
    return out


def test_plugin_default_matches_reference():
    """The plugin's default body for a uniform anisotropic STD (the anisotropic table) at the
    direction pairs of the first configuration."""
    p = _subset(_CONFIGS[0], np.arange(24))
    bsdf = mi.load_dict({"type": "ilstd", "sigma_u": float(p["sigma_u"][0]), "sigma_v": float(p["sigma_v"][0]),
                         "gamma": float(p["gamma"][0]), "ni": float(p["ni"][0]), "gaf": str(p["gaf"][0])})
    assert "anisotropic table" in str(bsdf)
    bodies = np.array([reference_body(p, k) for k in range(24)])
    got, want = plugin_f(p), reference_f(p, bodies)
    rel = np.abs(got / want - 1)
    assert rel.max() <= TOLERANCE, _worst(p, got, want)


def test_plugin_quadrature_holds_strong_anisotropy_at_grazing():
    """The plugin's ``body='quadrature'`` at its default node count for anisotropic roughness
    at 40 pairs with both θ in 80–87°, at the strongest anisotropy of the domain (ratio 8,
    γ = 1.6), where the 480-node rule is 1 % off."""
    rng = np.random.default_rng(2002)
    th = np.radians(rng.uniform(80.0, 87.0, (40, 2)))
    ph = rng.uniform(0, 2 * np.pi, (40, 2))
    p = _config(0.05, 0.4, 1.6, 1.5, "smith", 2002)
    p["wi"], p["wo"] = (np.stack([np.sin(th[:, j]) * np.cos(ph[:, j]), np.sin(th[:, j]) * np.sin(ph[:, j]),
                                  np.cos(th[:, j])], -1) for j in (0, 1))
    bodies = np.array([reference_body(p, k) for k in range(40)])
    got, want = plugin_f(p, body="quadrature"), reference_f(p, bodies)
    rel = np.abs(got / want - 1)
    assert rel.max() <= TOLERANCE, _worst(p, got, want)


@pytest.mark.parametrize(*tiered("n", [24, 60], fast=[24]))
def test_plugin_quadrature_matches_reference(n):
    """The plugin's ``body='quadrature'`` at its default node count (the 960-node rule for
    anisotropic roughness) at
    the first ``n`` of the 60 points of the kernel-level test (loading a plugin takes ~0.4 s:
    one per point)."""
    points, bodies = reference_bodies(20, 60)
    sel = np.arange(n)
    points, bodies = _subset(points, sel), bodies[sel]
    got = plugin_f(points, body="quadrature")
    want = reference_f(points, bodies)
    rel = np.abs(got / want - 1)
    assert rel.max() <= TOLERANCE, _worst(points, got, want)

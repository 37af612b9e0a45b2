"""Tests of ilstd.multiscatter: the Smith random walk on IL microfacets and the
Kulla-Conty energy compensation.

All parameters are passed as per-lane or opaque arrays, so that the walk's
kernels are compiled once per process (and then come from Dr.Jit's cache).
"""
import math

import drjit as dr
import numpy as np
import pytest

from conftest import F32  # noqa: F401  (selects the llvm_ad_rgb variant)
from drjit.llvm.ad import Array3f, Float

from ilstd.multiscatter._rng import CounterRNG, hash_floats
from ilstd.distributions import STD
from ilstd.il import InterfacedLambertian
from ilstd.multiscatter import EnergyCompensation, RandomWalkIL, single_albedo

BOUNCES = 64   # gamma = 1.6, sigma = 1 loses 8.6 % of the paths after 16 collisions, 0.08 % after 64

# independent validation table of the walk: sigma, gamma, n, kd, theta_i, total, single (walk)
TABLE = [(0.5, 3.0, 1.0, 1.0, 45, 1.0000, 0.8569),
         (0.8, 2.0, 1.5, 1.0, 60, 1.0004, 0.6143),
         (0.5, 8.0, 1.5, 1.0, 30, 0.9996, 0.8994),
         (0.5, 3.0, 1.5, 0.6, 45, 0.3783, 0.3482)]


def _dir(theta_deg, phi_deg=0.0):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return (math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t))


def _walk_lanes(configs, n):
    """A walk whose lanes carry ``n`` paths of each config (sigma, gamma, ni, kd, theta_i)."""
    cfg = np.asarray(configs, dtype=np.float64)
    rep = lambda col: Float(np.repeat(cfg[:, col], n))  # noqa: E731
    dist = STD(rep(0), rep(1), validate=False)
    model = InterfacedLambertian(dist, rep(2), rep(3), validate=False)
    th = np.radians(np.repeat(cfg[:, 4], n))
    wi = Array3f(Float(np.sin(th)), Float(0.0 * th), Float(np.cos(th)))
    return RandomWalkIL(model, BOUNCES, wavefront=True), wi


def _sample_grid(configs, n, seed=0):
    walk, wi = _walk_lanes(configs, n)
    key = hash_floats(Float(np.arange(dr.width(wi), dtype=np.float64)), seed=seed)
    wo, w, order = walk.sample(wi, key, return_order=True)
    w = w.numpy().reshape(len(configs), n)
    order = order.numpy().reshape(len(configs), n)
    return wo, w, order


def _single_model(sigma, gamma, ni, kd):
    return InterfacedLambertian(STD(dr.opaque(Float, sigma), dr.opaque(Float, gamma)),
                                dr.opaque(Float, ni), dr.opaque(Float, kd) if kd != 1.0 else 1.0)


# ----------------------------------------------------------------- RNG
def test_counter_rng_uniform_and_decorrelated():
    key = hash_floats(Float(np.arange(100000, dtype=np.float64)))
    rng = CounterRNG(key)
    u = np.stack([rng.next(Float).numpy() for _ in range(4)])
    assert u.min() >= 0 and u.max() < 1
    assert np.all(np.abs(u.mean(axis=1) - 0.5) < 0.005)
    assert np.all(np.abs(u.var(axis=1) - 1 / 12) < 0.002)
    c = np.corrcoef(u)
    assert np.max(np.abs(c - np.eye(4))) < 0.01
    # deterministic: same key, same counter -> same numbers
    assert np.array_equal(CounterRNG(key).next(Float).numpy(), u[0])


# ----------------------------------------------------------------- the walk
GRID = [(s, g, ni, 1.0, th) for s in (0.1, 0.5, 1.0) for g in (1.6, 2.0, 8.0)
        for ni in (1.0, 1.5) for th in (0.0, 60.0, 80.0)]


@pytest.fixture(scope="module")
def furnace():
    _, w, order = _sample_grid(GRID, 4000)
    return w, order


@pytest.mark.slow
def test_white_furnace(furnace):
    """Kd = 1, ni ∈ {1, 1.5}: the walk's albedo is 1 within 1 % over the grid."""
    w, _ = furnace
    alb = w.mean(axis=1)
    err = w.std(axis=1) / math.sqrt(w.shape[1])
    bad = [(c, a, e) for c, a, e in zip(GRID, alb, err) if abs(a - 1) > 0.01]
    assert not bad, bad
    # ni = 1: every escaped path has weight exactly 1
    for c, row in zip(GRID, w):
        if c[2] == 1.0:
            assert np.all((row == 1) | (row == 0))


@pytest.mark.slow
def test_table_single_and_total():
    """The independent validation table: total and first-order albedo within MC error."""
    n = 40000
    _, w, order = _sample_grid([c[:5] for c in TABLE], n, seed=3)
    for c, wr, orow in zip(TABLE, w, order):
        single = wr * (orow == 1)
        tol_t = 4 * wr.std() / math.sqrt(n) + 2e-3
        tol_s = 4 * single.std() / math.sqrt(n) + 3e-3
        assert abs(wr.mean() - c[5]) < tol_t, (c, wr.mean())
        assert abs(single.mean() - c[6]) < tol_s, (c, single.mean())
        assert wr.mean() <= 1 + tol_t            # bounded mean of the sample weights
        assert np.all(np.isfinite(wr)) and wr.min() >= 0


@pytest.mark.slow
def test_first_order_matches_single_scattering_model(furnace):
    """The walk's order-1 albedo = the deterministic single-scattering IL albedo."""
    w, order = furnace
    n = w.shape[1]
    sub = [i for i, c in enumerate(GRID) if c[0] in (0.5, 1.0) and c[1] in (1.6, 8.0) and c[4] > 0]
    for i in sub:
        s, g, ni, kd, th = GRID[i]
        ref = single_albedo(_single_model(s, g, ni, kd), [math.cos(math.radians(th))])[0].numpy()[0]
        single = w[i] * (order[i] == 1)
        tol = 4 * single.std() / math.sqrt(n) + 0.01 * ref
        assert abs(single.mean() - ref) < tol, (GRID[i], single.mean(), ref)


PAIRS = [((30, 0), (45, 180)), ((10, 0), (70, 90)), ((60, 0), (60, 180)), ((75, 0), (20, 30)),
         ((45, 0), (45, 0)), ((80, 0), (80, 180)), ((5, 0), (40, 270)), ((50, 0), (85, 120))]


def _pair_directions(n):
    """``n`` copies of every pair of PAIRS as (wi, wo), then the same pairs swapped."""
    a = np.array([_dir(*p[0]) for p in PAIRS])
    b = np.array([_dir(*p[1]) for p in PAIRS])
    return np.repeat(np.concatenate([a, b]), n, axis=0), np.repeat(np.concatenate([b, a]), n, axis=0)


def _assert_reciprocal(v, n):
    """``v`` (shape (2, len(PAIRS), n)): f(wi, wo) and f(wo, wi) agree within 4 σ of MC error (+1e-3)."""
    m, e = v.mean(axis=2), v.std(axis=2) / math.sqrt(n)
    for k in range(len(PAIRS)):
        assert abs(m[0, k] - m[1, k]) < 4 * math.hypot(e[0, k], e[1, k]) + 1e-3 * m[0, k], \
            (PAIRS[k], m[:, k], e[:, k])


@pytest.mark.slow
def test_eval_reciprocity():
    """f(wi, wo) = f(wo, wi) within MC error at 8 direction pairs (σ=0.5, γ=2, ni=1.5, Kd=0.8)."""
    n = 8000
    wi_np, wo_np = _pair_directions(n)
    wi = Array3f(*[Float(wi_np[:, k]) for k in range(3)])
    wo = Array3f(*[Float(wo_np[:, k]) for k in range(3)])
    model = InterfacedLambertian(STD(dr.opaque(Float, 0.5), dr.opaque(Float, 2.0)),
                                 dr.opaque(Float, 1.5), dr.opaque(Float, 0.8))
    walk = RandomWalkIL(model, BOUNCES, wavefront=True)
    key = hash_floats(Float(np.arange(wi_np.shape[0], dtype=np.float64)), seed=11)
    v = (walk.eval(wi, wo, key) / wo.z).numpy().reshape(2, len(PAIRS), n)
    _assert_reciprocal(v, n)


@pytest.mark.slow
def test_sample_histogram_matches_eval():
    """Histogram of sampled wo (weighted) against ∫_bin eval, in 4×4 coarse bins."""
    cfg = (0.6, 2.0, 1.5, 0.8, 50.0)
    n = 100000
    walk, wi = _walk_lanes([cfg], n)
    key = hash_floats(Float(np.arange(n, dtype=np.float64)), seed=5)
    wo, w = walk.sample(wi, key)
    wo_np = np.stack([wo.x.numpy(), wo.y.numpy(), wo.z.numpy()], axis=1)
    w = w.numpy()
    nb = 4
    ib = np.minimum((wo_np[:, 2] * nb).astype(int), nb - 1)                # cos θo bins
    jb = np.minimum(((np.arctan2(wo_np[:, 1], wo_np[:, 0]) % (2 * np.pi)) / (2 * np.pi) * nb)
                    .astype(int), nb - 1)
    hist = np.zeros((nb, nb))
    hvar = np.zeros((nb, nb))
    np.add.at(hist, (ib, jb), w)
    np.add.at(hvar, (ib, jb), w * w)
    hist /= n
    herr = np.sqrt(np.maximum(hvar / n - hist ** 2, 0) / n)
    # reference: stratified uniform directions in each bin, eval with independent keys
    m = 2000
    rng = np.random.default_rng(7)
    u1 = (np.arange(nb)[:, None, None] + rng.random((nb, nb, m))) / nb      # cos θo
    u2 = (np.arange(nb)[None, :, None] + rng.random((nb, nb, m))) / nb      # φ / 2π
    so = np.sqrt(1 - u1 ** 2)
    dirs = np.stack([so * np.cos(2 * np.pi * u2), so * np.sin(2 * np.pi * u2), u1], -1).reshape(-1, 3)
    th = math.radians(cfg[4])
    cfg_model = walk.model
    model = InterfacedLambertian(STD(dr.opaque(Float, cfg[0]), dr.opaque(Float, cfg[1])),
                                 dr.opaque(Float, cfg[2]), dr.opaque(Float, cfg[3]))
    del cfg_model
    w2 = RandomWalkIL(model, BOUNCES, wavefront=True)
    wi2 = Array3f(math.sin(th), 0, math.cos(th))
    wo2 = Array3f(*[Float(dirs[:, k]) for k in range(3)])
    key2 = hash_floats(Float(np.arange(dirs.shape[0], dtype=np.float64)), seed=9)
    v = w2.eval(wi2 + 0 * wo2, wo2, key2).numpy().reshape(nb, nb, m)
    area = 2 * np.pi / (nb * nb)                                            # each bin's solid angle
    ref = v.mean(axis=2) * area
    rerr = v.std(axis=2) / math.sqrt(m) * area
    z = (hist - ref) / np.sqrt(herr ** 2 + rerr ** 2 + (2e-3 * ref) ** 2)
    chi2 = float(np.sum(z ** 2))
    assert chi2 < 2 * nb * nb + 20, (chi2, hist, ref)
    assert np.all(np.abs(z) < 5), z
    assert abs(hist.sum() - ref.sum()) < 0.01


# ------------------------------------------------------- energy compensation
EC_GRID = [(s, g, ni) for s in (0.1, 0.5, 1.0) for g in (1.6, 2.0, 8.0) for ni in (1.0, 1.5)]


@pytest.mark.slow
def test_compensation_albedo_matches_walk(furnace):
    """The albedo of the plugin with multiscatter='compensate' (single
    scattering + f_ms) matches the walk's within 2 % over the point-1 grid (Kd = 1).

    The plugin's albedo is the mean of its sample weights (its sampler is the single-scattering
    one, weight = eval/pdf, checked by chi2 and the weight test in test_bsdf_sampling)."""
    w, _ = furnace
    walk_alb = {c: (a, e) for c, a, e in zip(GRID, w.mean(axis=1), w.std(axis=1) / math.sqrt(w.shape[1]))}
    worst, n = 0.0, 20000
    for s, g, ni in EC_GRID:
        bsdf = _plugin(sigma=s, gamma=g, ni=ni, multiscatter="compensate")
        for th in (0.0, 60.0, 80.0):
            _, wt, _ = _plugin_sample(bsdf, th, n, seed=int(th) + 1)
            total, err = wt[:, 0].mean(), wt[:, 0].std() / math.sqrt(n)
            ref, ref_err = walk_alb[(s, g, ni, 1.0, th)]
            worst = max(worst, abs(total - ref) / ref)
            assert abs(total - ref) < 0.02 * ref + 3 * math.hypot(err, ref_err), ((s, g, ni, th), total, ref)
    print("worst relative difference", worst)


@pytest.mark.slow
def test_compensation_coloured_kd():
    """Kd = 0.6, ni = 1.5 (the coloured factor): within 3 % of the walk (§8.3 table row 4)."""
    s, g, ni, kd, th, total_ref, _ = TABLE[3]
    ec = EnergyCompensation(_single_model(s, g, ni, kd))
    mu = math.cos(math.radians(th))
    single = single_albedo(ec.model, [mu])[0].numpy()[0]
    total = single + ec.albedo(Float(mu)).numpy()[0]
    assert abs(total - total_ref) < 0.03 * total_ref, (single, total, total_ref)


# ------------------------------------------------------- the plugin options
import mitsuba as mi  # noqa: E402
import ilstd  # noqa: E402,F401  (registers 'ilstd')

ilstd.register()


def _plugin(**kw):
    d = {"type": "ilstd", "kd": {"type": "rgb", "value": kw.pop("kd", 1.0)}}
    d.update(kw)
    return mi.load_dict(d)


def _si(wi_np, seed=0):
    n = wi_np.shape[0]
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*[mi.Float(wi_np[:, k]) for k in range(3)])
    si.p = mi.Point3f(mi.Float(np.arange(n, dtype=np.float64) + seed), 0, 0)   # decorrelates eval keys
    return si


def _plugin_sample(bsdf, theta, n, seed=0):
    """Weights and directions of ``n`` samples of the plugin at incidence ``theta`` (degrees)."""
    wi_np = np.repeat(np.array([_dir(theta)]), n, axis=0)
    si = _si(wi_np)
    rng = np.random.default_rng(seed)
    s1 = mi.Float(rng.random(n))
    s2 = mi.Point2f(mi.Float(rng.random(n)), mi.Float(rng.random(n)))
    bs, w = bsdf.sample(mi.BSDFContext(), si, s1, s2)
    return bs, np.asarray(w.numpy()).T, si


def test_plugin_multiscatter_options():
    """Load-time validation of multiscatter and max_bounces (clear ValueErrors)."""
    assert _plugin(sigma=0.5)._ms is None                                   # default: single scattering
    assert _plugin(sigma=0.5, multiscatter="none")._ms is None
    assert _plugin(sigma=0.5, multiscatter="walk", max_bounces=8)._ms.max_bounces == 8
    for bad in ({"multiscatter": "random"}, {"multiscatter": 1}, {"max_bounces": 0},
                {"max_bounces": 2.5}, {"max_bounces": True}, {"max_bounces": 10 ** 6}):
        with pytest.raises(Exception, match="multiscatter|max_bounces"):
            _plugin(sigma=0.5, **bad)
    def tex(v=0.4):
        return {"type": "bitmap", "data": mi.TensorXf(np.full((2, 2, 1), v, dtype=np.float32)), "raw": True}
    with pytest.raises(Exception, match="compensate"):
        _plugin(sigma_u=tex(), sigma_v=0.3, multiscatter="compensate")
    _plugin(sigma=0.5, gamma=tex(3.0), multiscatter="walk")                      # textures: fine for the walk


@pytest.mark.slow
@pytest.mark.parametrize("name,values,uniform_params", [
    ("sigma", [[0.15, 0.3], [0.6, 1.0]], {"gamma": 1.8}),
    ("gamma", [[1.7, 2.2], [3.0, 4.5]], {"sigma": 0.4})])
def test_plugin_compensate_textured_matches_uniform_per_texel(name, values, uniform_params):
    """A textured σ or γ with multiscatter='compensate' (the stacks of the body and of the
    albedo tables over that parameter): per texel, f within 0.5 % of the uniform plugin at
    that value, for a Kd with one channel at 1 (where the compensation lobe matters most)."""
    values = np.array(values, np.float32)
    tex = {"type": "bitmap", "bitmap": mi.Bitmap(values[..., None]), "raw": True,
           "filter_type": "nearest"}
    rng = np.random.default_rng(21)
    n = 300
    th = np.radians(rng.uniform(0, 87, (2, n)))
    ph = rng.uniform(0, 2 * np.pi, (2, n))
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    wi, wo = d[0], d[1]
    for kd in ([0.7, 0.2, 1.0],):
        textured = _plugin(**{name: tex}, **uniform_params, ni=1.5, kd=kd, multiscatter="compensate")
        for (r, c), s in np.ndenumerate(values):
            uniform = _plugin(**{name: float(s)}, **uniform_params, ni=1.5, kd=kd, multiscatter="compensate")
            si = _si(wi)
            si.uv = mi.Point2f(mi.Float(np.full(n, (c + 0.5) / 2)), mi.Float(np.full(n, (r + 0.5) / 2)))
            wo_d = mi.Vector3f(*[mi.Float(x) for x in wo.T.astype(np.float32)])
            got = np.asarray(textured.eval(mi.BSDFContext(), si, wo_d).numpy())
            want = np.asarray(uniform.eval(mi.BSDFContext(), si, wo_d).numpy())
            assert np.all(np.isfinite(got))
            rel = np.abs(got / want - 1)
            assert rel.max() < 5e-3, (s, kd, rel.max())


# σ, γ, ni, θi: a representative subset of the white-furnace grid (the full grid is below, slow)
FURNACE_SUBSET = [(1.0, 1.6, 1.5, 80.0), (0.5, 2.0, 1.0, 60.0), (0.1, 8.0, 1.5, 0.0), (1.0, 8.0, 1.0, 80.0)]


def _plugin_furnace(configs, n):
    out = []
    for s, g, ni, th in configs:
        bsdf = _plugin(sigma=s, gamma=g, ni=ni, multiscatter="walk")
        bs, w, _ = _plugin_sample(bsdf, th, n, seed=int(100 * s + g + th))
        assert np.all(np.isfinite(w)) and w.min() >= 0
        assert np.all(bs.wo.z.numpy()[w[:, 0] > 0] > 0)
        out.append((w[:, 0].mean(), w[:, 0].std() / math.sqrt(n)))
    return out


def test_plugin_walk_white_furnace_subset():
    """The walk through the plugin's sample: Kd = 1 ⇒ mean weight 1 within 1 %."""
    for c, (a, e) in zip(FURNACE_SUBSET, _plugin_furnace(FURNACE_SUBSET, 20000)):
        assert abs(a - 1) < 0.01, (c, a, e)


@pytest.mark.slow
def test_plugin_walk_white_furnace_full_grid():
    grid = [(s, g, ni, th) for s in (0.1, 0.5, 1.0) for g in (1.6, 2.0, 8.0)
            for ni in (1.0, 1.5) for th in (0.0, 60.0, 80.0)]
    res = _plugin_furnace(grid, 8000)
    bad = [(c, a, e) for c, (a, e) in zip(grid, res) if abs(a - 1) > 0.01]
    assert not bad, bad


def _eval_albedo(bsdf, theta, n, seed=0):
    """Directional albedo of the plugin's eval by cosine sampling of wo (independent of its sampler)."""
    wi_np = np.repeat(np.array([_dir(theta)]), n, axis=0)
    si = _si(wi_np, seed)
    rng = np.random.default_rng(seed + 1)
    u1, u2 = rng.random(n), rng.random(n)
    r = np.sqrt(u1)
    wo = mi.Vector3f(mi.Float(r * np.cos(2 * np.pi * u2)), mi.Float(r * np.sin(2 * np.pi * u2)),
                     mi.Float(np.sqrt(1 - u1)))
    v = np.asarray(bsdf.eval(mi.BSDFContext(), si, wo).numpy())[0] * math.pi / wo.z.numpy()
    assert np.all(np.isfinite(v))
    return v.mean(), v.std() / math.sqrt(n)


@pytest.mark.slow
def test_plugin_walk_eval_albedo():
    """eval = deterministic single scattering + walk orders ≥ 2: its albedo is ≈ 1 for Kd = 1
    (γ ≥ 2, where the single-scattering quadrature is accurate) and above the single scattering."""
    for s, g, ni, th in [(0.5, 2.0, 1.0, 60.0), (1.0, 8.0, 1.5, 30.0)]:
        a, e = _eval_albedo(_plugin(sigma=s, gamma=g, ni=ni, multiscatter="walk"), th, 40000)
        a1, _ = _eval_albedo(_plugin(sigma=s, gamma=g, ni=ni), th, 40000)
        assert abs(a - 1) < 0.02 + 4 * e, (s, g, ni, th, a, e)
        assert a > a1 + 0.03, (a, a1)


@pytest.mark.slow
def test_plugin_walk_reciprocity():
    """eval(wi, wo)/cos θo = eval(wo, wi)/cos θi within MC error at 8 pairs, through the plugin."""
    n = 4000
    bsdf = _plugin(sigma=0.5, gamma=2.0, ni=1.5, kd=0.8, multiscatter="walk")
    wi_np, wo_np = _pair_directions(n)
    si = _si(wi_np)
    wo = mi.Vector3f(*[mi.Float(wo_np[:, k]) for k in range(3)])
    v = (np.asarray(bsdf.eval(mi.BSDFContext(), si, wo).numpy())[0] / wo_np[:, 2]).reshape(2, len(PAIRS), n)
    _assert_reciprocal(v, n)


@pytest.mark.slow
def test_plugin_walk_sample_histogram_matches_eval():
    """The walk through the plugin: weighted histogram of sample() against ∫_bin eval."""
    cfg = dict(sigma=0.6, gamma=4.0, ni=1.5, kd=0.8, multiscatter="walk")
    bsdf, th, n, nb = _plugin(**cfg), 50.0, 100000, 4
    bs, w, _ = _plugin_sample(bsdf, th, n, seed=5)
    w = w[:, 0]
    wo_np = np.stack([bs.wo.x.numpy(), bs.wo.y.numpy(), bs.wo.z.numpy()], axis=1)
    ib = np.minimum((wo_np[:, 2] * nb).astype(int), nb - 1)
    jb = np.minimum(((np.arctan2(wo_np[:, 1], wo_np[:, 0]) % (2 * np.pi)) / (2 * np.pi) * nb)
                    .astype(int), nb - 1)
    hist, hvar = np.zeros((nb, nb)), np.zeros((nb, nb))
    np.add.at(hist, (ib, jb), w)
    np.add.at(hvar, (ib, jb), w * w)
    hist /= n
    herr = np.sqrt(np.maximum(hvar / n - hist ** 2, 0) / n)
    m = 2000
    rng = np.random.default_rng(7)
    u1 = (np.arange(nb)[:, None, None] + rng.random((nb, nb, m))) / nb
    u2 = (np.arange(nb)[None, :, None] + rng.random((nb, nb, m))) / nb
    so = np.sqrt(1 - u1 ** 2)
    dirs = np.stack([so * np.cos(2 * np.pi * u2), so * np.sin(2 * np.pi * u2), u1], -1).reshape(-1, 3)
    si = _si(np.repeat(np.array([_dir(th)]), dirs.shape[0], axis=0), seed=3)
    v = np.asarray(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(*[mi.Float(dirs[:, k]) for k in range(3)]))
                   .numpy())[0].reshape(nb, nb, m)
    area = 2 * np.pi / (nb * nb)
    ref, rerr = v.mean(axis=2) * area, v.std(axis=2) / math.sqrt(m) * area
    # 1 % systematic allowance: eval's order 1 is the deterministic quadrature, sample's the walk's
    z = (hist - ref) / np.sqrt(herr ** 2 + rerr ** 2 + (1e-2 * ref) ** 2)
    assert float(np.sum(z ** 2)) < 2 * nb * nb + 20, (z, hist, ref)
    assert np.all(np.abs(z) < 5), z
    assert w.mean() <= 1.0 and w.max() < 10                                  # bounded weights


def test_plugin_no_nan_in_render():
    """A small render in both modes: finite, and multiple bounces brighten a rough white-ish sphere."""
    from ilstd.preview import preview_scene
    means = {}
    for ms in ("none", "walk", "compensate"):
        bsdf = {"type": "ilstd", "sigma": 0.7, "gamma": 8.0, "ni": 1.0,
                "kd": {"type": "rgb", "value": 0.8}, "multiscatter": ms}
        img = np.asarray(mi.render(mi.load_dict(preview_scene(bsdf, 16, 4, floor=False)), seed=2))
        assert np.all(np.isfinite(img))
        means[ms] = img.mean()
    assert means["walk"] > means["none"] and means["compensate"] > means["none"]


@pytest.mark.slow
def test_plugin_compensate_gradients_match_finite_differences():
    """The compensation through the plugin: forward-mode AD against central differences
    (within 3 %) of f_ms = eval(compensate) − eval(none) at one direction pair, (a) in σ alone
    (it moves the table's visible-normal nodes) and (b) along the joint direction
    δ = (σ, γ, ni, Kd_r) = (5e-3, 2e-2, 5e-3, 5e-3), which checks γ, ni and Kd together with
    one AD kernel instead of three (the forward-mode kernels dominate the runtime)."""
    cfg = dict(sigma=0.5, gamma=3.0, ni=1.5, kd=0.7)
    comp, single = _plugin(multiscatter="compensate", **cfg), _plugin(**cfg)
    si = _si(np.array([_dir(40)]))
    wo = mi.Vector3f(*_dir(65, 120))
    ctx = mi.BSDFContext()
    pc, ps = mi.traverse(comp), mi.traverse(single)
    x0 = {k: type(pc[k])(pc[k]) for k in ("sigma", "gamma", "ni", "kd.value")}

    def f_ms():
        return comp.eval(ctx, si, wo)[0] - single.eval(ctx, si, wo)[0]

    def step(d, sgn):
        for p in (pc, ps):
            for k, h in d.items():
                p[k] = x0[k] + (sgn * h if k != "kd.value" else mi.Color3f(sgn * h, 0, 0))
            p.update()

    for d in ({"sigma": 5e-3}, {"sigma": 5e-3, "gamma": 2e-2, "ni": 5e-3, "kd.value": 5e-3}):
        for p in (pc, ps):
            for k, h in d.items():
                dr.enable_grad(p[k])
            p.update()
        v = f_ms()
        for p in (pc, ps):
            for k, h in d.items():
                dr.set_grad(p[k], mi.Color3f(h, 0, 0) if k == "kd.value" else h)
                dr.enqueue(dr.ADMode.Forward, p[k])
        dr.traverse(dr.ADMode.Forward)
        ad = dr.grad(v).numpy()[0]                       # derivative along d (not divided by |d|)
        for p in (pc, ps):
            for k in d:
                dr.disable_grad(p[k])
        step(d, 1)
        vp = f_ms().numpy()[0]
        step(d, -1)
        vm = f_ms().numpy()[0]
        step({k: 0.0 for k in d}, 1)
        fd = (vp - vm) / 2
        assert np.isfinite(ad) and abs(fd) > 1e-7, (d, ad, fd)
        assert abs(ad - fd) < 0.03 * abs(fd), (d, ad, fd)


# ------------------------------------------------------- V-groove multiple bounces (gaf='vcavity')
from ilstd.distributions import vcavity_G  # noqa: E402
from ilstd.multiscatter import VGrooveWalkIL  # noqa: E402
from ilstd.multiscatter._facet import tangent_frame  # noqa: E402


def _vcavity_single_mc(s, g, th, n=1000000, seed=0):
    """Independent MC of the V-cavity single-scattering albedo for ni = 1, Kd = 1:
    E = E[⟨i, m⟩ G_V(i, o, m) / (cos θi cos θm)], m ~ D cos θm, o cosine about m."""
    rng = np.random.default_rng(seed)
    dist = STD(dr.opaque(Float, s), dr.opaque(Float, g))
    from drjit.llvm.ad import Array2f
    m, _ = dist.sample(Array3f(0, 0, 1), Array2f(Float(rng.random(n)), Float(rng.random(n))), False)
    wi = Array3f(*_dir(th))
    u1, u2 = Float(rng.random(n)), Float(rng.random(n))
    tx, ty = tangent_frame(m)
    r = dr.sqrt(u1)
    sn, cs = dr.sincos(2 * math.pi * u2)
    o = dr.normalize(tx * (r * cs) + ty * (r * sn) + m * dr.sqrt(1 - u1))
    w = (dr.maximum(dr.dot(wi, m), 0) * vcavity_G(wi, o, m) / (wi.z * m.z)).numpy()
    return w.mean(), w.std() / math.sqrt(n)


def _vgroove(s, g, ni, kd=1.0):
    model = InterfacedLambertian(STD(dr.opaque(Float, s), dr.opaque(Float, g)), dr.opaque(Float, ni),
                                 dr.opaque(Float, kd) if kd != 1.0 else 1.0, gaf="vcavity")
    return VGrooveWalkIL(model, BOUNCES)


@pytest.mark.slow
def test_vgroove_first_order_is_vcavity_single_scattering():
    """The groove walk's first bounce reproduces Torrance–Sparrow's V-cavity masking (ni = 1):
    its order-1 albedo equals an independent MC of ⟨i,m⟩ G_V / (cos θi cos θm)."""
    n = 40000
    for s, g, th in [(0.5, 2.0, 60.0), (0.7, 8.0, 0.0)]:
        walk = _vgroove(s, g, 1.0)
        wi = Array3f(*_dir(th)) + Array3f(Float(np.zeros(n)), 0, 0)
        _, w, order = walk.sample(wi, hash_floats(Float(np.arange(n, dtype=np.float64)), seed=3),
                                  return_order=True)
        single = (w * (order == 1)).numpy()
        ref, ref_err = _vcavity_single_mc(s, g, th)
        assert abs(single.mean() - ref) < 4 * math.hypot(single.std() / math.sqrt(n), ref_err), \
            (s, g, th, single.mean(), ref)


@pytest.mark.slow
def test_vgroove_energy_through_plugin():
    """gaf='vcavity' + multiscatter='walk', Kd = 1, ni = 1: single ≤ albedo ≤ 1, and ≈ 1
    (the groove is closed and its facets lossless); ni = 1.5 keeps all but ~F² of it."""
    n = 20000
    for s, g, ni, th in [(0.7, 8.0, 1.0, 0.0), (1.0, 2.0, 1.0, 60.0), (0.5, 2.0, 1.5, 45.0)]:
        _, w1, _ = _plugin_sample(_plugin(sigma=s, gamma=g, ni=ni, gaf="vcavity"), th, n, seed=1)
        _, wm, _ = _plugin_sample(_plugin(sigma=s, gamma=g, ni=ni, gaf="vcavity", multiscatter="walk"),
                                  th, n, seed=2)
        a1, am = w1[:, 0].mean(), wm[:, 0].mean()
        err = wm[:, 0].std() / math.sqrt(n)
        assert np.all(np.isfinite(wm)) and wm.min() >= 0
        assert a1 + 0.05 < am <= 1 + 4 * err, (s, g, ni, th, a1, am)
        assert abs(am - 1) < (0.005 if ni == 1.0 else 0.01) + 4 * err, (s, g, ni, th, am)
        assert abs(am - 1) < abs(a1 - 1)                                   # closer to 1


@pytest.mark.slow
def test_vgroove_eval_reciprocity_and_albedo():
    """The groove walk's eval: reciprocal within MC error at 8 pairs, and its albedo
    (cosine-sampled wo, independent of its sampler) equals the mean sample weight."""
    n = 8000
    walk = _vgroove(0.5, 2.0, 1.5, 0.8)
    wi_np, wo_np = _pair_directions(n)
    wi = Array3f(*[Float(wi_np[:, k]) for k in range(3)])
    wo = Array3f(*[Float(wo_np[:, k]) for k in range(3)])
    key = hash_floats(Float(np.arange(wi_np.shape[0], dtype=np.float64)), seed=11)
    v = (walk.eval(wi, wo, key) / wo.z).numpy().reshape(2, len(PAIRS), n)
    _assert_reciprocal(v, n)
    # albedo: eval by cosine sampling vs sample weights, at 45°
    n2 = 100000
    rng = np.random.default_rng(4)
    u1, u2 = rng.random(n2), rng.random(n2)
    r = np.sqrt(u1)
    wo2 = Array3f(Float(r * np.cos(2 * np.pi * u2)), Float(r * np.sin(2 * np.pi * u2)), Float(np.sqrt(1 - u1)))
    wi2 = Array3f(*_dir(45)) + 0 * wo2
    ev = (walk.eval(wi2, wo2, hash_floats(Float(np.arange(n2, dtype=np.float64)), seed=12)) * math.pi / wo2.z).numpy()
    _, ws = walk.sample(wi2, hash_floats(Float(np.arange(n2, dtype=np.float64)), seed=13))
    # the order-1 specular part is not connected by eval (it is the deterministic f_s in the plugin)
    _, ws1, order = walk.sample(wi2, hash_floats(Float(np.arange(n2, dtype=np.float64)), seed=14),
                                return_order=True)
    ws, ws1, order = ws.numpy(), ws1.numpy(), order.numpy()
    spec1 = _vgroove_spec1(walk, 45.0)
    tol = 4 * math.hypot(ev.std(), ws.std()) / math.sqrt(n2)
    assert abs(ev.mean() + spec1 - ws.mean()) < tol + 2e-3, (ev.mean(), spec1, ws.mean())


def _vgroove_spec1(walk, th):
    """Specular single-scattering albedo of the V-cavity model (deterministic quadrature)."""
    spec_only = InterfacedLambertian(walk.model.distribution, walk.model.ni, 0.0, gaf="vcavity")
    return single_albedo(spec_only, [math.cos(math.radians(th))], n_spec=48, n_body=4)[0].numpy()[0]

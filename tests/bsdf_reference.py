"""Brute-force float64 reference of the IL microfacet BRDF (seed Eq. 1–5).

Written independently of ``ilstd``: NumPy/SciPy only, its own STD D (seed
Eq. 5 in the log1p form), its own Smith Λ (the incomplete-beta closed form of
the definition, cross-checked against a 1-D quadrature of the definition in
``tests/test_bsdf.py``), its own Fresnel (s/p amplitudes), its own r_i (a 1-D
quadrature of the hemispherical Fresnel average) and its own V-cavity G.

The body term is a 2-D quadrature of seed Eq. 1 over the microfacet normal m,
written in slope polar coordinates ``tan θm = σ ρ``, ``ρ = sinh τ``:

    D(m) dω_m = (1/π) (1 + ρ²/(γ−1))^(−γ) ρ cosh τ √(1 + σ²ρ²) dτ dφ

The τ integrand is analytic and decays like exp(−(2γ−3) τ); the only
non-smooth points are where the masks χ⁺(i·m), χ⁺(o·m) and the V-cavity
``min`` switch.  Their φ positions are known in closed form for every θm, so
each φ circle is split there and every piece gets its own Gauss–Legendre rule;
in τ the panels break (with geometric grading) at θm = π/2 − θi and π/2 − θo,
where those switch points appear.  Accuracy ~1e-7 relative or better.

Anisotropic roughness: wherever ``sigma`` is accepted it may also be a pair
``(sigma_u, sigma_v)`` (σu along x, σv along y).  The slopes divided by (σu, σv)
follow the unit-roughness isotropic STD, so

    D(m) = P22(m_x/(σu m_z), m_y/(σv m_z)) / (σu σv m_z⁴),

Smith Λ(v) is the isotropic Λ at the projected roughness
σ(φv) = √(σu² cos²φv + σv² sin²φv) of v's azimuth, and the V-cavity G is the
same function of m.  The body quadrature then uses the polar coordinates of the
unit-roughness slope: m ∝ (σu ρ cos φ, σv ρ sin φ, 1), ``ρ = sinh τ``,

    D(m) dω_m = (1/π) (1 + ρ²/(γ−1))^(−γ) ρ cosh τ √(1 + ρ² σ(φ)²) dτ dφ.

With the stretched direction (σu v_x, σv v_y) = r_v (cos ψv, sin ψv), v·m ∝
ρ r_v cos(φ − ψv) + v_z: the mask χ⁺(v·m) switches at cos(φ − ψv) = −v_z/(ρ r_v),
the V-cavity ratio 2 m_z v_z/(v·m) crosses 1 at cos(φ − ψv) = v_z/(ρ r_v) (τ
breakpoints at ρ = v_z/r_v), and the two ratios cross where
σu P cos φ + σv Q sin φ = 0, (P, Q) the x, y parts of o_z i − i_z o.  The φ
dependence of σ(φ) and of m has complex singularities at a distance
atanh(σmin/σmax) from the axis of the smaller σ, so the φ circle is also split
with geometric grading towards those two azimuths.  A scalar ``sigma`` takes the
isotropic code unchanged.

Conventions: local frame, n = (0, 0, 1); i and o point away from the surface.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import integrate, special

__all__ = ["fresnel", "r_internal", "std_D", "std_lambda", "std_lambda_quad", "G2",
           "specular", "body", "brdf", "brdf_rgb", "direction", "flat_body", "body_integral_of"]


# ---------------------------------------------------------------------- Fresnel
def fresnel(c, n):
    """Unpolarised Fresnel reflectance for light arriving from outside (index 1)
    onto a dielectric of relative index ``n`` at incidence cosine ``c`` (s/p form).
    For ``n < 1`` total internal reflection gives 1."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    n = float(n)
    if n == 1.0:
        return np.zeros_like(c)
    s2t = (1 - c * c) / (n * n)
    tir = s2t >= 1
    ct = np.sqrt(np.maximum(1 - s2t, 0))
    rs = (c - n * ct) / (c + n * ct)
    rp = (n * c - ct) / (n * c + ct)
    return np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp))


@lru_cache(maxsize=None)
def r_internal(n):
    """r_i = 2 ∫_0^1 F(μ; 1/n) μ dμ (light inside the medium), by adaptive quadrature."""
    n = float(n)
    if n == 1.0:
        return 0.0
    mu_c = math.sqrt(1 - 1 / (n * n))        # critical angle cosine: TIR below it
    f = lambda mu: 2 * float(fresnel(mu, 1 / n)) * mu
    a, _ = integrate.quad(f, mu_c, 1.0, epsabs=1e-14, epsrel=1e-13, limit=200)
    return a + mu_c * mu_c                   # 2 ∫_0^{μc} μ dμ of the TIR part


# ---------------------------------------------------------------------- STD
def _is_pair(sigma):
    """True for an anisotropic roughness ``(sigma_u, sigma_v)``."""
    return np.ndim(sigma) == 1


def std_D(m, sigma, gamma):
    """Seed Eq. 5, log1p form: 1/(π σ² cos⁴θ) exp(−γ log1p(tan²θ / ((γ−1)σ²))).

    For ``sigma = (σu, σv)``: 1/(π σu σv cos⁴θ) exp(−γ log1p((x̃²/σu² + ỹ²/σv²)/(γ−1))),
    x̃ = m_x/m_z, ỹ = m_y/m_z."""
    m = np.asarray(m, dtype=np.float64)
    cz = m[..., 2]
    ok = cz > 0
    czs = np.where(ok, cz, 1.0)
    if _is_pair(sigma):
        su, sv = (float(x) for x in sigma)
        r2 = ((m[..., 0] / su) ** 2 + (m[..., 1] / sv) ** 2) / (czs * czs)
        val = np.exp(-gamma * np.log1p(r2 / (gamma - 1))) / (math.pi * su * sv * czs ** 4)
        return np.where(ok, val, 0.0)
    tan2 = (m[..., 0] ** 2 + m[..., 1] ** 2) / (czs * czs)
    val = np.exp(-gamma * np.log1p(tan2 / ((gamma - 1) * sigma * sigma))) / (math.pi * sigma ** 2 * czs ** 4)
    return np.where(ok, val, 0.0)


def std_lambda(cos_t, sigma, gamma, phi=None):
    """Smith Λ of STD (the definition of docs/theory/std.md#smith-lambda, integrated in closed form):

        Λ = t w^(γ−3/2) K1 a/(2γ−3) − ½ I_w(γ−1, ½),   t = σ tanθ, a = γ−1,
        w = a t²/(1 + a t²),  K1 = Γ(γ−½)/(Γ(γ−1) √(π a)).

    (With μ = 1/t: ∫_μ^∞ (x−μ) P2 dx = [−J]_μ^∞ − μ·tail(μ), J and tail of the
    1-D Student-t marginal P2 = K1 (1 + x²/a)^(½−γ).)

    For ``sigma = (σu, σv)`` the direction's azimuth ``phi`` is needed: Λ is the
    isotropic Λ at the projected roughness σ(φ) = √(σu² cos²φ + σv² sin²φ)."""
    if _is_pair(sigma):
        if phi is None:
            raise ValueError("std_lambda: an anisotropic sigma needs the azimuth phi")
        su, sv = (float(x) for x in sigma)
        sigma = np.sqrt((su * np.cos(phi)) ** 2 + (sv * np.sin(phi)) ** 2)
    c = np.clip(np.asarray(cos_t, dtype=np.float64), 0.0, 1.0)
    s = np.sqrt(np.maximum(1 - c * c, 0))
    a = gamma - 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = sigma * s / c
        q = a * t * t
        w = np.where(np.isinf(q), 1.0, q / (1 + q))
        k1 = math.exp(special.gammaln(gamma - 0.5) - special.gammaln(gamma - 1)) / math.sqrt(math.pi * a)
        lam = t * w ** (gamma - 1.5) * k1 * a / (2 * gamma - 3) - 0.5 * special.betainc(a, 0.5, w)
    return np.where(c <= 0, np.inf, np.where(t == 0, 0.0, lam))


def std_lambda_quad(cos_t, sigma, gamma, phi=None):
    """Λ by 1-D adaptive quadrature of the definition (1/μ) ∫_μ^∞ (x − μ) P2(x) dx
    (``sigma = (σu, σv)``: at the projected roughness of the azimuth ``phi``)."""
    if _is_pair(sigma):
        su, sv = (float(x) for x in sigma)
        sigma = math.sqrt((su * math.cos(phi)) ** 2 + (sv * math.sin(phi)) ** 2)
    a = gamma - 1.0
    mu = cos_t / (sigma * math.sqrt(1 - cos_t * cos_t))
    k1 = math.exp(special.gammaln(gamma - 0.5) - special.gammaln(gamma - 1)) / math.sqrt(math.pi * a)
    f = lambda x: (x - mu) * k1 * math.exp((0.5 - gamma) * math.log1p(x * x / a))
    v, _ = integrate.quad(f, mu, np.inf, epsabs=0, epsrel=1e-12, limit=400)
    return v / mu


def G2(i, o, m, sigma, gamma, gaf):
    """Masking-shadowing G(i, o, m) with the χ⁺ factors (docs/theory/masking.md)."""
    ci, co = i[..., 2], o[..., 2]
    im = np.sum(i * m, axis=-1)
    om = np.sum(o * m, axis=-1)
    vis = (im > 0) & (om > 0) & (ci > 0) & (co > 0) & (m[..., 2] > 0)
    if gaf == "vcavity":
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.minimum(1.0, np.minimum(2 * m[..., 2] * co / om, 2 * m[..., 2] * ci / im))
        return np.where(vis, g, 0.0)
    if _is_pair(sigma):
        li = std_lambda(ci, sigma, gamma, np.arctan2(i[..., 1], i[..., 0]))
        lo = std_lambda(co, sigma, gamma, np.arctan2(o[..., 1], o[..., 0]))
    else:
        li = std_lambda(ci, sigma, gamma)
        lo = std_lambda(co, sigma, gamma)
    if gaf == "smith":
        g = 1 / (1 + li + lo)
    elif gaf == "smith_separable":
        g = 1 / ((1 + li) * (1 + lo))
    else:
        raise ValueError(gaf)
    return np.where(vis, g, 0.0)


# ---------------------------------------------------------------------- BRDF
def direction(theta_deg, phi_deg=0.0):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])


def specular(i, o, sigma, gamma, ni, gaf="smith"):
    """Seed Eq. 2: F(i·h) D(h) G(i, o, h) / (4 cos θi cos θo)."""
    i, o = np.asarray(i, float), np.asarray(o, float)
    if i[2] <= 0 or o[2] <= 0:
        return 0.0
    h = i + o
    h = h / np.linalg.norm(h)
    f = float(fresnel(np.dot(i, h), ni))
    return f * float(std_D(h, sigma, gamma)) * float(G2(i, o, h, sigma, gamma, gaf)) / (4 * i[2] * o[2])


_GL_CACHE = {}


def _gl(n):
    if n not in _GL_CACHE:
        _GL_CACHE[n] = np.polynomial.legendre.leggauss(n)
    return _GL_CACHE[n]


def _tau_panels(bps, tmax, core):
    """Panel edges on [0, tmax]: width 0.25 up to ``core``, 2 beyond, broken at the
    breakpoints with geometric grading towards them (ratio 0.2, 8 levels)."""
    edges = set(np.arange(0.0, core, 0.25).tolist())
    edges.update(np.arange(core, tmax, 2.0).tolist())
    edges.add(tmax)
    for b in bps:
        if 0 < b < tmax:
            edges.add(b)
            for k in range(1, 9):
                d = 0.5 * 0.2 ** k
                edges.update([b - d, b + d])
    e = np.array(sorted(x for x in edges if 0 <= x <= tmax))
    return e[:-1], e[1:]


def _arc_ends(c, centre):
    """The two ends ``centre ± arccos c`` of the arc where ``cos(φ − centre) > c`` (0 where
    ``|c| ≥ 1``: no end on the circle)."""
    ok = np.abs(c) < 1
    ac = np.arccos(np.clip(c, -1, 1))
    return [np.where(ok, centre + ac, 0.0), np.where(ok, centre - ac, 0.0)]


def _phi_rule(cands, n, n_phi):
    """Gauss–Legendre nodes and weights ``(φ, w)``, shape ``(n, K, n_phi)``, on each interval
    of [0, 2π) between the sorted break points ``cands`` (a list of ``(n,)`` arrays)."""
    br = np.mod(np.stack(cands, axis=1), 2 * math.pi)
    br = np.sort(np.concatenate([np.zeros((n, 1)), br, np.full((n, 1), 2 * math.pi)], axis=1), axis=1)
    a0, a1 = br[:, :-1], br[:, 1:]                          # (Nτ, K) intervals
    y, wy = _gl(n_phi)
    phi = 0.5 * (a1 - a0)[..., None] * (y + 1) + a0[..., None]        # (Nτ, K, nφ)
    wphi = 0.5 * (a1 - a0)[..., None] * wy
    return phi, wphi


def body_integral_of(h_fun, i, o, sigma, gamma, n_tau=16, n_phi=24):
    """∫ h(m) D(m) dω_m over the upper hemisphere of m, for h(m) with kinks only
    where χ⁺(i·m), χ⁺(o·m) or the V-cavity ratios switch (see module docstring).

    ``h_fun(m)`` takes an (..., 3) array of normals; ``sigma`` a float or a pair
    ``(sigma_u, sigma_v)``."""
    if _is_pair(sigma):
        return _body_integral_anisotropic(h_fun, i, o, sigma, gamma, n_tau, n_phi)
    i, o = np.asarray(i, float), np.asarray(o, float)
    a = gamma - 1.0
    ti, to = math.acos(min(i[2], 1)), math.acos(min(o[2], 1))
    pi_, po = math.atan2(i[1], i[0]), math.atan2(o[1], o[0])
    # τ breakpoints where θm = π/2 − θ (tan θm = cot θ)
    bps = []
    for th in (ti, to):
        if th > 1e-12:
            bps.append(math.asinh(1 / (math.tan(th) * sigma)))
    core = max([math.asinh(math.sqrt(a)) + 4.0] + [b + 1.0 for b in bps])
    tmax = max(core + 2, math.asinh(math.sqrt(a)) + 40.0 / (2 * gamma - 3) + 2.0)
    lo, hi = _tau_panels(bps, tmax, core)
    x, wx = _gl(n_tau)
    tau = (0.5 * (hi - lo)[:, None] * (x[None] + 1) + lo[:, None]).ravel()
    wtau = (0.5 * (hi - lo)[:, None] * wx[None]).ravel()
    rho = np.sinh(tau)
    tan_m = sigma * rho
    cos_m = 1 / np.sqrt(1 + tan_m * tan_m)
    sin_m = tan_m * cos_m
    radial = np.exp(-gamma * np.log1p(rho * rho / a)) * rho * np.cosh(tau) / cos_m / math.pi
    # φ breakpoints per τ node
    with np.errstate(divide="ignore", invalid="ignore"):
        cot_m = cos_m / sin_m
        cands = []
        for th, ph in ((ti, pi_), (to, po)):
            cot_t = math.cos(th) / math.sin(th) if th > 1e-12 else np.inf
            for c in (-cot_t * cot_m, cot_t * cot_m):      # χ⁺ edge; V-cavity ratio = 1
                cands += _arc_ends(c, ph)
    P = o[2] * i[0] - i[2] * o[0]
    Q = o[2] * i[1] - i[2] * o[1]
    if abs(P) + abs(Q) > 1e-14:                              # V-cavity ratios cross
        p0 = math.atan2(-P, Q)
        cands += [np.full_like(tau, p0), np.full_like(tau, p0 + math.pi)]
    phi, wphi = _phi_rule(cands, tau.size, n_phi)
    sm = sin_m[:, None, None]
    m = np.stack([sm * np.cos(phi), sm * np.sin(phi), np.broadcast_to(cos_m[:, None, None], phi.shape)], axis=-1)
    val = h_fun(m)
    inner = np.sum(val * wphi, axis=(1, 2))
    return float(np.sum(inner * radial * wtau))


def _phi_grading(sigma, ratio=0.3):
    """Fixed φ split points of an anisotropic σ: towards the axis of the smaller σ
    (φ = π/2, 3π/2 for σu > σv), points at ± (π/2) ratio^k, k ≥ 1, down to the distance
    atanh(σmin/σmax) of the complex singularities of σ(φ) from that axis."""
    su, sv = (float(x) for x in sigma)
    q = min(su, sv) / max(su, sv)
    if q == 1.0:
        return []
    eps = math.atanh(q)
    c = 0.5 * math.pi if su > sv else 0.0
    pts = []
    d = 0.5 * math.pi * ratio
    while True:
        for cc in (c, c + math.pi):
            pts += [cc - d, cc + d]
        if d <= eps:
            break
        d *= ratio
    return pts


def _body_integral_anisotropic(h_fun, i, o, sigma, gamma, n_tau, n_phi):
    """``body_integral_of`` for ``sigma = (σu, σv)``: the polar coordinates (ρ = sinh τ, φ)
    of the unit-roughness slope, m ∝ (σu ρ cos φ, σv ρ sin φ, 1) (module docstring)."""
    i, o = np.asarray(i, float), np.asarray(o, float)
    su, sv = (float(x) for x in sigma)
    a = gamma - 1.0
    # stretched directions (σu v_x, σv v_y) = r (cos ψ, sin ψ): v·m ∝ ρ r cos(φ − ψ) + v_z
    dirs = []
    for v in (i, o):
        r = math.hypot(su * v[0], sv * v[1])
        dirs.append((v[2], r, math.atan2(sv * v[1], su * v[0]), math.hypot(v[0], v[1]) > 1e-12))
    # τ breakpoints where the φ switch points appear: ρ = v_z / r
    bps = [math.asinh(vz / r) for vz, r, _, tilted in dirs if tilted]
    core = max([math.asinh(math.sqrt(a)) + 4.0] + [b + 1.0 for b in bps])
    tmax = max(core + 2, math.asinh(math.sqrt(a)) + 40.0 / (2 * gamma - 3) + 2.0)
    lo, hi = _tau_panels(bps, tmax, core)
    x, wx = _gl(n_tau)
    tau = (0.5 * (hi - lo)[:, None] * (x[None] + 1) + lo[:, None]).ravel()
    wtau = (0.5 * (hi - lo)[:, None] * wx[None]).ravel()
    rho = np.sinh(tau)
    # log form: ρ² overflows at large τ when γ is near 3/2
    big = rho > 1e100
    log1p_r2 = np.where(big, 2 * np.log(np.where(big, rho, 1.0)) - math.log(a), np.log1p(np.where(big, 0.0, rho) ** 2 / a))
    radial = np.exp(-gamma * log1p_r2 + np.log(rho) + np.logaddexp(tau, -tau) - math.log(2)) / math.pi
    # φ breakpoints per τ node
    cands = [np.full_like(tau, p) for p in _phi_grading(sigma)]
    with np.errstate(divide="ignore", invalid="ignore"):
        for vz, r, psi, tilted in dirs:
            if not tilted:
                continue
            for c in (-vz / (rho * r), vz / (rho * r)):      # χ⁺ edge; V-cavity ratio = 1
                cands += _arc_ends(c, psi)
    P = o[2] * i[0] - i[2] * o[0]
    Q = o[2] * i[1] - i[2] * o[1]
    if abs(P) + abs(Q) > 1e-14:                              # V-cavity ratios cross
        p0 = math.atan2(-su * P, sv * Q)
        cands += [np.full_like(tau, p0), np.full_like(tau, p0 + math.pi)]
    phi, wphi = _phi_rule(cands, tau.size, n_phi)
    r3 = rho[:, None, None]
    cx, cy = su * r3 * np.cos(phi), sv * r3 * np.sin(phi)
    nrm = np.hypot(1.0, np.hypot(cx, cy))                  # 1/cos θm = √(1 + ρ² σ(φ)²)
    m = np.stack([cx / nrm, cy / nrm, np.broadcast_to(1 / nrm, phi.shape)], axis=-1)
    val = h_fun(m) * nrm
    inner = np.sum(val * wphi, axis=(1, 2))
    return float(np.sum(inner * radial * wtau))


def _body_h(i, o, sigma, gamma, ni, gaf):
    def h(m):
        im = np.sum(m * i, axis=-1)
        om = np.sum(m * o, axis=-1)
        tt = (1 - fresnel(np.maximum(im, 0), ni)) * (1 - fresnel(np.maximum(om, 0), ni))
        g = G2(i, o, m, sigma, gamma, gaf)   # i, o broadcast against m
        return tt * np.maximum(im, 0) * np.maximum(om, 0) * g / (i[2] * o[2])
    return h


def body(i, o, sigma, gamma, ni, kd, gaf="smith", **quad):
    """Seed Eq. 1 with the body microfacet BRDF of seed Eq. 4, by 2-D quadrature."""
    i, o = np.asarray(i, float), np.asarray(o, float)
    if i[2] <= 0 or o[2] <= 0 or kd == 0:
        return 0.0
    fac = kd / (math.pi * ni * ni * (1 - kd * r_internal(ni)))
    return fac * body_integral_of(_body_h(i, o, sigma, gamma, ni, gaf), i, o, sigma, gamma, **quad)


def brdf(i, o, sigma, gamma, ni, kd, gaf="smith"):
    return specular(i, o, sigma, gamma, ni, gaf) + body(i, o, sigma, gamma, ni, kd, gaf)


def brdf_rgb(wi, wo, sigma, gamma, ni, kd, gaf="smith"):
    """``f`` (N × 3, no cosine) at the direction pairs ``wi``, ``wo`` (N × 3) for an RGB
    ``kd``: one body integral per pair, shared by the channels."""
    kd = np.asarray(kd, float)
    fac = kd / (math.pi * ni * ni * (1 - kd * r_internal(ni)))
    out = np.zeros((len(wi), 3))
    for n, (i, o) in enumerate(zip(np.asarray(wi, float), np.asarray(wo, float))):
        if i[2] <= 0 or o[2] <= 0:
            continue
        b = body_integral_of(_body_h(i, o, sigma, gamma, ni, gaf), i, o, sigma, gamma)
        out[n] = specular(i, o, sigma, gamma, ni, gaf) + fac * b
    return out


def flat_body(cos_i, cos_o, ni, kd):
    """Flat IL: Kd (1 − F(θi))(1 − F(θo)) / (π ni² (1 − Kd r_i))."""
    return kd * (1 - fresnel(cos_i, ni)) * (1 - fresnel(cos_o, ni)) / (math.pi * ni * ni * (1 - kd * r_internal(ni)))

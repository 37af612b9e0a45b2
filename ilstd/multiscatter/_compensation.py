"""Energy compensation of the IL model: a Kulla–Conty multiple-scattering lobe.

:class:`EnergyCompensation`: a deterministic, differentiable Kulla–Conty
style lobe built from ilstd's own single-scattering albedo ``E(μ)``,
tabulated by quadrature at a few ``μ`` nodes in Dr.Jit (with AD) and
interpolated linearly between them (:func:`albedo_grid`):

    f_ms(i, o) = (1 − E₁(μi)) (1 − E₁(μo)) / (π (1 − E₁,avg)) · ρ_ms,
    ρ_ms = ρ̄² E₁,avg / (1 − ρ̄ (1 − E₁,avg)),
    ρ̄ = r_e + (1 − r_e) Kd (1 − r_i)/(1 − Kd r_i)

where ``E₁`` is the single-scattering albedo of the *white* (``Kd = 1``)
surface with the same σ, γ, ni (its facets are lossless, so everything it
misses is multiple scattering) and ``ρ̄`` is the cosine-weighted average
albedo of one IL facet.  For ``Kd = 1`` ``ρ_ms = 1`` and the total albedo is
exactly ``E(μi) + (1 − E(μi)) = 1`` (up to the quadrature of ``E``).
``ρ_ms`` is Kulla & Conty's (2017) coloured-Fresnel factor with the facet
albedo in place of the average Fresnel reflectance: a geometric series over
bounces in which each bounce keeps ``ρ̄`` of the energy and a fraction
``E_avg`` escapes.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import drjit as dr

from .._numerics.arrays import tiny
from .._numerics.interpolation import LogNodes
from .._numerics.quadrature import gauss_legendre
from ..distributions import STD
from ..fresnel import diffuse_reflectance_external, fresnel_dielectric
from ..il import InterfacedLambertian
from ._facet import array2_t

__all__ = ["EnergyCompensation", "CompensationStack", "CompensationStack2D", "energy_compensation",
           "albedo_grid", "single_albedo"]

#: A Dr.Jit array (any backend and precision, with or without AD) or a Python float.
_Array = Any


#: First node of the albedo table: θ = 0.81°.  The IL kernels' σ-derivative is NaN
#: for float32 ``μ ≥ 0.99999`` (θ ≲ 0.26°); above this node the table is held constant
#: (at γ = 1.6 that underestimates E(1) by 0.9 %, at γ ≥ 2 by < 0.1 %).
_MU_TOP = 0.9999
#: Grazing incidences (degrees) added to the albedo table of :func:`albedo_grid`.
_GRAZING_NODES_DEG = (75.0, 78.0, 81.0, 84.0, 86.0, 88.0, 89.5)


def albedo_grid(n: int = 12) -> tuple[list[float], list[float]]:
    """Nodes ``μ_j`` (decreasing) of the albedo table and the weights of ``E_avg``.

    ``μ_0 = 0.9999`` and ``μ_j = 1 − (j/n)⁴`` for ``2 ≤ j < n`` put nodes close to normal incidence,
    where the single-scattering albedo of heavy-tailed STDs (γ < 2) has a cusp
    (at γ = 1.6 it rises by 3 % between θ = 3° and 0°); the cosines of
    ``_GRAZING_NODES_DEG`` resolve the fall towards grazing.  ``E(μ)`` is
    interpolated linearly in μ and held constant outside the nodes.  The
    weights ``c_j`` give ``E_avg = ∫₀¹ 2 μ E(μ) dμ = Σ c_j E_j`` *exactly* for
    that interpolant, which keeps Kulla–Conty's lobe energy-exact.
    """
    mus = [_MU_TOP] + [1 - (j / n) ** 4 for j in range(2, n)]
    mus = [m for m in mus if m > math.cos(math.radians(_GRAZING_NODES_DEG[0])) + 1e-3]
    mus += [math.cos(math.radians(t)) for t in _GRAZING_NODES_DEG]
    c = [0.0] * len(mus)
    for j in range(len(mus) - 1):
        a, b = mus[j + 1], mus[j]                 # segment [a, b]; E linear from E_{j+1} to E_j
        # ∫_a^b 2μ (E_{j+1} (b − μ) + E_j (μ − a)) / (b − a) dμ
        c[j] += (2 * b ** 3 / 3 - a * b * b + a ** 3 / 3) / (b - a)
        c[j + 1] += (b * b * b / 3 - b * a * a + 2 * a ** 3 / 3) / (b - a)
    c[-1] += mus[-1] ** 2                         # constant below the last node
    c[0] += 1 - mus[0] ** 2                       # and above the first
    return mus, c


def _array_types(model):
    """``(Float, Array3f)`` of the Dr.Jit parameters of ``model`` (LLVM AD float32 if none)."""
    d = model.distribution
    for p in (d.sigma_u, getattr(d, "gamma", None), model.ni):
        if dr.is_array_v(p):
            t = type(p)
            mod = __import__(t.__module__, fromlist=["Array3f"])
            v3 = getattr(mod, "Array3f64" if dr.type_v(t) == dr.VarType.Float64 else "Array3f")
            return t, v3
    import drjit.llvm.ad as m
    return m.Float, m.Array3f


def single_albedo(model: InterfacedLambertian, mu: Sequence[float], *, n_spec: int = 24,
                  n_body: int = 12) -> list:
    """Single-scattering directional albedo ``E(μ) = ∫ f(i, o) cos θo dωo`` of ``model``
    at the Python cosines ``mu``, by deterministic quadrature:

    - specular: ``∫ F(i·h) G(i, o, h) σ_t(i)/cos θi dD_i(h)`` over the visible normals of
      ``wi`` at a product Gauss–Legendre rule of ``n_spec²`` nodes in the sample square;
    - body: ``∫ f_b cos θo dωo`` over ``(μo, φo)`` ∈ [0, 1] × [0, π], ``n_body²``
      Gauss–Legendre nodes, mirrored in φ.

    Differentiable in σ, γ and ni (the visible-normal nodes move with them).  Returns a
    list of width-1 arrays, one per ``mu`` (RGB if ``model.kd`` is).
    """
    t, v3 = _array_types(model)
    dist = model.distribution
    n_mu = len(mu)
    # --- specular: visible normals of wi at product Gauss nodes
    gx, gw = gauss_legendre(n_spec)
    ns = n_spec * n_spec
    import numpy as np
    mu_arr = np.repeat(np.asarray(mu, dtype=np.float64), ns)
    u1 = np.tile(np.repeat(gx, n_spec), n_mu)
    u2 = np.tile(np.tile(gx, n_spec), n_mu)
    ww = np.tile(np.outer(gw, gw).ravel(), n_mu)
    ci = t(mu_arr)
    wi = v3(dr.sqrt(dr.maximum(1 - ci * ci, 0)), 0, ci)
    arr2 = array2_t(v3)
    h, _ = dist.sample(wi, arr2(t(u1), t(u2)), True)
    c_ih = dr.dot(wi, h)
    o = 2 * c_ih * h - wi
    f = fresnel_dielectric(c_ih, model.ni)
    g = model.masking(wi, o, h)
    spec = f * g * dist.projected_area(wi) / dr.maximum(ci, tiny(t))
    spec = dr.select(o.z > 0, spec, 0) * t(ww)
    # --- body: Gauss-Legendre over (mu_o, phi_o)
    bx, bw = gauss_legendre(n_body)
    px, pw = gauss_legendre(n_body, 0.0, math.pi)
    nb = n_body * n_body
    mu_b = np.repeat(np.asarray(mu, dtype=np.float64), nb)
    mo = np.tile(np.repeat(bx, n_body), n_mu)
    ph = np.tile(np.tile(px, n_body), n_mu)
    wb = np.tile(np.outer(bw, pw).ravel(), n_mu) * 2.0
    cib = t(mu_b)
    wib = v3(dr.sqrt(dr.maximum(1 - cib * cib, 0)), 0, cib)
    co = t(mo)
    so = dr.sqrt(dr.maximum(1 - co * co, 0))
    wo = v3(so * t(np.cos(ph)), so * t(np.sin(ph)), co)
    body = model.body(wib, wo) * co * t(wb)
    # per-μ sums as separate width-1 arrays (a list): a gather of each block and dr.sum,
    # whose reverse-mode derivative stays cheap (dr.block_reduce's is slow here)
    out = []
    for j in range(n_mu):
        sj = dr.sum(dr.gather(type(spec), spec, dr.arange(dr.uint32_array_t(t), j * ns, (j + 1) * ns)))
        bj = dr.sum(dr.gather(type(body), body, dr.arange(dr.uint32_array_t(t), j * nb, (j + 1) * nb)))
        out.append(sj + bj)
    return out


def _rho_ms(model, kd, e_avg):
    """``ρ̄² E_avg / (1 − ρ̄ (1 − E_avg))``, ``ρ̄ = r_e + (1 − r_e) Kd (1 − r_i)/(1 − Kd r_i)``
    (module docstring); ``kd`` ``None``: the model's."""
    kd = model.kd if kd is None else kd
    r_e = diffuse_reflectance_external(model.ni)
    kk = kd * (1 - model.r_i) / (1 - kd * model.r_i)
    rho = r_e + (1 - r_e) * kk
    return rho * rho * e_avg / (1 - rho * (1 - e_avg))


class EnergyCompensation:
    """Deterministic Kulla–Conty multiple-scattering lobe for an IL model (module docstring).

    **Arguments:**

    - ``model``: the :class:`~ilstd.il.InterfacedLambertian` of the single
      scattering (its σ, γ, ni, gaf and body_samples define ``E₁``; σ and γ must
      be uniform: one value, a Python float or a width-1 array).
    - ``n_mu``: near-normal nodes of the albedo table in ``μ = cos θ``
      (:func:`albedo_grid`; 7 grazing nodes are added; linear interpolation).
    - ``n_spec``, ``n_body``: nodes per dimension of the specular and the body albedo
      (:func:`single_albedo`).

    The table is computed in Dr.Jit when the object is built, with AD through
    σ, γ and ni (the visible-normal nodes move with the parameters), so
    gradients of :meth:`eval` are exact derivatives of the deterministic lobe.
    """

    def __init__(self, model: InterfacedLambertian, *, n_mu: int = 12, n_spec: int = 24,
                 n_body: int = 12) -> None:
        self.model = model
        self.white = InterfacedLambertian(model.distribution, model.ni, 1.0, gaf=model.gaf,
                                          body_samples=model.body_samples, r_i=model.r_i,
                                          validate=False)
        self.mu_nodes, self.avg_weights = albedo_grid(n_mu)
        self.n_spec, self.n_body = n_spec, n_body
        # clipped to [0, 1] *before* E_avg, so that E_avg is the exact mean of the
        # interpolant that eval uses (a node at 1.002 from quadrature error would
        # otherwise break the energy balance when 1 − E_avg is small)
        e = [dr.clip(ej, 0, 1) for ej in single_albedo(self.white, self.mu_nodes,
                                                       n_spec=n_spec, n_body=n_body)]
        e_avg = 0
        for ej, cj in zip(e, self.avg_weights):
            e_avg = e_avg + cj * ej
        self._table = (e, e_avg)

    def table(self) -> tuple:
        """``(E₁ at the μ nodes, E₁,avg)``, built with the object."""
        return self._table

    def E1(self, mu: _Array) -> _Array:
        """White single-scattering albedo ``E₁(μ)`` interpolated at an array ``mu``."""
        e, _ = self.table()
        xs = self.mu_nodes
        res = e[-1]
        for j in range(len(xs) - 1):           # piecewise linear in μ (xs decreasing)
            res = res + (e[j] - e[j + 1]) * dr.clip((mu - xs[j + 1]) * (1 / (xs[j] - xs[j + 1])), 0, 1)
        return dr.clip(res, 0, 1)

    def rho_ms(self, kd: _Array | None = None) -> _Array:
        """Coloured factor ``ρ̄² E_avg / (1 − ρ̄ (1 − E_avg))`` (1 for ``Kd = 1``).

        ``kd`` overrides the model's albedo (e.g. a texture value per lane)."""
        return _rho_ms(self.model, kd, self.table()[1])

    def eval(self, wi: _Array, wo: _Array, kd: _Array | None = None) -> _Array:
        """``f_ms(wi, wo) · cos θo`` (zero below the horizon); ``kd`` as in :meth:`rho_ms`."""
        _, e_avg = self.table()
        ci, co = wi.z, wo.z
        val = (1 - self.E1(ci)) * (1 - self.E1(co)) / (math.pi * dr.maximum(1 - e_avg, 1e-6)) * co
        return dr.select((ci > 0) & (co > 0), val * self.rho_ms(kd), 0)

    def albedo(self, mu: _Array, kd: _Array | None = None) -> _Array:
        """Directional albedo of ``f_ms`` alone: ``(1 − E₁(μ)) ρ_ms`` (exact for the GL table)."""
        return (1 - self.E1(mu)) * self.rho_ms(kd)


class CompensationStack:
    """:class:`EnergyCompensation` for a per-lane σ (at uniform γ and ni) or a per-lane γ (at
    uniform σ and ni): the white albedo tables ``E₁(μ_j)`` and ``E₁,avg`` at the nodes of the
    body's stack (``nodes``, a :class:`~ilstd._numerics.interpolation.LogNodes`), interpolated
    per lane by the same Catmull-Rom cubic
    (docs/theory/multiple-scattering.md#energy-compensation).  The interpolation is linear in the
    tables, so ``E₁,avg`` stays the exact mean of the interpolated ``E₁`` and the lobe
    stays energy-exact per lane.

    ``model_at(x)`` returns the single-scattering model at the node value ``x`` (its σ, γ,
    ni, gaf, body rule); ``model`` is the model whose ``ni``, ``r_i`` and ``kd`` the lobe uses.
    """

    def __init__(self, model: InterfacedLambertian,
                 model_at: Callable[[float], InterfacedLambertian], nodes: LogNodes,
                 **kw: int) -> None:
        self.model = model
        self.nodes = nodes
        self.levels = [EnergyCompensation(model_at(s), **kw) for s in nodes.values()]
        for level in self.levels:
            e, e_avg = level.table()
            dr.make_opaque(*e, e_avg)

    def _mix(self, x, fn):
        """``Σ_j c_j fn(level_{k+j})`` per lane."""
        first, weights = self.nodes.weights(x)
        per_level = [fn(level) for level in self.levels]
        res = 0
        for j, c in enumerate(weights):
            value = 0
            for k, v in enumerate(per_level):           # the level of each lane, by select
                value = dr.select(first + j == k, v, value)
            res = res + c * value
        return res

    def eval(self, wi: _Array, wo: _Array, x: _Array, kd: _Array | None = None) -> _Array:
        """``f_ms(wi, wo) · cos θo`` at the per-lane parameter ``x`` (σ or γ); ``kd`` as in
        :meth:`EnergyCompensation.rho_ms`."""
        ci, co = wi.z, wo.z
        e_i = dr.clip(self._mix(x, lambda lv: lv.E1(ci)), 0, 1)
        e_o = dr.clip(self._mix(x, lambda lv: lv.E1(co)), 0, 1)
        e_avg = self._mix(x, lambda lv: lv.table()[1])
        val = (1 - e_i) * (1 - e_o) / (math.pi * dr.maximum(1 - e_avg, 1e-6)) * co
        return dr.select((ci > 0) & (co > 0), val * _rho_ms(self.model, kd, e_avg), 0)


class CompensationStack2D:
    """:class:`EnergyCompensation` for a per-lane σ *and* γ (at a uniform ni): the white albedo
    tables ``E₁(μ_j)`` and ``E₁,avg`` at the tensor grid of the body stack's nodes
    (``sigma_nodes`` × ``gamma_nodes``, :class:`~ilstd._numerics.interpolation.LogNodes`),
    interpolated per lane by the tensor Catmull-Rom cubic of
    :class:`~ilstd.il._body_stack2d.BodySigmaGammaStack`,

        E₁(μ; σ, γ) = Σ_{a,b} c_a c_b E₁(μ; σ_{k+a}, γ_{l+b}),

    each level's ``E₁(μ)`` piecewise linear in μ as in :meth:`EnergyCompensation.E1`
    (docs/theory/multiple-scattering.md#energy-compensation).  Linear in the tables, so
    ``E₁,avg`` stays the exact mean of the interpolated ``E₁`` and the lobe energy-exact per
    lane.  The tables are gathered (one flat array of the levels' ``E₁(μ_j)``), not
    selected level by level.

    ``model_at(σ, γ)`` returns the single-scattering model at a node (its ni, gaf, body
    rule); ``model`` is the model whose ``ni``, ``r_i`` and ``kd`` the lobe uses.
    """

    def __init__(self, model: InterfacedLambertian,
                 model_at: Callable[[float, float], InterfacedLambertian], sigma_nodes: LogNodes,
                 gamma_nodes: LogNodes, **kw: int) -> None:
        self.model = model
        self.sigma_nodes, self.gamma_nodes = sigma_nodes, gamma_nodes
        self.levels = [EnergyCompensation(model_at(s, g), **kw)
                       for s in sigma_nodes.values() for g in gamma_nodes.values()]
        self.mu_nodes = self.levels[0].mu_nodes
        self._e = dr.concat([ej for lv in self.levels for ej in lv.table()[0]])
        self._e_avg = dr.concat([lv.table()[1] for lv in self.levels])
        dr.make_opaque(self._e, self._e_avg)

    def _terms(self, sigma, gamma):
        """``[(level, c_a c_b)]``: the 16 levels around each lane's ``(σ, γ)`` and their weights."""
        fs, ws = self.sigma_nodes.weights(sigma)
        fg, wg = self.gamma_nodes.weights(gamma)
        n_g = self.gamma_nodes.n
        return [((fs + a) * n_g + fg + b, ca * cb) for a, ca in enumerate(ws) for b, cb in enumerate(wg)]

    def _e1(self, terms, mu):
        """``Σ_t w_t E₁(μ; level_t)``, piecewise linear in μ (decreasing nodes ``μ_j``,
        constant outside)."""
        t = type(mu)
        u_t = dr.uint32_array_t(t)
        xs = self.mu_nodes
        n = len(xs)
        above = u_t(0)
        for x in xs:
            above = above + dr.select(mu < x, u_t(1), u_t(0))
        j = dr.minimum(dr.maximum(above, 1), n - 1) - 1          # segment [μ_{j+1}, μ_j]
        x_hi = dr.gather(t, t(xs), j)
        x_lo = dr.gather(t, t(xs), j + 1)
        f = dr.clip((mu - x_lo) / (x_hi - x_lo), 0, 1)
        res = 0
        for level, w in terms:
            e_hi = dr.gather(t, self._e, level * n + j)
            e_lo = dr.gather(t, self._e, level * n + j + 1)
            res = res + w * dr.fma(f, e_hi - e_lo, e_lo)
        return res

    def eval(self, wi: _Array, wo: _Array, sigma: _Array, gamma: _Array, kd: _Array | None = None) -> _Array:
        """``f_ms(wi, wo) · cos θo`` at the per-lane ``sigma`` and ``gamma``; ``kd`` as in
        :meth:`EnergyCompensation.rho_ms`."""
        ci, co = wi.z, wo.z
        terms = self._terms(sigma, gamma)
        e_i = dr.clip(self._e1(terms, ci), 0, 1)
        e_o = dr.clip(self._e1(terms, co), 0, 1)
        t = type(ci)
        e_avg = dr.zeros(t, dr.width(ci))
        for level, w in terms:
            e_avg = e_avg + w * dr.gather(t, self._e_avg, level)
        val = (1 - e_i) * (1 - e_o) / (math.pi * dr.maximum(1 - e_avg, 1e-6)) * co
        return dr.select((ci > 0) & (co > 0), val * _rho_ms(self.model, kd, e_avg), 0)


def energy_compensation(sigma: _Array, gamma: _Array, ni: _Array, kd: _Array, wi: _Array,
                        wo: _Array, **kw: int) -> _Array:
    """Functional form of :class:`EnergyCompensation` for the STD: ``f_ms · cos θo``."""
    model = InterfacedLambertian(STD(sigma, gamma, validate=False), ni, kd, validate=False)
    return EnergyCompensation(model, **kw).eval(wi, wo)

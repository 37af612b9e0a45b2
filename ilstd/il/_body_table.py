"""Tabulated body term of the IL model for uniform, isotropic parameters.

The body term (Ribardière et al. 2017, MAM, Eq. 1; docs/theory/interfaced-lambertian.md#macro-brdf)
factors as

    f_b(i, o) = Kd / (π ni² (1 − Kd r_i)) · B(i, o; σ, γ, ni),
    B(i, o) = (1/(cos θi cos θo)) ∫ T(i·m) T(o·m) ⟨i, m⟩⁺ ⟨o, m⟩⁺ D(m) G(i, o, m) dω_m,

``T = 1 − F`` (Ribardière et al. 2017, MAM, Eq. 4;
:meth:`ilstd.il.InterfacedLambertian.body_integral` is ``B``).  For an isotropic distribution
``B`` depends on the directions only through ``(θi, θo, φ)``, ``φ = |φo − φi| ∈ [0, π]``,
and it is reciprocal, ``B(θi, θo, φ) = B(θo, θi, φ)``.  :class:`BodyTable` tabulates the smooth ratio

    R(θi, θo, φ) = B(i, o) / (T(cos θi) T(cos θo))

(``R → 1`` in the flat limit σ → 0, docs/theory/interfaced-lambertian.md#limits, so the table
is exact there; ``R = B`` for ``ni = 1``) on a regular grid in ``(θi, θo, φ)``, computed
by the deterministic polar rule (:class:`~ilstd.il._body_quadrature.PolarBodyRule`)
with ``body_samples`` nodes (≥ 480 for the 0.5 % accuracy of that rule), and
interpolates it at eval — linearly on the two triangles of each (θi, θo) cell split
along the diagonal θi = θo (B has a cusp there at φ = 0, the retro-reflection peak of
i = o, which bilinear interpolation across the diagonal smears), linearly in φ:

    B ≈ T(cos θi) T(cos θo) · exp(interp(log R)(θi, θo, φ)).

* The table is built in Dr.Jit **with AD attached** (no detach, no NumPy values):
  gradients of σ, γ and ni flow through every table entry (``dr.gather`` is
  differentiable w.r.t. the table; its adjoint is a scatter-add), unlike Mitsuba's
  C++ ``roughplastic``, whose tables come from detached scalars.
* Only the ``θi ≤ θo`` half is integrated; the other half is gathered from it, and
  the lookup sorts ``(θi, θo)``, so the table path is exactly reciprocal.
* The lookup uses ``θ = atan2(|v_t|, v_z)`` and ``φ = atan2(|i_t × o_t|, i_t · o_t)``
  (finite derivatives everywhere, no clamped ``acos``); directions past the last
  θ node (``theta_max``) use the last node's ratio; ``T(cos θ)`` is evaluated exactly.
* Trilinear gathers rather than ``dr.Texture3f``: the same code is generic over
  float32/float64 and scalar/LLVM/CUDA, and the (sorted) lookup stays exactly
  reciprocal.

Valid for a spatially uniform, isotropic STD (σ, γ, ni not textured); the
stacks of :mod:`~ilstd.il._body_stack`, :mod:`~ilstd.il._body_stack2d`, the anisotropic table
and stack cover the textured and anisotropic cases.  :class:`BodyTable` is a body evaluator
of :class:`~ilstd.il.InterfacedLambertian` (``body=``).
"""
from __future__ import annotations

import dataclasses
import math

import drjit as dr

from .._numerics.arrays import tangent
from ..fresnel import fresnel_dielectric
from ._body_quadrature import PolarBodyRule

__all__ = ["BodyTable", "DEFAULT_TABLE_THETA", "DEFAULT_TABLE_PHI", "DEFAULT_BUILD_SAMPLES",
           "DEFAULT_JAC_THETA", "DEFAULT_JAC_PHI", "THETA_MAX_DEG"]

#: Default grid: θ nodes per direction and φ nodes on [0, π]
#: (docs/theory/interfaced-lambertian.md#body-table, docs/accuracy.md#body-table).
DEFAULT_TABLE_THETA = 96
DEFAULT_TABLE_PHI = 96
#: Grid of the Jacobian columns (∂ log R/∂σ, γ, ni), interpolated onto the table's nodes
#: (Smith masking; V-cavity keeps the table's grid): the derivatives are smooth, so the
#: coarser grid keeps their accuracy and makes a rebuild with gradients cheaper.
DEFAULT_JAC_THETA = 48
DEFAULT_JAC_PHI = 48
#: Relative step of the parameters over which ``curvature=True`` takes the change of the
#: Jacobian columns.
CURVATURE_STEP = 1e-2
#: Quadrature nodes per table entry (the polar rule meets 0.5 % at 480).
DEFAULT_BUILD_SAMPLES = 480
#: Last θ node (degrees).
THETA_MAX_DEG = 89.5


class BodyTable:
    """``B(i, o)`` (``body_integral``) by a differentiable lookup table.

    **Arguments:**

    - ``sigma``, ``gamma``: σ and γ of an isotropic STD, single (opaque) values;
      ``ni``: the relative index (single value).  Any of them may carry AD.
    - ``gaf``, ``body_samples``: masking option and node count of the
      polar body rule (:class:`~ilstd.il._body_quadrature.PolarBodyRule`) that
      builds the table.
    - ``n_theta``, ``n_phi``: grid nodes per θ axis (on [0, ``theta_max``]) and
      on φ ∈ [0, π]; both ≥ 2.
    - ``theta_max``: last θ node in degrees (default 89.5); ``warp`` (β),
      ``phi_warp`` (α): node spacing of the θ and φ axes (see
      :meth:`theta_nodes`, :meth:`phi_nodes`); ``log``: interpolate ``log R``.

    **Derivatives.**  The entries are ``R = S · Q`` with ``S`` the sum of the
    rule's radial rings and ``Q = G/(cos θi cos θo T_i T_o)``.  The rule is
    evaluated one radial node at a time (small kernels: a single kernel of the
    whole 480-node rule is slow to compile in forward or reverse mode);
    when σ, γ or ni carry AD, each ring's exact forward-mode derivatives
    ``∂S/∂p`` (Dr.Jit AD; only for the parameters that carry AD) are accumulated,
    and the table is attached to the AD graph as ``R + Σ_p ∂R/∂p (p − detach(p))``
    (same primal; the adjoint of a table entry reaches σ, γ and ni through the exact
    Jacobian of the rule).  The Jacobian is computed on a coarser grid
    (``jac_theta`` × ``jac_theta`` × ``jac_phi``, default 48³; ignored for
    ``gaf='vcavity'``) and interpolated onto the table's nodes.  :meth:`rebind`
    re-attaches a stored table to new AD variables of the same parameter values
    without any quadrature.
    """

    def __init__(self, sigma, gamma, ni, gaf="smith", body_samples=DEFAULT_BUILD_SAMPLES,
                 n_theta=DEFAULT_TABLE_THETA, n_phi=DEFAULT_TABLE_PHI, theta_max=THETA_MAX_DEG,
                 warp=1.0, log=True, phi_warp=0.5, jac_theta=DEFAULT_JAC_THETA, jac_phi=DEFAULT_JAC_PHI,
                 curvature=False):
        if n_theta < 2 or n_phi < 2:
            raise ValueError("BodyTable: n_theta and n_phi must be >= 2")
        self.grid = _Grid(int(n_theta), int(n_phi), math.radians(theta_max), float(warp),
                          float(phi_warp))
        # the Jacobian grid: never finer than the table; the table's own for V-cavity, whose
        # per-node masking makes the derivatives less smooth
        if gaf == "vcavity":
            jac_theta = jac_phi = None
        self.jac_grid = self.grid.resized(min(int(jac_theta or n_theta), self.grid.n_theta),
                                          min(int(jac_phi or n_phi), self.grid.n_phi))
        self.log = bool(log)
        self.gaf, self.body_samples = gaf, body_samples
        self.rule = PolarBodyRule(body_samples)
        self.ni = ni
        self.curvature = bool(curvature)
        self.values = self._build(sigma, gamma, ni)

    @property
    def n_theta(self):
        """θ nodes per direction."""
        return self.grid.n_theta

    @property
    def n_phi(self):
        """φ nodes on [0, π]."""
        return self.grid.n_phi

    def theta_nodes(self):
        """θ nodes of the table (:meth:`_Grid.theta_nodes`)."""
        return self.grid.theta_nodes()

    def phi_nodes(self):
        """φ nodes of the table (:meth:`_Grid.phi_nodes`)."""
        return self.grid.phi_nodes()

    # ------------------------------------------------------------------ build
    def _build(self, sigma, gamma, ni):
        t = type(sigma)
        if not dr.is_jit_v(t):
            raise TypeError("BodyTable needs Dr.Jit array parameters (JIT variants)")
        params = [sigma, gamma, ni]
        diff = [k for k, p in enumerate(params) if dr.grad_enabled(p)]   # Jacobian columns needed
        wi, wo, full_idx = self.grid.nodes(t)
        coarse = diff and self.jac_grid != self.grid
        s_val, q_val, s_jac, q_jac = self._integrate(params, [] if coarse else diff, wi, wo)
        ratio = s_val * q_val
        value = dr.log(dr.maximum(ratio, 1e-30)) if self.log else ratio
        dr.eval(value)
        jg = self.jac_grid
        jac_nodes = jg.nodes(t) if coarse or (self.curvature and diff) else None

        def columns_at(ps):     # the columns at ps on the Jacobian grid, at this table's nodes
            cwi, cwo, cidx = jac_nodes
            cs, cq, csj, cqj = self._integrate(ps, diff, cwi, cwo)
            out = {}
            for k, c in self._columns(diff, cs, cq, csj, cqj).items():
                out[k] = jg.interp(dr.gather(t, c, cidx), wi, wo)
                dr.eval(out[k])
            return out
        cols = columns_at(params) if coarse else self._columns(diff, s_val, q_val, s_jac, q_jac)
        # the change of the columns over a small step in each parameter: directions of the
        # second derivatives, for a reduced basis (docs/theory/interfaced-lambertian.md#reduced-basis)
        self._curvature = []
        if self.curvature:
            for j in diff:
                shifted = list(params)
                shifted[j] = dr.opaque(t, float(dr.detach(params[j])[0]) * (1 + CURVATURE_STEP))
                moved = columns_at(shifted)
                self._curvature += [moved[k] - cols[k] for k in diff]
        # kept for rebind(): the detached half table, its Jacobian columns, the index map
        self._base, self._cols, self._full_idx = value, cols, full_idx
        self._key = self._params_key(params)
        return self._attach(params)

    def _columns(self, diff, s_val, q_val, s_jac, q_jac):
        """``∂(log) R/∂p`` for the parameters ``diff`` (:func:`ratio_columns`)."""
        return ratio_columns(diff, s_val, q_val, s_jac, q_jac, self.log)

    def _model_of(self, ps):
        """The model of the parameters ``ps`` = [σ, γ, ni] with this table's rule and masking."""
        from ..distributions import STD
        from ._model import InterfacedLambertian
        return InterfacedLambertian(STD(ps[0], ps[1], validate=False), ps[2], 1.0, gaf=self.gaf,
                                    body_samples=self.body_samples, body=self.rule, validate=False)

    def _integrate(self, params, diff, wi, wo):
        """``(S, Q, [∂S/∂p], [∂Q/∂p])`` at the nodes ``(wi, wo)`` (:func:`integrate_ratio`
        for this table's isotropic STD)."""
        return integrate_ratio(self.rule, self._model_of, params, diff, wi, wo)

    @classmethod
    def assembled(cls, template, base, cols, params, full=True):
        """A table of ``template``'s grid, rule and masking from a given half table
        ``base`` of ``log R`` (or ``R``) and its Jacobian columns ``cols`` ({parameter
        index: column}) at ``params`` = [σ, γ, ni], attached to their AD graph as a built
        one is (used by :class:`~ilstd.il._body_basis.BodyTableBasis`).  ``full=False``
        keeps the half table only (``values`` is None; for a stack that gathers the full
        tables from :meth:`half` itself)."""
        table = object.__new__(cls)
        table.__dict__.update({k: getattr(template, k) for k in
                               ("grid", "jac_grid", "log", "gaf", "body_samples", "rule")})
        table.ni = params[2]
        table._base, table._cols, table._full_idx = base, cols, template._full_idx
        table.curvature, table._curvature = False, []
        table._key = cls._params_key(params)
        table.values = table._attach(params) if full else None
        return table

    @staticmethod
    def _params_key(params):
        return tuple(float(dr.detach(p)[0]) for p in params)

    def half(self, params):
        """The stored half table ``θi ≤ θo`` attached to the AD graph of the parameters
        ``params`` = [σ, γ, ni] that carry AD: ``R + Σ_p ∂R/∂p (p − detach(p))``."""
        value = self._base
        t = type(value)
        for k, coef in self._cols.items():
            p = params[k]
            if dr.grad_enabled(p):
                value = t(value) + coef * tangent(p)
        return value

    def _attach(self, params):
        """The full table from :meth:`half` (gathered through the index map)."""
        value = self.half(params)
        values = dr.gather(type(value), value, self._full_idx)
        dr.make_opaque(values)
        return values

    def can_rebind(self, sigma, gamma, ni):
        """True when the table was built for these values of σ, γ, ni and holds the
        Jacobian columns of every one of them that carries AD now."""
        params = [sigma, gamma, ni]
        try:
            if self._params_key(params) != self._key:
                return False
        except (TypeError, IndexError):
            return False
        return all(k in self._cols for k, p in enumerate(params) if dr.grad_enabled(p))

    def rebind(self, sigma, gamma, ni):
        """Re-attach the stored table to (new AD variables of) the same parameter values
        (no quadrature: a few gathers); see :meth:`can_rebind`."""
        self.ni = ni              # the exact T(cos θ) factors of eval use it
        self.values = self._attach([sigma, gamma, ni])
        return self

    # ------------------------------------------------------------------ eval
    def eval(self, wi, wo):
        """``B(i, o)`` by interpolation of the (log) ratio table (0 unless both
        directions are above the surface)."""
        res = self.grid.interp(self.values, wi, wo)
        return body_from_ratio(dr.exp(res) if self.log else res, wi, wo, self.ni)

    def integral(self, model, wi, wo):
        """``B(i, o)`` as a body evaluator of ``model`` (:meth:`eval`; the table holds
        its own σ, γ, ni and masking)."""
        return self.eval(wi, wo)


def body_from_ratio(ratio, wi, wo, ni):
    """``B = R · T(cos θi) T(cos θo)`` from the tabulated ratio ``R``, with the exact
    Fresnel transmissions (0 unless both directions are above the surface)."""
    ci, co = wi.z, wo.z
    trans = (1 - fresnel_dielectric(dr.maximum(ci, 0), ni)) * (1 - fresnel_dielectric(dr.maximum(co, 0), ni))
    return dr.select((ci > 0) & (co > 0), ratio * trans, 0)


def ratio_columns(diff, s_val, q_val, s_jac, q_jac, log=True):
    """``∂ log R/∂p`` (``∂R/∂p`` when not ``log``) for the parameter indices ``diff``, from
    the two factors of ``R = S · Q`` and their derivatives (:func:`integrate_ratio`)."""
    ratio = s_val * q_val
    scale = 1 / dr.maximum(ratio, 1e-30) if log else 1
    cols = {}
    for k, js, jq in zip(diff, s_jac, q_jac):
        coef = (js * q_val + s_val * jq) * scale
        # An entry whose derivative is not finite (a node at a singular point of a
        # kernel's derivative) gets none: ``inf · 0`` would make the primal NaN.
        coef = dr.select(dr.isfinite(coef), coef, 0)
        dr.eval(coef)
        cols[k] = coef
    return cols


def integrate_ratio(rule, model_of, params, diff, wi, wo):
    """The two factors of ``R = S · Q`` at the directions ``(wi, wo)`` and their
    forward-mode derivatives: ``(S, Q, [∂S/∂p], [∂Q/∂p])`` for the parameter indices
    ``diff`` (detached values).

    ``S`` is the sum of the radial rings of the polar body rule ``rule``
    (:class:`~ilstd.il._body_quadrature.PolarBodyRule`) and ``Q = G/(cos θi cos θo T_i T_o)``
    its post factor over the Fresnel transmissions; ``model_of(params)`` builds the
    :class:`~ilstd.il.InterfacedLambertian` of the parameters (its ``ni`` is the last
    one).  The rule runs one radial node at a time (small kernels), each ring's exact
    derivatives accumulated by Dr.Jit's forward mode.
    """
    t = type(params[0])
    with_grad = bool(diff)

    def fresh():       # detached copies; AD-enabled when derivatives are needed
        ps = [t(dr.detach(p)) for p in params]
        dr.make_opaque(*ps)
        for k in diff:
            dr.enable_grad(ps[k])
        return ps

    def value_and_jac(fn):
        ps = fresh()
        y = fn(model_of(ps))
        val = dr.detach(y)
        dr.eval(val)
        jac = []
        if with_grad:
            for p in (ps[k] for k in diff):
                dr.forward_from(p, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
                g = dr.grad(y)
                dr.eval(g)
                jac.append(g)
                dr.clear_grad(y)
        return val, jac

    def post(model):
        trans = (1 - fresnel_dielectric(wi.z, model.ni)) * (1 - fresnel_dielectric(wo.z, model.ni))
        return rule.post_factor(model, wi, wo) / trans

    q_val, q_jac = value_and_jac(post)
    s_val, s_jac = 0, [0] * len(diff)
    for panel in range(rule.n_panels):
        for x_k, w_k in rule.radial_rule:
            xk, wk = dr.opaque(t, x_k), dr.opaque(t, w_k)

            def ring(model):
                return rule.ring(model, rule.setup(model, wi, wo), panel, xk, wk)
            v, j = value_and_jac(ring)
            s_val = s_val + v
            s_jac = [a + b for a, b in zip(s_jac, j)] if with_grad else s_jac
            dr.eval(s_val, *s_jac) if with_grad else dr.eval(s_val)
    return s_val, q_val, s_jac, q_jac


@dataclasses.dataclass(frozen=True)
class _Grid:
    """The ``(θi, θo, φ)`` grid of a body table: ``n_theta`` warped θ nodes on
    [0, ``theta_max``] (radians, warp β) per direction and ``n_phi`` warped φ nodes
    on [0, π] (warp α = ``phi_warp``); its nodes and its interpolation."""

    n_theta: int
    n_phi: int
    theta_max: float
    warp: float
    phi_warp: float

    def resized(self, n_theta, n_phi):
        """The same axes with other node counts."""
        return dataclasses.replace(self, n_theta=n_theta, n_phi=n_phi)

    def nodes(self, t):
        """Directions (wi, wo) of the half table θi ≤ θo and its full index map."""
        import numpy as np     # integer index bookkeeping only; every value is Dr.Jit
        nt, nph = self.n_theta, self.n_phi
        u_t = dr.uint32_array_t(t)
        a_idx, b_idx = np.triu_indices(nt)
        n_half = len(a_idx)
        c_all = np.tile(np.arange(nph), n_half)
        a_all = np.repeat(a_idx, nph)
        b_all = np.repeat(b_idx, nph)
        th_nodes = t(self.theta_nodes())
        sa, ca = dr.sincos(dr.gather(t, th_nodes, u_t(np.asarray(a_all, np.uint32))))
        sb, cb = dr.sincos(dr.gather(t, th_nodes, u_t(np.asarray(b_all, np.uint32))))
        sp, cp = dr.sincos(dr.gather(t, t(self.phi_nodes()), u_t(np.asarray(c_all, np.uint32))))
        v3 = _vector3_t(t)
        wi = v3(sa, 0 * sa, ca)
        wo = v3(sb * cp, sb * sp, cb)
        pos = np.full((nt, nt), -1, np.int64)
        pos[a_idx, b_idx] = np.arange(n_half)
        pos[b_idx, a_idx] = np.arange(n_half)
        full_idx = (pos[:, :, None] * nph + np.arange(nph)[None, None, :]).ravel()
        return wi, wo, u_t(np.asarray(full_idx, np.uint32))

    def half_index(self, idx):
        """The index in the half table ``θi ≤ θo`` (the order of :meth:`nodes`) of the full
        index ``idx = (a · n_θ + b) · n_φ + c`` of an entry with ``a ≤ b``:
        ``(a n_θ − a(a − 1)/2 + b − a) · n_φ + c``.  Every entry that :meth:`_cell` returns
        has ``a ≤ b`` (it sorts the two θ)."""
        nt, nph = self.n_theta, self.n_phi
        ab = idx // nph
        a = ab // nt
        b = ab - a * nt
        return (a * (2 * nt + 1 - a) // 2 + b - a) * nph + (idx - ab * nph)

    def _s_of_theta(self, th, cos_th):
        """Warped θ coordinate ``s(θ) = θ − β log cos θ`` (node spacing ∝ 1/(1 + β tan θ):
        uniform in θ at normal incidence, where ``B`` is smooth in θ and in
        ``sin θ cos φ``, and dense near grazing)."""
        return th - self.warp * dr.log(cos_th)

    def theta_nodes(self):
        """θ nodes: ``s(θ)`` uniform on [0, s(θmax)] (bisection)."""
        n, beta = self.n_theta, self.warp
        s = lambda th: th - beta * math.log(math.cos(th))     # noqa: E731
        s_max = s(self.theta_max)
        out = []
        for k in range(n):
            target, lo, hi = s_max * k / (n - 1), 0.0, self.theta_max
            for _ in range(100):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if s(mid) < target else (lo, mid)
            out.append(0.5 * (lo + hi))
        out[0], out[-1] = 0.0, self.theta_max
        return out

    def phi_nodes(self):
        """φ nodes: ``w(φ) = φ + α sin φ cos φ`` uniform on [0, π] (``α = phi_warp``;
        spacing ∝ 1/(1 + α cos 2φ): dense at backward (φ = 0) and forward (φ = π)
        scattering, where ``B`` varies fastest at grazing)."""
        n, al = self.n_phi, self.phi_warp
        out = []
        for k in range(n):
            target, lo, hi = math.pi * k / (n - 1), 0.0, math.pi
            for _ in range(100):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if mid + al * math.sin(mid) * math.cos(mid) < target else (lo, mid)
            out.append(0.5 * (lo + hi))
        out[0], out[-1] = 0.0, math.pi
        return out

    def _axis(self, v):
        """Continuous θ-node coordinate of direction ``v``."""
        c = dr.clip(v.z, math.cos(self.theta_max), 1)
        th = dr.atan2(dr.sqrt(dr.fma(v.x, v.x, v.y * v.y)), c)
        s_max = self.theta_max - self.warp * math.log(math.cos(self.theta_max))
        return self._s_of_theta(th, c) * ((self.n_theta - 1) / s_max)

    def _cell(self, wi, wo):
        """Indices and weights of the interpolation at ``(wi, wo)``: the three corners of
        the (θi, θo) triangle (``base``, ``mid``, ``base + diag``) with their weights, and
        the φ weights of the corner and its neighbour in φ."""
        corners, weights, _, fc = self.cell_and_phi_node(wi, wo)
        return corners, weights, (1 - fc, fc)

    def cell_and_phi_node(self, wi, wo):
        """:meth:`_cell`'s corners and triangle weights, with the lower φ node ``k`` of the
        interval (in the corners' indices) and the φ fraction ``f`` (weights ``1 − f``, ``f``)."""
        t = type(wi.z)
        u_t = dr.uint32_array_t(t)
        nt, nph = self.n_theta, self.n_phi
        ui, uo = self._axis(wi), self._axis(wo)
        u0 = dr.clip(dr.minimum(ui, uo), 0, nt - 1)
        u1 = dr.clip(dr.maximum(ui, uo), 0, nt - 1)
        ka, fa = _split(u0, nt)
        kb, fb = _split(u1, nt)
        kc, fc = self.phi_cell(wi, wo)
        # (θi, θo): the two triangles of each cell split along the diagonal θi = θo, on
        # which B has a cusp at φ = 0 (the retro-reflection peak of i = o); φ: linear
        upper = fa <= fb
        corners = ((ka * nt + kb) * nph + kc,
                   (ka * nt + kb) * nph + kc + dr.select(upper, u_t(nph), u_t(nt * nph)),
                   (ka * nt + kb) * nph + kc + (nt + 1) * nph)
        weights = (1 - dr.maximum(fa, fb), dr.abs(fb - fa), dr.minimum(fa, fb))
        return corners, weights, kc, fc

    def phi_cell(self, wi, wo):
        """The φ interval ``[k, k + 1]`` of the nodes of ``(wi, wo)`` (``k ≤ n_phi − 2``) and the
        fraction within it, in the warped coordinate ``φ + phi_warp sin φ cos φ``."""
        cross = dr.abs(wi.x * wo.y - wi.y * wo.x)
        dot = dr.fma(wi.x, wo.x, wi.y * wo.y)
        phi = dr.atan2(cross, dot)
        rn = dr.rsqrt(dr.maximum(dr.fma(cross, cross, dot * dot), 1e-30))
        phi = phi + self.phi_warp * (cross * rn) * (dot * rn)
        return _split(dr.clip(phi * ((self.n_phi - 1) / math.pi), 0, self.n_phi - 1), self.n_phi)

    @staticmethod
    def _gather(values, corners, weights, phi_weights, offset):
        t = type(weights[0])
        res = 0
        for off, wc in zip((0, 1), phi_weights):
            v = 0
            for idx, w in zip(corners, weights):
                v = v + w * dr.gather(t, values, idx + (offset + off))
            res = res + wc * v
        return res

    def interp(self, values, wi, wo):
        """Interpolation of a full table ``values`` of this grid at ``(wi, wo)``."""
        corners, weights, phi_weights = self._cell(wi, wo)
        return self._gather(values, corners, weights, phi_weights, 0)

    def interp_stack(self, values, wi, wo, offset, size, slice_weights):
        """``Σ_j slice_weights[j] · interp(slice offset + j size)`` for a stack of full
        tables of this grid, one after the other in ``values`` (``offset`` per lane); the
        cell and its weights are computed once for all slices."""
        corners, weights, phi_weights = self._cell(wi, wo)
        res = 0
        for j, sw in enumerate(slice_weights):
            res = res + sw * self._gather(values, corners, weights, phi_weights, offset + j * size)
        return res


def _split(u, n):
    """The node interval ``[k, k + 1]`` of the coordinate ``u ∈ [0, n − 1]`` (``k ≤ n − 2``) and
    the fraction ``u − k``."""
    t = type(u)
    k = dr.minimum(dr.uint32_array_t(t)(dr.floor(u)), n - 2)
    return k, u - t(k)


def _jit_module(t):
    """The Dr.Jit module of float array type ``t`` (``drjit.llvm``, ``drjit.cuda.ad``, …)."""
    import drjit
    mod = {dr.JitBackend.LLVM: drjit.llvm, dr.JitBackend.CUDA: drjit.cuda}[dr.backend_v(t)]
    return mod.ad if dr.is_diff_v(t) else mod


def _vector3_t(t):
    """The 3-vector type of float array type ``t`` (same backend, precision, AD)."""
    return float_array_t(t, 3)


def float_array_t(t, n=None):
    """The ``n``-component static array type (``n`` = 2, 3 or 4), or for ``n=None`` the
    dynamic-size ``ArrayXf``, of float array type ``t`` (same backend, precision, AD): the
    target of packet gathers."""
    mod = _jit_module(t)
    name = f"Array{n if n is not None else 'X'}f"
    return getattr(mod, name + "64" if dr.type_v(t) == dr.VarType.Float64 else name)

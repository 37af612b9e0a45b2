"""Tabulated body term of the IL model for a uniform, anisotropic STD (σu ≠ σv).

For an anisotropic distribution the body integral ``B(i, o)``
(Ribardière et al. 2017, MAM, Eq. 1 and 4; docs/theory/interfaced-lambertian.md#macro-brdf)
depends on the azimuths of ``i`` and ``o`` relative to the roughness axes, not only on
their difference.  Write them as the difference ``Δ = φo − φi`` and the mean azimuth
``ψ = (φi + φo)/2``.  The distribution's symmetries (the mirrors ``y → −y`` and
``x → −x``, and so the rotation by π) and reciprocity reduce the domain to

    θa ≤ θb,  Δ ∈ [0, π],  ψ ∈ [0, π) (periodic),

with ``a`` the direction nearer the normal: the lookup swaps ``i`` and ``o`` when
``θi > θo`` (``Δ → −Δ``) and mirrors ``y → −y`` when ``Δ < 0`` (``ψ → −ψ``)
(docs/theory/interfaced-lambertian.md#anisotropic-table).  :class:`BodyAnisoTable`
tabulates ``log R = log(B/(T_i T_o))`` on that 4-D grid: the ``(θa, θb, Δ)`` axes are
those of the isotropic table (:class:`~ilstd.il._body_table._Grid`: warped nodes, triangles
split along θa = θb), but ``Δ`` is interpolated by the Catmull-Rom cubic over four nodes
(the end node repeated at 0 and π; :meth:`_AnisoGrid.delta_taps`), and ``ψ`` has
``n_psi`` uniform nodes interpolated by the periodic Catmull-Rom cubic.

* ``2ψ`` is taken as the angle of the complex product of the tangential parts of ``i``
  and ``o``, which is symmetric in ``i ↔ o``; the entries on the diagonal θa = θb are
  symmetrised in ``ψ → −ψ``, so the lookup is exactly reciprocal.
* Gradients of σu, σv, γ and ni flow through every entry, as for the isotropic table
  (:class:`~ilstd.il._body_table.BodyTable`): ``log R + Σ_p ∂ log R/∂p (p − detach p)``
  with the exact forward-mode Jacobian of the rule.
"""
from __future__ import annotations

import dataclasses
import math

import drjit as dr

from .._numerics.arrays import tangent
from .._numerics.interpolation import catmull_rom_weights
from ._body_quadrature import PolarBodyRule
from ._body_table import (CURVATURE_STEP, DEFAULT_BUILD_SAMPLES, DEFAULT_TABLE_PHI, DEFAULT_TABLE_THETA,
                          THETA_MAX_DEG, BodyTable, _Grid, _vector3_t, body_from_ratio, integrate_ratio, ratio_columns)

__all__ = ["BodyAnisoTable", "DEFAULT_ANISO_THETA", "DEFAULT_ANISO_DELTA", "DEFAULT_ANISO_SAMPLES",
           "default_n_psi", "aniso_model", "iso_parts"]

#: Default θ nodes of the anisotropic table and their warp β (of ``s(θ) = θ − β log cos θ``),
#: by masking: with V-cavity masking 48 nodes at β = 1 missed grazing pairs near the
#: retro-reflection by up to 0.9 %, 64 at β = 1.5 by 0.44 %; with Smith masking they gain
#: less (0.45 → 0.38 % at ratio 8) and cost about 15–25 % of an anisotropic render
#: (docs/accuracy.md#anisotropic-table).
DEFAULT_ANISO_THETA = {"smith": (48, 1.0), "vcavity": (64, 1.5)}
#: Default Δ nodes of the anisotropic table.
DEFAULT_ANISO_DELTA = 48
#: Most θ and Δ nodes of the grid on which the Jacobian columns are computed and then
#: interpolated onto the table's nodes: half the table's nodes with Smith masking (the
#: columns of ``C`` vary less across the directions than its values), all of them with
#: V-cavity masking, whose derivatives are less smooth (as for the isotropic table).
JACOBIAN_MAX_NODES = {"smith": 24, "vcavity": 48}
#: Rule nodes per entry: for anisotropic roughness the 480-node rule is 1–2 % off at grazing
#: angles, the 960-node one within 0.3 % (docs/accuracy.md#anisotropic-table).
DEFAULT_ANISO_SAMPLES = 960


@dataclasses.dataclass(frozen=True)
class _AnisoGrid:
    """The ``(θa, θb, Δ, ψ)`` grid: the isotropic grid ``base`` times ``n_psi`` uniform
    nodes ``ψ_k = kπ/n_psi`` of the mean azimuth (module docstring)."""

    base: _Grid
    n_psi: int

    @property
    def size(self) -> int:
        b = self.base
        return b.n_theta * b.n_theta * b.n_phi * self.n_psi

    def nodes(self, t):
        """Directions ``(wa, wb)`` of the half grid θa ≤ θb and the two index maps of the
        full table into it (equal off the diagonal; ``ψ_k`` and ``ψ_{−k}`` on it)."""
        import numpy as np     # integer index bookkeeping only; every value is Dr.Jit
        b, npsi = self.base, self.n_psi
        nt, nd = b.n_theta, b.n_phi
        u_t = dr.uint32_array_t(t)
        a_idx, b_idx = np.triu_indices(nt)
        n_half = len(a_idx)
        per_pair = nd * npsi
        a_all = np.repeat(a_idx, per_pair)
        b_all = np.repeat(b_idx, per_pair)
        d_all = np.tile(np.repeat(np.arange(nd), npsi), n_half)
        k_all = np.tile(np.arange(npsi), n_half * nd)

        def gather(nodes, idx):
            return dr.gather(t, t(nodes), u_t(np.asarray(idx, np.uint32)))

        th_a = gather(b.theta_nodes(), a_all)
        th_b = gather(b.theta_nodes(), b_all)
        delta = gather(b.phi_nodes(), d_all)
        psi = gather([math.pi * k / npsi for k in range(npsi)], k_all)
        v3 = _vector3_t(t)

        def direction(th, ph):
            st, ct = dr.sincos(th)
            sp, cp = dr.sincos(ph)
            return v3(st * cp, st * sp, ct)
        wa = direction(th_a, psi - 0.5 * delta)
        wb = direction(th_b, psi + 0.5 * delta)
        # full index: (θa, θb, Δ, ψ) -> half entry; the lower half mirrors (ψ -> -ψ)
        pos = np.full((nt, nt), -1, np.int64)
        pos[a_idx, b_idx] = np.arange(n_half)
        pos[b_idx, a_idx] = np.arange(n_half)
        ka = np.arange(nt)[:, None, None, None]
        kb = np.arange(nt)[None, :, None, None]
        kd = np.arange(nd)[None, None, :, None]
        kp = np.arange(npsi)[None, None, None, :]
        kp_m = (npsi - kp) % npsi
        upper = ka <= kb
        base_idx = pos[ka[..., 0, 0], kb[..., 0, 0]][..., None, None] * per_pair + kd * npsi
        idx1 = np.where(upper, base_idx + kp, base_idx + kp_m)
        idx2 = np.where(ka == kb, base_idx + kp_m, idx1)
        return wa, wb, u_t(np.asarray(idx1.ravel(), np.uint32)), u_t(np.asarray(idx2.ravel(), np.uint32))

    @staticmethod
    def _doubled(wi, wo):
        """``(z_x, z_y)``: a vector at angle 2ψ, the complex product of the tangential
        parts of ``wi`` and ``wo`` (symmetric in them); where one is zero, the other's
        square (``B`` does not depend on the azimuth of a direction along the normal)."""
        zx = wi.x * wo.x - wi.y * wo.y
        zy = wi.x * wo.y + wi.y * wo.x
        b_first = wi.z >= wo.z        # b, the direction farther from the normal
        bx = dr.select(b_first, wo.x, wi.x)
        by = dr.select(b_first, wo.y, wi.y)
        zero = (zx == 0) & (zy == 0)
        return dr.select(zero, bx * bx - by * by, zx), dr.select(zero, 2 * bx * by, zy), b_first

    def psi_weights(self, wi, wo):
        """Lower node index and the four periodic Catmull-Rom weights of the canonical
        mean azimuth ψ ∈ [0, π) of ``(wi, wo)``."""
        t = type(wi.z)
        u_t = dr.uint32_array_t(t)
        n = self.n_psi
        zx, zy, b_first = self._doubled(wi, wo)
        # mirror y -> -y when Δ (from a to b) is negative: ψ -> -ψ
        cross = wi.x * wo.y - wi.y * wo.x
        neg = dr.select(b_first, cross < 0, cross > 0)
        zy = dr.select(neg, -zy, zy)
        psi = 0.5 * dr.atan2(zy, zx)                 # (−π/2, π/2]
        u = psi * (n / math.pi)
        u = dr.select(u < 0, u + n, u)
        fl = dr.floor(u)
        k = u_t(fl)
        k = dr.select(k >= n, k - n, k)
        return k, catmull_rom_weights(u - fl)

    def delta_taps(self, wi, wo):
        """The (θa, θb) triangle of ``(wi, wo)`` and its Δ nodes: the three corners' indices
        at the lower Δ node ``k`` of the interval and their weights, and the offsets (in
        entries, modulo 2³²) and Catmull-Rom weights of the Δ nodes ``k − 1 … k + 2``.  At
        the ends of [0, π] the missing node is the end node (its weight folded onto it)."""
        b, n = self.base, self.n_psi
        corners, weights, kc, fc = b.cell_and_phi_node(wi, wo)
        u_t = type(kc)
        w = list(catmull_rom_weights(fc))
        first, last = kc == 0, kc == b.n_phi - 2
        w[1] = w[1] + dr.select(first, w[0], 0)
        w[0] = dr.select(first, 0, w[0])
        w[2] = w[2] + dr.select(last, w[3], 0)
        w[3] = dr.select(last, 0, w[3])
        zero = u_t(0)
        offsets = [dr.select(first, zero, zero - n), zero, zero + n, dr.select(last, zero + n, zero + 2 * n)]
        return corners, weights, offsets, w

    def taps(self, wi, wo, psi_shift=None):
        """The 48 ``(entry index, weight)`` pairs of the interpolation at ``(wi, wo)``: the 4
        ψ nodes × 4 Δ nodes × 3 (θa, θb) triangle corners (:meth:`delta_taps`).
        ``psi_shift``: lanes (a mask) whose ψ nodes move by ``n_psi/2``, i.e. ψ by π/2: the
        lookup of the directions rotated by 90° about the normal (σu and σv swapped)."""
        n = self.n_psi
        corners, weights, d_offsets, d_weights = self.delta_taps(wi, wo)
        k, psi_w = self.psi_weights(wi, wo)
        if psi_shift is not None:
            k = dr.select(psi_shift, (k + n // 2) % n, k)
        out = []
        for j, wj in enumerate(psi_w):
            kj = (k + (j + n - 1)) % n           # nodes k − 1 … k + 2, periodic
            for off, wd in zip(d_offsets, d_weights):
                for idx, wc in zip(corners, weights):
                    out.append((idx * n + kj + off, wj * (wd * wc)))
        return out

    def interp(self, values, wi, wo):
        """Interpolation of a full table ``values`` of this grid at ``(wi, wo)``."""
        t = type(wi.z)
        res = 0
        for idx, w in self.taps(wi, wo):
            res = dr.fma(w, dr.gather(t, values, idx), res)
        return res


class BodyAnisoTable:
    """``B(i, o)`` of a uniform anisotropic STD by a differentiable 4-D lookup table
    (module docstring).

    The table holds the difference ``C = log R − log R_iso`` between the anisotropic ratio
    and the isotropic table (:class:`~ilstd.il._body_table.BodyTable`) at the mean
    roughness ``σ̄ = √(σu σv)``, which carries the sharp structure of ``R`` near grazing and
    near the retro-reflection cusp; ``C`` is smooth there and needs fewer θ and Δ nodes.
    ``eval`` adds the two interpolations (docs/theory/interfaced-lambertian.md#anisotropic-table).

    **Arguments:** ``sigma_u``, ``sigma_v``, ``gamma``, ``ni``: single (opaque) values,
    any of them may carry AD; ``gaf``, ``body_samples``: masking option and node count of
    the polar body rule that builds the 4-D table (``iso_samples``: the isotropic one's, whose
    rule error cancels in ``C`` at the nodes); ``n_theta``, ``warp``, ``n_delta``: θ nodes
    per direction and their warp (default :data:`DEFAULT_ANISO_THETA` of the masking) and Δ
    nodes on [0, π]; ``n_psi``: ψ nodes on [0, π) (default
    :func:`default_n_psi` of the anisotropy ratio); ``iso_theta``, ``iso_phi``: the grid of
    the isotropic table; ``iso``: that table, when the caller has it (built at √(σu σv), γ,
    ni with the same masking); ``curvature``: indices of parameters (of [σu, σv, γ, ni]) whose
    1 % step changes the Jacobian columns of ``C`` into further vectors of a reduced basis
    (:class:`~ilstd.il._body_basis.AnisoTableBasis`; only on a coarser Jacobian grid, for γ
    and ni, with an isotropic table that holds its own such changes).

    **Derivatives.**  As for the isotropic table: the rule's exact forward-mode Jacobian
    columns ``∂ log R/∂p``, computed on a grid of half the θ and Δ nodes (the table's grid
    for V-cavity masking), at most :data:`JACOBIAN_MAX_NODES` of each, and attached as
    ``log R + Σ_p ∂ log R/∂p (p − detach p)``; the isotropic table carries its own.  What is
    interpolated onto the table's nodes is the column of ``C``, which varies less across the
    directions than that of ``log R``.
    :meth:`rebind` re-attaches a stored table to new AD variables of the same values.
    """

    def __init__(self, sigma_u, sigma_v, gamma, ni, gaf="smith", body_samples=DEFAULT_ANISO_SAMPLES,
                 n_theta=None, n_delta=DEFAULT_ANISO_DELTA, n_psi=None,
                 iso_theta=DEFAULT_TABLE_THETA, iso_phi=DEFAULT_TABLE_PHI, iso_samples=DEFAULT_BUILD_SAMPLES,
                 theta_max=THETA_MAX_DEG, warp=None, phi_warp=0.5, iso=None, curvature=()):
        params = [sigma_u, sigma_v, gamma, ni]
        t = type(sigma_u)
        if not dr.is_jit_v(t):
            raise TypeError("BodyAnisoTable needs Dr.Jit array parameters (JIT variants)")
        if n_psi is None:
            n_psi = default_n_psi(*self._params_key(params)[:2])
        masking = "vcavity" if gaf == "vcavity" else "smith"
        theta_default, warp_default = DEFAULT_ANISO_THETA[masking]
        n_theta = theta_default if n_theta is None else n_theta
        warp = warp_default if warp is None else warp
        if n_theta < 2 or n_delta < 2 or n_psi < 4:
            raise ValueError("BodyAnisoTable: n_theta and n_delta must be >= 2 and n_psi >= 4")
        base = _Grid(int(n_theta), int(n_delta), math.radians(theta_max), float(warp), float(phi_warp))
        self.grid = _AnisoGrid(base, int(n_psi))
        share = 1 if masking == "vcavity" else 2
        jac_theta, jac_delta = (max(2, min(n // share, JACOBIAN_MAX_NODES[masking])) for n in (base.n_theta, base.n_phi))
        self.jac_grid = self.grid if (jac_theta, jac_delta) == (base.n_theta, base.n_phi) else \
            _AnisoGrid(base.resized(jac_theta, jac_delta), int(n_psi))
        self.gaf, self.body_samples = gaf, body_samples
        self.rule = PolarBodyRule(body_samples)
        self.ni = ni
        self.curvature = tuple(curvature)
        self.iso = iso if iso is not None else \
            BodyTable(self.mean_sigma(params), gamma, ni, gaf, iso_samples, iso_theta, iso_phi)
        self._build(params)
        self.values = self._attach(params)

    @classmethod
    def assembled(cls, template, correction, cols, params, iso):
        """A table of ``template``'s grids, rule and masking from a given half table
        ``correction`` of ``C = log R − log R_iso`` and its Jacobian columns ``cols``
        ({parameter index: ∂C/∂p}) at ``params`` = [σu, σv, γ, ni], with the isotropic table
        ``iso`` at √(σu σv), γ, ni, attached to their AD graph as a built one is (used by
        :class:`~ilstd.il._body_basis.AnisoTableBasis`, which projects ``C``).  It holds ``C``
        itself (no ``log R``): :meth:`correction` returns it as it is."""
        table = object.__new__(cls)
        table.__dict__.update({k: getattr(template, k) for k in
                               ("grid", "jac_grid", "gaf", "body_samples", "rule")})
        table.ni, table.iso = params[3], iso
        table._nodes, table._base, table._cols = template._nodes, None, cols
        table._correction, table._curvature = correction, []
        table._key = cls._params_key(params)
        table.values = table._attach(params)
        return table

    @staticmethod
    def mean_sigma(params):
        """``√(σu σv)`` of ``params`` = [σu, σv, …]: the isotropic table's σ."""
        return dr.sqrt(params[0] * params[1])

    _params_key = staticmethod(BodyTable._params_key)

    def _model_of(self, ps):
        return aniso_model(self.gaf, self.body_samples, self.rule, ps)

    def _log_ratio(self, params, diff, grid):
        """``log R`` at the half-grid nodes of ``grid`` and its Jacobian columns."""
        wa, wb, idx1, idx2 = grid.nodes(type(params[0]))
        s_val, q_val, s_jac, q_jac = integrate_ratio(self.rule, self._model_of, params, diff, wa, wb)
        base = dr.log(dr.maximum(s_val * q_val, 1e-30))
        dr.eval(base)
        return (wa, wb, idx1, idx2), base, ratio_columns(diff, s_val, q_val, s_jac, q_jac)

    def _build(self, params):
        t = type(params[0])
        diff = [k for k, p in enumerate(params) if dr.grad_enabled(p)]
        same = self.jac_grid == self.grid
        nodes, base, cols = self._log_ratio(params, diff if same else [], self.grid)
        if diff and not same:
            # the columns on the coarse grid, symmetrised and interpolated at this grid's nodes:
            # those of the correction C (the isotropic table's columns taken out at the coarse
            # nodes and put back at these), which vary much less across the directions
            (cwa, cwb, cidx1, cidx2), _, ccols = self._log_ratio(params, diff, self.jac_grid)
            wa, wb = nodes[0], nodes[1]
            sigmas = self._params_key(params)[:2]
            iso_coarse, iso_fine = (iso_parts(self.iso, sigmas, a, b, diff)[1] for a, b in ((cwa, cwb), (wa, wb)))

            def fine(c):     # a coarse half-grid column of C, symmetrised, at this grid's nodes
                full = 0.5 * (dr.gather(t, c, cidx1) + dr.gather(t, c, cidx2))
                out = self.jac_grid.interp(full, wa, wb)
                dr.eval(out)
                return out
            for k, c in ccols.items():
                cols[k] = fine(c - iso_coarse[k]) + iso_fine[k]
                dr.eval(cols[k])
            self._curvature = self._curvature_vectors(params, diff, ccols, (cwa, cwb), fine)
        else:
            self._curvature = []
        self._nodes, self._base, self._cols = nodes, base, cols
        self._key = self._params_key(params)

    def _curvature_vectors(self, params, diff, ccols, coarse_nodes, fine):
        """For each parameter ``j`` of :attr:`curvature` with AD, the change of the columns of
        ``C`` in every parameter with AD over a step of :data:`CURVATURE_STEP` in ``p_j``:
        ``log R``'s coarse columns at the shifted parameters minus those here, minus the
        isotropic table's own changes (its curvature vectors) at the coarse nodes,
        interpolated to this grid (the directions of ``∂²C/∂p_j ∂p_k`` for a reduced basis)."""
        iso, t = self.iso, type(params[0])
        iso_diff = list(iso._cols)
        if not set(diff) <= {2, 3} or not getattr(iso, "_curvature", None) or \
                any(k - 1 not in iso_diff for k in diff):
            return []
        out = []
        for j in (j for j in self.curvature if j in diff):
            shifted = list(params)
            shifted[j] = dr.opaque(t, float(dr.detach(params[j])[0]) * (1 + CURVATURE_STEP))
            moved = self._log_ratio(shifted, diff, self.jac_grid)[2]
            for k in diff:
                vec = iso._curvature[iso_diff.index(j - 1) * len(iso_diff) + iso_diff.index(k - 1)]
                d_iso = iso.grid.interp(dr.gather(t, vec, iso._full_idx), *coarse_nodes)
                out.append(fine(moved[k] - ccols[k] - d_iso))
        return out

    def _attach(self, params):
        """The full table of ``C``, attached to the AD graph of the parameters that carry
        AD (for a built table, the isotropic table's part through its own attachment)."""
        wa, wb = self._nodes[:2]
        value = self._correction if self._base is None else self._base
        t = type(value)
        for k, coef in self._cols.items():
            if dr.grad_enabled(params[k]):
                value = t(value) + coef * tangent(params[k])
        if self._base is not None:
            value = value - self.iso.grid.interp(self.iso.values, wa, wb)
        values = self.full(value)
        dr.make_opaque(values)
        return values

    def full(self, half):
        """A half-grid array on the full grid: each full entry the mean of its two half-grid
        entries (exactly reciprocal)."""
        t = type(half)
        _, _, idx1, idx2 = self._nodes
        return 0.5 * (dr.gather(t, half, idx1) + dr.gather(t, half, idx2))

    def can_rebind(self, sigma_u, sigma_v, gamma, ni) -> bool:
        """True when the table was built for these values and holds the Jacobian columns
        of every one of them that carries AD now."""
        params = [sigma_u, sigma_v, gamma, ni]
        try:
            if self._params_key(params) != self._key:
                return False
        except (TypeError, IndexError):
            return False
        return all(k in self._cols for k, p in enumerate(params) if dr.grad_enabled(p)) and \
            self.iso.can_rebind(self.mean_sigma(params), gamma, ni)

    def rebind(self, sigma_u, sigma_v, gamma, ni, iso=None):
        """Re-attach the stored tables to (new AD variables of) the same values; ``iso``:
        the isotropic table to refer to from now on, when its owner has re-attached it
        (else the table's own is re-attached)."""
        params = [sigma_u, sigma_v, gamma, ni]
        self.ni = ni
        if iso is not None:
            self.iso = iso
        else:
            self.iso.rebind(self.mean_sigma(params), gamma, ni)
        self.values = self._attach(params)
        return self

    def correction(self, diff=()):
        """``(C, {k: ∂C/∂p_k})`` at the half-grid nodes, ``C = log R − log R_iso`` (the
        stored table minus its isotropic table there), for the parameters ``diff`` (indices
        of [σu, σv, γ, ni]; detached; a column this table or its isotropic table does not
        hold counts as 0)."""
        if self._base is None:                 # assembled from a projected correction
            zero = 0.0 * self._correction
            return self._correction, {k: self._cols.get(k, zero) for k in diff}
        wa, wb = self._nodes[:2]
        value, cols = iso_parts(self.iso, self._key[:2], wa, wb, diff)
        own = {k: self._cols.get(k, 0.0) for k in diff}
        correction = self._base - value
        dr.eval(correction)
        return correction, {k: own[k] - cols[k] for k in diff}

    def eval(self, wi, wo):
        """``B(i, o)`` (0 unless both directions are above the surface); ``wi``, ``wo`` in
        the frame of the roughness axes (x along σu)."""
        log_r = self.grid.interp(self.values, wi, wo) + self.iso.grid.interp(self.iso.values, wi, wo)
        return body_from_ratio(dr.exp(log_r), wi, wo, self.ni)

    def integral(self, model, wi, wo):
        """``B(i, o)`` as a body evaluator of ``model`` (:meth:`eval`; the table holds its
        own parameters and masking)."""
        return self.eval(wi, wo)


def iso_parts(iso, sigmas, wi, wo, diff):
    """``(log R_iso, {k: ∂ log R_iso/∂p_k})`` of the isotropic table ``iso`` (at √(σu σv), γ,
    ni) interpolated at ``wi``, ``wo``, for the parameters ``diff`` (indices of [σu, σv, γ,
    ni]; ``sigmas`` = (σu, σv) as floats: σu, σv act through ∂√(σu σv)/∂σu = √(σv/σu)/2;
    0 where ``iso`` holds no column)."""
    t = type(iso._base)
    value = iso.grid.interp(dr.detach(iso.values), wi, wo)
    su, sv = sigmas
    cols = {}
    for k in diff:
        k_iso, scale = (0, 0.5 * math.sqrt((sv / su) if k == 0 else (su / sv))) if k < 2 else (k - 1, 1.0)
        col = iso._cols.get(k_iso)
        cols[k] = 0.0 * value if col is None else \
            scale * iso.grid.interp(dr.gather(t, col, iso._full_idx), wi, wo)
    dr.eval(value, *cols.values())
    return value, cols


def aniso_model(gaf, body_samples, rule, ps):
    """The model of ``ps`` = [σu, σv, γ, ni] with the body rule ``rule`` of ``body_samples``
    nodes and the masking ``gaf``."""
    from ..distributions import STD
    from ._model import InterfacedLambertian
    return InterfacedLambertian(STD((ps[0], ps[1]), ps[2], validate=False), ps[3], 1.0, gaf=gaf,
                                body_samples=body_samples, body=rule, validate=False)


def default_n_psi(sigma_u: float, sigma_v: float) -> int:
    """ψ nodes for the anisotropy ratio ``ρ = max/min(σu, σv)``: 32 up to ρ = 4, 64 above
    (docs/accuracy.md#anisotropic-table)."""
    ratio = max(sigma_u, sigma_v) / max(min(sigma_u, sigma_v), 1e-30)
    return 32 if ratio <= 4 else 64

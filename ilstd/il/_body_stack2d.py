"""Body term of the IL model for a per-lane (textured) σ *and* γ at a uniform ni.

:class:`BodySigmaGammaStack` holds :class:`~ilstd.il._body_table.BodyTable` slices of
``log R = log(B/(T_i T_o))`` (Ribardière et al. 2017, MAM, Eq. 1 and 4;
docs/theory/interfaced-lambertian.md#sigma-gamma-stack) at the tensor grid of σ nodes
equally spaced in ``u = log σ`` and γ nodes equally spaced in ``v = log(γ − 3/2)``
(the nodes of :class:`~ilstd.il._body_stack.BodySigmaStack` and
:class:`~ilstd.il._body_stack.BodyGammaStack`), and interpolates per lane by the tensor
Catmull-Rom cubic through the 4 × 4 nearest slices:

    log R(u, v) = Σ_{a=−1..2} Σ_{b=−1..2} c_a(f) c_b(g) log R_{k+a, l+b},
    u = u_0 + (k + f) h_σ,  v = v_0 + (l + g) h_γ,

``c_j`` the weights of :meth:`LogNodes.weights <ilstd._numerics.interpolation.LogNodes.weights>`;
the ``(θi, θo, φ)`` cell and its weights (:meth:`_Grid._cell
<ilstd.il._body_table._Grid._cell>`) are computed once for the 16 slices.  The stack stores
the slices interleaved, entry-major, in rows of γ slices padded to a multiple of 4
(``values[(e · n_σ + a) · row + b]``, slice ``a · n_γ + b``; ``e`` an entry of the half
table ``θi ≤ θo``: the lookup sorts the two θ, so only that half is stored), so that the
four γ slices of one σ node lie in two aligned packets of 4: each of the 6 corners of the
``(θi, θo, φ)`` lookup takes 4 σ rows × 2 packet gathers (``dr.gather`` of a 4-vector),
their 8 values weighted by the four γ weights shifted to the window
(:func:`_shifted_weights`, zeros elsewhere) — 48 packet loads per lane instead of 96
single gathers.

* Differentiable in the per-lane σ and γ (through the weights) and, through each slice's
  Jacobian column, in ni; exactly reciprocal (each slice is); a σ or γ outside the
  ranges takes the value at the nearest end.
* **Slices by projection** (docs/accuracy.md#sigma-gamma-stack).  Most slices are not
  integrated: the exact rule is evaluated (with ``∂/∂ni`` when ni carries AD) at
  ``check_entries`` fixed entries of every slice, and the slices are taken in turn as
  full builds, each time the one whose check entries the span of the slices built so
  far reproduces worst (values and Jacobian columns,
  :class:`~ilstd._numerics.reduced_basis.SnapshotProjection`), until every other slice
  is reproduced at its check entries to ``max |r − A c| ≤ value_tol`` and the
  elasticity criterion ``jacobian_tol`` (docs/theory/interfaced-lambertian.md#reduced-basis);
  those are the least-squares combinations ``Σ_k c_k U_k`` of the built ones.  The
  accuracy is thus guaranteed by the check, as for
  :class:`~ilstd.il._body_basis.BodyTableBasis`.
* The nodes are plain numbers: textures that change within the ranges need no rebuild;
  a change of ni rebuilds the slices (the built slices of the previous stack start the
  basis, ``basis=``), unchanged values re-attach them (:meth:`can_rebind`).
"""
from __future__ import annotations

import math

import drjit as dr
import numpy as np

from .._numerics.interpolation import LogNodes
from .._numerics.reduced_basis import SnapshotProjection, check_settings, elasticities_close
from ._body_basis import DEFAULT_CHECK_ENTRIES, DEFAULT_JACOBIAN_TOL, check_entries_of, rule_at_entries
from ._body_quadrature import PolarBodyRule
from ._body_stack import DEFAULT_LOG_GAMMA_STEP, DEFAULT_LOG_SIGMA_STEP
from ._body_table import (DEFAULT_BUILD_SAMPLES, DEFAULT_TABLE_PHI, DEFAULT_TABLE_THETA,
                          THETA_MAX_DEG, BodyTable, _Grid, body_from_ratio, float_array_t)

__all__ = ["BodySigmaGammaStack", "DEFAULT_STACK2D_VALUE_TOL"]

#: Acceptance threshold (absolute, in log R, at every check entry) of a projected slice
#: (docs/accuracy.md#sigma-gamma-stack).
DEFAULT_STACK2D_VALUE_TOL = 1e-3


class BodySigmaGammaStack:
    """``B(i, o)`` for a per-lane isotropic σ in ``[sigma_min, sigma_max]`` and γ in
    ``[gamma_min, gamma_max]`` at one uniform ni (module docstring).

    **Arguments:** the ranges (Python floats, ``0 < sigma_min ≤ sigma_max``,
    ``3/2 < gamma_min ≤ gamma_max``); ``ni``: a single (opaque) value, may carry AD;
    ``gaf``, ``body_samples``, ``n_theta``, ``n_phi``: as for
    :class:`~ilstd.il._body_table.BodyTable`; ``sigma_step``, ``gamma_step``: the node
    spacings in log σ and log(γ − 3/2); ``check_entries``, ``value_tol``,
    ``jacobian_tol``: the check of the projected slices; ``basis``: built slices
    (:class:`BodyTable`, same grid and masking) to start the projection's basis with.

    ``built`` counts the slices integrated in full, ``projected`` the others;
    ``built_slices`` holds the built tables that a later stack may start its basis with.
    """

    def __init__(self, sigma_min: float, sigma_max: float, gamma_min: float, gamma_max: float, ni,
                 gaf="smith", body_samples=DEFAULT_BUILD_SAMPLES, n_theta=DEFAULT_TABLE_THETA,
                 n_phi=DEFAULT_TABLE_PHI, sigma_step=DEFAULT_LOG_SIGMA_STEP,
                 gamma_step=DEFAULT_LOG_GAMMA_STEP, *, check_entries=DEFAULT_CHECK_ENTRIES,
                 value_tol=DEFAULT_STACK2D_VALUE_TOL, jacobian_tol=DEFAULT_JACOBIAN_TOL, basis=()):
        name = type(self).__name__
        try:
            self.sigma_nodes = LogNodes.covering(float(sigma_min), float(sigma_max), sigma_step)
            self.gamma_nodes = LogNodes.covering(float(gamma_min), float(gamma_max), gamma_step, 1.5)
        except ValueError as e:
            raise ValueError(f"{name}: {e}") from None
        check_settings(name, "check_entries", check_entries, value_tol, jacobian_tol, 1)
        self.sigma_range = (float(sigma_min), float(sigma_max))
        self.gamma_range = (float(gamma_min), float(gamma_max))
        self.gaf, self.body_samples = gaf, body_samples
        self.grid = _Grid(int(n_theta), int(n_phi), math.radians(THETA_MAX_DEG), 1.0, 0.5)
        self.check_entries = int(check_entries)
        self.value_tol, self.jacobian_tol = float(value_tol), float(jacobian_tol)
        self.ni = ni
        self.slices, self.built_slices = self._build(ni, [b for b in basis if self._compatible(b)])
        self.built = sum(1 for s in self.slices if any(s is b for b in self.built_slices))
        self.projected = len(self.slices) - self.built
        self.values = self._stack(ni)

    # ------------------------------------------------------------------ build
    def _compatible(self, table):
        return isinstance(table, BodyTable) and table.grid == self.grid and table.gaf == self.gaf and \
            table.body_samples == self.body_samples

    def node_params(self) -> list[tuple[float, float]]:
        """``(σ, γ)`` of each slice, σ-major (slice ``a · n_γ + b``)."""
        return [(s, g) for s in self.sigma_nodes.values() for g in self.gamma_nodes.values()]

    @property
    def n_slices(self) -> int:
        """Number of slices."""
        return self.sigma_nodes.n * self.gamma_nodes.n

    def _build(self, ni, basis):
        t = type(ni)
        diff = [2] if dr.grad_enabled(ni) else []
        nodes = [[dr.opaque(t, s), dr.opaque(t, g), ni] for s, g in self.node_params()]
        check = check_entries_of(self.grid, t, self.check_entries)
        _, cwi, cwo = check
        rule = PolarBodyRule(self.body_samples)
        exact = [rule_at_entries(self.gaf, self.body_samples, rule, cwi, cwo, p, diff) for p in nodes]
        ni_value = float(dr.detach(ni)[0])
        built = list(basis)
        slices = [None] * len(nodes)
        proj = None
        while True:
            worst, worst_k, found = 0.0, None, {}
            if built:
                vectors = [v for b in built for v in [b._base] + list(b._cols.values())]
                proj = SnapshotProjection(vectors, check[0])
            for k, (r, jac) in enumerate(exact):
                if slices[k] is not None:
                    continue
                miss = math.inf if proj is None else self._misfit(proj, r, jac, ni_value)
                if miss <= 1:
                    found[k] = proj.coefficients(r, jac, {2: ni_value}, math.inf, math.inf)
                elif miss > worst:
                    worst, worst_k = miss, k
            if worst_k is None:
                break
            table = BodyTable(*nodes[worst_k], self.gaf, self.body_samples, self.grid.n_theta, self.grid.n_phi)
            slices[worst_k] = table
            built.append(table)
        template = next(s for s in slices + built if s is not None)
        for k, (c, dcs) in found.items():
            base = proj.combine(c)
            cols = {j: proj.combine(dc) for j, dc in dcs.items()}
            slices[k] = BodyTable.assembled(template, base, cols, nodes[k], full=False)
        # the basis kept for the next stack: the most recent built tables, at most one per slice
        return slices, built[-len(slices):]

    def _misfit(self, proj, r, jac, ni_value):
        """The projection's misfit at the check entries relative to the tolerances (≤ 1:
        accepted)."""
        a, a_pinv = proj.rows, proj.pinv
        miss = float(np.max(np.abs(r - a @ (a_pinv @ r)))) / self.value_tol
        for dr_dp in jac.values():
            if not elasticities_close(a @ (a_pinv @ dr_dp), dr_dp, ni_value, self.jacobian_tol):
                miss = max(miss, math.inf)
        return miss

    @property
    def row(self) -> int:
        """Stored γ slices per σ node: ``n_γ`` rounded up to a multiple of 4 (the padding
        is zeros)."""
        return -(-self.gamma_nodes.n // 4) * 4

    def _stack(self, ni):
        """The slices' half tables ``θi ≤ θo`` at ni (:meth:`BodyTable.half`; the lookup
        sorts the two θ, so it reads no other entry, :meth:`_Grid.half_index`), interleaved
        entry-major in rows of :attr:`row` γ slices:
        ``values[(e · n_σ + a) · row + b] = slice_{a · n_γ + b}[e]`` (0 for ``b ≥ n_γ``),
        and 4 zeros at the end (the last entry's packets may reach past its row)."""
        t = type(ni)
        u_t = dr.uint32_array_t(t)
        halves = [sl.half([dr.opaque(t, s), dr.opaque(t, g), ni])
                  for sl, (s, g) in zip(self.slices, self.node_params())]
        n_e = dr.width(halves[0])
        n_g, row = self.gamma_nodes.n, self.row
        flat = dr.concat(halves + [dr.zeros(t, 1)])
        per_entry = self.sigma_nodes.n * row
        idx = dr.arange(u_t, n_e * per_entry + 4)
        entry = idx // per_entry
        a = (idx - entry * per_entry) // row
        b = idx - entry * per_entry - a * row
        valid = (b < n_g) & (entry < n_e)
        src = dr.select(valid, (a * n_g + b) * n_e + entry, u_t(len(halves) * n_e))
        stacked = dr.gather(t, flat, src)
        dr.make_opaque(stacked)
        return stacked

    # ------------------------------------------------------------------ rebinding
    def can_rebind(self, sigma_min, sigma_max, gamma_min, gamma_max, ni) -> bool:
        """True when the stack covers both ranges and every slice can be re-attached to
        ``ni`` (:meth:`BodyTable.can_rebind`)."""
        (s_lo, s_hi), (g_lo, g_hi) = self.sigma_range, self.gamma_range
        if not (s_lo <= sigma_min and sigma_max <= s_hi and g_lo <= gamma_min and gamma_max <= g_hi):
            return False
        t = type(ni)
        return all(sl.can_rebind(dr.opaque(t, s), dr.opaque(t, g), ni)
                   for sl, (s, g) in zip(self.slices, self.node_params()))

    def rebind(self, ni):
        """Re-attach the stack to (a new AD variable of) the same ni."""
        self.ni = ni
        self.values = self._stack(ni)
        return self

    # ------------------------------------------------------------------ eval
    def eval(self, wi, wo, sigma, gamma):
        """``B(i, o)`` at the per-lane ``sigma`` and ``gamma`` (0 unless both directions are
        above the surface)."""
        t = type(wi.z)
        packet = float_array_t(t, 4)
        fs, ws = self.sigma_nodes.weights(sigma)
        fg, wg = self.gamma_nodes.weights(gamma)
        shift = fg & 3
        window = _shifted_weights(wg, shift)
        quads = self.row // 4                      # packets of 4 per σ row
        first = fs * quads + (fg - shift) // 4
        per_entry = self.sigma_nodes.n * quads
        corners, weights, phi_weights = self.grid._cell(wi, wo)
        corners = [self.grid.half_index(idx) for idx in corners]
        log_r = 0
        for off, wc in zip((0, 1), phi_weights):
            for idx, w in zip(corners, weights):
                base = (idx + off) * per_entry + first
                v = 0
                for a, ca in enumerate(ws):
                    lo = dr.gather(packet, self.values, base + a * quads)
                    hi = dr.gather(packet, self.values, base + a * quads + 1)
                    g = 0
                    for j in range(4):
                        g = dr.fma(window[j], lo[j], g)
                        g = dr.fma(window[4 + j], hi[j], g)
                    v = dr.fma(ca, g, v)
                log_r = dr.fma(wc * w, v, log_r)
        return body_from_ratio(dr.exp(log_r), wi, wo, self.ni)

    def integral(self, model, wi, wo):
        """``B(i, o)`` as a body evaluator of ``model``: its distribution's per-lane σ and
        γ; ni and the masking are the stack's."""
        dist = model.distribution
        return self.eval(wi, wo, dist.sigma_u, dist.gamma)


def _shifted_weights(weights, shift):
    """The four Catmull-Rom ``weights`` placed at ``shift … shift + 3`` (``shift`` ∈ 0…3 per
    lane) in a window of 8 (zeros elsewhere): the weights of the two aligned packets of 4
    that hold the four γ slices."""
    out = []
    for j in range(8):
        v = 0
        for s in range(4):
            if 0 <= j - s < 4:
                v = dr.select(shift == s, weights[j - s], v)
        out.append(v)
    return out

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
* **Steps in ni** (docs/theory/interfaced-lambertian.md#sigma-gamma-stack).  The stack keeps
  the stacked values ``V`` and their ni columns ``D`` at one or two *ends* ``n_0 < n_1``; an
  end is made as above, its slices projected onto the slices built so far (their ni columns
  included) or built.  While ni stays in ``[n_0, n_1]``, the stack is their cubic Hermite
  interpolant

      V(ni) = h₀₀(t) V₀ + h₁₀(t) H D₀ + h₀₁(t) V₁ + h₁₁(t) H D₁,   t = (ni − n_0)/H,  H = n_1 − n_0,

  and its ni column the same combination of the weights' derivatives: a step costs one pass
  over the four stored arrays, no rule.  A step beyond the ends makes a new end ``H`` further on
  (:data:`DEFAULT_NI_SEGMENT`), accepted when the interpolant at the middle of the new
  segment reproduces the rule at the check entries of every slice to ``value_tol`` and
  ``jacobian_tol`` (else ``H`` is halved); a step further than ``H`` (or without AD in ni)
  makes a single end at the new ni.
* The nodes are plain numbers: textures that change within the ranges need no rebuild
  (:meth:`covers`); unchanged values re-attach the stack (:meth:`update`).
"""
from __future__ import annotations

import dataclasses
import math

import drjit as dr
import numpy as np

from .._numerics.arrays import tangent
from .._numerics.interpolation import LogNodes
from .._numerics.reduced_basis import SnapshotProjection, check_settings, elasticities_close
from ._body_basis import DEFAULT_CHECK_ENTRIES, DEFAULT_JACOBIAN_TOL, check_entries_of, rules_at
from ._body_quadrature import PolarBodyRule
from ._body_stack import DEFAULT_LOG_GAMMA_STEP, DEFAULT_LOG_SIGMA_STEP
from ._body_table import (DEFAULT_BUILD_SAMPLES, DEFAULT_TABLE_PHI, DEFAULT_TABLE_THETA,
                          THETA_MAX_DEG, BodyTable, _Grid, body_from_ratio, float_array_t)

__all__ = ["BodySigmaGammaStack", "DEFAULT_STACK2D_VALUE_TOL", "DEFAULT_NI_SEGMENT"]

#: Acceptance threshold (absolute, in log R, at every check entry) of a projected slice
#: (docs/accuracy.md#sigma-gamma-stack).
DEFAULT_STACK2D_VALUE_TOL = 1e-3
#: Width in ni of a Hermite segment between two ends (module docstring): from ni = 1.5 the
#: slices still project onto the built ones at 1.7 (docs/theory/interfaced-lambertian.md#sigma-gamma-stack).
DEFAULT_NI_SEGMENT = 0.1
#: Halvings of the segment before a step falls back to a single end at its ni.
SEGMENT_HALVINGS = 3


@dataclasses.dataclass
class _End:
    """The stack at one ni: the stacked half tables ``values`` and their ni column
    ``column`` (None without AD in ni), both detached; at the check entries (slice-major,
    ``(S, M)``) their values and columns; the projection's ``vectors`` and the coefficients
    ``(m, S)`` of each slice's half table in them."""

    ni: float
    values: object
    column: object
    at_checks: np.ndarray
    column_at_checks: object
    vectors: list
    coefficients: np.ndarray


class BodySigmaGammaStack:
    """``B(i, o)`` for a per-lane isotropic σ in ``[sigma_min, sigma_max]`` and γ in
    ``[gamma_min, gamma_max]`` at one uniform ni (module docstring).

    **Arguments:** the ranges (Python floats, ``0 < sigma_min ≤ sigma_max``,
    ``3/2 < gamma_min ≤ gamma_max``); ``ni``: a single (opaque) value, may carry AD;
    ``gaf``, ``body_samples``, ``n_theta``, ``n_phi``: as for
    :class:`~ilstd.il._body_table.BodyTable`; ``sigma_step``, ``gamma_step``: the node
    spacings in log σ and log(γ − 3/2); ``check_entries``, ``value_tol``,
    ``jacobian_tol``: the check of the projected slices and of the Hermite segments;
    ``basis``: built slices (:class:`BodyTable`, same grid and masking) to start the
    projection's basis with; ``ni_segment``: the Hermite segments' width in ni.

    ``built`` counts the slices of the last end made that were integrated in full,
    ``projected`` the others; ``built_slices`` holds the built tables (the most recent one
    per slice at most) that later ends, or a later stack, start their basis with.
    """

    def __init__(self, sigma_min: float, sigma_max: float, gamma_min: float, gamma_max: float, ni,
                 gaf="smith", body_samples=DEFAULT_BUILD_SAMPLES, n_theta=DEFAULT_TABLE_THETA,
                 n_phi=DEFAULT_TABLE_PHI, sigma_step=DEFAULT_LOG_SIGMA_STEP,
                 gamma_step=DEFAULT_LOG_GAMMA_STEP, *, check_entries=DEFAULT_CHECK_ENTRIES,
                 value_tol=DEFAULT_STACK2D_VALUE_TOL, jacobian_tol=DEFAULT_JACOBIAN_TOL, basis=(),
                 ni_segment=DEFAULT_NI_SEGMENT):
        name = type(self).__name__
        try:
            self.sigma_nodes = LogNodes.covering(float(sigma_min), float(sigma_max), sigma_step)
            self.gamma_nodes = LogNodes.covering(float(gamma_min), float(gamma_max), gamma_step, 1.5)
        except ValueError as e:
            raise ValueError(f"{name}: {e}") from None
        check_settings(name, "check_entries", check_entries, value_tol, jacobian_tol, 1)
        if not ni_segment > 0:
            raise ValueError(f"{name}: ni_segment must be > 0, got {ni_segment!r}")
        self.sigma_range = (float(sigma_min), float(sigma_max))
        self.gamma_range = (float(gamma_min), float(gamma_max))
        self.gaf, self.body_samples = gaf, body_samples
        self.grid = _Grid(int(n_theta), int(n_phi), math.radians(THETA_MAX_DEG), 1.0, 0.5)
        self.check_entries = int(check_entries)
        self.value_tol, self.jacobian_tol = float(value_tol), float(jacobian_tol)
        self.ni_segment = float(ni_segment)
        self._type = type(ni)
        self._check = check_entries_of(self.grid, self._type, self.check_entries)
        self.built_slices = [b for b in basis if self._compatible(b)]
        self._ends = [self._end(float(dr.detach(ni)[0]), dr.grad_enabled(ni))]
        self._attach(ni)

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

    @property
    def row(self) -> int:
        """Stored γ slices per σ node: ``n_γ`` rounded up to a multiple of 4 (the padding
        is zeros)."""
        return -(-self.gamma_nodes.n // 4) * 4

    def _position(self, k):
        """Slice ``k``'s place in an entry's stacked values: ``a · row + b``."""
        a, b = divmod(k, self.gamma_nodes.n)
        return a * self.row + b

    # ------------------------------------------------------------------ ends
    def _end(self, ni_value, diff) -> _End:
        """The stack at ``ni_value`` (with its ni column when ``diff``): every slice projected
        onto the built slices' half tables and ni columns where that reproduces the rule at
        its check entries, else built (the worst first), then stacked."""
        t = self._type
        r, jac = self._exact(ni_value, diff)
        built, new = list(self.built_slices), {}
        while True:
            vectors = [v for b in built for v in self._vectors_of(b)]
            proj = SnapshotProjection(vectors, self._check[0]) if built else None
            worst, worst_k = 1.0, None
            for k in range(self.n_slices):
                if k in new:
                    continue
                miss = math.inf if proj is None else self._misfit(proj, r[k], None if jac is None else jac[k],
                                                                  ni_value)
                if miss > worst:
                    worst, worst_k = miss, k
            if worst_k is None:
                break
            ni = dr.opaque(t, ni_value)
            if diff:
                dr.enable_grad(ni)
            s, g = self.node_params()[worst_k]
            table = BodyTable(dr.opaque(t, s), dr.opaque(t, g), ni, self.gaf, self.body_samples,
                              self.grid.n_theta, self.grid.n_phi)
            table.values = None          # the stacked values hold it
            new[worst_k] = table
            built.append(table)
        self.built, self.projected = len(new), self.n_slices - len(new)
        self.built_slices = built[-self.n_slices:]
        # each slice's half table and ni column as combinations of the vectors (the loop ends
        # with the projection onto every built slice)
        assert proj is not None
        first, offset = {}, 0          # each built slice's first vector
        for b in built:
            first[id(b)], offset = offset, offset + len(self._vectors_of(b))
        width = self.sigma_nodes.n * self.row
        coef, d_coef = np.zeros((len(vectors), width)), np.zeros((len(vectors), width))
        for k in range(self.n_slices):
            col = self._position(k)
            if k in new:
                coef[first[id(new[k])], col] = 1
                if diff:
                    d_coef[first[id(new[k])] + 1, col] = 1
            else:
                c, dcs = proj.coefficients(r[k], {} if jac is None else {2: jac[k]}, {2: ni_value},
                                           math.inf, math.inf)
                coef[:, col] = c
                if diff:
                    d_coef[:, col] = dcs[2]
        slices = [self._position(k) for k in range(self.n_slices)]
        rows = proj.rows
        return _End(ni_value, self._stacked(vectors, coef), self._stacked(vectors, d_coef) if diff else None,
                    (rows @ coef[:, slices]).T, (rows @ d_coef[:, slices]).T if diff else None,
                    vectors, coef[:, slices])

    @staticmethod
    def _vectors_of(table):
        """A built slice's vectors of the projection: its half table and ni column."""
        return [table._base] + ([table._cols[2]] if 2 in table._cols else [])

    def _exact(self, ni_value, diff):
        """``log R`` of the rule at the check entries of every slice, ``(S, M)``, and its ni
        derivative (or None): one wide evaluation, the slices' σ and γ per lane
        (:func:`~ilstd.il._body_basis.rules_at`)."""
        t = self._type
        ni = dr.opaque(t, ni_value)
        if diff:
            dr.enable_grad(ni)
        params = [[dr.opaque(t, s), dr.opaque(t, g), ni] for s, g in self.node_params()]
        _, wi, wo = self._check
        out = rules_at(self.gaf, self.body_samples, PolarBodyRule(self.body_samples), wi, wo, params, None)
        return np.stack([r for r, _ in out]), np.stack([jac[2] for _, jac in out]) if diff else None

    def _stacked(self, vectors, coef):
        """``values[(e · n_σ + a) · row + b] = Σ_j coef[j, a · row + b] U_j[e]`` (the slices
        interleaved entry-major; one matrix product) and 4 zeros at the end (the last
        entry's packets may reach past its row)."""
        t = self._type
        dtype = np.float32 if dr.type_v(t) == dr.VarType.Float32 else np.float64
        rows = np.stack([np.asarray(v, dtype) for v in vectors])          # (m, n_e)
        flat = np.zeros(rows.shape[1] * coef.shape[1] + 4, dtype)
        np.matmul(rows.T, coef.astype(dtype), out=flat[:-4].reshape(rows.shape[1], coef.shape[1]))
        out = t(flat)
        dr.make_opaque(out)
        return out

    def _misfit(self, proj, r, dr_dni, ni_value):
        """The projection's misfit at the check entries relative to the tolerances (≤ 1:
        accepted)."""
        a, a_pinv = proj.rows, proj.pinv
        miss = float(np.max(np.abs(r - a @ (a_pinv @ r)))) / self.value_tol
        if dr_dni is not None and not elasticities_close(a @ (a_pinv @ dr_dni), dr_dni, ni_value,
                                                         self.jacobian_tol):
            miss = math.inf
        return miss

    # ------------------------------------------------------------------ steps
    def covers(self, sigma_min, sigma_max, gamma_min, gamma_max) -> bool:
        """True when the stack's ranges contain the given ones."""
        (s_lo, s_hi), (g_lo, g_hi) = self.sigma_range, self.gamma_range
        return s_lo <= sigma_min and sigma_max <= s_hi and g_lo <= gamma_min and gamma_max <= g_hi

    def _holds(self, ni_value, diff) -> bool:
        """True when the ends give the stack at ``ni_value`` (with its ni column if ``diff``)."""
        if len(self._ends) == 2:
            return self._ends[0].ni <= ni_value <= self._ends[1].ni
        end = self._ends[0]
        return ni_value == end.ni and (not diff or end.column is not None)

    def can_rebind(self, sigma_min, sigma_max, gamma_min, gamma_max, ni) -> bool:
        """True when the stack covers both ranges and holds ``ni`` without a new end."""
        return self.covers(sigma_min, sigma_max, gamma_min, gamma_max) and \
            self._holds(float(dr.detach(ni)[0]), dr.grad_enabled(ni))

    def update(self, ni):
        """The stack at (a new AD variable of) ``ni``: interpolated between its ends, or
        moved to new ones (module docstring)."""
        value, diff = float(dr.detach(ni)[0]), dr.grad_enabled(ni)
        if not self._holds(value, diff):
            self._ends = self._moved_ends(value, diff)
        self._attach(ni)
        return self

    rebind = update

    def _moved_ends(self, value, diff):
        """New ends that hold ``value``: a segment from the nearest end toward it, checked at
        its middle (module docstring), else a single end at ``value``."""
        anchor = min(self._ends, key=lambda e: abs(e.ni - value))
        width = self.ni_segment
        if diff and anchor.column is not None and 0 < abs(value - anchor.ni) <= width:
            sign = 1.0 if value > anchor.ni else -1.0
            for _ in range(SEGMENT_HALVINGS + 1):
                target = max(anchor.ni + sign * width, 1.0)
                if abs(target - anchor.ni) < abs(value - anchor.ni):
                    break
                ends = sorted([anchor, self._end(target, True)], key=lambda e: e.ni)
                if self._segment_holds(*ends):
                    return ends
                width *= 0.5
        return [self._end(value, diff)]

    def _segment_holds(self, lo, hi) -> bool:
        """True when the Hermite interpolant of the ends at the middle of ``[lo, hi]``
        reproduces the rule at every slice's check entries (values to ``value_tol``, the
        elasticities in ni to ``jacobian_tol``)."""
        h = hi.ni - lo.ni
        mid = lo.ni + 0.5 * h
        r, jac = self._exact(mid, True)
        value = 0.5 * (lo.at_checks + hi.at_checks) + h / 8 * (lo.column_at_checks - hi.column_at_checks)
        slope = 1.5 * (hi.at_checks - lo.at_checks) / h - 0.25 * (lo.column_at_checks + hi.column_at_checks)
        if np.max(np.abs(value - r)) > self.value_tol:
            return False
        return all(elasticities_close(s, j, mid, self.jacobian_tol) for s, j in zip(slope, jac))

    def _attach(self, ni):
        """``values`` at ``ni``, attached to its AD graph: the single end with its column
        times the tangent of ni, or the Hermite interpolant of the two ends."""
        self.ni = ni
        if len(self._ends) == 1:
            end = self._ends[0]
            values = end.values
            if end.column is not None and dr.grad_enabled(ni):
                values = values + end.column * tangent(ni)
        else:
            lo, hi = self._ends
            h = hi.ni - lo.ni
            x = dr.detach(ni - lo.ni) * (1 / h)
            x2 = x * x
            x3 = x2 * x
            weights = (2 * x3 - 3 * x2 + 1, (x3 - 2 * x2 + x) * h, 3 * x2 - 2 * x3, (x3 - x2) * h)
            slopes = (6 * (x2 - x) / h, 3 * x2 - 4 * x + 1, 6 * (x - x2) / h, 3 * x2 - 2 * x)
            arrays = (lo.values, lo.column, hi.values, hi.column)
            values, column = 0, 0
            for w, d, array in zip(weights, slopes, arrays):
                values, column = dr.fma(w, array, values), dr.fma(d, array, column)
            if dr.grad_enabled(ni):
                # one column times the tangent (the backward pass then takes one reduction)
                dr.make_opaque(values, column)
                values = values + column * tangent(ni)
        dr.make_opaque(values)
        self.values = values

    def slice_half(self, k):
        """Slice ``k``'s half table at an end (the stack's ni must be one):
        ``Σ_j c_j U_j`` of its coefficients in the projection's vectors (for the tests; the
        lookup reads :attr:`values`)."""
        value = float(dr.detach(self.ni)[0])
        end = next(e for e in self._ends if e.ni == value)
        out = 0
        for c, vec in zip(end.coefficients[:, k], end.vectors):
            out = dr.fma(float(c), vec, out)
        return out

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

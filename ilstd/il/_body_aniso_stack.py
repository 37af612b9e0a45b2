"""Body term of the IL model for a per-lane (textured) anisotropic σu, σv at uniform γ and ni.

Write a lane's roughness as its mean and its anisotropy,

    s = √(σu σv),   ρ = ½ log(σu/σv),

and split the log ratio ``log R = log(B/(T_i T_o))`` (Ribardière et al. 2017, MAM, Eq. 1
and 4; docs/theory/interfaced-lambertian.md#anisotropic-stack) as in the uniform anisotropic
table (:class:`~ilstd.il._body_aniso.BodyAnisoTable`):

    log R(s, ρ) = log R_iso(s) + C(s, ρ; θa, θb, Δ, ψ).

The isotropic part is a σ stack (:class:`~ilstd.il._body_stack.BodySigmaStack`) over the
range of ``s``.  The correction ``C`` is a combination of ``K`` built 4-D tables ``C_k``
(each the ``C`` of a :class:`~ilstd.il._body_aniso.BodyAnisoTable` at a node ``(s_k, ρ_k)``)
with per-lane coefficients:

    C(s, ρ) = Σ_k c_k(s, ρ) C_k,   c_k(s, ρ) = Σ_{a,b=−1..2} w_a(log s) w_b(ρ) c_k[i + a, j + b],

the bicubic Catmull-Rom interpolation (:func:`~ilstd._numerics.interpolation.catmull_rom_weights`)
of coefficients stored at a node grid: the σ stack's nodes in ``log s`` times nodes
``ρ_j = j h`` in ``ρ``.

* **Symmetries.**  Swapping σu and σv is a 90° rotation of the frame:
  ``C(s, −ρ, ψ) = C(s, ρ, ψ + π/2)``.  Only ``ρ ≥ 0`` is stored; a lane with ``ρ < 0``
  looks up ``|ρ|`` with its ψ nodes moved by ``n_psi/2`` (the same cell and weights).  At
  ``ρ = 0`` the correction is 0 (a lane with σu = σv is the σ stack), and the node below,
  ``ρ = −h``, is the quadratic extrapolation ``C₋₁ = 3C₀ − 3C₁ + C₂ = C₂ − 3C₁``.
* **Which tables.**  At every node whose coefficients a lane in the textures' ranges can
  use, the exact rule is evaluated at ``check_entries`` fixed entries of the 4-D half table
  (minus the σ stack's slice there).  Tables are built in turn at the node whose check
  entries the span of the tables built so far reproduces worst, until every node is
  reproduced to ``max |r − A c| ≤ value_tol``; a node's coefficients are then its
  least-squares projection ``c = A⁺ r`` (docs/theory/interfaced-lambertian.md#reduced-basis).
* **Layout.**  The ``K`` tables are stored interleaved entry-major (``values[e · K + k]``,
  ``K`` padded with zero tables to a multiple of :data:`PACKET`), so that a tap of the 4-D
  lookup reads ``K`` adjacent values in packets; the coefficients likewise (``K`` per node).
* **Lookup.**  Two symbolic loops, so that the kernel holds the code of one node and three
  taps, not of 16 and 48 (its compile time grows faster than its size): one over the 16
  coefficient nodes (the ``K`` coefficients of the lane), one over the 48 taps in 16 steps
  of 3 (the ``K`` tables interpolated at its directions); then ``C = Σ_k c_k D_k``.  The σ
  stack adds its 24 gathers, unrolled.
* **Derivatives.**  The loops run on detached values, and the result carries its first-order
  derivatives: in σu, σv through the tangents of the lane's fractions in ``log s`` and ``ρ``
  times ``Σ_k (∂c_k/∂f) D_k`` (the Catmull-Rom weights' derivatives), in γ and ni through
  their tangents times ``Σ_k c_k ∂D_k/∂p``, where ``∂values/∂p`` (the built tables' and their
  isotropic slices' Jacobian columns) is taken once, when the stack is built or re-attached.
  The projected nodes take the combination of the built tables' columns, which the check does
  not test (tests/test_body_aniso_stack.py compares them with central differences of the
  brute force).  The directions enter the correction detached.
* **Steps.**  Each built node keeps an :class:`~ilstd.il._body_basis.AnisoTableBasis` of
  its table (:data:`~ilstd.il._body_stack.STACK_SNAPSHOTS` stored tables, on the σ stack's
  slice).  New values of γ or ni (:meth:`update`; an optimiser step) move the σ stack's
  slices, project each built table onto its node's stored tables and their Jacobian columns
  (their corrections to the slice; checked at the check entries to
  :data:`STACK_TABLE_VALUE_TOL`, else built again), and project every node's coefficients
  again onto the moved tables (docs/theory/interfaced-lambertian.md#anisotropic-stack).
* Exactly reciprocal (every table is); a σu or σv outside the ranges is clamped to the
  node grid (``s`` to its range, ``|ρ|`` to the largest ``ρ`` of the ranges).
"""
from __future__ import annotations

import dataclasses
import math

import drjit as dr
import numpy as np

from .._numerics.arrays import interleaved, pick, tangent
from .._numerics.interpolation import catmull_rom_derivatives, catmull_rom_weights
from .._numerics.reduced_basis import SnapshotProjection, check_settings
from ._body_aniso import DEFAULT_ANISO_DELTA, DEFAULT_ANISO_SAMPLES, _AnisoGrid, aniso_model
from ._body_basis import (DEFAULT_CHECK_ENTRIES, DEFAULT_VALUE_TOL, AnisoTableBasis, check_entries_of, rules_at,
                          rules_at_checks)
from ._body_quadrature import PolarBodyRule
from ._body_stack import DEFAULT_LOG_SIGMA_STEP, STACK_JACOBIAN_TOL, STACK_SNAPSHOTS, BodySigmaStack
from ._body_table import (DEFAULT_BUILD_SAMPLES, DEFAULT_TABLE_PHI, DEFAULT_TABLE_THETA, THETA_MAX_DEG,
                          BodyTable, _Grid, body_from_ratio, float_array_t)

__all__ = ["BodyAnisoStack", "RhoNodes", "DEFAULT_RHO_STEP", "DEFAULT_ANISO_STACK_VALUE_TOL",
           "DEFAULT_ANISO_STACK_PSI", "DEFAULT_ANISO_STACK_THETA", "DEFAULT_ANISO_STACK_WARP"]

#: Spacing of the coefficient nodes in ρ = ½ log(σu/σv) (docs/accuracy.md#anisotropic-stack).
DEFAULT_RHO_STEP = 0.1
#: Acceptance threshold (absolute, in log R, at every check entry) of a projected node: at
#: 1e-3 the span needs about 21 tables over σu, σv ∈ [0.1, 0.6], at 3e-3 about 15, with the
#: same accuracy against the brute force (docs/accuracy.md#anisotropic-stack).
DEFAULT_ANISO_STACK_VALUE_TOL = 3e-3
#: Acceptance threshold (absolute, in log R, at every check entry) of a node's 4-D table
#: projected in a step: the table is ``log R_iso + C`` with the σ stack's slice projected to
#: its own 5e-4, and the correction's own misfit gets as much again (still well below
#: :data:`DEFAULT_ANISO_STACK_VALUE_TOL`, what a projected node may miss;
#: docs/theory/interfaced-lambertian.md#anisotropic-stack).
STACK_TABLE_VALUE_TOL = 2 * DEFAULT_VALUE_TOL
#: Values per packet gather of the lookup (a multiple of it pads the tables).
PACKET = 8
#: ψ nodes of the stack's tables (the uniform table takes 64 above an anisotropy ratio of 4,
#: which doubles every build; docs/accuracy.md#anisotropic-stack).
DEFAULT_ANISO_STACK_PSI = 32
#: θ nodes (warp β = 1) of the stack's tables: the uniform table's 64 (β = 1.5) would make
#: each of the 15–23 builds 1.8 times as long (docs/accuracy.md#anisotropic-stack).
DEFAULT_ANISO_STACK_THETA = 48
DEFAULT_ANISO_STACK_WARP = 1.0


@dataclasses.dataclass(frozen=True)
class RhoNodes:
    """Nodes ``ρ_j = j h``, ``j = 0 … n − 1``, with ``ρ_{n−2} = ρ_max`` (one node beyond, the
    support of the Catmull-Rom cubic) and the extrapolated node ``j = −1`` (module
    docstring); row ``j + 1`` of a coefficient table holds node ``j``."""

    step: float
    n: int

    @classmethod
    def covering(cls, rho_max: float, step: float) -> "RhoNodes":
        if not step > 0 or not rho_max >= 0:
            raise ValueError(f"need rho_max >= 0 and step > 0, got {rho_max!r}, {step!r}")
        n_inner = max(1, math.ceil(rho_max / step - 1e-9))
        return cls(rho_max / n_inner if rho_max > 0 else float(step), n_inner + 2)

    @property
    def rows(self) -> int:
        """Rows of a coefficient table: the nodes and the extrapolated one."""
        return self.n + 1

    def values(self) -> list[float]:
        """``ρ_j`` of each node ``j ≥ 0``."""
        return [j * self.step for j in range(self.n)]

    def weights(self, rho):
        """``(k, (c₋₁, c₀, c₁, c₂))``: the first of the four rows ``k … k + 3`` (nodes
        ``k − 1 … k + 2``) around each lane's ``ρ ≥ 0`` (clamped to ``[0, ρ_max]``) and their
        Catmull-Rom weights at ``ρ = (k + f) h``."""
        k, f = self.cell(rho)
        return k, catmull_rom_weights(f)

    def cell(self, rho):
        """``(k, f)`` of :meth:`weights`: the first row and the fraction ``f``."""
        t = type(rho)
        u_t = dr.uint32_array_t(t)
        x = dr.clip(rho * (1 / self.step), 0, self.n - 2)
        k = dr.minimum(u_t(dr.floor(x)), self.n - 3)
        return k, x - t(k)


class BodyAnisoStack:
    """``B(i, o)`` for a per-lane anisotropic σu in ``sigma_u_range`` and σv in
    ``sigma_v_range`` at one uniform γ and ni (module docstring).

    **Arguments:** ``sigma_u_range``, ``sigma_v_range``: ``(min, max)`` (Python floats,
    ``0 < min ≤ max``); ``gamma``, ``ni``: single (opaque) values, may carry AD; ``gaf``;
    ``body_samples``, ``n_theta``, ``n_delta``, ``n_psi``: the rule and grid of the 4-D tables
    (:class:`~ilstd.il._body_aniso.BodyAnisoTable`); ``iso_samples``, ``iso_theta``,
    ``iso_phi``, ``sigma_step``: the σ stack's rule, grid and node spacing in log s;
    ``rho_step``: the node spacing in ρ;
    ``check_entries``, ``value_tol``: the check of the projected nodes.

    ``built`` counts the 4-D tables integrated in full (over every update),
    ``tables_projected`` those taken by projection in steps, ``projected`` the nodes whose
    coefficients are projections.
    """

    def __init__(self, sigma_u_range, sigma_v_range, gamma, ni, gaf="smith", body_samples=DEFAULT_ANISO_SAMPLES,
                 n_theta=DEFAULT_ANISO_STACK_THETA, n_delta=DEFAULT_ANISO_DELTA, n_psi=DEFAULT_ANISO_STACK_PSI,
                 iso_samples=DEFAULT_BUILD_SAMPLES, iso_theta=DEFAULT_TABLE_THETA, iso_phi=DEFAULT_TABLE_PHI,
                 sigma_step=DEFAULT_LOG_SIGMA_STEP, rho_step=DEFAULT_RHO_STEP, *,
                 check_entries=DEFAULT_CHECK_ENTRIES, value_tol=DEFAULT_ANISO_STACK_VALUE_TOL):
        name = type(self).__name__
        (u_lo, u_hi), (v_lo, v_hi) = [(float(a), float(b)) for a, b in (sigma_u_range, sigma_v_range)]
        if not (0 < u_lo <= u_hi and 0 < v_lo <= v_hi):
            raise ValueError(f"{name}: need 0 < min <= max for both ranges, got {sigma_u_range!r}, "
                             f"{sigma_v_range!r}")
        check_settings(name, "check_entries", check_entries, value_tol, 1.0, 1)
        self.sigma_u_range, self.sigma_v_range = (u_lo, u_hi), (v_lo, v_hi)
        rho_max = 0.5 * max(math.log(u_hi / v_lo), math.log(v_hi / u_lo), 0.0)
        try:
            self.rho_nodes = RhoNodes.covering(rho_max, rho_step)
        except ValueError as e:
            raise ValueError(f"{name}: {e}") from None
        if n_theta < 2 or n_delta < 2 or n_psi < 4 or n_psi % 2:
            raise ValueError(f"{name}: n_theta and n_delta must be >= 2 and n_psi even and >= 4")
        self.iso = BodySigmaStack(math.sqrt(u_lo * v_lo), math.sqrt(u_hi * v_hi), gamma, ni, gaf, iso_samples,
                                  iso_theta, iso_phi, sigma_step)
        self.grid = _AnisoGrid(_Grid(int(n_theta), int(n_delta), math.radians(THETA_MAX_DEG),
                                     DEFAULT_ANISO_STACK_WARP, 0.5), int(n_psi))
        self.gaf, self.body_samples = gaf, body_samples
        self.check_entries, self.value_tol = int(check_entries), float(value_tol)
        self._bases = {}             # node -> AnisoTableBasis of its 4-D table
        self._shared_nodes = None    # the half grid's directions and index maps (one copy)
        self._set(gamma, ni)

    def _set(self, gamma, ni):
        """The tables, coefficients, stacked values and Jacobian columns at γ, ni."""
        self.ni = ni
        self._key = BodyTable._params_key([gamma, ni])
        self.tables, self.coefficients = self._build(gamma, ni)
        self.projected = len(self._needed_nodes()) - len(self.tables)
        self.values = self._stack()
        self.tangents = self._tangents(gamma, ni)
        for tab in self.tables:      # the stacked values hold them
            tab.values = None

    @property
    def built(self) -> int:
        """4-D tables integrated in full so far (over every update)."""
        return sum(b.built for b in self._bases.values())

    @property
    def tables_projected(self) -> int:
        """4-D tables taken by projection in steps so far."""
        return sum(b.projected for b in self._bases.values())

    # ------------------------------------------------------------------ nodes
    def _node_sigmas(self, a, j):
        """``(σu, σv)`` of node ``(a, j)``: ``s_a e^{±ρ_j}`` (σu the larger)."""
        s, rho = self.iso.node_values()[a], self.rho_nodes.values()[j]
        return s * math.exp(rho), s * math.exp(-rho)

    def _needed_nodes(self):
        """The nodes ``(a, j)``, ``j ≥ 1``, whose coefficients a lane within the ranges uses:
        those of the cells that meet the ranges (module docstring)."""
        sn, rn = self.iso.nodes, self.rho_nodes
        (u_lo, u_hi), (v_lo, v_hi) = self.sigma_u_range, self.sigma_v_range
        lu, lv = (math.log(u_lo), math.log(u_hi)), (math.log(v_lo), math.log(v_hi))
        needed = set()
        for i in range(1, sn.n - 2):                # the cells a clamped lane can be in
            x0, x1 = sn.u0 + i * sn.step, sn.u0 + (i + 1) * sn.step
            for k in range(rn.n - 2):
                y0, y1 = k * rn.step, (k + 1) * rn.step
                # the larger σ is s e^ρ: (σ_big, σ_small) in U × V or V × U
                if _cell_meets(x0, x1, y0, y1, lu, lv) or _cell_meets(x0, x1, y0, y1, lv, lu):
                    needed.update((a, j) for a in range(i - 1, i + 3) for j in range(k - 1, k + 3) if j >= 1)
        return sorted(needed)

    # ------------------------------------------------------------------ build
    def _node_params(self, a, j, gamma, ni):
        """``[σu, σv, γ, ni]`` of node ``(a, j)``."""
        t = type(ni)
        su, sv = self._node_sigmas(a, j)
        return [dr.opaque(t, su), dr.opaque(t, sv), gamma, ni]

    def _table_at(self, a, j, gamma, ni, exact=None):
        """The 4-D table of node ``(a, j)`` at γ, ni from the node's basis
        (:class:`~ilstd.il._body_basis.AnisoTableBasis`: its stored table re-attached,
        projected onto that table and its Jacobian columns, or built), on the σ stack's
        current slice ``a`` (``exact``: the rule at the basis's check entries, as for
        :meth:`~ilstd.il._body_basis.BodyTableBasis.table`)."""
        basis = self._bases.get((a, j))
        if basis is None:
            g = self.grid
            basis = self._bases[a, j] = AnisoTableBasis(
                self.gaf, self.body_samples, self.iso.grid.n_theta, self.iso.grid.n_phi,
                grid=dict(n_theta=g.base.n_theta, n_delta=g.base.n_phi, n_psi=g.n_psi, warp=g.base.warp),
                iso_of=lambda params, a=a: self.iso.slices[a], check_entries=self.check_entries,
                max_snapshots=STACK_SNAPSHOTS, jacobian_tol=STACK_JACOBIAN_TOL, value_tol=STACK_TABLE_VALUE_TOL,
                curvature=True)
        table = basis.table(*self._node_params(a, j, gamma, ni), exact=exact)
        if self._shared_nodes is None:
            self._shared_nodes = table._nodes
        table._nodes = self._shared_nodes             # every table has the same nodes: keep one copy
        return table

    def _build(self, gamma, ni):
        t = type(ni)
        check = check_entries_of(self.grid, t, self.check_entries)
        _, cwi, cwo = check
        rule = PolarBodyRule(self.body_samples)
        nodes = self._needed_nodes()
        exact = {}
        model_of = lambda p: aniso_model(self.gaf, self.body_samples, rule, p)   # noqa: E731

        def exact_at(node):        # C of the rule at the check entries (nodes without a table only)
            if node not in exact:
                pending = [n for n in nodes if n not in built and n not in exact]
                ps = [[dr.detach(p) for p in self._node_params(*n, gamma, ni)] for n in pending]
                for n, (r, _) in zip(pending, rules_at(self.gaf, self.body_samples, rule, cwi, cwo, ps, model_of)):
                    iso = self.iso.slices[n[0]]
                    exact[n] = r - np.asarray(iso.grid.interp(dr.detach(iso.values), cwi, cwo), np.float64)
            return exact[node]
        built, vectors, proj = {}, [], None
        # a step: the nodes' stored tables first, those that project evaluating the rule together
        stored = sorted(self._bases)
        params = {n: self._node_params(*n, gamma, ni) for n in stored}
        moving = [n for n in stored if self._bases[n].projects(*params[n])]
        rules = dict(zip(moving, rules_at_checks([self._bases[n] for n in moving], [params[n] for n in moving])))
        for node in stored:
            built[node] = self._table_at(*node, gamma, ni, exact=rules.get(node))
            vectors.append(built[node].correction()[0])
        if vectors:
            proj = SnapshotProjection(vectors, check[0])
        while True:
            worst, worst_node = 1.0, None
            for node in nodes:
                if node in built:
                    continue
                miss = math.inf if proj is None else self._misfit(proj, exact_at(node))
                if miss > worst:
                    worst, worst_node = miss, node
            if worst_node is None:
                break
            table = self._table_at(*worst_node, gamma, ni)
            built[worst_node] = table
            vectors.append(table.correction()[0])
            proj = SnapshotProjection(vectors, check[0])
        order = list(built)
        k_pad = _packet_width(len(order))
        coef = np.zeros((self.iso.nodes.n, self.rho_nodes.rows, k_pad))
        for node in nodes:
            a, j = node
            coef[a, j + 1, :len(order)] = np.eye(len(order))[order.index(node)] if node in built else \
                proj.pinv @ exact_at(node)
        coef[:, 0] = coef[:, 3] - 3 * coef[:, 2]        # ρ = −h: C₂ − 3C₁ (C₀ = 0)
        coefficients = t(np.asarray(coef.ravel(), np.float32 if dr.type_v(t) == dr.VarType.Float32 else np.float64))
        dr.make_opaque(coefficients)
        return [built[n] for n in order], coefficients

    def _misfit(self, proj, r):
        """``max |r − A A⁺ r|`` relative to ``value_tol`` (≤ 1: accepted)."""
        return float(np.max(np.abs(r - proj.rows @ (proj.pinv @ r)))) / self.value_tol

    def _stack(self, tables=None):
        """The tables (detached; or ``tables``) interleaved entry-major, padded with zero
        tables to the packet width."""
        t = type(self.coefficients)
        k_pad = dr.width(self.coefficients) // (self.iso.nodes.n * self.rho_nodes.rows)
        if tables is None:
            tables = [dr.detach(tab.values) for tab in self.tables]
        tables = list(tables) + [dr.zeros(t, self.grid.size)] * (k_pad - len(tables))
        values = interleaved(tables)
        dr.make_opaque(values)
        return values

    def _tangents(self, gamma, ni):
        """``[(p, ∂values/∂p)]`` for each of γ and ni that carries AD: the stacked tables'
        Jacobian columns of ``C`` in ``p`` (:meth:`BodyAnisoTable.correction
        <ilstd.il._body_aniso.BodyAnisoTable.correction>`), symmetrised onto the full grid as the
        values are; the lookup attaches them to ``p`` (:meth:`log_correction`)."""
        diff = [k for k, p in ((2, gamma), (3, ni)) if dr.grad_enabled(p)]
        columns = [tab.correction(diff)[1] for tab in self.tables]
        return [(p, self._stack([tab.full(cols[k]) for tab, cols in zip(self.tables, columns)]))
                for k, p in ((2, gamma), (3, ni)) if k in diff]

    @property
    def width(self) -> int:
        """Values per entry (the tables, padded)."""
        return dr.width(self.values) // self.grid.size

    # ------------------------------------------------------------------ rebinding
    def covers(self, sigma_u_range, sigma_v_range) -> bool:
        """True when the stack's ranges contain ``sigma_u_range`` and ``sigma_v_range``."""
        (u_lo, u_hi), (v_lo, v_hi) = self.sigma_u_range, self.sigma_v_range
        return u_lo <= sigma_u_range[0] and sigma_u_range[1] <= u_hi and \
            v_lo <= sigma_v_range[0] and sigma_v_range[1] <= v_hi

    def can_rebind(self, sigma_u_range, sigma_v_range, gamma, ni) -> bool:
        """True when the stack covers both ranges, was built for these γ and ni and holds
        the Jacobian columns of those that carry AD now."""
        if not self.covers(sigma_u_range, sigma_v_range):
            return False
        try:
            if BodyTable._params_key([gamma, ni]) != self._key:
                return False
        except (TypeError, IndexError):
            return False
        diff = [k for k, p in ((2, gamma), (3, ni)) if dr.grad_enabled(p)]
        return all(k in tab._cols for tab in self.tables for k in diff) and \
            self.iso.can_rebind(*self.iso.range, gamma, ni)

    def update(self, gamma, ni):
        """The stack at new values of γ and ni (an optimiser step) over the same ranges:
        re-attached where they are unchanged (:meth:`rebind`); else the σ stack's slices move
        (:meth:`BodySigmaStack.update <ilstd.il._body_stack.BodySigmaStack.update>`), each
        built 4-D table is projected onto its stored table and that table's Jacobian columns
        where this reproduces the rule at the check entries (else built again), and the
        coefficients of every node are projected again onto the moved tables (a node that
        they no longer reproduce gets a table of its own)."""
        if self.can_rebind(self.sigma_u_range, self.sigma_v_range, gamma, ni):
            return self.rebind(gamma, ni)
        self.iso.update(gamma, ni)
        self._set(gamma, ni)
        return self

    def rebind(self, gamma, ni):
        """Re-attach the stored tables to (new AD variables of) the same γ and ni: the
        stacked values are unchanged, their Jacobian columns are taken again."""
        self.iso.rebind(gamma, ni)
        for tab in self.tables:
            tab.ni = ni
        self.ni = ni
        self.tangents = self._tangents(gamma, ni)
        return self

    # ------------------------------------------------------------------ eval
    def log_correction(self, wi, wo, s_cell, rho, swap):
        """``C`` at ``(wi, wo)``: ``s_cell`` = the σ stack's ``(first node, fraction)`` of
        the lane's ``s`` (:meth:`LogNodes.cell <ilstd._numerics.interpolation.LogNodes.cell>`),
        ``rho = |ρ|``, ``swap``: lanes with σu < σv.

        ``C = Σ_k c_k D_k``, with the ``K`` coefficients ``c_k`` of the lane's ``(s, ρ)``
        (:meth:`_coefficients`) and the ``K`` tables ``D_k`` interpolated at its directions
        (:meth:`_table_values`), each in a symbolic loop (over the 16 coefficient nodes and
        over the 8 ψ × Δ nodes of the taps) on detached values, so that the kernel's size
        does not grow with them.  The derivatives are attached to the result to first order: in ``s`` and
        ``ρ`` through the fractions' tangents times ``Σ_k (∂c_k/∂f) D_k``, in γ and ni
        through their tangents times ``Σ_k c_k ∂D_k/∂p`` (:meth:`_tangents`).  The
        directions enter detached."""
        fs, f_s = s_cell
        fr, f_r = self.rho_nodes.cell(rho)
        wi, wo = dr.detach(wi), dr.detach(wo)
        diff = [f for f in (f_s, f_r) if dr.grad_enabled(f)]
        coef, d_coef = self._coefficients(fs, dr.detach(f_s), fr, dr.detach(f_r), bool(diff))
        columns = [col for _, col in self.tangents]
        d, d_cols = self._table_values(wi, wo, swap, columns)

        def dot(a, b):
            out = 0
            for x, y in zip(a, b):
                out = dr.fma(x, y, out)
            return out
        out = type(wi.z)(dot(coef, d))
        if diff:
            out = out + dot(d_coef[0], d) * tangent(f_s) + dot(d_coef[1], d) * tangent(f_r)
        for (p, _), dc in zip(self.tangents, d_cols):
            out = out + dot(coef, dc) * tangent(p)
        return out

    def _coefficients(self, fs, f_s, fr, f_r, derivatives):
        """The ``K`` per-lane coefficients at the fractions ``f_s`` (of row ``fs`` of log s)
        and ``f_r`` (of row ``fr`` of ρ), and for ``derivatives`` their derivatives in
        ``f_s`` and in ``f_r``: a symbolic loop over the 16 nodes of the bicubic, each
        gathering its ``K`` coefficients in packets."""
        t = type(f_s)
        xf = float_array_t(t)
        width = self.width
        chunk = min(width, PACKET)
        rows = self.rho_nodes.rows
        ws, wr = catmull_rom_weights(f_s), catmull_rom_weights(f_r)
        dws, dwr = (catmull_rom_derivatives(f_s), catmull_rom_derivatives(f_r)) if derivatives else ((), ())
        sets = 3 if derivatives else 1

        def body(i, *acc):
            a, b = i >> 2, i & 3
            wa, wb = pick(a, ws), pick(b, wr)
            weights = (wa * wb, pick(a, dws) * wb, wa * pick(b, dwr)) if derivatives else (wa * wb,)
            row = ((fs + a) * rows + (fr + b)) * (width // chunk)
            acc = list(acc)
            for part in range(width // chunk):
                packet = dr.gather(xf, self.coefficients, row + part, shape=(chunk, dr.width(row)))
                for q in range(chunk):
                    for m, w in enumerate(weights):
                        e = m * width + part * chunk + q
                        acc[e] = dr.fma(w, packet[q], acc[e])
            return (i + 1, *acc)
        state = _loop(t, dr.width(f_s), 16, sets * width, body, "ilstd_aniso_coefficients")
        return state[:width], (state[width:2 * width], state[2 * width:])

    def _table_values(self, wi, wo, swap, columns):
        """The ``K`` tables (and the ``K`` values of each Jacobian column in ``columns``)
        interpolated at ``(wi, wo)``: the 48 taps of the 4-D lookup
        (:meth:`_AnisoGrid.taps <ilstd.il._body_aniso._AnisoGrid.taps>`) as a symbolic loop
        over the 4 ψ × 4 Δ nodes, each taking the 3 corners of the (θa, θb) triangle; a tap
        gathers ``K`` adjacent values in packets."""
        t = type(wi.z)
        xf = float_array_t(t)
        width = self.width
        chunk = min(width, PACKET)
        n = self.grid.n_psi
        corners, weights, d_offsets, d_weights = self.grid.delta_taps(wi, wo)
        k, psi_w = self.grid.psi_weights(wi, wo)
        k = dr.select(swap, (k + n // 2) % n, k)
        arrays = [self.values] + list(columns)

        def body(i, *acc):
            j, d = i >> 2, i & 3               # ψ node j and Δ node d; the 3 corners unrolled
            node = (k + (j + n - 1)) % n + pick(d, d_offsets)
            w_node = pick(j, psi_w) * pick(d, d_weights)
            acc = list(acc)
            for corner, w_corner in zip(corners, weights):
                idx, w = corner * n + node, w_node * w_corner
                for m, values in enumerate(arrays):
                    for part in range(width // chunk):
                        packet = dr.gather(xf, values, idx * (width // chunk) + part, shape=(chunk, dr.width(idx)))
                        for q in range(chunk):
                            e = m * width + part * chunk + q
                            acc[e] = dr.fma(w, packet[q], acc[e])
            return (i + 1, *acc)
        state = _loop(t, dr.width(k), 16, len(arrays) * width, body, "ilstd_aniso_taps")
        return state[:width], [state[(m + 1) * width:(m + 2) * width] for m in range(len(columns))]

    def eval(self, wi, wo, sigma_u, sigma_v):
        """``B(i, o)`` at the per-lane ``sigma_u``, ``sigma_v`` (0 unless both directions are
        above the surface); ``wi``, ``wo`` in the frame of the roughness axes."""
        s = dr.sqrt(sigma_u * sigma_v)
        rho = 0.5 * dr.log(sigma_u / sigma_v)
        first, f = self.iso.nodes.cell(s)
        log_r = self.iso.log_ratio(wi, wo, first, catmull_rom_weights(f)) + \
            self.log_correction(wi, wo, (first, f), dr.abs(rho), rho < 0)
        return body_from_ratio(dr.exp(log_r), wi, wo, self.ni)

    def integral(self, model, wi, wo):
        """``B(i, o)`` as a body evaluator of ``model``: its distribution's per-lane σu and
        σv; γ, ni and the masking are the stack's."""
        dist = model.distribution
        return self.eval(wi, wo, dist.sigma_u, dist.sigma_v)


def _loop(t, width, count, n_acc, body, label):
    """``n_acc`` accumulators of type ``t`` (``width`` lanes, from 0) after ``count``
    iterations of ``body(i, *acc) → (i + 1, *acc)``: one symbolic loop."""
    u_t = dr.uint32_array_t(t)
    zero = dr.zeros(t, width)
    state = dr.while_loop((dr.zeros(u_t, width),) + (zero,) * n_acc, lambda i, *acc: i < count, body,
                          label=label)
    return list(state[1:])


def _cell_meets(x0, x1, y0, y1, big, small):
    """True when the cell ``[x0, x1] × [y0, y1]`` of ``(x, y) = (log s, ρ)`` meets the
    rectangle ``x + y ∈ big``, ``x − y ∈ small`` (log σ of the larger and the smaller σ):
    their projections overlap on the four axes x, y, x + y, x − y (separating axes of two
    convex polygons)."""
    eps = 1e-12

    def overlap(a, b):
        return a[0] <= b[1] + eps and b[0] <= a[1] + eps
    rect_x = (0.5 * (big[0] + small[0]), 0.5 * (big[1] + small[1]))
    rect_y = (0.5 * (big[0] - small[1]), 0.5 * (big[1] - small[0]))
    return overlap((x0, x1), rect_x) and overlap((y0, y1), rect_y) and \
        overlap((x0 + y0, x1 + y1), big) and overlap((x0 - y1, x1 - y0), small)


def _packet_width(k: int) -> int:
    """``k`` rounded up to a packet of the gathers: 1, 2, 4, or a multiple of :data:`PACKET`."""
    return next(w for w in (1, 2, 4) if k <= w) if k <= 4 else PACKET * math.ceil(k / PACKET)


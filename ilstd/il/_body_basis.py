"""Body tables at moving uniform parameters from a reduced basis of stored tables.

An optimiser moves σ, γ and ni by small steps, and every step needs the body table
(:class:`~ilstd.il._body_table.BodyTable`) at the new values with its Jacobian.  A full
build integrates the polar rule at every one of the table's ~4.5·10⁵ entries.  But
``log R(θi, θo, φ; σ, γ, ni)`` is smooth in the parameters: near the parameters already
tabulated, it lies (to well under the table's accuracy) in the span of the stored
tables and of their Jacobian columns ``∂ log R/∂p``.  :class:`BodyTableBasis` keeps those
*snapshots* and, for new parameters ``p`` (docs/theory/interfaced-lambertian.md#reduced-basis):

1. evaluates the exact rule, with its forward-mode derivatives, at ``M`` fixed *check
   entries* of the table only: ``r(p) = log R(p)`` and ``∂r/∂p`` there;
2. projects them onto the basis ``U`` (the snapshot vectors, ``A = U`` at the check
   entries) by least squares: ``c = A⁺ r``, ``∂c/∂p = A⁺ ∂r/∂p``;
3. accepts the projection when it reproduces the rule at the check entries:
   ``max |r − A c| ≤ value_tol`` and, for each parameter with AD, the elasticities
   ``e = p ∂r/∂p`` agree in the root mean square,
   ``rms(p (∂r/∂p − A ∂c/∂p)) ≤ jacobian_tol · max(rms(e), 1) + a_p`` (relative where the
   elasticities are large, absolute where they are below 1), with the allowance ``a_p``
   the largest misfit of a stored table's own column ``∂ log R/∂p`` there (the columns are
   interpolated from a coarser grid: a projection need not be better than a build); the
   table is then ``Σ_k c_k U_k`` with the Jacobian columns ``Σ_k (∂c_k/∂p) U_k``;
4. otherwise builds the full table at ``p`` and stores it as a new snapshot (the oldest
   is dropped beyond ``max_snapshots``).

Where a part of ``log R`` is known without the rule, it is taken out of both sides (the
snapshots' vectors and ``r``), and the result is assembled from what was projected:
:class:`AnisoTableBasis` projects only the correction of a 4-D table to its isotropic table,
which depends much less on ni than ``log R`` does, and its tables hold that correction.

The result is a :class:`~ilstd.il._body_table.BodyTable` either way, attached to the AD
graph as a built one is, so a step costs ``M`` entries of the rule instead of all of them
whenever the basis covers it.  Snapshots are taken only in :meth:`table`, which the
owner calls when its parameters change (never during eval).
"""
from __future__ import annotations

import drjit as dr
import numpy as np

from .._numerics.reduced_basis import SnapshotProjection, check_settings, elasticity_misfit
from ..fresnel import fresnel_dielectric
from ._body_aniso import DEFAULT_ANISO_SAMPLES, BodyAnisoTable, iso_parts
from ._body_table import DEFAULT_BUILD_SAMPLES, DEFAULT_TABLE_PHI, DEFAULT_TABLE_THETA, BodyTable

__all__ = ["BodyTableBasis", "AnisoTableBasis", "rule_at_entries", "rules_at_checks", "rules_at", "check_entries_of"]

#: Check entries of the projection, and its acceptance thresholds
#: (docs/accuracy.md#reduced-basis).
DEFAULT_CHECK_ENTRIES = 1024
DEFAULT_VALUE_TOL = 5e-4
DEFAULT_JACOBIAN_TOL = 1e-2
DEFAULT_MAX_SNAPSHOTS = 4
#: The largest θ of the accuracy domain: the check entries are those its lookups read
#: (:func:`check_entries_of`; docs/theory/interfaced-lambertian.md#reduced-basis).
CHECK_THETA_MAX_DEG = 87.0


class BodyTableBasis:
    """Body tables (:class:`~ilstd.il._body_table.BodyTable`) for one masking option and
    rule at any uniform, isotropic (σ, γ, ni), projected onto stored snapshots where they
    reproduce the rule (module docstring), else built.

    **Arguments:** ``gaf``, ``body_samples``, ``n_theta``, ``n_phi``: as for
    :class:`~ilstd.il._body_table.BodyTable`; ``check_entries``: ``M``;
    ``value_tol`` (absolute, in ``log R``), ``jacobian_tol`` (of the elasticities, root
    mean square over the check entries): the acceptance thresholds; ``max_snapshots``: tables
    kept; ``curvature``: the snapshots also hold the change of their Jacobian columns over a
    1 % step in each parameter with AD (:class:`~ilstd.il._body_table.BodyTable`), so that
    the basis spans the second derivatives and reaches further steps.
    """

    def __init__(self, gaf="smith", body_samples=DEFAULT_BUILD_SAMPLES, n_theta=DEFAULT_TABLE_THETA,
                 n_phi=DEFAULT_TABLE_PHI, *, check_entries=DEFAULT_CHECK_ENTRIES,
                 value_tol=DEFAULT_VALUE_TOL, jacobian_tol=DEFAULT_JACOBIAN_TOL,
                 max_snapshots=DEFAULT_MAX_SNAPSHOTS, curvature=False):
        check_settings("BodyTableBasis", "check_entries", check_entries, value_tol, jacobian_tol,
                       max_snapshots)
        self.gaf, self.body_samples = gaf, body_samples
        self.n_theta, self.n_phi = int(n_theta), int(n_phi)
        self.check_entries = int(check_entries)
        self.value_tol, self.jacobian_tol = float(value_tol), float(jacobian_tol)
        self.max_snapshots = int(max_snapshots)
        self.curvature = bool(curvature)
        self.snapshots: list[BodyTable] = []
        self.projected = 0            #: tables returned by projection
        self.built = 0                #: tables built in full
        self._last = None             # the table last returned (re-attached when unchanged)
        self._check = None            # (entry indices, wi, wo) of the check entries
        self._projection = None       # SnapshotProjection onto the snapshots
        self._misfits = []            # per snapshot: {parameter: misfit of its column at the checks}
        self._vectors = []            # per snapshot: its vectors of the projection

    # ------------------------------------------------------------------ public
    def table(self, *params, exact=None) -> BodyTable:
        """The body table at ``params`` = ``(sigma, gamma, ni)`` (single opaque values; any
        may carry AD): a stored snapshot re-attached, a projection onto the snapshots, or a
        new snapshot.  ``exact``: the rule's ``(r, {k: ∂r/∂p_k})`` at the check entries,
        where the caller evaluated it (:func:`rules_at_checks`)."""
        stored = self._stored(params)
        if stored is not None:
            self._last = self._rebind(stored, params)
            return self._last
        projected = self._project(list(params), exact) if self.snapshots else None
        if projected is not None:
            self.projected += 1
            self._last = projected
        else:
            self._last = self._snapshot(list(params))
        return self._last

    def projects(self, *params) -> bool:
        """True when :meth:`table` would evaluate the rule at the check entries for
        ``params`` (it has snapshots and none to re-attach)."""
        return bool(self.snapshots) and self._stored(params) is None

    # ------------------------------------------------------------------ internals
    def _stored(self, params):
        """The stored table that can be re-attached to ``params``, or None."""
        return next((t for t in [self._last] + self.snapshots[::-1] if t is not None and t.can_rebind(*params)),
                    None)

    def _rebind(self, stored, params):
        """``stored`` re-attached to (new AD variables of) the same ``params``."""
        return stored.rebind(*params)

    def _build(self, params):
        """A new table at ``params``, built in full."""
        return BodyTable(*params, self.gaf, self.body_samples, self.n_theta, self.n_phi,
                         curvature=self.curvature)

    def _assemble(self, template, base, cols, params):
        """The table at ``params`` from a projected half table and its Jacobian columns (in
        the space of :meth:`_snapshot_vectors`)."""
        return BodyTable.assembled(template, base, cols, params)

    def _snapshot(self, params):
        table = self._build(params)
        self.built += 1
        self.snapshots = (self.snapshots + [table])[-self.max_snapshots:]
        self._misfits = (self._misfits + [self._column_misfits(table, params)])[-self.max_snapshots:]
        self._vectors = (self._vectors + [self._snapshot_vectors(table, params)])[-self.max_snapshots:]
        self._set_basis()
        return table

    def _snapshot_vectors(self, table, params):
        """The vectors a new snapshot adds to the projection: its half table, its Jacobian
        columns and their changes (``curvature``)."""
        return [table._base] + list(table._cols.values()) + list(table._curvature)

    def _known(self, params, diff):
        """A part of ``log R`` at ``params`` that is known without the rule and is taken out
        of the projection, as ``(value, {k: ∂/∂p_k})`` at the check entries, or None (here:
        nothing)."""
        return None

    def _checks(self, table):
        """``(indices, wi, wo)`` of the check entries (chosen once, at random over the half
        table)."""
        if self._check is None:
            self._check = check_entries_of(table.grid, type(table._base), self.check_entries)
        return self._check

    def _column_misfits(self, table, params):
        """``{k: rms(p_k (col_k − ∂r/∂p_k))}`` at the check entries: how far a built table's
        Jacobian columns are from the rule's derivatives (the projection's allowance)."""
        diff = [k for k, p in enumerate(params) if dr.grad_enabled(p) and k in table._cols]
        if not diff:
            return {}
        idx = self._checks(table)[0]
        _, jac = self._rule_at_checks(table, params, diff)
        t = type(table._base)
        return {k: elasticity_misfit(np.asarray(dr.gather(t, table._cols[k], idx), np.float64), jac[k],
                                     float(dr.detach(params[k])[0])) for k in diff}

    def _set_basis(self):
        """The projection onto every snapshot's vectors, checked at the check entries
        (chosen once, at random over the half table)."""
        self._checks(self.snapshots[0])
        self._projection = SnapshotProjection([v for vs in self._vectors for v in vs], self._check[0])

    def _project(self, params, exact=None):
        """The projected table at ``params``, or None where the check fails."""
        template = self.snapshots[-1]
        diff = [k for k, p in enumerate(params) if dr.grad_enabled(p)]
        r, jac = self._rule_at_checks(template, params, diff) if exact is None else exact
        known = self._known(params, diff)
        if known is not None:
            r = r - np.asarray(known[0], np.float64)
            jac = {k: jac[k] - np.asarray(known[1][k], np.float64) for k in diff}
        allowance = {k: max(m.get(k, 0.0) for m in self._misfits) for k in diff}
        found = self._projection.coefficients(r, jac, {k: float(dr.detach(params[k])[0]) for k in diff},
                                              self.value_tol, self.jacobian_tol, allowance)
        if found is None:
            return None
        c, dcs = found
        combine = self._projection.combine
        return self._assemble(template, combine(c), {k: combine(dc) for k, dc in dcs.items()}, params)

    def _rule_at_checks(self, template, params, diff):
        """``log R`` of the polar rule at the check entries and its derivatives in the
        parameters ``diff`` (:func:`rule_at_entries`)."""
        _, wi, wo = self._check
        return rule_at_entries(self.gaf, self.body_samples, template.rule, wi, wo, params, diff,
                               model_of=template._model_of)


class AnisoTableBasis(BodyTableBasis):
    """Anisotropic body tables (:class:`~ilstd.il._body_aniso.BodyAnisoTable`) at any uniform
    (σu, σv, γ, ni), projected onto stored snapshots where they reproduce the rule at check
    entries of the 4-D half table (module docstring), else built; the isotropic table each
    refers to comes from a :class:`BodyTableBasis` of its own.

    **Arguments:** ``gaf``; ``body_samples``: the 4-D table's rule (default
    :data:`~ilstd.il._body_aniso.DEFAULT_ANISO_SAMPLES`); ``iso_theta``, ``iso_phi``: the
    isotropic table's grid; ``grid``: other keyword arguments of the 4-D tables (``n_theta``,
    ``n_delta``, ``n_psi``); ``iso_samples``: the isotropic tables' rule; ``iso_of``: where
    the caller owns the isotropic tables, a function of ``params`` that returns the one to
    use (the basis then keeps none of its own); the others as for :class:`BodyTableBasis`
    (``curvature``: the 4-D tables' columns are changed by a 1 % step in γ, where their
    isotropic tables hold their own such changes).
    """

    def __init__(self, gaf="smith", body_samples=None, iso_theta=DEFAULT_TABLE_THETA,
                 iso_phi=DEFAULT_TABLE_PHI, *, grid=None, iso_samples=DEFAULT_BUILD_SAMPLES, iso_of=None,
                 **kw):
        super().__init__(gaf, body_samples or DEFAULT_ANISO_SAMPLES, iso_theta, iso_phi, **kw)
        self.grid = dict(grid or {})
        self.iso = BodyTableBasis(gaf, iso_samples, iso_theta, iso_phi, **kw) if iso_of is None else None
        self._iso_of = iso_of

    def _iso_table(self, params):
        if self._iso_of is not None:
            return self._iso_of(params)
        return self.iso.table(BodyAnisoTable.mean_sigma(params), params[2], params[3])

    def _rebind(self, stored, params):
        if self._iso_of is not None:
            return stored.rebind(*params, iso=self._iso_of(params))
        return stored.rebind(*params)

    def _build(self, params):
        return BodyAnisoTable(*params, gaf=self.gaf, body_samples=self.body_samples, iso_theta=self.n_theta,
                              iso_phi=self.n_phi, iso=self._iso_table(params),
                              curvature=(2,) if self.curvature else (), **self.grid)

    def _assemble(self, template, base, cols, params):
        """The table from its projected correction and the correction's columns."""
        return BodyAnisoTable.assembled(template, base, cols, params, self._iso_table(params))

    def _snapshot_vectors(self, table, params):
        """The snapshot's correction to its isotropic table, ``log R − log R_iso`` at its half
        nodes, and that of its Jacobian columns: the projection then reproduces only the
        correction, whose dependence on γ and ni is much weaker than that of ``log R``
        (docs/theory/interfaced-lambertian.md#reduced-basis)."""
        value, cols = table.correction(list(table._cols))
        return [value] + list(cols.values()) + list(table._curvature)

    def _known(self, params, diff):
        """The isotropic table at ``params`` and its Jacobian columns."""
        iso, sigmas = self._iso_table(params), [float(dr.detach(p)[0]) for p in params[:2]]
        return iso_parts(iso, sigmas, *self._check[1:], diff)


def rules_at_checks(bases, params):
    """The rule at the check entries of each basis in ``bases`` (one kind, grid, rule and
    masking) at its ``params`` ([σ, γ, ni], or [σu, σv, γ, ni]), as ``(r, {k: ∂r/∂p_k})``
    for :meth:`BodyTableBasis.table`'s ``exact``: one wide evaluation, the parameters that
    differ between the bases per lane (a stack's slices or nodes)."""
    if not bases:
        return []
    first = bases[0]
    _, wi, wo = first._check
    template = first.snapshots[-1]
    return rules_at(first.gaf, first.body_samples, template.rule, wi, wo, params, template._model_of)


def rules_at(gaf, body_samples, rule, wi, wo, params, model_of):
    """:func:`rule_at_entries` at the entries ``(wi, wo)`` for each parameter list in
    ``params`` (the derivatives in those of the first that carry AD), as one wide evaluation
    with the parameters that differ per lane: ``[(r, {k: ∂r/∂p_k})]`` (``model_of``: as for
    :func:`rule_at_entries`)."""
    t = type(wi.z)
    m = dr.width(wi.z)
    diff = [k for k, p in enumerate(params[0]) if dr.grad_enabled(p)]
    lanes = []
    for k in range(len(params[0])):
        values = [float(dr.detach(ps[k])[0]) for ps in params]
        lanes.append(params[0][k] if len(set(values)) == 1 else t(np.repeat(np.asarray(values), m)))
    idx = dr.arange(dr.uint32_array_t(t), m * len(params)) % m
    r, jac = rule_at_entries(gaf, body_samples, rule, dr.gather(type(wi), wi, idx), dr.gather(type(wo), wo, idx),
                             lanes, diff, model_of=model_of)
    return [(r[i * m:(i + 1) * m], {k: jac[k][i * m:(i + 1) * m] for k in diff}) for i in range(len(params))]


def check_entries_of(grid, t, n_check):
    """``(indices, wi, wo)`` of ``n_check`` entries of the half table of ``grid`` (array type
    ``t``), drawn once at random with a fixed seed among the entries that a lookup with both
    θ ≤ :data:`CHECK_THETA_MAX_DEG` reads: both θ at most the first θ node at or beyond it
    (the lookups are linear in θ between nodes; the nodes beyond it, dense near grazing,
    serve only θ above that node)."""
    wi, wo = grid.nodes(t)[:2]
    theta = np.degrees(np.arccos(np.clip(np.minimum(np.asarray(wi.z, np.float64), np.asarray(wo.z, np.float64)),
                                         -1, 1)))
    nodes = np.unique(np.round(theta, 4))
    cover = nodes[nodes >= CHECK_THETA_MAX_DEG - 1e-3]
    inside = np.flatnonzero(theta <= (cover[0] if cover.size else nodes[-1]) + 1e-3)
    m = min(n_check, inside.size)
    idx = np.sort(np.random.default_rng(0x1757D).choice(inside, m, replace=False))
    ui = dr.uint32_array_t(t)(np.asarray(idx, np.uint32))
    return ui, dr.gather(type(wi), wi, ui), dr.gather(type(wo), wo, ui)


def rule_at_entries(gaf, body_samples, rule, wi, wo, params, diff, model_of=None):
    """``log R`` of the polar rule ``rule`` at the table entries ``(wi, wo)`` for ``params``
    = [σ, γ, ni] and its derivatives in the parameters ``diff`` (forward mode), as float64
    NumPy arrays; the rule evaluates its nodes as one wide array (one kernel per pass).
    ``model_of(params)``: the model of other parameters (ni last), e.g. an anisotropic STD's."""
    from ..distributions import STD
    from ._model import InterfacedLambertian
    t = type(wi.z)
    ps = [t(dr.detach(p)) for p in params]
    dr.make_opaque(*ps)
    for k in diff:
        dr.enable_grad(ps[k])
    if model_of is not None:
        model = model_of(ps)
    else:
        model = InterfacedLambertian(STD(ps[0], ps[1], validate=False), ps[2], 1.0, gaf=gaf,
                                     body_samples=body_samples, body=rule, validate=False)
    trans = (1 - fresnel_dielectric(wi.z, ps[-1])) * (1 - fresnel_dielectric(wo.z, ps[-1]))
    log_r = dr.log(dr.maximum(model.body_integral(wi, wo) / trans, 1e-30))
    value = np.asarray(dr.detach(log_r), np.float64)
    jac = {}
    for k in diff:
        dr.forward_from(ps[k], flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        g = np.asarray(dr.grad(log_r), np.float64)
        dr.clear_grad(log_r)
        jac[k] = np.where(np.isfinite(g), g, 0.0)
    return value, jac

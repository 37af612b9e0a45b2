"""Body term of the IL model for a uniform anisotropic σu, σv with a per-lane (textured) γ.

Split the log ratio ``log R = log(B/(T_i T_o))`` (Ribardière et al. 2017, MAM, Eq. 1 and 4;
docs/theory/interfaced-lambertian.md#anisotropic-gamma-stack) as in the uniform anisotropic
table (:class:`~ilstd.il._body_aniso.BodyAnisoTable`), at the mean roughness
``σ̄ = √(σu σv)``:

    log R(γ) = log R_iso(σ̄, γ) + C(γ; θa, θb, Δ, ψ).

* **The isotropic part** is a γ stack (:class:`~ilstd.il._body_stack.BodyGammaStack`) at
  ``σ̄`` over the texture's γ range: slices at nodes ``γ_k`` equally spaced in
  ``u = log(γ − 3/2)`` and a Catmull-Rom cubic in ``u`` through the four nearest.
* **The correction** at each node is the ``C_k`` of a 4-D anisotropic table at
  ``(σu, σv, γ_k, ni)`` built on the stack's slice ``k``, and is interpolated per lane by the
  same cubic: ``C(γ) = Σ_{j=−1..2} c_j(f) C_{k+j}``.  ``C`` changes with γ by up to 0.3 in
  ``log R`` between γ = 2 and 4; the cubic at the γ stack's spacing follows it
  (docs/accuracy.md#anisotropic-gamma-stack).
* **Layout.**  The tables are stored interleaved entry-major (``values[e · K + k]``), so that
  the four γ nodes of a lookup tap are adjacent in memory.
* **Derivatives.**  In the per-lane γ through the weights ``c_j`` (as the γ stack); in σu,
  σv and ni through each table's and slice's attached Jacobian columns.
* **Steps.**  Each node has an :class:`~ilstd.il._body_basis.AnisoTableBasis`: new values of
  σu, σv or ni (:meth:`update`; an optimiser step) re-attach, project or build each 4-D table
  as for the uniform anisotropic table, on the γ stack's moved slices.
* Exactly reciprocal (every table is, and the weights depend on γ alone); a γ outside the
  range takes the value at the nearest end.
"""
from __future__ import annotations

import drjit as dr

from .._numerics.arrays import interleaved
from ._body_aniso import DEFAULT_ANISO_SAMPLES, BodyAnisoTable
from ._body_basis import AnisoTableBasis
from ._body_stack import DEFAULT_LOG_GAMMA_STEP, STACK_JACOBIAN_TOL, STACK_SNAPSHOTS, BodyGammaStack
from ._body_table import DEFAULT_BUILD_SAMPLES, DEFAULT_TABLE_PHI, DEFAULT_TABLE_THETA, body_from_ratio

__all__ = ["BodyAnisoGammaStack"]


class BodyAnisoGammaStack:
    """``B(i, o)`` for a uniform anisotropic σu, σv and ni with a per-lane γ in
    ``[gamma_min, gamma_max]`` (module docstring).

    **Arguments:** ``gamma_min``, ``gamma_max`` (Python floats, ``3/2 < min ≤ max``);
    ``sigma_u``, ``sigma_v``, ``ni``: single (opaque) values, may carry AD; ``gaf``;
    ``body_samples``: the 4-D tables' rule; ``iso_samples``, ``iso_theta``, ``iso_phi``: the
    γ stack's rule and grid; ``step``: its node spacing in log(γ − 3/2); ``grid``: other
    keyword arguments of the 4-D tables (``n_theta``, ``n_delta``, ``n_psi``, ``warp``).
    """

    def __init__(self, gamma_min: float, gamma_max: float, sigma_u, sigma_v, ni, gaf="smith",
                 body_samples=DEFAULT_ANISO_SAMPLES, iso_samples=DEFAULT_BUILD_SAMPLES,
                 iso_theta=DEFAULT_TABLE_THETA, iso_phi=DEFAULT_TABLE_PHI, step=DEFAULT_LOG_GAMMA_STEP, **grid):
        self.gaf = gaf
        self.iso = BodyGammaStack(gamma_min, gamma_max, BodyAnisoTable.mean_sigma([sigma_u, sigma_v]), ni, gaf,
                                  iso_samples, iso_theta, iso_phi, step)
        self.range = self.iso.range
        self._bases = [AnisoTableBasis(gaf, body_samples, iso_theta, iso_phi, grid=grid,
                                       iso_of=lambda params, k=k: self.iso.slices[k],
                                       max_snapshots=STACK_SNAPSHOTS, jacobian_tol=STACK_JACOBIAN_TOL)
                       for k in range(self.iso.n_slices)]
        self._set_tables(sigma_u, sigma_v, ni)

    @property
    def n_slices(self) -> int:
        """Number of γ nodes (4-D tables)."""
        return self.iso.n_slices

    @property
    def built(self) -> int:
        """4-D tables built in full and stored, over all updates."""
        return sum(len(b.snapshots) for b in self._bases)

    def covers(self, lo, hi) -> bool:
        """True when the stack's γ range contains ``[lo, hi]``."""
        return self.iso.covers(lo, hi)

    def _set_tables(self, sigma_u, sigma_v, ni):
        """The 4-D tables on the γ stack's current slices, interleaved."""
        gammas = [dr.opaque(type(ni), g) for g in self.iso.node_values()]
        self.tables = [basis.table(sigma_u, sigma_v, g, ni) for basis, g in zip(self._bases, gammas)]
        for table in self.tables[1:]:
            table._nodes = self.tables[0]._nodes      # every table has the same nodes: keep one copy
        self.grid = self.tables[0].grid
        self.ni = ni
        self.values = interleaved([tb.values for tb in self.tables])
        dr.make_opaque(self.values)

    def update(self, sigma_u, sigma_v, ni):
        """The tables at new uniform σu, σv and ni (single opaque values, may carry AD): the
        γ stack's slices and every 4-D table re-attached, projected onto its stored tables, or
        built (module docstring)."""
        self.iso.update(BodyAnisoTable.mean_sigma([sigma_u, sigma_v]), ni)
        self._set_tables(sigma_u, sigma_v, ni)
        return self

    def log_correction(self, wi, wo, first, weights):
        """``C`` at ``(wi, wo)`` by the cubic through the tables ``first … first + 3``."""
        t, k = type(wi.z), len(self.tables)
        res = 0
        for idx, w in self.grid.taps(wi, wo):
            base = idx * k + first
            acc = 0
            for j, c in enumerate(weights):
                acc = dr.fma(c, dr.gather(t, self.values, base + j), acc)
            res = dr.fma(w, acc, res)
        return res

    def eval(self, wi, wo, gamma):
        """``B(i, o)`` at the per-lane ``gamma`` (0 unless both directions are above the
        surface); ``wi``, ``wo`` in the frame of the roughness axes (x along σu)."""
        first, weights = self.iso.nodes.weights(gamma)
        log_r = self.iso.log_ratio(wi, wo, first, weights) + self.log_correction(wi, wo, first, weights)
        return body_from_ratio(dr.exp(log_r), wi, wo, self.ni)

    def integral(self, model, wi, wo):
        """``B(i, o)`` as a body evaluator of ``model``: its distribution's per-lane γ; σu,
        σv, ni and the masking are the stack's."""
        return self.eval(wi, wo, model.distribution.gamma)

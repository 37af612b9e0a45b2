"""Body term of the IL model for a per-lane (textured) σ or γ, the others uniform.

The body integral ``B(i, o; σ, γ, ni)`` (Ribardière et al. 2017, MAM, Eq. 1 and 4;
docs/theory/interfaced-lambertian.md#macro-brdf) is smooth in ``u = log σ``.  A
:class:`BodySigmaStack` holds :class:`~ilstd.il._body_table.BodyTable` slices of
``log R = log(B/(T_i T_o))`` at σ nodes equally spaced in ``u`` (spacing
:data:`DEFAULT_LOG_SIGMA_STEP`) over a σ range, and interpolates per lane: the table
interpolation in ``(θi, θo, φ)`` (:meth:`_Grid.interp
<ilstd.il._body_table._Grid.interp>`, the same weights for every slice) and a Catmull-Rom
cubic in ``u`` through the four nearest slices (docs/theory/interfaced-lambertian.md#sigma-stack):

    log R(u) = Σ_{j=−1..2} c_j(f) log R_{k+j},  u = u_0 + (k + f) h,
    c_{−1} = (−f + 2f² − f³)/2,  c_0 = (2 − 5f² + 3f³)/2,
    c_1 = (f + 4f² − 3f³)/2,     c_2 = (−f² + f³)/2.

* Differentiable in the per-lane σ (through the weights ``c_j``, whose derivative is that
  of the interpolant) and, through each slice's Jacobian columns, in γ and ni.
* Exactly reciprocal (each slice is), and a σ outside the stack's range takes the value
  at the nearest end of the range.
* The σ nodes are plain numbers, so a σ texture that changes within the range needs no
  rebuild.  Each slice has its own :class:`~ilstd.il._body_basis.BodyTableBasis`: new
  values of γ or ni (:meth:`update`; an optimiser step) re-attach a slice when they are
  unchanged, project it onto that slice's stored tables and their Jacobian columns where
  that reproduces the rule at the check entries, and build it otherwise
  (docs/theory/interfaced-lambertian.md#reduced-basis).

:class:`BodyGammaStack` is the same over a per-lane γ at uniform σ and ni, with nodes
equally spaced in ``u = log(γ − 3/2)`` (spacing :data:`DEFAULT_LOG_GAMMA_STEP`), in which
``log R`` is as smooth as in ``log σ`` (docs/accuracy.md#gamma-stack).
"""
from __future__ import annotations

import drjit as dr

from .._numerics.interpolation import LogNodes
from ._body_basis import BodyTableBasis, rules_at_checks
from ._body_table import DEFAULT_BUILD_SAMPLES, DEFAULT_TABLE_PHI, DEFAULT_TABLE_THETA, body_from_ratio

__all__ = ["BodySigmaStack", "BodyGammaStack", "DEFAULT_LOG_SIGMA_STEP", "DEFAULT_LOG_GAMMA_STEP"]

#: Spacing of the σ nodes in log σ (docs/accuracy.md#sigma-stack).
DEFAULT_LOG_SIGMA_STEP = 0.25
#: Spacing of the γ nodes in log(γ − 3/2) (docs/accuracy.md#gamma-stack).
DEFAULT_LOG_GAMMA_STEP = 0.4
#: Stored tables per slice (the projection basis of a slice's steps in the uniform
#: parameters), and the elasticity threshold of its projections: half the uniform table's,
#: so that a projected slice's derivatives stay within 1 % per lane, not only in the mean
#: (docs/accuracy.md#reduced-basis).
STACK_SNAPSHOTS = 2
STACK_JACOBIAN_TOL = 5e-3


class _BodyStack:
    """Slices of the body table at the nodes of one parameter, interpolated per lane
    (the module docstring); subclasses say which parameter."""

    _name = ""            # "sigma" or "gamma": the per-lane parameter
    _offset = 0.0         # the nodes are equally spaced in log(x − offset)

    def __init__(self, lo, hi, other, ni, gaf, body_samples, n_theta, n_phi, step):
        try:
            self.nodes = LogNodes.covering(float(lo), float(hi), step, self._offset)
        except ValueError as e:
            raise ValueError(f"{type(self).__name__}: {e}") from None
        self.range = (float(lo), float(hi))
        self._bases = [BodyTableBasis(gaf, body_samples, n_theta, n_phi, max_snapshots=STACK_SNAPSHOTS,
                                      jacobian_tol=STACK_JACOBIAN_TOL, curvature=True)
                       for _ in range(self.nodes.n)]
        self.update(other, ni)
        self.grid = self.slices[0].grid

    @staticmethod
    def _slice_params(x, other):
        """``(σ, γ)`` of the slice at node value ``x``, ``other`` the uniform parameter."""
        raise NotImplementedError

    @property
    def n_slices(self) -> int:
        """Number of slices."""
        return self.nodes.n

    def node_values(self) -> list[float]:
        """The per-lane parameter's value at each slice."""
        return self.nodes.values()

    def _stack(self):
        values = dr.concat([s.values for s in self.slices]) if len(self.slices) > 1 else \
            self.slices[0].values
        dr.make_opaque(values)
        return values

    def covers(self, lo, hi) -> bool:
        """True when the stack's range contains ``[lo, hi]``."""
        r_lo, r_hi = self.range
        return r_lo <= lo and hi <= r_hi

    def can_rebind(self, lo, hi, other, ni) -> bool:
        """True when the stack covers ``[lo, hi]`` and every slice can be re-attached to
        the uniform parameter ``other`` and ``ni`` (:meth:`BodyTable.can_rebind`)."""
        if not self.covers(lo, hi):
            return False
        return all(s.can_rebind(*self._slice_params(x, other), ni)
                   for s, x in zip(self.slices, self._opaque_nodes(type(other))))

    @property
    def projected(self) -> int:
        """Slices taken by projection (not built) so far, over all updates."""
        return sum(b.projected for b in self._bases)

    @property
    def built(self) -> int:
        """Tables built in full and stored (at most :data:`STACK_SNAPSHOTS` per slice)."""
        return sum(len(b.snapshots) for b in self._bases)

    def _opaque_nodes(self, t):
        return [dr.opaque(t, x) for x in self.node_values()]

    def update(self, other, ni):
        """The slices at the uniform parameter ``other`` and ``ni`` (single opaque values,
        may carry AD): each re-attached, projected or built by its
        :class:`~ilstd.il._body_basis.BodyTableBasis` (module docstring)."""
        t = type(other)
        params = [list(self._slice_params(x, other)) + [ni] for x in self._opaque_nodes(t)]
        # the slices that project evaluate the rule at their check entries together
        moving = [i for i, (basis, ps) in enumerate(zip(self._bases, params)) if basis.projects(*ps)]
        exact = dict(zip(moving, rules_at_checks([self._bases[i] for i in moving], [params[i] for i in moving])))
        self.slices = [basis.table(*ps, exact=exact.get(i)) for i, (basis, ps) in enumerate(zip(self._bases, params))]
        self.ni = ni
        self.values = self._stack()
        return self

    def rebind(self, other, ni):
        """Re-attach the slices to (new AD variables of) the same uniform parameter and ni
        (:meth:`can_rebind`)."""
        return self.update(other, ni)

    def eval(self, wi, wo, x):
        """``B(i, o)`` at the per-lane parameter ``x`` (0 unless both directions are above
        the surface)."""
        log_r = self.log_ratio(wi, wo, *self.nodes.weights(x))
        return body_from_ratio(dr.exp(log_r), wi, wo, self.ni)

    def log_ratio(self, wi, wo, first, weights):
        """``log R`` at ``(wi, wo)`` by the cubic through the slices ``first … first + 3``
        with ``weights`` (:meth:`LogNodes.weights <ilstd._numerics.interpolation.LogNodes.weights>`
        of the per-lane parameter)."""
        size = self.grid.n_theta * self.grid.n_theta * self.grid.n_phi
        return self.grid.interp_stack(self.values, wi, wo, first * size, size, weights)

    def integral(self, model, wi, wo):
        """``B(i, o)`` as a body evaluator of ``model``: its distribution's per-lane
        parameter; the uniform one, ni and the masking are the stack's."""
        dist = model.distribution
        return self.eval(wi, wo, dist.sigma_u if self._name == "sigma" else dist.gamma)


class BodySigmaStack(_BodyStack):
    """``B(i, o)`` for a per-lane isotropic σ in ``[sigma_min, sigma_max]`` at one
    uniform γ and ni (module docstring).

    **Arguments:** ``sigma_min``, ``sigma_max`` (Python floats, ``0 < min ≤ max``): the
    range the slices cover; ``gamma``, ``ni``: single (opaque) values, may carry AD;
    ``gaf``, ``body_samples``, ``n_theta``, ``n_phi``: as for
    :class:`~ilstd.il._body_table.BodyTable`; ``step``: the node spacing in log σ.
    """

    _name = "sigma"

    def __init__(self, sigma_min: float, sigma_max: float, gamma, ni, gaf="smith",
                 body_samples=DEFAULT_BUILD_SAMPLES, n_theta=DEFAULT_TABLE_THETA,
                 n_phi=DEFAULT_TABLE_PHI, step=DEFAULT_LOG_SIGMA_STEP):
        super().__init__(sigma_min, sigma_max, gamma, ni, gaf, body_samples, n_theta, n_phi, step)

    @staticmethod
    def _slice_params(x, other):
        return x, other


class BodyGammaStack(_BodyStack):
    """``B(i, o)`` for a per-lane γ in ``[gamma_min, gamma_max]`` at one uniform,
    isotropic σ and ni (module docstring).

    **Arguments:** ``gamma_min``, ``gamma_max`` (Python floats, ``3/2 < min ≤ max``);
    ``sigma``, ``ni``: single (opaque) values, may carry AD; the others as for
    :class:`BodySigmaStack`, ``step`` in log(γ − 3/2).
    """

    _name = "gamma"
    _offset = 1.5

    def __init__(self, gamma_min: float, gamma_max: float, sigma, ni, gaf="smith",
                 body_samples=DEFAULT_BUILD_SAMPLES, n_theta=DEFAULT_TABLE_THETA,
                 n_phi=DEFAULT_TABLE_PHI, step=DEFAULT_LOG_GAMMA_STEP):
        super().__init__(gamma_min, gamma_max, sigma, ni, gaf, body_samples, n_theta, n_phi, step)

    @staticmethod
    def _slice_params(x, other):
        return other, x

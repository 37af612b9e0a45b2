"""Body term of the IL model for a per-lane (textured) σ at uniform γ and ni.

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
  rebuild; a change of γ or ni rebuilds the slices (or re-attaches them when the values
  are unchanged, :meth:`can_rebind`).
"""
from __future__ import annotations

import drjit as dr

from .._numerics.interpolation import LogSigmaNodes
from ..fresnel import fresnel_dielectric
from ._body_table import DEFAULT_BUILD_SAMPLES, DEFAULT_TABLE_PHI, DEFAULT_TABLE_THETA, BodyTable

__all__ = ["BodySigmaStack", "DEFAULT_LOG_SIGMA_STEP"]

#: Spacing of the σ nodes in log σ (docs/accuracy.md#sigma-stack).
DEFAULT_LOG_SIGMA_STEP = 0.25


class BodySigmaStack:
    """``B(i, o)`` for a per-lane isotropic σ in ``[sigma_min, sigma_max]`` at one
    uniform γ and ni (module docstring).

    **Arguments:** ``sigma_min``, ``sigma_max`` (Python floats, ``0 < min ≤ max``): the
    range the slices cover; ``gamma``, ``ni``: single (opaque) values, may carry AD;
    ``gaf``, ``body_samples``, ``n_theta``, ``n_phi``: as for
    :class:`~ilstd.il._body_table.BodyTable`; ``step``: the node spacing in log σ.
    """

    def __init__(self, sigma_min: float, sigma_max: float, gamma, ni, gaf="smith",
                 body_samples=DEFAULT_BUILD_SAMPLES, n_theta=DEFAULT_TABLE_THETA,
                 n_phi=DEFAULT_TABLE_PHI, step=DEFAULT_LOG_SIGMA_STEP):
        try:
            self.nodes = LogSigmaNodes.covering(float(sigma_min), float(sigma_max), step)
        except ValueError as e:
            raise ValueError(f"BodySigmaStack: {e}") from None
        self.sigma_range = (float(sigma_min), float(sigma_max))
        t = type(gamma)
        self.slices = [BodyTable(dr.opaque(t, s), gamma, ni, gaf, body_samples, n_theta, n_phi)
                       for s in self.nodes.sigmas()]
        self.grid = self.slices[0].grid
        self.ni = ni
        self.values = self._stack()

    @property
    def n_sigma(self) -> int:
        """Number of slices."""
        return self.nodes.n

    def sigma_nodes(self) -> list[float]:
        """The σ of each slice."""
        return self.nodes.sigmas()

    def _stack(self):
        values = dr.concat([s.values for s in self.slices]) if len(self.slices) > 1 else \
            self.slices[0].values
        dr.make_opaque(values)
        return values

    def can_rebind(self, sigma_min, sigma_max, gamma, ni) -> bool:
        """True when the stack covers ``[sigma_min, sigma_max]`` and every slice can be
        re-attached to ``gamma`` and ``ni`` (:meth:`BodyTable.can_rebind`)."""
        lo, hi = self.sigma_range
        if not (lo <= sigma_min and sigma_max <= hi):
            return False
        return all(s.can_rebind(s_sigma, gamma, ni)
                   for s, s_sigma in zip(self.slices, self._slice_sigmas(type(gamma))))

    def _slice_sigmas(self, t):
        return [dr.opaque(t, s) for s in self.sigma_nodes()]

    def rebind(self, gamma, ni):
        """Re-attach the slices to (new AD variables of) the same γ and ni."""
        for s, s_sigma in zip(self.slices, self._slice_sigmas(type(gamma))):
            s.rebind(s_sigma, gamma, ni)
        self.ni = ni
        self.values = self._stack()
        return self

    def eval(self, wi, wo, sigma):
        """``B(i, o)`` at the per-lane ``sigma`` (0 unless both directions are above the
        surface)."""
        first, weights = self.nodes.weights(sigma)
        size = self.grid.n_theta * self.grid.n_theta * self.grid.n_phi
        log_r = self.grid.interp_stack(self.values, wi, wo, first * size, size, weights)
        ci, co = wi.z, wo.z
        trans = (1 - fresnel_dielectric(dr.maximum(ci, 0), self.ni)) * \
            (1 - fresnel_dielectric(dr.maximum(co, 0), self.ni))
        return dr.select((ci > 0) & (co > 0), dr.exp(log_r) * trans, 0)

    def integral(self, model, wi, wo):
        """``B(i, o)`` as a body evaluator of ``model``: its distribution's per-lane σ;
        γ, ni and the masking are the stack's."""
        return self.eval(wi, wo, model.distribution.sigma_u)

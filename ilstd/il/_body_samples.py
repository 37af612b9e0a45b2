"""The body term at a fixed set of directions for moving parameters (fitting).

A fit evaluates ``B(i, o; σ, γ, ni)`` (Ribardière et al. 2017, MAM, Eq. 1 and 4) with its
derivatives at the same ``N`` sample directions for every iterate.  With ``N`` in the tens of
thousands, the 480-node polar rule at every sample dominates the fit.
:class:`BodySampleBasis` does for these ``N`` values what
:class:`~ilstd.il._body_basis.BodyTableBasis` does for a table
(docs/theory/interfaced-lambertian.md#reduced-basis). It keeps snapshots, each being
``log B`` at all samples together with its Jacobian columns. At new parameters it evaluates the
rule only at ``M`` check samples and projects onto the snapshots by least squares
(:class:`~ilstd._numerics.reduced_basis.SnapshotProjection`). Where the projection
reproduces the rule there, it is used at all ``N``. Otherwise the rule runs at all ``N`` and
the result is stored as a new snapshot.

:meth:`BodySampleBasis.at` is called once per iterate, by the fit, and returns a body
evaluator of the model (``integral(model, wi, wo)``) for those directions and parameters.
It is attached to the AD graph as ``log B + Σ_p ∂ log B/∂p (p − detach p)``.
"""
from __future__ import annotations

import drjit as dr
import numpy as np

from .._numerics.arrays import tangent
from .._numerics.reduced_basis import SnapshotProjection, check_settings
from ._body_basis import DEFAULT_CHECK_ENTRIES, DEFAULT_JACOBIAN_TOL, DEFAULT_MAX_SNAPSHOTS, DEFAULT_VALUE_TOL
from ._body_quadrature import PolarBodyRule

__all__ = ["BodySampleBasis"]


class BodySampleBasis:
    """``B`` at the directions ``(wi, wo)`` (Dr.Jit 3-vectors, ``N`` lanes) for any
    uniform (σ, γ, ni): projected onto stored snapshots where that reproduces the rule at
    ``check_samples`` of them, else evaluated at all (module docstring).

    **Arguments:** ``wi``, ``wo``; ``gaf``, ``body_samples``: masking and node count of the
    polar rule; ``check_samples`` (``M``), ``value_tol``, ``jacobian_tol``,
    ``max_snapshots``: as for :class:`~ilstd.il._body_basis.BodyTableBasis`.  With fewer
    than ``4 M`` directions nothing is stored and every call evaluates the rule.
    """

    def __init__(self, wi, wo, gaf="smith", body_samples=480, *, check_samples=DEFAULT_CHECK_ENTRIES,
                 value_tol=DEFAULT_VALUE_TOL, jacobian_tol=DEFAULT_JACOBIAN_TOL,
                 max_snapshots=DEFAULT_MAX_SNAPSHOTS):
        check_settings("BodySampleBasis", "check_samples", check_samples, value_tol, jacobian_tol,
                       max_snapshots)
        self.wi, self.wo = wi, wo
        self.gaf = gaf
        self.rule = PolarBodyRule(body_samples)
        self.value_tol, self.jacobian_tol = float(value_tol), float(jacobian_tol)
        self.max_snapshots = int(max_snapshots)
        n = dr.width(wi)
        self.stores = n >= 4 * check_samples
        self.snapshots: list[tuple] = []     # (log B, {parameter index: ∂ log B/∂p})
        self.projected = 0                   #: iterates served by projection
        self._projection = None
        self._check = None
        if self.stores:
            t = type(wi.x)
            idx = np.sort(np.random.default_rng(0x5A3B1E).choice(n, int(check_samples), replace=False))
            ui = dr.uint32_array_t(t)(np.asarray(idx, np.uint32))
            self._check = (ui, dr.gather(type(wi), wi, ui), dr.gather(type(wo), wo, ui))

    def at(self, sigma, gamma, ni):
        """The body evaluator at ``(sigma, gamma, ni)`` (single opaque values that may carry
        AD) for this basis's directions."""
        params = [sigma, gamma, ni]
        if not self.stores:
            return self.rule
        diff = [k for k, p in enumerate(params) if dr.grad_enabled(p)]
        found = None
        if self._projection is not None:
            _, cwi, cwo = self._check
            r, jac = self._log_body(params, diff, cwi, cwo)
            r, jac = np.asarray(r, np.float64), {k: np.asarray(j, np.float64) for k, j in jac.items()}
            values = {k: float(dr.detach(params[k])[0]) for k in diff}
            found = self._projection.coefficients(r, jac, values, self.value_tol, self.jacobian_tol)
        if found is not None:
            self.projected += 1
            c, dcs = found
            combine = self._projection.combine
            base, cols = combine(c), {k: combine(dc) for k, dc in dcs.items()}
        else:
            base, cols = self._log_body(params, diff, self.wi, self.wo)
            self.snapshots = (self.snapshots + [(base, cols)])[-self.max_snapshots:]
            vectors = [v for b, cs in self.snapshots for v in (b, *cs.values())]
            self._projection = SnapshotProjection(vectors, self._check[0])
        return _AttachedBody(self, base, cols, params)

    def _log_body(self, params, diff, wi, wo):
        """``log B`` of the rule at ``(wi, wo)`` and its forward-mode derivatives in the
        parameters ``diff`` (detached Dr.Jit arrays)."""
        from ..distributions import STD
        from ._model import InterfacedLambertian
        t = type(params[0])
        ps = [t(dr.detach(p)) for p in params]
        dr.make_opaque(*ps)
        for k in diff:
            dr.enable_grad(ps[k])
        model = InterfacedLambertian(STD(ps[0], ps[1], validate=False), ps[2], 1.0, gaf=self.gaf,
                                     body=self.rule, validate=False)
        log_b = dr.log(dr.maximum(model.body_integral(wi, wo), 1e-30))
        value = dr.detach(log_b)
        dr.eval(value)
        jac = {}
        for k in diff:
            dr.forward_from(ps[k], flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
            g = dr.grad(log_b)
            g = dr.select(dr.isfinite(g), g, 0)
            dr.eval(g)
            jac[k] = g
            dr.clear_grad(log_b)
        return value, jac


class _AttachedBody:
    """``B`` at a basis's directions for one set of parameters: ``exp(log B + Σ_p ∂ log B/∂p
    (p − detach p))`` (a body evaluator of the model, for those directions only)."""

    def __init__(self, basis, log_b, cols, params):
        self._basis = basis
        for k, col in cols.items():
            p = params[k]
            log_b = log_b + col * tangent(p)
        self._b = dr.exp(log_b)

    def integral(self, model, wi, wo):
        if wi is not self._basis.wi or wo is not self._basis.wo:
            raise ValueError("BodySampleBasis: evaluated at other directions than its own")
        return self._b

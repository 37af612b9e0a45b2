"""Least-squares projection of a function of parameters onto stored snapshots, checked at
a few rows.

A vector ``v(p)`` (a body table, or the body term at a fit's sample directions) that is
smooth in a few parameters ``p`` lies, near parameters already evaluated, in the span of
the stored vectors ``U_k`` (values and Jacobian columns at those parameters).  Given the
exact ``r = v(p)`` and ``∂r/∂p`` at ``M`` fixed check rows only, with ``A`` the rows of
``U`` there (docs/theory/interfaced-lambertian.md#reduced-basis):

    c = A⁺ r,   ∂c/∂p = A⁺ ∂r/∂p,   v(p) ≈ Σ_k c_k U_k,   ∂v/∂p ≈ Σ_k (∂c_k/∂p) U_k,

accepted when ``max |r − A c| ≤ value_tol`` and, for every parameter, the elasticities
``e = p ∂r/∂p`` (``r`` a logarithm: ``∂ log v/∂ log p``) agree in the root mean square,
``rms(p (∂r/∂p − A ∂c/∂p)) ≤ jacobian_tol · max(rms(e), 1) + a_p``, where the allowance
``a_p`` (0 unless given) is the misfit that the stored vectors' own Jacobian columns have at
the check rows, where they are approximations (e.g. from a coarser grid).
"""
from __future__ import annotations

import math

import drjit as dr
import numpy as np

__all__ = ["SnapshotProjection", "check_settings", "elasticities_close", "elasticity_misfit"]


class SnapshotProjection:
    """The projection onto ``vectors`` (Dr.Jit arrays of one length), checked at the rows
    ``check`` (a Dr.Jit uint32 index array): :meth:`coefficients` and :meth:`combine`."""

    def __init__(self, vectors, check):
        t = type(vectors[0])
        self.vectors = list(vectors)
        self.rows = np.stack([np.asarray(dr.gather(t, v, check), np.float64) for v in vectors], axis=1)
        self.pinv = np.linalg.pinv(self.rows, rcond=1e-7)

    def coefficients(self, r, jac, values, value_tol, jacobian_tol, allowance=None):
        """``(c, {k: ∂c/∂p_k})`` for the exact values ``r`` (M,) and derivatives
        ``jac`` ({k: (M,)}) at the check rows, ``values`` ({k: p_k}) the parameters;
        None when the projection does not reproduce them to the tolerances
        (``allowance``: {k: a_k}, module docstring)."""
        a, a_pinv = self.rows, self.pinv
        c = a_pinv @ r
        if not np.all(np.abs(r - a @ c) <= value_tol):
            return None
        dcs = {}
        for k, dr_dp in jac.items():
            dc = a_pinv @ dr_dp
            if not elasticities_close(a @ dc, dr_dp, values[k], jacobian_tol, (allowance or {}).get(k, 0.0)):
                return None
            dcs[k] = dc
        return c, dcs

    def combine(self, coefficients):
        """``Σ_k coefficients[k] · U_k`` (opaque coefficients: no recompilation per call)."""
        t = type(self.vectors[0])
        out = 0
        for ck, vec in zip(coefficients, self.vectors):
            out = dr.fma(dr.opaque(t, float(ck)), vec, out)
        dr.eval(out)
        return out


def check_settings(owner, check_name, n_check, value_tol, jacobian_tol, max_snapshots):
    """Raise ValueError (naming ``owner``) unless the counts are ≥ 1 and the tolerances > 0."""
    if n_check < 1 or max_snapshots < 1 or not (value_tol > 0 and jacobian_tol > 0):
        raise ValueError(f"{owner}: {check_name} and max_snapshots must be >= 1 and the tolerances > 0")


def elasticities_close(approx, exact, p, tol, allowance=0.0):
    """``rms(p (approx − exact)) ≤ tol · max(rms(p · exact), 1) + allowance``: the
    elasticities agree to ``tol`` relative, or ``tol`` absolute where they are below 1 (the
    derivatives themselves where ``p`` is not finite, as γ = ∞), beyond ``allowance``."""
    return elasticity_misfit(approx, exact, p) <= tol * max(elasticity_misfit(0.0, exact, p), 1.0) + allowance


def elasticity_misfit(approx, exact, p):
    """``rms(p (approx − exact))`` (``p`` taken as 1 where it is not finite)."""
    p = p if math.isfinite(p) else 1.0
    return float(np.sqrt(np.mean(np.square(p * (approx - exact)))))

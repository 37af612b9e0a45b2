"""Standard errors of a least-squares fit from the Gauss–Newton covariance
(docs/theory/fitting.md#standard-errors)."""
from __future__ import annotations

import math

import numpy as np

from ._model import U_MAX, regular

__all__ = ["RCOND", "BOUND_TOL", "standard_errors"]

#: Relative cutoff of the singular values of the column-scaled Jacobian: below ``RCOND · s_max``
#: a direction counts as undetermined (the float32 model's Jacobian columns are good to
#: ~1e-6 relative, so smaller singular values are rounding noise).
RCOND = 1e-5
#: A parameter whose weight in the undetermined directions exceeds this (sum of the squared
#: components of the null-space vectors) gets ``inf``.
NULL_WEIGHT = 1e-2
#: Distance (in the regular coordinate, relative to its range) below which a parameter is
#: taken to sit at a bound.
BOUND_TOL = 1e-6


def _at_bound(name, q, ni_max):
    if name.startswith("kd"):
        return q <= BOUND_TOL or q >= 1 - BOUND_TOL
    if name == "gamma":
        return q <= BOUND_TOL * U_MAX or q >= U_MAX * (1 - BOUND_TOL)
    if name == "ni":
        hi = ni_max is not None and q >= ni_max - BOUND_TOL * (ni_max - 1)
        return q <= 1 + BOUND_TOL or hi
    return False


def covariance(jac, loss, n_params):
    """``(C, undetermined)``: ``C = s² (JᵀJ)⁺`` with ``s² = 2 loss/(N_res − N_params)`` (the
    residual variance; ``loss = ½ Σ r²``), the pseudo-inverse on the column-scaled ``J``
    (singular values below ``RCOND · s_max`` dropped), and the mask of parameters with weight
    > ``NULL_WEIGHT`` in the dropped directions."""
    n_res = jac.shape[0]
    dof = n_res - n_params
    s2 = 2 * loss / dof if dof > 0 else math.inf
    scale = np.linalg.norm(jac, axis=0)
    zero = ~(scale > 0) | ~np.isfinite(scale)
    scale = np.where(zero, 1.0, scale)
    js = np.where(zero[None, :], 0.0, jac / scale[None, :])
    # every right singular vector (n_params of them); U only as wide as needed: a full U of a
    # large fit would be N_res × N_res
    _, sv, vt = np.linalg.svd(js, full_matrices=n_res < n_params)
    sv = np.concatenate([sv, np.zeros(n_params - sv.size)])
    keep = sv > RCOND * (sv[0] if sv.size and sv[0] > 0 else 1.0)
    vk = vt[keep]
    cov_s = (vk.T / sv[keep] ** 2) @ vk
    cov = cov_s / np.outer(scale, scale) * s2
    null_weight = np.sum(vt[~keep] ** 2, axis=0)
    return cov, (null_weight > NULL_WEIGHT) | zero


def standard_errors(model, free, y, loss):
    """{internal name: standard error in physical units} of the free parameters at the
    unconstrained optimum ``y``, and the covariance in the regular coordinates.

    The Jacobian is taken in the regular coordinates ``q`` (σ, ``u = 1/(γ − 1)``, ni, Kd), where
    the model has no stationary point at the bounds; the physical errors follow by the delta
    method (σ, ni, Kd: ``q`` itself; γ: ``|dγ/du| = 1/u²``).  ``inf`` for parameters at a bound
    (a one-sided optimum has no symmetric standard error; γ = ∞ included), for undetermined
    ones, and for all where there are no more residuals than parameters."""
    q = [regular(n, v, model.ni_max)[0] for n, v in zip(free, y)]
    _, jq = model.value_and_jacobian(np.asarray(q), coords="regular")
    cov, undetermined = covariance(jq, loss, len(free))
    out = {}
    for i, (n, qi) in enumerate(zip(free, q)):
        var = cov[i, i]
        if undetermined[i] or _at_bound(n, qi, model.ni_max) or not math.isfinite(var):
            out[n] = math.inf
            continue
        se = math.sqrt(max(var, 0.0))
        out[n] = se / (qi * qi) if n == "gamma" else se
    return out, cov

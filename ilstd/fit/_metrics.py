"""Goodness-of-fit metrics of a BRDF fit, from NumPy samples."""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["log_cos_rmse", "relative_l2_cos"]


def _arrays(wi_in, wo_in, f_meas_in, f_fit_in) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    wi, wo, f_meas, f_fit = (np.asarray(a, dtype=np.float64) for a in (wi_in, wo_in, f_meas_in, f_fit_in))
    n = wi.shape[0] if wi.ndim == 2 else -1
    for name, a in (("wi", wi), ("wo", wo), ("f_meas", f_meas), ("f_fit", f_fit)):
        if a.ndim != 2 or a.shape[0] != n or a.shape[0] == 0 or \
                (a.shape[1] != 3 and name in ("wi", "wo")):
            raise ValueError(f"{name!r} must have shape (N, 3) (or (N, C) for f) with the same N > 0, "
                             f"got {a.shape}")
    if f_meas.shape != f_fit.shape:
        raise ValueError(f"'f_meas' and 'f_fit' must have the same shape, got {f_meas.shape}, {f_fit.shape}")
    return wi, wo, f_meas, f_fit


def log_cos_rmse(wi: npt.ArrayLike, wo: npt.ArrayLike, f_meas: npt.ArrayLike,
                 f_fit: npt.ArrayLike) -> float:
    """The log-cosine RMSE of Löw et al. (2012, Eq. 11), their fitting error E.

    ``E = sqrt( mean over samples and channels of (ln(1 + cos θi f_meas) − ln(1 + cos θi f_fit))² )``

    with ``cos θi = max(wi_z, 0)`` of the incident direction ``wi`` and the BRDF values
    ``f`` (no cosine; negative measured values clipped to 0).  ``wi``, ``wo``: N×3 unit
    directions; ``f_meas``, ``f_fit``: N×C (C = 3 for RGB).

    Source: J. Löw, J. Kronander, A. Ynnerman, J. Unger, "BRDF models for accurate and
    efficient rendering of glossy surfaces", ACM TOG 31(1), 2012 (docs/references.md).
    """
    wi_a, _, fm, ff = _arrays(wi, wo, f_meas, f_fit)
    c = np.clip(wi_a[:, 2], 0, None)[:, None]
    d = np.log1p(c * np.clip(fm, 0, None)) - np.log1p(c * np.clip(ff, 0, None))
    return float(math.sqrt(np.mean(d * d)))


def relative_l2_cos(wi: npt.ArrayLike, wo: npt.ArrayLike, f_meas: npt.ArrayLike,
                    f_fit: npt.ArrayLike) -> float:
    """The relative L2 error of the cosine-weighted BRDF.

    ``‖cos θo (f_fit − f_meas)‖₂ / ‖cos θo f_meas‖₂``, the norms over all samples and
    channels, ``cos θo = max(wo_z, 0)``: the error of the cosine-weighted BRDF (the reflected
    radiance of the sampled directions) relative to its size (docs/theory/fitting.md#metrics).
    ``inf`` where the measured norm is 0 and the fitted one not, 0 where both are.
    """
    _, wo_a, fm, ff = _arrays(wi, wo, f_meas, f_fit)
    c = np.clip(wo_a[:, 2], 0, None)[:, None]
    num = float(np.linalg.norm(c * (ff - fm)))
    den = float(np.linalg.norm(c * fm))
    if den == 0:
        return 0.0 if num == 0 else math.inf
    return num / den

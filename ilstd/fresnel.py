"""Dielectric Fresnel reflectance and the diffuse reflectances of a flat interface.

- :func:`fresnel_dielectric`: exact unpolarised reflectance, from either side,
  with total internal reflection (formulas.md §6.1, Walter et al. 2007 Eq. 22).
- :func:`diffuse_reflectance_external` ``r_e`` and
  :func:`diffuse_reflectance_internal` ``r_i``: the cosine-weighted hemispherical
  averages ``2 ∫₀¹ F(μ) μ dμ`` lit from outside and from inside (§6.2, §6.3),
  as closed forms evaluated in float64 and differentiable in the index.
"""
from __future__ import annotations

import drjit as dr

from ._array import float_t, float64_t, tiny, to_float

__all__ = ["fresnel_dielectric", "diffuse_reflectance_external", "diffuse_reflectance_internal"]


def fresnel_dielectric(cos_theta_i, eta):
    """Unpolarised Fresnel reflectance ``F(cos θi, η)`` of a smooth dielectric.

    ``eta = n_inside / n_outside``.  As in Mitsuba's ``fresnel``, a negative
    ``cos_theta_i`` means the light arrives from inside, where the relative
    index is ``1/eta``.  With ``c = |cos θ|`` and ``g² = η² − 1 + c²``:

        F = ½ (g − c)²/(g + c)² · [1 + (c(g + c) − 1)² / (c(g − c) + 1)²],

    and ``F = 1`` when ``g² ≤ 0`` (total internal reflection).
    """
    t = float_t(cos_theta_i, eta)
    outside = cos_theta_i >= 0
    e = dr.select(outside, eta, 1 / eta)
    c = dr.minimum(dr.abs(cos_theta_i), 1)
    g2 = e * e - 1 + c * c
    tir = g2 <= 0
    g = dr.sqrt(dr.maximum(g2, tiny(t)))
    eps = tiny(t)
    a = dr.square(g - c) / dr.maximum(dr.square(g + c), eps)
    b = dr.square(c * (g + c) - 1) / dr.maximum(dr.square(c * (g - c) + 1), eps)
    f = 0.5 * a * (1 + b)
    return dr.select(tir, 1, dr.clip(f, 0, 1))


# Below this distance from η = 1 the closed form of r_e is replaced by its
# leading-order behaviour (the terms cancel; float64 keeps ~1e-10 absolute).
_ETA_SERIES = 1e-5


def _re_closed_form(n):
    n2 = n * n
    n4 = n2 * n2
    return (0.5 + (n - 1) * (3 * n + 1) / (6 * dr.square(n + 1))
            + n2 * dr.square(n2 - 1) / dr.power(n2 + 1, 3) * dr.log((n - 1) / (n + 1))
            - 2 * n2 * n * (n2 + 2 * n - 1) / ((n2 + 1) * (n4 - 1))
            + 8 * n4 * (n4 + 1) / ((n2 + 1) * dr.square(n4 - 1)) * dr.log(n))


def diffuse_reflectance_external(eta):
    """``r_e(η)``: reflectance of a flat interface under Lambertian light from outside.

    Closed form of Stern (1964) (formulas.md §6.2), evaluated in float64, for
    ``η ≥ 1``.  ``r_e(1) = 0``; within 1e-5 of η = 1, where the closed form's
    terms cancel, it is continued linearly to 0.
    """
    t = float_t(eta)
    t64 = float64_t(t)
    n = to_float(t64, eta) if t is not float else float(eta)
    n_safe = dr.maximum(n, 1 + _ETA_SERIES)
    r = _re_closed_form(n_safe)
    r = dr.select(n < 1 + _ETA_SERIES, r * dr.maximum(n - 1, 0) / _ETA_SERIES, r)
    return to_float(t, r) if t is not float else float(r)


def diffuse_reflectance_internal(eta):
    """``r_i(η) = 1 − (1 − r_e(η))/η²``: the same for Lambertian light inside (§6.3)."""
    return 1 - (1 - diffuse_reflectance_external(eta)) / (eta * eta)

"""Dielectric Fresnel reflectance and the diffuse reflectances of a flat interface.

- :func:`fresnel_dielectric`: exact unpolarised reflectance, from either side,
  with total internal reflection (docs/theory/fresnel.md#dielectric-reflectance,
  Walter et al. 2007, Eq. 22).
- :func:`diffuse_reflectance_external` ``r_e`` and
  :func:`diffuse_reflectance_internal` ``r_i``: the cosine-weighted hemispherical
  averages ``2 ∫₀¹ F(μ) μ dμ`` lit from outside and from inside
  (docs/theory/fresnel.md#external, #internal), as closed forms evaluated in float64
  and differentiable in the index.

Every function takes Python floats or Dr.Jit arrays (LLVM or CUDA, float32 or
float64, with or without AD) and returns the type of its arguments.
"""
from __future__ import annotations

from typing import Any

import drjit as dr

from ._numerics.arrays import float64_t, float_t, tiny, to_float
from ._validate import check_range

__all__ = ["fresnel_dielectric", "diffuse_reflectance_external", "diffuse_reflectance_internal"]

#: A Dr.Jit array (any backend and precision, with or without AD) or a Python float.
_Array = Any


def fresnel_dielectric(cos_theta_i: _Array, eta: _Array) -> _Array:
    """Unpolarised Fresnel reflectance ``F(cos θi, η)`` of a smooth dielectric.

    docs/theory/fresnel.md#dielectric-reflectance (Walter et al. 2007, Eq. 22).
    ``eta = n_inside / n_outside`` (Mitsuba's convention).  A negative ``cos_theta_i``
    means that the light arrives from inside, where the relative index is ``1/eta``.  With
    ``c = |cos θi|``, ``e`` the relative index on the side of arrival and
    ``g² = e² − 1 + c²``:

        F = ½ (g − c)²/(g + c)² · [1 + (c(g + c) − 1)² / (c(g − c) + 1)²],

    and ``F = 1`` when ``g² ≤ 0`` (total internal reflection), except that
    ``F = 0`` for ``η = 1`` at every angle (no interface).  ``g − c`` is
    evaluated as ``(e² − 1)/(g + c)`` so that ``F`` keeps full relative accuracy
    for ``e`` close to 1.

    **Arguments:**

    - ``cos_theta_i``: cosine of the incident angle, in ``[−1, 1]``.
    - ``eta``: relative index of refraction ``> 0``.

    **Returns:** ``F`` in ``[0, 1]``, of the type of the arguments.
    """
    t = float_t(cos_theta_i, eta)
    eps = tiny(t)
    if t is not float:      # Python floats would otherwise enter dr.select as float32
        cos_theta_i, eta = to_float(t, cos_theta_i), to_float(t, eta)
    outside = cos_theta_i >= 0
    e = dr.select(outside, eta, 1 / eta)
    c = dr.minimum(dr.abs(cos_theta_i), 1)
    e2m1 = (e - 1) * (e + 1)
    g2 = e2m1 + c * c
    tir = g2 <= 0
    matched = e2m1 == 0     # no interface: F = 0, also at grazing incidence
    g = dr.sqrt(dr.maximum(g2, eps))
    gpc = g + c
    gmc = e2m1 / dr.maximum(gpc, eps)           # = g − c without cancellation
    a = dr.square(gmc / dr.maximum(gpc, eps))
    b = dr.square((c * gpc - 1) / (c * gmc + 1))
    f = 0.5 * a * (1 + b)
    return dr.select(matched, 0, dr.select(tir, 1, dr.minimum(f, 1)))


# Below η = 1 + _SERIES_BELOW the closed form of r_e loses digits to cancellation:
# its relative error grows like 1e-16/(η − 1)² (1e-11 at η − 1 = 1e-2, 4e-5 at
# 1e-4, and at 1e-6 it even turns negative).  There the expansion about η = 1,
# to (η − 1)¹⁶, is used instead; at the switch its truncation error and the
# closed form's rounding error are both ~1e-15 relative.
_SERIES_BELOW = 0.1

# r_e(1 + d) = Σ_k d^k (p_k + q_k ln(d/2)), k = 1..16: the series of r_e about n = 1
# (docs/theory/fresnel.md#external; derived with sympy, checked against 40-digit
# evaluations of the closed form).
_SERIES = (
    (1, 1 / 3, 0.0),
    (2, 19 / 24, 1 / 2),
    (3, -79 / 60, 0.0),
    (4, 37 / 160, -5 / 8),
    (5, 275 / 224, 5 / 8),
    (6, -341 / 210, -1 / 16),
    (7, 1489 / 2016, -1 / 2),
    (8, 22189 / 40320, 5 / 8),
    (9, -555019 / 443520, -5 / 16),
    (10, 2083877 / 2027520, -1 / 8),
    (11, -11581223 / 46126080, 3 / 8),
    (12, -22405057 / 49201152, -43 / 128),
    (13, 513194771 / 738017280, 15 / 128),
    (14, -12758917 / 26836992, 25 / 256),
    (15, 328663 / 4752384, -3 / 16),
    (16, 82416451 / 350945280, 37 / 256),
)


def _re_closed_form(n):
    """Stern's closed form of r_e (docs/theory/fresnel.md#external), for n > 1."""
    n2 = n * n
    n4 = n2 * n2
    return (0.5 + (n - 1) * (3 * n + 1) / (6 * dr.square(n + 1))
            + n2 * dr.square(n2 - 1) / dr.power(n2 + 1, 3) * dr.log((n - 1) / (n + 1))
            - 2 * n2 * n * (n2 + 2 * n - 1) / ((n2 + 1) * (n4 - 1))
            + 8 * n4 * (n4 + 1) / ((n2 + 1) * dr.square(n4 - 1)) * dr.log(n))


def _re_series(d):
    """Expansion of r_e about n = 1 in ``d = n − 1 ≥ 0`` (exact at d = 0)."""
    log_half_d = dr.log(dr.maximum(d, 1e-300) * 0.5)
    res = 0.0
    for _, p, q in reversed(_SERIES):            # Horner: Σ d^k (p_k + q_k ln(d/2))
        res = (res + p + q * log_half_d) * d
    return res


def _re64(n):
    """r_e of a float64 (or Python float) index n ≥ 1."""
    # dr.select rather than min/max clamps: the derivative at η = 1 must be 1/3.
    d = dr.select(n < 1, 0, n - 1)
    small = d < _SERIES_BELOW
    closed = _re_closed_form(dr.select(small, 1 + _SERIES_BELOW, n))
    series = _re_series(dr.select(small, d, _SERIES_BELOW))
    return dr.select(small, series, closed)


def _as64(eta):
    t = float_t(eta)
    if t is float:
        return t, float(eta)
    return t, to_float(float64_t(t), eta)


def _back(t, value):
    return float(value) if t is float else to_float(t, value)


def diffuse_reflectance_external(eta: _Array) -> _Array:
    """``r_e(η)``: reflectance of a flat interface under Lambertian light from outside.

    ``r_e = 2 ∫₀¹ F(μ; η) μ dμ``, by the closed form of Stern (1964)
    (docs/theory/fresnel.md#external), evaluated in float64.  It is 0 at ``η = 1``; below
    ``η = 1.1``, where the closed form's terms cancel, the function uses its
    expansion ``d/3 + d²(ln(d/2)/2 + 19/24) + …`` in ``d = η − 1`` instead, so
    it is accurate to ~1e-15 relative and differentiable everywhere
    (``dr_e/dη = 1/3`` at η = 1).

    **Arguments:** ``eta`` ≥ 1, a Python float or a Dr.Jit array.

    **Returns:** ``r_e`` of the type of ``eta``.  Raises ``ValueError`` if ``eta``
    is below 1 or not finite.
    """
    check_range("eta", eta, ge=1)
    t, n = _as64(eta)
    return _back(t, _re64(n))


def diffuse_reflectance_internal(eta: _Array) -> _Array:
    """``r_i(η)``: the same under Lambertian light inside the medium of index η.

    docs/theory/fresnel.md#internal: ``1 − r_i = (1 − r_e)/η²`` (the n² law of radiance),
    i.e. ``r_i = 2 ∫₀¹ F(μ; 1/η) μ dμ``.  Evaluated as ``((η² − 1) + r_e)/η²`` in float64,
    so ``r_i(1) = 0`` exactly.

    **Arguments:** ``eta`` ≥ 1, a Python float or a Dr.Jit array.

    **Returns:** ``r_i`` of the type of ``eta``.
    """
    check_range("eta", eta, ge=1)
    t, n = _as64(eta)
    n2 = n * n
    return _back(t, ((n - 1) * (n + 1) + _re64(n)) / n2)


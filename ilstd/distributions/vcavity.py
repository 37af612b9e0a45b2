"""Torrance–Sparrow V-cavity masking-shadowing (docs/theory/masking.md#v-cavity-g).

The V-cavity GAF is an alternative to Smith's: each facet ``m`` forms a
symmetric V-groove with its mirror image, and

    G1_V(ω, m)     = χ⁺(ω·m) · min(1, 2 (n·m)(n·ω) / (ω·m)),
    G2_V(i, o, m)  = χ⁺(i·m) χ⁺(o·m) · min(1, 2(n·m)(n·o)/(o·m), 2(n·m)(n·i)/(i·m)).

It satisfies the masking normalisation exactly (Heitz 2014), for any D.
"""
from __future__ import annotations

import drjit as dr

from .._numerics.arrays import ArrayLike, float_t, tiny

__all__ = ["vcavity_g1", "vcavity_G"]


def _ratio(v, m):
    t = float_t(v)
    vm = dr.dot(v, m)
    return 2 * m.z * v.z / dr.maximum(vm, tiny(t))


def vcavity_g1(v: ArrayLike, m: ArrayLike) -> ArrayLike:
    """V-cavity masking ``G1_V(v, m)``."""
    ok = (dr.dot(v, m) > 0) & (v.z > 0) & (m.z > 0)
    return dr.select(ok, dr.minimum(1, _ratio(v, m)), 0)


def vcavity_G(wi: ArrayLike, wo: ArrayLike, m: ArrayLike) -> ArrayLike:
    """V-cavity masking-shadowing ``G2_V(wi, wo, m)`` (Torrance & Sparrow 1967)."""
    ok = (dr.dot(wi, m) > 0) & (dr.dot(wo, m) > 0) & (wi.z > 0) & (wo.z > 0) & (m.z > 0)
    return dr.select(ok, dr.minimum(1, dr.minimum(_ratio(wi, m), _ratio(wo, m))), 0)

"""ilstd: interfaced Lambertian microfacets with the Student-t slope distribution.

A differentiable BSDF library on Dr.Jit and Mitsuba 3, after Ribardière,
Meneveaux, Bringier and Simonot, *Appearance of Interfaced Lambertian
Microfacets, using STD Distribution* (MAM 2017).

Conventions: local shading frame with the normal ``(0, 0, 1)``; ``wi`` and ``wo``
both point away from the surface; Mitsuba's ``eval`` includes ``cos θo``.

``import ilstd`` registers the Mitsuba BSDFs ``ilstd`` and ``merl`` (a measured
MERL table, :mod:`ilstd.merl_bsdf`) when a Mitsuba variant is already selected; a
failure to register is reported as a ``RuntimeWarning`` that names the exception.
"""
from __future__ import annotations

import warnings

from . import distributions as distributions
from . import fresnel as fresnel
from . import il as il
from .il import InterfacedLambertian as InterfacedLambertian

__all__ = ["distributions", "fresnel", "il", "InterfacedLambertian", "register"]

__version__ = "0.1.0"


def register() -> None:
    """Register the Mitsuba BSDFs ``ilstd`` and ``merl`` for the active variant.

    ``import ilstd`` does this once if a variant is already selected; call it
    again after each ``mi.set_variant``.
    """
    from .bsdf import register as _register
    from .merl_bsdf import register as _register_merl
    _register()
    _register_merl()


def _auto_register():
    """Register the plugin if Mitsuba is importable and a variant is selected; warn
    (naming the exception) if that fails."""
    try:
        import mitsuba as mi
    except ImportError:          # pragma: no cover - the kernels work without Mitsuba
        return
    variant = mi.variant()
    if variant is None:
        return
    try:
        register()
    except Exception as exc:
        warnings.warn(f"ilstd: the Mitsuba plugins 'ilstd' and 'merl' were not registered for variant "
                      f"{variant!r}: {type(exc).__name__}: {exc}", RuntimeWarning, stacklevel=2)


_auto_register()

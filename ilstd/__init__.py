"""ilstd: interfaced Lambertian microfacets with the Student-t slope distribution.

A differentiable BSDF library on Dr.Jit and Mitsuba 3, after Ribardière,
Meneveaux, Bringier and Simonot, *Appearance of Interfaced Lambertian
Microfacets, using STD Distribution* (MAM 2017).

Conventions: local shading frame with the normal ``(0, 0, 1)``; ``wi`` and ``wo``
both point away from the surface; Mitsuba's ``eval`` includes ``cos θo``.
"""
from . import distributions as distributions
from . import fresnel as fresnel
from . import il as il
from .il import InterfacedLambertian as InterfacedLambertian


def register():
    """Register the Mitsuba BSDF ``ilstd`` for the active variant.

    ``import ilstd`` does this once if a variant is already selected; call it
    again after each ``mi.set_variant``.
    """
    from .bsdf import register as _register
    _register()


def _auto_register():
    try:
        import mitsuba as mi
        if mi.variant() is not None:
            register()
    except Exception:       # pragma: no cover - no usable Mitsuba variant
        pass


_auto_register()

__version__ = "0.1.0"

"""ilstd: interfaced Lambertian microfacets with the Student-t slope distribution.

A differentiable BSDF library on Dr.Jit and Mitsuba 3, after Ribardière,
Meneveaux, Bringier and Simonot, *Appearance of Interfaced Lambertian
Microfacets, using STD Distribution* (MAM 2017).

Conventions: local shading frame with the normal ``(0, 0, 1)``; ``wi`` and ``wo``
both point away from the surface; Mitsuba's ``eval`` includes ``cos θo``.
"""
from . import distributions as distributions
from . import fresnel as fresnel

__version__ = "0.1.0"

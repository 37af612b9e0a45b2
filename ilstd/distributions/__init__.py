"""Microfacet distributions: STD, and GGX and Beckmann to validate its limits.

Each class has the method names of Mitsuba's ``MicrofacetDistribution``:
``eval``, ``smith_lambda``, ``smith_g1``, ``G``, ``sample``, ``pdf``.
:func:`prepare_tables` builds the tables of fast float32 STD visible sampling; call it
before a symbolic loop or render (Mitsuba plugins: at load).
"""
from .base import MicrofacetDistribution as MicrofacetDistribution
from .beckmann import Beckmann as Beckmann
from .ggx import GGX as GGX
from .std import STD as STD, GAMMA_ASYMPTOTIC as GAMMA_ASYMPTOTIC, prepare_tables as prepare_tables
from .vcavity import vcavity_g1 as vcavity_g1, vcavity_G as vcavity_G

__all__ = ["MicrofacetDistribution", "STD", "GGX", "Beckmann", "vcavity_g1", "vcavity_G",
           "GAMMA_ASYMPTOTIC", "prepare_tables"]

"""Microfacet distributions: STD, and GGX and Beckmann to validate its limits.

Each class has the method names of Mitsuba's ``MicrofacetDistribution``:
``eval``, ``smith_lambda``, ``smith_g1``, ``G``, ``sample``, ``pdf``.
:class:`STDShape` holds what depends on γ only (shared by STDs of the same γ; its
``prepare_sampling`` builds the tables of fast float32 visible sampling, to be called before a
symbolic loop or render), :class:`SamplingTables` the tables of per-lane γ.
"""
from .base import MicrofacetDistribution as MicrofacetDistribution
from .beckmann import Beckmann as Beckmann
from .ggx import GGX as GGX
from .std import GAMMA_ASYMPTOTIC as GAMMA_ASYMPTOTIC, STD as STD, STDShape as STDShape
from .std import SamplingTables as SamplingTables
from .vcavity import vcavity_g1 as vcavity_g1, vcavity_G as vcavity_G

__all__ = ["MicrofacetDistribution", "STD", "STDShape", "SamplingTables", "GGX", "Beckmann",
           "vcavity_g1", "vcavity_G", "GAMMA_ASYMPTOTIC"]

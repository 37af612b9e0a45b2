"""Multiple scattering between IL microfacets: random walks and energy compensation.

- ``_smith.py``: :class:`RandomWalkIL`, the stochastic Smith random walk of Heitz,
  Hanika, d'Eon and Dachsbacher (2016) with the IL facet phase function (unbiased
  estimates of ``f cos θo`` and one-walk sampling);
- ``_vgroove.py``: :class:`VGrooveWalkIL`, the same walk inside V-grooves
  (Torrance–Sparrow V-cavities), for ``gaf='vcavity'``;
- ``_facet.py``: the scattering at one IL facet that both walks share, and
  ``_walk.py`` their common base (arguments, loop);
- ``_compensation.py``: :class:`EnergyCompensation`, a deterministic, differentiable
  Kulla–Conty lobe from the model's own single-scattering albedo;
- ``_rng.py``: the counter-based random numbers of the walks and their keys
  (:func:`key_from_samples`, :func:`key_from_directions`).

The walks are detached from AD; use the compensation for gradients.  Nothing here
knows the Mitsuba plugin: its ``multiscatter`` option lives beside the plugin.
"""
from ._compensation import CompensationStack as CompensationStack
from ._compensation import CompensationStack2D as CompensationStack2D
from ._compensation import EnergyCompensation as EnergyCompensation
from ._compensation import albedo_grid as albedo_grid
from ._compensation import energy_compensation as energy_compensation
from ._compensation import single_albedo as single_albedo
from ._rng import key_from_directions as key_from_directions
from ._rng import key_from_samples as key_from_samples
from ._smith import C1 as C1
from ._smith import RandomWalkIL as RandomWalkIL
from ._smith import invC1 as invC1
from ._vgroove import VGrooveWalkIL as VGrooveWalkIL

__all__ = ["RandomWalkIL", "VGrooveWalkIL", "EnergyCompensation", "CompensationStack", "CompensationStack2D", "energy_compensation",
           "single_albedo", "albedo_grid", "C1", "invC1", "key_from_samples",
           "key_from_directions"]

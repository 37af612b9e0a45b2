"""The interfaced-Lambertian (IL) microfacet model: specular and body terms.

The model and the evaluation of its body integral are kept apart:

- ``_model.py``: :class:`InterfacedLambertian`, the model.  It owns the specular
  term ``f_s`` (Ribardière et al. 2017, MAM, Eq. 2), the masking option and the body
  term's factorisation ``f_b = body_factor · B(i, o)`` (MAM, Eq. 1 and 4); it evaluates
  nothing of ``B`` itself but calls its *body evaluator*.
- A body evaluator is any object with ``integral(model, wi, wo) -> B(i, o)``:

  - ``_body_quadrature.py``: ``PolarBodyRule``, the deterministic polar product rule
    (the reference, the default, and what the tests compare against); it also
    exposes its rings (``setup``, ``ring``, ``post_factor``, ``radial_rule``,
    ``n_panels``) for the table; ``_body_arcs.py`` holds the geometry of its circles
    (the arcs the masks allow, split where the V-cavity masking switches);
  - ``_body_table.py``: ``BodyTable``, ``B`` tabulated over ``(θi, θo, φ)`` for
    uniform, isotropic parameters, built with AD from ``PolarBodyRule``'s rings (the
    Mitsuba plugin's default);
  - ``_body_aniso.py``: ``BodyAnisoTable``, ``B`` of a uniform anisotropic STD tabulated
    over ``(θa, θb, Δφ, mean azimuth)``, relative to ``BodyTable`` at ``√(σu σv)``;
  - ``_body_basis.py``: ``BodyTableBasis``, the body table at moving parameters (an
    optimiser's steps): projected onto stored tables where that reproduces the rule at
    check entries, else built;
  - ``_body_samples.py``: ``BodySampleBasis``, the same for the body term at a fit's
    fixed sample directions;
  - ``_body_stack.py``: ``BodySigmaStack``, tables at σ nodes for a per-lane σ;
  - ``_body_aniso_stack.py``: ``BodyAnisoStack``, for a per-lane anisotropic σu, σv: a σ
    stack plus a few 4-D tables combined with per-lane coefficients;
  - ``_body_aniso_gamma.py``: ``BodyAnisoGammaStack``, for a uniform σu, σv with a
    per-lane γ: a γ stack plus 4-D tables at its γ nodes.

  A new evaluator (e.g. a parametric fit of ``B``) goes into a new private module
  here and implements ``integral``; the model takes it as ``body=`` and nothing else
  changes.

The model knows nothing of the Mitsuba plugin, fitting or the CLI.
"""
from .._numerics.quadrature import fibonacci_nodes as fibonacci_nodes
from ._body_quadrature import body_rule as body_rule
from ._model import DEFAULT_BODY_SAMPLES as DEFAULT_BODY_SAMPLES
from ._model import GAF_OPTIONS as GAF_OPTIONS
from ._model import InterfacedLambertian as InterfacedLambertian
from ._model import flat_body as flat_body

__all__ = ["InterfacedLambertian", "GAF_OPTIONS", "DEFAULT_BODY_SAMPLES", "flat_body",
           "body_rule", "fibonacci_nodes"]

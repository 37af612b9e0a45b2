"""The Student's t-distribution of slopes (STD) of Ribardière et al. (2017).

``D(m) = 1/(π σu σv m_z⁴) · [1 + ((m_x/σu)² + (m_y/σv)²)/((γ − 1) m_z²)]^(−γ)`` (Eq. 5):
γ = 2 is GGX with α = σ, γ → ∞ Beckmann with α = σ.  The formulas, their stable forms and
their limits are derived in docs/theory/std.md (D, Λ, the slope marginal) and
docs/theory/sampling.md (visible-normal sampling).

Public objects:

- :class:`STD`, the distribution (σ and γ, or σ and an :class:`STDShape`);
- :class:`STDShape`, the state that depends on γ only: its constants, its float32 Λ fit
  (made at construction) and its sampling tables (made by
  :meth:`STDShape.prepare_sampling`); shared by every STD built from it;
- :class:`SamplingTables`, the parameter-free tables of float32 visible sampling for
  per-lane γ, built by their constructor and passed to an ``STDShape``;
- :data:`GAMMA_ASYMPTOTIC`, the γ above which float32 kernels use the expansion around
  Beckmann.

Which form runs.  Every kernel is a function of the γ constants (:mod:`._constants`) in
one of the private modules: :mod:`._reference` (float64 and reference forms), :mod:`._fast`
(float32), :mod:`._asymptotic` (float32, large γ), :mod:`._lambda_fit`, :mod:`._tail_fit`
and :mod:`._sampling_tables`.  Evaluation and sampling never build or change anything.

==========================  ==================================  ==============================
quantity                    float64 (and Python floats)          float32
==========================  ==================================  ==============================
D, pdf                      ``log_x`` + ``exp``                 JIT: ``log2_x`` (bit-split
                                                                ``log2``/``exp2``); else as
                                                                float64
Λ (γ ≤ GAMMA_ASYMPTOTIC)    ``_reference.excess`` (Lentz)       the shape's Λ fit (one γ, JIT,
                                                                shape made outside a symbolic
                                                                scope), else ``_fast.excess``
                                                                (Wallis recurrence)
Λ (γ > GAMMA_ASYMPTOTIC)    ``_reference.excess``               ``_asymptotic.excess``
first visible slope         Newton, 10 steps from the generic   prepared shape: fine table, no
                            start, ``_reference`` residual      step; ``SamplingTables``: coarse
                                                                trilinear start + 1 step;
                                                                neither: 8 steps from the
                                                                generic start (``_fast``
                                                                residual)
conditional slope (t        Cornish–Fisher + 10 Newton steps    prepared shape: 1-D cubic, no
quantile)                                                       step; ``SamplingTables``:
                                                                bicubic, no step; neither:
                                                                Cornish–Fisher + 8 steps
implicit derivative of the  ``_reference`` residuals            prepared shape: the tail fit's
samples                                                         residual; else ``_fast``
==========================  ==================================  ==============================

Per-lane γ with lanes on both sides of ``GAMMA_ASYMPTOTIC`` (or γ not readable, inside a
symbolic scope) evaluates both float32 forms and selects per lane, the exact forms on γ
clamped to ``GAMMA_ASYMPTOTIC`` (their derivatives stay finite there); table starts are then
followed by two Newton steps.
"""
from ._constants import GAMMA_ASYMPTOTIC as GAMMA_ASYMPTOTIC
from ._distribution import STD as STD
from ._sampling_tables import SamplingTables as SamplingTables
from ._shape import STDShape as STDShape

__all__ = ["STD", "STDShape", "SamplingTables", "GAMMA_ASYMPTOTIC"]

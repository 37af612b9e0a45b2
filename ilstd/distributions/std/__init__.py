"""The Student's t-distribution of slopes (STD) of Ribardière et al. (2017).

``D(m) = 1/(π σu σv m_z⁴) · [1 + ((m_x/σu)² + (m_y/σv)²)/((γ − 1) m_z²)]^(−γ)``
(Ribardière et al. 2017, Eq. 5):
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
  Beckmann (float64: ``GAMMA_ASYMPTOTIC_64`` = 10⁶ in :mod:`._constants`);
- :data:`GAMMA_BECKMANN`, the γ (by float type) to which every kernel clamps γ: γ = ∞ is
  Beckmann, and above the clamp the results are those of γ = ∞
  (docs/theory/std.md#the-beckmann-limit).

Which form runs.  Every kernel is a function of the γ constants (:mod:`._constants`) in
one of the private modules: :mod:`._reference` (float64 and reference forms), :mod:`._fast`
(float32), :mod:`._asymptotic` (float32, large γ), :mod:`._lambda_fit`, :mod:`._tail_fit`
and :mod:`._sampling_tables`.  Evaluation and sampling never build or change anything.

- D and the visible pdf: float32 JIT ``_fast.log2_x`` (bit-split ``log2``/``exp2``);
  otherwise the log-space ratio of :mod:`ilstd.distributions.base` (``_log_x``) and ``exp``.
- Λ: float64 ``_reference.excess`` (Lentz's continued fraction), γ > 10⁶
  ``_asymptotic.excess``.  float32, γ ≤
  ``GAMMA_ASYMPTOTIC``: the shape's Λ fit where it was made (one γ, a JIT type, the shape
  built outside a symbolic scope), else ``_fast.excess`` (the Wallis recurrence); float32,
  γ > ``GAMMA_ASYMPTOTIC``: ``_asymptotic.excess``.
- First visible slope: float64 10 safeguarded Newton steps from the generic start with the
  ``_reference`` residual.  float32: a prepared shape's fine table with no step; else the
  shape's :class:`SamplingTables` (coarse trilinear start and one step); else 8 steps from
  the generic start with the ``_fast`` residual.
- Conditional slope (the t quantile): float64 Cornish–Fisher and 10 Newton steps.  float32:
  a prepared shape's 1-D cubic table, or the bicubic of :class:`SamplingTables`, no step;
  else Cornish–Fisher and 8 steps (``_fast`` residual); γ > ``GAMMA_ASYMPTOTIC``:
  Cornish–Fisher alone.
- The implicit derivative of the samples: the residual of the first slope, float32 with the
  prepared shape's tail fit (``_fast.visible_residual_fit``), else as above.

Per-lane γ with lanes on both sides of ``GAMMA_ASYMPTOTIC`` (or γ not readable, inside a
symbolic scope) evaluates both float32 forms and selects per lane, the exact forms on γ
clamped to ``GAMMA_ASYMPTOTIC`` (their derivatives stay finite there); table starts are then
followed by two Newton steps.
"""
from ._constants import GAMMA_ASYMPTOTIC as GAMMA_ASYMPTOTIC, GAMMA_BECKMANN as GAMMA_BECKMANN
from ._distribution import STD as STD
from ._sampling_tables import SamplingTables as SamplingTables
from ._shape import STDShape as STDShape

__all__ = ["STD", "STDShape", "SamplingTables", "GAMMA_ASYMPTOTIC", "GAMMA_BECKMANN"]

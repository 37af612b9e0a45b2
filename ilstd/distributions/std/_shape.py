"""``STDShape``: everything of an STD that depends on γ only, held explicitly."""
from __future__ import annotations

import drjit as dr

from ..._numerics.arrays import ArrayLike, float_t
from ..._validate import check_range
from . import _lambda_fit
from ._constants import std_constants
from ._sampling_tables import SamplingTables, ShapeTables

__all__ = ["STDShape"]


class STDShape:
    """The γ-dependent state of :class:`~ilstd.distributions.STD`: constants, the float32 Λ
    fit and, once prepared, the sampling tables.

    **Arguments:**

    - ``gamma``: γ > 1.5 or ``math.inf`` (Beckmann), a Python float or a Dr.Jit array (one
      value, or one per lane).
    - ``float_type``: the float type of the kernels (default: that of ``gamma``; a Python
      float γ then means Python-float kernels).
    - ``tables``: :class:`~ilstd.distributions.SamplingTables` of ``float_type``, used by
      float32 visible sampling where γ has no tables of its own (per-lane γ, or before
      :meth:`prepare_sampling`).
    - ``validate``: check γ (disable only for per-lane values inside a symbolic call, which
      were checked when the scene was loaded).

    The constructor computes the constants of γ (:func:`._constants.std_constants`, float64
    with AD) and, for one γ ≤ ``GAMMA_ASYMPTOTIC`` with a float32 JIT type outside a symbolic
    scope, the per-γ Chebyshev fit of Λ (:mod:`._lambda_fit`, a few ms).  The sampling
    tables of one γ are built by :meth:`prepare_sampling` only.  Evaluation and sampling
    read this state and never change it, so one shape can serve many distributions
    (``STD(sigma, shape)``), e.g. the per-lane σ of a textured Mitsuba plugin inside a
    render, where nothing can be built.
    """

    def __init__(self, gamma: ArrayLike, float_type: type | None = None, *,
                 tables: SamplingTables | None = None, validate: bool = True) -> None:
        if validate:
            check_range("gamma", gamma, gt=1.5, allow_inf=True)
        t = float_t(gamma) if float_type is None else \
            (float_t(float_type()) if dr.is_array_v(float_type) else float_type)
        self.gamma = gamma
        self.float_type = t
        self.constants = k = std_constants(gamma, t)
        if tables is not None:
            tables.check_type(t)
        self.tables = tables
        self._lambda_fit = None
        if k.regime == "exact" and _lambda_fit.can_fit(t, gamma):
            self._lambda_fit = _lambda_fit.fit(t, k.g)
        self._own_tables: ShapeTables | None = None

    def __repr__(self) -> str:
        from ..base import _short
        return f"STDShape(gamma={_short(self.gamma)}, float_type={getattr(self.float_type, '__name__', '?')})"

    @property
    def sampling_prepared(self) -> bool:
        """Whether :meth:`prepare_sampling` has built this γ's own sampling tables."""
        return self._own_tables is not None

    def prepare_sampling(self) -> bool:
        """Build this γ's sampling tables now (:class:`._sampling_tables.ShapeTables`, ~0.2 s):
        where γ is one value ≤ ``GAMMA_ASYMPTOTIC`` and the float type float32 JIT.  Call it
        outside any symbolic scope, before a loop or render that samples; inside one it builds
        nothing.  Returns whether the tables exist afterwards (False where they do not apply:
        float64 and Python-float kernels invert the CDFs by Newton's method from generic
        starts, with or without them)."""
        if self._own_tables is None and _lambda_fit.can_fit(self.float_type, self.gamma) \
                and self.constants.regime == "exact":
            self._own_tables = ShapeTables(self.constants, self.float_type)
        return self._own_tables is not None

    def lambda_fit(self, t: type) -> _lambda_fit.LambdaFit | None:
        """The float32 Λ fit for kernels of type ``t``, or None where none was made."""
        if self._lambda_fit is None:
            return None
        self._check_type(t)
        return self._lambda_fit

    def own_tables(self, t: type) -> ShapeTables | None:
        """This γ's :class:`._sampling_tables.ShapeTables` for kernels of type ``t``, or None."""
        if self._own_tables is None:
            return None
        self._own_tables.check_type(t)
        return self._own_tables

    def sampling_tables(self, t: type) -> ShapeTables | SamplingTables | None:
        """The tables float32 visible sampling of type ``t`` starts from: this γ's own, else
        the shared :class:`SamplingTables`, else None (no table: Newton from generic starts)."""
        own = self.own_tables(t)
        if own is not None:
            return own
        if self.tables is not None:
            self.tables.check_type(t)
        return self.tables

    def _check_type(self, t):
        if t is not self.float_type:
            raise TypeError(f"STDShape of {getattr(self.float_type, '__name__', self.float_type)} "
                            f"used with {getattr(t, '__name__', t)}")

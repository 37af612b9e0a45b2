"""What the random walks share: their arguments, their loop and their types."""
from __future__ import annotations

import drjit as dr

from .._numerics.arrays import float_t
from ._facet import spectrum_type

__all__ = ["Walk"]


class Walk:
    """Base of the IL random walks (:class:`~ilstd.multiscatter.RandomWalkIL`,
    :class:`~ilstd.multiscatter.VGrooveWalkIL`).

    **Arguments:**

    - ``model``: an :class:`~ilstd.il.InterfacedLambertian` (its distribution,
      ``ni``, ``kd`` and ``r_i`` are used; ``gaf`` and ``body_samples`` are not:
      the walk produces its masking by itself).
    - ``max_bounces``: collisions followed (paths still inside after that are
      dropped: a small, positive bias in the lost energy).
    - ``wavefront``: run the walk as an *evaluated* ``dr.while_loop`` (one
      kernel launch per bounce, only outside symbolic Mitsuba calls).  The
      default is a *symbolic* ``dr.while_loop``: one kernel whose size does not
      grow with ``max_bounces``, usable inside Mitsuba's ``sample``/``eval``.

    The walks are always detached from AD: a symbolic loop cannot carry
    reverse-mode derivatives inside Mitsuba's path-replay integrator, and the
    derivative of a stochastic estimate with frozen paths is not the gradient of
    the BSDF anyway.  Use :class:`~ilstd.multiscatter.EnergyCompensation` for
    gradients.
    """

    def __init__(self, model, max_bounces=64, *, wavefront=False):
        if isinstance(max_bounces, bool) or not isinstance(max_bounces, int) or max_bounces < 1:
            raise ValueError(f"'max_bounces' must be a positive integer, got {max_bounces!r}")
        self.model = model
        self.max_bounces = max_bounces
        self.wavefront = wavefront

    def _loop(self, state, cond, body, name):
        """``dr.while_loop`` over the walk state, symbolic or evaluated (``wavefront``)."""
        mode = "evaluated" if self.wavefront else "symbolic"
        return dr.while_loop(state, cond, body, mode=mode, label=f"ilstd_{name}")

    def _types(self, wi):
        """``(float type, path-weight type, UInt32 type)`` of a walk from ``wi``."""
        t = float_t(wi)
        return t, spectrum_type(self.model, t), dr.uint32_array_t(t)

    def _order_range(self, u_t, min_order, max_order):
        """``(kmax, kmin)`` as ``u_t`` for the kept scattering orders of ``eval``."""
        max_order = self.max_bounces if max_order is None else min(max_order, self.max_bounces)
        return u_t(max_order), u_t(min_order)

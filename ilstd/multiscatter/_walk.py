"""What the random walks share: their arguments, their loop and their types."""
from __future__ import annotations

from typing import Any

import drjit as dr

from .._numerics.arrays import float_t
from ..il import InterfacedLambertian
from ._facet import spectrum_type
from ._rng import key_from_directions

__all__ = ["Walk"]

#: A Dr.Jit array (any backend and precision, with or without AD) or a Python float.
_Array = Any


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

    def __init__(self, model: InterfacedLambertian, max_bounces: int = 64, *,
                 wavefront: bool = False) -> None:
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

    def sample(self, wi: _Array, key: _Array, *, return_order: bool = False) -> tuple:
        """Follow one walk from ``wi`` (``wi.z > 0``), detached from AD.

        ``key``: a ``UInt32`` array (e.g. :func:`~ilstd.multiscatter.key_from_samples`).

        Returns ``(wo, weight)`` with ``wo`` the escape direction and ``weight``
        the path throughput (0 for paths still inside after ``max_bounces``, and
        where the walk leaves out a path, see the walk's class docstring);
        ``E[weight · g(wo)] = ∫ f(wi, wo) cos θo g(wo) dωo``.  With
        ``return_order=True`` also the number of collisions (``UInt32``).
        """
        with dr.suspend_grad():
            wo, weight, order = self._walk_sample(dr.detach(wi), key)
            weight = dr.select(dr.isfinite(weight), weight, 0)
        if return_order:
            return wo, weight, order
        return wo, weight

    def eval(self, wi: _Array, wo: _Array, key: _Array | None = None, *, min_order: int = 1,
             max_order: int | None = None) -> _Array:
        """Estimate of ``f(wi, wo) cos θo`` by next-event estimation at every collision
        (detached; unbiased for the Smith walk, the body-connected part for the V-groove
        walk, see its class docstring).

        - ``key``: ``UInt32`` array; default :func:`~ilstd.multiscatter.key_from_directions`
          (``wi``, ``wo``).
        - ``min_order`` / ``max_order``: keep only scattering orders in that
          range (``min_order=2``: the multiple-scattering part alone).
        """
        u_t = dr.uint32_array_t(float_t(wi))
        if key is None:
            key = key_from_directions(wi, wo)
        max_order = self.max_bounces if max_order is None else min(max_order, self.max_bounces)
        with dr.suspend_grad():
            return self._walk_eval(dr.detach(wi), dr.detach(wo), key, u_t(min_order), u_t(max_order))

    def _walk_sample(self, wi, key):
        """``(wo, weight, order)`` of one walk from the detached ``wi``."""
        raise NotImplementedError

    def _walk_eval(self, wi, wo, key, kmin, kmax):
        """The estimate for the detached ``wi``, ``wo``, orders in ``[kmin, kmax]``."""
        raise NotImplementedError

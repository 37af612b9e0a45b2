"""Cubic interpolation over nodes equally spaced in ``u = log(x − offset)``, shared by the
stacks of the body term (σ: offset 0; γ: offset 3/2) and of the energy compensation
(docs/theory/interfaced-lambertian.md#sigma-stack)."""
from __future__ import annotations

import dataclasses
import math

import drjit as dr

__all__ = ["LogNodes", "catmull_rom_weights", "catmull_rom_derivatives"]


@dataclasses.dataclass(frozen=True)
class LogNodes:
    """Nodes ``x_k = offset + exp(u0 + k h)``, ``k = 0 … n − 1``, covering ``[lo, hi]``
    with spacing ``h ≤ step`` in ``u = log(x − offset)`` and one node beyond each end (the
    support of the Catmull-Rom cubic)."""

    u0: float
    step: float
    n: int
    offset: float = 0.0

    @classmethod
    def covering(cls, lo: float, hi: float, step: float, offset: float = 0.0) -> "LogNodes":
        if not offset < lo <= hi:
            raise ValueError(f"need {offset:g} < min <= max, got {lo!r}, {hi!r}")
        if not step > 0:
            raise ValueError(f"'step' must be > 0, got {step!r}")
        u_lo, u_hi = math.log(lo - offset), math.log(hi - offset)
        n_inner = max(1, math.ceil((u_hi - u_lo) / step - 1e-9))
        h = (u_hi - u_lo) / n_inner if u_hi > u_lo else step
        return cls(u_lo - h, h, n_inner + 3, float(offset))

    def values(self) -> list[float]:
        """The value ``x_k`` of each node."""
        return [self.offset + math.exp(self.u0 + k * self.step) for k in range(self.n)]

    def weights(self, x):
        """``(k, (c₋₁, c₀, c₁, c₂))``: the first of the four nodes ``k − 1 … k + 2`` around
        each lane's ``x`` (clamped to the range) and their Catmull-Rom weights,
        ``c₋₁ = (−f + 2f² − f³)/2``, ``c₀ = (2 − 5f² + 3f³)/2``, ``c₁ = (f + 4f² − 3f³)/2``,
        ``c₂ = (f³ − f²)/2`` at ``log(x − offset) = u0 + (k + f) h``; ``k − 1`` is returned."""
        first, f = self.cell(x)
        return first, catmull_rom_weights(f)

    def cell(self, x):
        """``(k − 1, f)``: the first of the four nodes around each lane's ``x`` (clamped to
        the range) and the fraction ``f`` of its interval, ``log(x − offset) = u0 + (k + f) h``
        (:meth:`weights` takes the weights at ``f``)."""
        t = type(x)
        u_t = dr.uint32_array_t(t)
        shifted = x - self.offset if self.offset else x
        s = dr.clip((dr.log(dr.maximum(shifted, 1e-30)) - self.u0) / self.step, 1, self.n - 2)
        k = dr.minimum(u_t(dr.floor(s)), self.n - 3)
        return k - 1, s - t(k)


def catmull_rom_weights(f):
    """The Catmull-Rom weights of the four nodes ``k − 1 … k + 2`` at the fraction ``f`` of
    the interval ``[k, k + 1]``: ``c₋₁ = (−f + 2f² − f³)/2``, ``c₀ = (2 − 5f² + 3f³)/2``,
    ``c₁ = (f + 4f² − 3f³)/2``, ``c₂ = (f³ − f²)/2``."""
    f2 = f * f
    f3 = f2 * f
    return (0.5 * (-f + 2 * f2 - f3), 0.5 * (2 - 5 * f2 + 3 * f3),
            0.5 * (f + 4 * f2 - 3 * f3), 0.5 * (f3 - f2))


def catmull_rom_derivatives(f):
    """The derivatives in ``f`` of :func:`catmull_rom_weights`: ``(−1 + 4f − 3f²)/2``,
    ``(−10f + 9f²)/2``, ``(1 + 8f − 9f²)/2``, ``(3f² − 2f)/2``."""
    f2 = f * f
    return (0.5 * (-1 + 4 * f - 3 * f2), 0.5 * (9 * f2 - 10 * f), 0.5 * (1 + 8 * f - 9 * f2), 0.5 * (3 * f2 - 2 * f))

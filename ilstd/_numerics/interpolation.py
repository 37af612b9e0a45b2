"""Cubic interpolation over equally spaced nodes in log σ, shared by the σ stacks of the
body term and of the energy compensation (docs/theory/interfaced-lambertian.md#sigma-stack)."""
from __future__ import annotations

import dataclasses
import math

import drjit as dr

__all__ = ["LogSigmaNodes"]


@dataclasses.dataclass(frozen=True)
class LogSigmaNodes:
    """σ nodes ``exp(u0 + k h)``, ``k = 0 … n − 1``, covering ``[sigma_min, sigma_max]``
    with spacing ``h ≤ step`` in ``u = log σ`` and one node beyond each end (the support
    of the Catmull-Rom cubic)."""

    u0: float
    step: float
    n: int

    @classmethod
    def covering(cls, sigma_min: float, sigma_max: float, step: float) -> "LogSigmaNodes":
        if not 0 < sigma_min <= sigma_max:
            raise ValueError(f"need 0 < sigma_min <= sigma_max, got {sigma_min!r}, {sigma_max!r}")
        if not step > 0:
            raise ValueError(f"'step' must be > 0, got {step!r}")
        lo, hi = math.log(sigma_min), math.log(sigma_max)
        n_inner = max(1, math.ceil((hi - lo) / step - 1e-9))
        h = (hi - lo) / n_inner if hi > lo else step
        return cls(lo - h, h, n_inner + 3)

    def sigmas(self) -> list[float]:
        """The σ of each node."""
        return [math.exp(self.u0 + k * self.step) for k in range(self.n)]

    def weights(self, sigma):
        """``(k, (c₋₁, c₀, c₁, c₂))``: the first of the four nodes ``k − 1 … k + 2`` around
        each lane's σ (clamped to the range) and their Catmull-Rom weights,
        ``c₋₁ = (−f + 2f² − f³)/2``, ``c₀ = (2 − 5f² + 3f³)/2``, ``c₁ = (f + 4f² − 3f³)/2``,
        ``c₂ = (f³ − f²)/2`` at ``log σ = u0 + (k + f) h``; ``k − 1`` is returned."""
        t = type(sigma)
        u_t = dr.uint32_array_t(t)
        s = dr.clip((dr.log(sigma) - self.u0) / self.step, 1, self.n - 2)
        k = dr.minimum(u_t(dr.floor(s)), self.n - 3)
        f = s - t(k)
        f2 = f * f
        f3 = f2 * f
        return k - 1, (0.5 * (-f + 2 * f2 - f3), 0.5 * (2 - 5 * f2 + 3 * f3),
                       0.5 * (f + 4 * f2 - 3 * f3), 0.5 * (f3 - f2))

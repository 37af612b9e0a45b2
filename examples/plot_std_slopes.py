"""Figure 1 (middle) of Ribardière et al. 2017: STD slope distributions on a log scale.

P22(x̃, ỹ), the density of microfacet slopes, against the slope magnitude
``r = tan θm`` for σ = 0.1 and σ = 0.5 and γ ∈ {2, 4, 8, 49}, with Beckmann
(the limit γ → ∞, α = σ) dashed.  The curves are evaluated through ilstd's
kernels: ``P22 = D(m) cos⁴θm`` (docs/theory/std.md#slope-statistics) with ``D`` from
:class:`ilstd.distributions.STD` and :class:`ilstd.distributions.Beckmann`.

What it shows: all curves share the peak region, and γ controls the tail. Small
γ gives heavy (power-law, ∝ r^(−2γ)) tails; as γ grows the tail falls towards
Beckmann's Gaussian, but even at γ = 49 it stays several times above Beckmann
far out (docs/theory/std.md#limits).

Run alone: ``python examples/plot_std_slopes.py [out.png]``.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field

import numpy as np

SIGMAS = (0.1, 0.5)
GAMMAS = (2.0, 4.0, 8.0, 49.0)
#: slopes are plotted on [0, R_MAX_OVER_SIGMA · σ]
R_MAX_OVER_SIGMA = 8.0
POINTS = {"quick": 200, "default": 600, "hq": 2000}
DPI = {"quick": 80, "default": 120, "hq": 200}


@dataclass
class SlopeFigure:
    """What :func:`figure_std_slopes` drew: the PNG and the plotted data."""

    path: str
    #: ``curves[(sigma, gamma)] = (r, p22)``; ``gamma = inf`` is Beckmann
    curves: dict = field(default_factory=dict)


def p22_along_slope(dist, r):
    """P22 at slopes ``(r, 0)`` for the ilstd distribution ``dist`` (float64, LLVM).

    ``m = normalize(−r, 0, 1)`` has ``tan θm = r`` and ``cos⁴θm = 1/(1 + r²)²``,
    so ``P22 = D(m) cos⁴θm`` (docs/theory/std.md#slope-statistics).
    """
    import drjit as dr
    from drjit.llvm import Array3f64, Float64

    r = np.asarray(r, dtype=np.float64)
    m = dr.normalize(Array3f64(Float64(-r), Float64(np.zeros_like(r)), Float64(np.ones_like(r))))
    cos4 = dr.square(dr.square(m.z))
    return (dist.eval(m) * cos4).numpy()


def compute_curves(quality="default"):
    """The curves of the figure: ``{(sigma, gamma): (r, p22)}`` with Beckmann at γ = ∞."""
    from ilstd.distributions import STD, Beckmann

    n = POINTS[quality]
    curves = {}
    for sigma in SIGMAS:
        r = np.linspace(0, R_MAX_OVER_SIGMA * sigma, n)
        for gamma in GAMMAS:
            curves[(sigma, gamma)] = (r, p22_along_slope(STD(sigma, gamma), r))
        curves[(sigma, float("inf"))] = (r, p22_along_slope(Beckmann(sigma), r))
    return curves


def figure_std_slopes(out_dir="out", quality="default"):
    """Draw Figure 1 (middle) into ``out_dir/fig1_std_slopes.png``; returns a :class:`SlopeFigure`."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = compute_curves(quality)
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, "fig1_std_slopes.png")

    fig, axes = plt.subplots(1, len(SIGMAS), figsize=(10, 4), constrained_layout=True)
    colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, len(GAMMAS)))
    for ax, sigma in zip(axes, SIGMAS):
        for gamma, color in zip(GAMMAS, colors):
            r, p = curves[(sigma, gamma)]
            ax.semilogy(r, p, color=color, lw=1.8, label=f"STD, γ = {gamma:g}")
        r, p = curves[(sigma, float("inf"))]
        ax.semilogy(r, p, "k--", lw=1.4, label="Beckmann (γ → ∞)")
        peak = max(float(c[1][0]) for (s, _), c in curves.items() if s == sigma)
        ax.set_ylim(peak * 1e-9, peak * 3)
        ax.set_xlim(0, r[-1])
        ax.set_title(f"σ = {sigma:g}")
        ax.set_xlabel("slope magnitude  r = tan θm")
        ax.set_ylabel("P22(r, 0)")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("STD slope distributions (Ribardière et al. 2017, Fig. 1 middle)")
    fig.savefig(path, dpi=DPI[quality])
    plt.close(fig)
    return SlopeFigure(path=path, curves=curves)


if __name__ == "__main__":
    target = sys.argv[1] if len(sys.argv) > 1 else os.path.join("out", "fig1_std_slopes.png")
    result = figure_std_slopes(os.path.dirname(target) or ".")
    if os.path.abspath(result.path) != os.path.abspath(target):
        os.replace(result.path, target)
    print(target)

"""Report figures (matplotlib PNGs): in-plane slices and a polar lobe plot per material.

The plane of incidence of a sample is the plane through the normal and its ``wi``; the signed
outgoing angle is ``θo = atan2(-wo'_x, wo'_z)`` in the frame rotated by ``-φi`` about the normal,
so that ``θo > 0`` is the mirror side. Measured samples count as in-plane when
``|wo'_y| < 0.08`` (within ~4.6° of the plane).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["plot_slices", "plot_polar", "incidence_slices", "in_plane"]

#: Line style of each fit in the figures.
FIT_STYLES = {"primary": ("k", "-", "fit"), "ggx": ("C0", "--", "GGX (γ = 2)"),
              "beckmann": ("C3", ":", "Beckmann (γ = ∞)")}
MAX_PANELS = 9
_IN_PLANE = 0.08


def incidence_slices(theta_i: np.ndarray, max_panels: int = MAX_PANELS) -> list[float]:
    """The distinct measured θi (radians), at most ``max_panels`` of them evenly chosen."""
    values = np.unique(np.round(np.asarray(theta_i, dtype=np.float64), 6))
    if len(values) > max_panels:
        values = values[np.unique(np.linspace(0, len(values) - 1, max_panels).round().astype(int))]
    return [float(v) for v in values]


def in_plane(wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mask of the samples near their plane of incidence, signed θo in degrees)."""
    phi = np.arctan2(wi[:, 1], wi[:, 0])
    c, s = np.cos(phi), np.sin(phi)
    x = c * wo[:, 0] + s * wo[:, 1]
    y = -s * wo[:, 0] + c * wo[:, 1]
    return np.abs(y) < _IN_PLANE, np.degrees(np.arctan2(-x, wo[:, 2]))


def _lines(theta_i: float, params: Mapping[str, Any], n: int = 121):
    """Signed θo (degrees) and the mean-RGB f_r of ``params`` in the plane of incidence."""
    from ..fit import eval_brdf
    t = np.radians(np.linspace(-88.0, 88.0, n))
    wo = np.stack([-np.sin(t), np.zeros_like(t), np.cos(t)], -1)
    wi = np.tile([math.sin(theta_i), 0.0, math.cos(theta_i)], (n, 1))
    f = eval_brdf(wi, wo, params["sigma"], params["gamma"], params["ni"], params["kd"])
    return np.degrees(t), f.mean(-1)


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_slices(data, params: Mapping[str, Mapping[str, Any]], out: str) -> str:
    """One panel per measured θi: measured f_r (dots, mean of RGB, in-plane samples) and the
    fits of ``params`` ({'primary', 'ggx', 'beckmann'} -> parameters) as lines; log scale."""
    plt = _pyplot()
    mask, theta_o = in_plane(data.wi, data.wo)
    slices = incidence_slices(data.theta_i)
    fig, axes = plt.subplots(1, len(slices), figsize=(2.3 * len(slices), 2.5), squeeze=False,
                             sharey=True)
    for ax, ti in zip(axes[0], slices):
        sel = mask & (np.abs(data.theta_i - ti) < 1e-5)
        ax.plot(theta_o[sel], data.f[sel].mean(-1), ".", color="0.45", ms=3, label="measured")
        for key, p in params.items():
            color, style, label = FIT_STYLES[key]
            x, y = _lines(ti, p)
            ax.plot(x, y, style, color=color, lw=1.2, label=label)
        ax.set_yscale("log")
        ax.set_title(f"θi = {math.degrees(ti):.0f}°", fontsize=9)
        ax.set_xlabel("θo (°, > 0 mirror side)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("f_r (1/sr), mean RGB", fontsize=8)
    axes[0][-1].legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def plot_polar(data, params: Mapping[str, Mapping[str, Any]], out: str) -> str:
    """Polar plot of f_r cos θo (mean of RGB) in the plane of incidence at each measured θi:
    measured (dots) and the primary fit (lines)."""
    plt = _pyplot()
    mask, theta_o = in_plane(data.wi, data.wo)
    fig, ax = plt.subplots(subplot_kw={"projection": "polar"}, figsize=(4.6, 2.8))
    ax.set_thetamin(-90)
    ax.set_thetamax(90)
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    for i, ti in enumerate(incidence_slices(data.theta_i)):
        color = f"C{i % 10}"
        sel = mask & (np.abs(data.theta_i - ti) < 1e-5)
        cos_o = np.cos(np.radians(theta_o[sel]))
        ax.plot(np.radians(theta_o[sel]), data.f[sel].mean(-1) * cos_o, ".", color=color, ms=2)
        x, y = _lines(ti, params["primary"])
        ax.plot(np.radians(x), y * np.cos(np.radians(x)), "-", color=color, lw=1,
                label=f"{math.degrees(ti):.0f}°")
    ax.set_title("f_r cos θo: measured (dots), fit (lines)", fontsize=8)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, title="θi", title_fontsize=6, loc="center left", bbox_to_anchor=(1.05, 0.4))
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out

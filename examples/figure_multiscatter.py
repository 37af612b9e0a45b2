"""Figure 6 of the paper: single scattering against multiple bounces between microfacets.

Rough Lambertian microfacets (ni = 1) with the STD, γ = 8, σ = 0.7, Smith masking,
rendered three times with the ``ilstd`` plugin's ``multiscatter`` option:
``'none'`` (single scattering: the light that would bounce again is lost),
``'walk'`` (the stochastic Smith random walk, Heitz et al. 2016) and
``'compensate'`` (the deterministic Kulla–Conty lobe).  Below the renders, the
directional albedo against θi for Kd = 1: single scattering loses up to a
third of the light at this roughness; both multiple-scattering modes give it back.
"""
from __future__ import annotations

import math
import os

import numpy as np

from figures_render import RenderFigure, _grid, _mitsuba, render_sphere

#: The material of the paper's Figure 6 (Kd chosen bright so that the bounces show).  At γ = 8
#: 16 collisions keep all but < 0.1 % of the light (the albedo curve below checks it).
FIG6 = {"sigma": 0.7, "gamma": 8.0, "ni": 1.0, "gaf": "smith", "max_bounces": 16}
FIG6_KD = [0.9, 0.75, 0.55]
MODES = (("none", "single scattering"), ("walk", "multiple: random walk"),
         ("compensate", "multiple: compensation"))


def albedo_curves(theta_deg, n=20000, seed=0):
    """Directional albedo (Kd = 1) of each mode at the incidences ``theta_deg``, by the mean
    sample weight of the plugin (``{mode: array}``)."""
    mi = _mitsuba()
    import drjit as dr
    out = {}
    for mode, _ in MODES:
        bsdf = mi.load_dict({"type": "ilstd", "kd": {"type": "rgb", "value": 1.0},
                             "multiscatter": mode, **FIG6})
        rng = np.random.default_rng(seed)
        th = np.radians(np.repeat(np.asarray(theta_deg, dtype=np.float64), n))   # one call for all θi
        si = dr.zeros(mi.SurfaceInteraction3f, th.size)
        si.wi = mi.Vector3f(mi.Float(np.sin(th)), 0.0, mi.Float(np.cos(th)))
        s1 = mi.Float(rng.random(th.size))
        s2 = mi.Point2f(mi.Float(rng.random(th.size)), mi.Float(rng.random(th.size)))
        _, w = bsdf.sample(mi.BSDFContext(), si, s1, s2)
        vals = np.asarray(w.numpy())[0].reshape(len(theta_deg), n).mean(axis=1)
        out[mode] = np.array(vals)
    return out


def figure_multiple_scattering(out_dir="out", quality="default"):
    """Figure 6: rough Lambertian (γ = 8, σ = 0.7, Smith), single against multiple bounces."""
    res = RenderFigure(path=os.path.join(out_dir, "fig6_multiple_scattering.png"))
    row, titles = [], []
    for mode, title in MODES:
        img = render_sphere({"type": "ilstd", "kd": {"type": "rgb", "value": FIG6_KD},
                             "multiscatter": mode, **FIG6}, quality)
        res.images[mode] = img
        row.append(img)
        titles.append(title)
    theta = np.array([0.0, 20.0, 40.0, 60.0, 75.0, 85.0])
    res.curves = {"theta": theta, **albedo_curves(theta, 4000 if quality == "quick" else 20000)}

    def plot(ax):
        for (mode, title), style in zip(MODES, ("-o", "--s", ":^")):
            ax.plot(theta, res.curves[mode], style, label=title)
        ax.set_ylim(0, 1.1)
        ax.set_xlabel("θi (°)")
        ax.set_ylabel("directional albedo, Kd = 1")
        ax.legend(fontsize=8)

    _grid(res.path, [row], [titles],
          "Figure 6: rough Lambertian, γ = 8, σ = 0.7, Smith: single scattering vs multiple bounces", plot)
    return res

"""The rendered figures of the demo: the paper's Figures 1 (left/right), 3, 4 and 5.

Each ``figure_*(out_dir, quality)`` writes one PNG and returns a
:class:`RenderFigure` whose ``path`` is the image and whose ``images`` hold
the linear renders (so tests can check that parameters change the pictures).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

#: (resolution, spp) per quality level.
SETTINGS = {"quick": (32, 4), "default": (96, 32), "hq": (256, 256)}


@dataclass
class RenderFigure:
    path: str
    images: dict = field(default_factory=dict)
    curves: dict = field(default_factory=dict)


def _mitsuba():
    import mitsuba as mi
    if mi.variant() != "llvm_ad_rgb":
        mi.set_variant("llvm_ad_rgb")
    import ilstd
    ilstd.register()
    return mi


def render_sphere(bsdf, quality, seed=1):
    """Linear RGB render (H×W×3 numpy) of the preview scene with ``bsdf``."""
    mi = _mitsuba()
    from ilstd.preview import preview_scene
    res, spp = SETTINGS[quality]
    img = mi.render(mi.load_dict(preview_scene(bsdf, res, spp)), seed=seed)
    return np.asarray(img)


def _to_srgb(img):
    x = np.clip(img, 0, None)
    x = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.clip(x, 0, 1)


def _grid(out, rows, titles, suptitle=None, extra=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n_rows = len(rows) + (1 if extra else 0)
    cols = max(len(r) for r in rows)
    fig, axes = plt.subplots(n_rows, cols, figsize=(2.3 * cols, 2.4 * n_rows), squeeze=False)
    for i, row in enumerate(rows):
        for j in range(cols):
            ax = axes[i, j]
            ax.axis("off")
            if j < len(row):
                ax.imshow(_to_srgb(row[j]))
                ax.set_title(titles[i][j], fontsize=8)
    if extra:
        for j in range(cols):
            axes[-1, j].axis("off")
        ax = fig.add_subplot(n_rows, 1, n_rows)
        extra(ax)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    fig.tight_layout()
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


KD = [0.55, 0.25, 0.12]


def figure_sigma_gamma(out_dir="out", quality="default"):
    """Figure 4 on the paper's grid: σ ∈ {0.1, 0.3} × γ ∈ {1.55, 8}, ni = 1.5."""
    res = RenderFigure(path=os.path.join(out_dir, "fig4_sigma_gamma.png"))
    rows = [(f"σ = {s}", [{"ni": 1.5, "sigma": s, "gamma": g} for g in (1.55, 8.0)]) for s in (0.1, 0.3)]
    return _sphere_grid(res, rows, quality, lambda name, p: f"σ={p['sigma']}, γ={p['gamma']:g}",
                        lambda p: f"σ = {p['sigma']}, γ = {p['gamma']:g}",
                        "Figure 4: σ (rows) and γ (columns), ni = 1.5")


def _sphere_grid(res, rows_spec, quality, key, title, suptitle):
    """Render a grid of spheres, a row per ``(name, [plugin parameters])`` of ``rows_spec``,
    into ``res.images[key(name, p)]`` and the picture ``res.path``."""
    rows, titles = [], []
    for name, specs in rows_spec:
        row, trow = [], []
        for p in specs:
            img = render_sphere({"type": "ilstd", "kd": {"type": "rgb", "value": KD}, **p}, quality)
            res.images[key(name, p)] = img
            row.append(img)
            trow.append(title(p))
        rows.append(row)
        titles.append(trow)
    _grid(res.path, rows, titles, suptitle)
    return res


def roughness_maps(n=128):
    """Two raw (H, W, 1) float32 maps over the sphere's (u, v): σ between 0.03 and 0.5 in
    24 smooth stripes along u (around the sphere, across the highlight), and γ stepping
    between 1.6 and 20 in bands along v."""
    u = (np.arange(n) + 0.5) / n
    sigma = np.broadcast_to(0.03 + 0.47 * (0.5 - 0.5 * np.cos(2 * np.pi * 24 * u))[None, :], (n, n))
    gamma = np.broadcast_to(np.where((np.arange(n) // (n // 4)) % 2 == 0, 1.6, 20.0)[:, None], (n, n))
    as_map = lambda a: np.ascontiguousarray(a, dtype=np.float32)[..., None]   # noqa: E731
    return as_map(sigma), as_map(gamma)


def figure_textured(out_dir="out", quality="default"):
    """A sphere whose σ and γ vary across the surface through bitmap textures, beside the
    same sphere at the maps' mean σ: something Mitsuba's ``roughplastic`` cannot do."""
    mi = _mitsuba()
    sigma, gamma = roughness_maps()
    res = RenderFigure(path=os.path.join(out_dir, "fig_textured_roughness.png"))
    tex = lambda a: {"type": "bitmap", "bitmap": mi.Bitmap(a), "raw": True}   # noqa: E731
    cases = {
        "σ texture, γ = 2": {"sigma": tex(sigma), "gamma": 2.0},
        "σ and γ textures": {"sigma": tex(sigma), "gamma": tex(gamma)},
        "uniform σ = 0.27, γ = 2": {"sigma": round(float(sigma.mean()), 2), "gamma": 2.0},
    }
    row = []
    for name, p in cases.items():
        img = render_sphere({"type": "ilstd", "kd": {"type": "rgb", "value": KD}, "ni": 1.5, **p},
                            quality)
        res.images[name] = img
        row.append(img)
    _grid(res.path, [row], [list(cases)],
          "Textured roughness: σ stripes 0.03–0.5 around the sphere, γ bands 1.6 / 20")
    return res


def figure_spheres(out_dir="out", quality="default"):
    """Figure 1 (left, right): rows varying γ and σ, for ni = 1.5 and ni = 1."""
    rows_spec = {
        "specular, σ = 0.1": [{"ni": 1.5, "sigma": 0.1, "gamma": g} for g in (2.0, 4.0, 8.0, 49.0)],
        "specular, γ = 2": [{"ni": 1.5, "sigma": s, "gamma": 2.0} for s in (0.1, 0.3, 0.5)],
        "Lambertian, σ = 0.5": [{"ni": 1.0, "sigma": 0.5, "gamma": g} for g in (2.0, 4.0, 8.0, 49.0)],
        "Lambertian, γ = 2": [{"ni": 1.0, "sigma": s, "gamma": 2.0} for s in (0.1, 0.5, 1.0)],
    }
    res = RenderFigure(path=os.path.join(out_dir, "fig1_spheres.png"))
    return _sphere_grid(res, list(rows_spec.items()), quality,
                        lambda name, p: f"{name}: σ={p['sigma']}, γ={p['gamma']:g}",
                        lambda p: f"σ={p['sigma']}, γ={p['gamma']:g}, ni={p['ni']}",
                        "Rough specular (ni = 1.5) and rough Lambertian (ni = 1) IL microfacets")


def figure_flat_body(out_dir="out", quality="default"):
    """Figure 3: the body BRDF of a flat IL surface, Kd = 0.6, ni ∈ {1, 1.2, 1.33, 1.5}."""
    import drjit as dr
    mi = _mitsuba()
    from ilstd.il import flat_body
    res = RenderFigure(path=os.path.join(out_dir, "fig3_flat_body.png"))
    nis = (1.0, 1.2, 1.33, 1.5)
    theta_o = np.linspace(0, 89.5, 180)
    for ni in nis:
        v = flat_body(mi.Float(1.0), mi.Float(np.cos(np.radians(theta_o))), mi.Float(ni), mi.Float(0.6))
        res.curves[ni] = np.asarray(dr.ravel(v))
    row = []
    for ni in nis:
        img = render_sphere({"type": "ilstd", "sigma": 0.02, "gamma": 2.0, "ni": ni,
                             "kd": {"type": "rgb", "value": 0.6}}, quality)
        res.images[f"ni={ni}"] = img
        row.append(img)

    def plot(ax):
        for ni in nis:
            ax.plot(theta_o, res.curves[ni], label=f"ni = {ni}")
        ax.set_xlabel("θo (°), θi = 0")
        ax.set_ylabel("f_b (1/sr)")
        ax.set_title("Flat IL body BRDF, Kd = 0.6", fontsize=9)
        ax.legend(fontsize=8)

    _grid(res.path, [row], [[f"ni = {ni}, σ = 0.02" for ni in nis]],
          "Figure 3: flat interfaced Lambertian; the body darkens towards grazing as ni grows", plot)
    return res


def figure_gaf(out_dir="out", quality="default"):
    """Figure 5: Smith (height-correlated) against Torrance–Sparrow V-cavities, γ = 1.75, σ = 0.5, ni = 1.5."""
    import drjit as dr
    mi = _mitsuba()
    from ilstd.distributions import STD
    from ilstd.il import InterfacedLambertian
    res = RenderFigure(path=os.path.join(out_dir, "fig5_smith_vs_vcavity.png"))
    row, titles = [], []
    for gaf in ("smith", "vcavity"):
        img = render_sphere({"type": "ilstd", "sigma": 0.5, "gamma": 1.75, "ni": 1.5, "gaf": gaf,
                             "kd": {"type": "rgb", "value": KD}}, quality)
        res.images[gaf] = img
        row.append(img)
        titles.append("Smith" if gaf == "smith" else "Torrance–Sparrow (V-cavity)")
    theta_o = np.linspace(-89, 89, 179)
    to = np.radians(theta_o)
    wo = mi.Vector3f(np.sin(to), 0 * to, np.cos(to))
    ti = math.radians(60)
    wi = mi.Vector3f(-math.sin(ti), 0.0, math.cos(ti))
    for gaf in ("smith", "vcavity"):
        model = InterfacedLambertian(STD(mi.Float(0.5), mi.Float(1.75)), mi.Float(1.5), mi.Float(0.6), gaf=gaf)
        res.curves[gaf] = np.asarray(dr.ravel(model.eval(wi, wo)))

    def plot(ax):
        for gaf, lab in (("smith", "Smith"), ("vcavity", "V-cavity")):
            ax.plot(theta_o, res.curves[gaf], label=lab)
        ax.set_yscale("log")
        ax.set_xlabel("θo (°) in the plane of incidence, θi = 60°")
        ax.set_ylabel("f (1/sr), Kd = 0.6")
        ax.legend(fontsize=8)

    _grid(res.path, [row], [titles], "Figure 5: γ = 1.75, σ = 0.5, ni = 1.5", plot)
    return res

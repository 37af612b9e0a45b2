"""Rows of spheres like the paper's Figures 1 and 4: γ ∈ {2, 4, 8, 49} and σ ∈ {0.1, 0.3, 0.5},
for rough specular microfacets (ni = 1.5) and rough Lambertian microfacets (ni = 1.0).

    python examples/render_spheres.py [--out out/spheres.png] [--resolution 96] [--spp 64]

Each sphere sits on a floor in the procedural preview scene of
:mod:`ilstd.preview`; the material is the ``ilstd`` plugin.
"""
from __future__ import annotations

import argparse
import os

import mitsuba as mi
import numpy as np

from ilstd.preview import preview_scene


def render_row(params, resolution=96, spp=64, progress=None):
    """Render one sphere per parameter dict (merged into the plugin dict); returns sRGB uint8 tiles."""
    tiles = []
    for p in params:
        bsdf = {"type": "ilstd", "kd": {"type": "rgb", "value": [0.55, 0.25, 0.12]}, **p}
        img = mi.render(mi.load_dict(preview_scene(bsdf, resolution, spp)), seed=1)
        tiles.append(np.asarray(mi.Bitmap(img).convert(
            mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)))
        if progress is not None:
            progress.update(1)
    return tiles


ROWS = {
    "gamma, ni = 1.5, sigma = 0.1": [{"ni": 1.5, "sigma": 0.1, "gamma": g} for g in (2.0, 4.0, 8.0, 49.0)],
    "sigma, ni = 1.5, gamma = 2": [{"ni": 1.5, "sigma": s, "gamma": 2.0} for s in (0.1, 0.3, 0.5)],
    "gamma, ni = 1.0, sigma = 0.5": [{"ni": 1.0, "sigma": 0.5, "gamma": g} for g in (2.0, 4.0, 8.0, 49.0)],
    "sigma, ni = 1.0, gamma = 2": [{"ni": 1.0, "sigma": s, "gamma": 2.0} for s in (0.1, 0.3, 0.5)],
}


def render_figure(out, resolution=96, spp=64, progress=None):
    """Render every row of :data:`ROWS` into one PNG; returns the tiles per row."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = {name: render_row(p, resolution, spp, progress) for name, p in ROWS.items()}
    cols = max(len(r) for r in rows.values())
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.2 * cols, 2.3 * len(rows)), squeeze=False)
    for i, (name, tiles) in enumerate(rows.items()):
        for j in range(cols):
            ax = axes[i, j]
            ax.axis("off")
            if j < len(tiles):
                ax.imshow(tiles[j])
                p = ROWS[name][j]
                ax.set_title(f"σ={p['sigma']}, γ={p['gamma']:g}, ni={p['ni']}", fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/fig1_fig4_spheres.png")
    ap.add_argument("--resolution", type=int, default=96)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    args = ap.parse_args(argv)
    mi.set_variant(args.variant)
    import ilstd
    ilstd.register()
    render_figure(args.out, args.resolution, args.spp)
    print(args.out)


if __name__ == "__main__":
    main()

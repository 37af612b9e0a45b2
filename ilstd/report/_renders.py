"""The measured and the fitted material rendered in the same small scene, and their difference.

The scene is :func:`ilstd.preview.preview_scene` without the floor: a unit sphere under the
procedural environment and a point light, path traced with the same seed for both materials.
The measured material is Mitsuba's ``measured`` plugin for an RGL ``.bsdf`` file and ilstd's
``merl`` plugin for a MERL ``.binary`` file; the fitted one is the ``ilstd`` plugin.

Image-space difference (a = measured render, b = fitted render, linear RGB, over the pixels
``P`` where the sphere is seen and the three channels)::

    image_rel_diff = Σ_P |a − b| / Σ_P a

i.e. the mean absolute difference relative to the mean measured radiance on the sphere. It
includes the Monte Carlo noise of both renders, so its noise floor is reported beside it:
``image_rel_noise``, the same quantity between two renders of the measured material with
different seeds. A fit is as good as the renders can tell when the two are close.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["render_comparison", "image_rel_diff", "measured_plugin"]

#: Colour scale of the difference image: mean_c |a − b| per pixel, relative to the mean
#: measured value on the sphere; this value is white.
DIFF_SCALE = 0.5


def measured_plugin(path: str) -> dict[str, Any]:
    """The Mitsuba plugin dict of a measured file (``measured`` for .bsdf, ``merl`` for .binary)."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".bsdf":
        return {"type": "measured", "filename": path}
    if ext == ".binary":
        return {"type": "merl", "filename": path}
    raise ValueError(f"no Mitsuba plugin for {path!r}: expected a .bsdf or .binary file")


def fitted_plugin(params: Mapping[str, Any]) -> dict[str, Any]:
    """The ``ilstd`` plugin dict of fitted parameters."""
    return {"type": "ilstd", "sigma": float(params["sigma"]), "gamma": float(params["gamma"]),
            "ni": float(params["ni"]), "kd": {"type": "rgb", "value": [float(k) for k in params["kd"]]}}


def image_rel_diff(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """``Σ_mask |a − b| / Σ_mask a`` over the pixels of ``mask`` and the channels."""
    a_m, b_m = a[mask], b[mask]
    total = float(a_m.sum())
    if not mask.any() or not total > 0:
        raise ValueError("the measured render is black where the sphere is seen")
    return float(np.abs(a_m - b_m).sum() / total)


def _render(bsdf, resolution, spp, seed, integrator="path"):
    import mitsuba as mi

    from ..preview import preview_scene
    scene = preview_scene(bsdf, resolution, spp, floor=False, max_depth=4)
    if integrator == "aov":
        scene["integrator"] = {"type": "aov", "aovs": "depth:depth"}
    return np.asarray(mi.render(mi.load_dict(scene), seed=seed), dtype=np.float64)


def _write_png(img, path):
    import mitsuba as mi
    bmp = mi.Bitmap(np.ascontiguousarray(img, dtype=np.float32))
    bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True).write(path)
    return path


def _write_diff_png(a, b, mask, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ref = a[mask].mean()
    d = np.abs(a - b).mean(-1) / ref
    plt.imsave(path, np.clip(d / DIFF_SCALE, 0, 1), cmap="magma", vmin=0, vmax=1)
    return path


def render_comparison(path: str, params: Mapping[str, Any], out_dir: str, *, resolution: int = 128,
                      spp: int = 16, seed: int = 0) -> dict[str, Any]:
    """Render the measured file and the fitted ``params``; write three PNGs into ``out_dir``.

    Returns ``{"images": {"render_measured", "render_fit", "render_diff"}: paths,
    "image_rel_diff": float, "image_rel_noise": float}`` (see the module docstring).
    """
    a = _render(measured_plugin(path), resolution, spp, seed)
    a_again = _render(measured_plugin(path), resolution, spp, seed + 1)
    b = _render(fitted_plugin(params), resolution, spp, seed)
    mask = _render({"type": "diffuse"}, resolution, 1, seed, integrator="aov")[..., 0] > 0
    images = {"render_measured": _write_png(a, os.path.join(out_dir, "render_measured.png")),
              "render_fit": _write_png(b, os.path.join(out_dir, "render_fit.png")),
              "render_diff": _write_diff_png(a, b, mask, os.path.join(out_dir, "render_diff.png"))}
    return {"images": images, "image_rel_diff": image_rel_diff(a, b, mask),
            "image_rel_noise": image_rel_diff(a, a_again, mask)}

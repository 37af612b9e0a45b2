"""A procedural material-preview scene for the ``ilstd`` plugin (no files needed).

One unit sphere on a floor, seen from the front, under a procedural
latitude-longitude environment (sky gradient, dark ground, a small warm sun)
and a point light.  Used by the command-line ``ilstd render``, the examples,
the demo and the benchmarks.
"""
from __future__ import annotations

import numpy as np

__all__ = ["environment", "preview_scene"]


def environment(width: int = 64) -> np.ndarray:
    """Procedural RGB environment map (float32, ``width/2 × width × 3``)."""
    h = width // 2
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = (np.arange(width) + 0.5) / width * 2 * np.pi
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    up = np.cos(th)
    sky = np.clip(up, 0, 1)[..., None] * np.array([0.5, 0.6, 0.8]) + 0.05
    ground = np.clip(-up, 0, 1)[..., None] * np.array([0.08, 0.07, 0.06])
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    sun = np.array([0.5, 0.3, 0.81])
    sun /= np.linalg.norm(sun)
    spot = np.exp(-((1 - d @ sun) / 0.003))[..., None] * np.array([40.0, 36.0, 30.0])
    return (sky + ground + spot).astype(np.float32)


def preview_scene(bsdf: dict, resolution: int | tuple[int, int] = 96, spp: int = 64,
                  integrator: str = "path", max_depth: int = 6, floor: bool = True) -> dict:
    """Scene dict with ``bsdf`` (a plugin dict) on a unit sphere.

    ``resolution`` is an int (square) or ``(width, height)``.
    """
    import mitsuba as mi
    w, h = (resolution, resolution) if isinstance(resolution, int) else resolution
    scene = {
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": max_depth},
        "sensor": {
            "type": "perspective", "fov": 30,
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, -4.2, 0.6], target=[0, 0, 0],
                                                       up=[0, 0, 1]),
            "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "env": {"type": "envmap", "bitmap": mi.Bitmap(environment()),
                "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], 90)},
        "light": {"type": "point", "position": [3, -3, 4],
                  "intensity": {"type": "rgb", "value": 25.0}},
        "sphere": {"type": "sphere", "bsdf": bsdf},
    }
    if floor:
        scene["floor"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().translate([0, 0, -1]).scale(4),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "checkerboard",
                     "color0": {"type": "rgb", "value": 0.2}, "color1": {"type": "rgb", "value": 0.4},
                     "to_uv": mi.ScalarTransform4f().scale([6, 6, 1])}},
        }
    return scene

"""The shared benchmark and test scene: a sphere on a floor under an environment and a point light.

Everything is made in code (no files): a small procedural sky envmap (a bitmap
built with NumPy, or a constant emitter), a point light, a unit sphere resting on
a square floor, and a perspective camera.  The material is one BSDF, defined once
at the top level with the id ``mat`` and referenced by both shapes (so
``mi.traverse(scene)`` exposes it as ``mat.*``), unless ``floor_bsdf`` is given.

Used by ``benchmarks/bench_bsdf.py`` and ``tests/test_render_gradients.py``::

    import mitsuba as mi; mi.set_variant('llvm_ad_rgb'); import ilstd
    from benchmarks.scene import make_scene
    scene = make_scene({'type': 'ilstd', 'sigma': 0.3}, res=64, integrator='prb', max_depth=3)
"""
from __future__ import annotations

import numpy as np

__all__ = ["make_scene", "sky_bitmap", "MATERIAL_ID"]

#: The id of the shared material (``mi.traverse`` keys are ``mat.<param>``).
MATERIAL_ID = "mat"


def sky_bitmap(width=32, height=16):
    """A smooth procedural latitude-longitude sky (RGB float32 array, H x W x 3).

    Bright bluish zenith, warm horizon, dark ground, and a soft brighter patch at
    one azimuth, so the lighting is directional but has no sharp features.
    """
    v = (np.arange(height) + 0.5) / height            # 0 = top (zenith), 1 = bottom
    u = (np.arange(width) + 0.5) / width
    theta = v * np.pi
    phi = u * 2 * np.pi
    cz = np.cos(theta)[:, None] * np.ones((1, width))
    sky = np.clip(cz, 0, 1)
    patch = np.exp(-((phi[None, :] - 1.3) ** 2) / 0.3) * np.exp(-((theta[:, None] - 1.0) ** 2) / 0.2)
    r = 0.15 + 0.55 * sky + 0.9 * patch + 0.2 * (1 - np.abs(cz))
    g = 0.18 + 0.65 * sky + 0.8 * patch + 0.15 * (1 - np.abs(cz))
    b = 0.25 + 0.95 * sky + 0.6 * patch + 0.05 * (1 - np.abs(cz))
    img = np.stack([r, g, b], axis=-1)
    img[cz < -0.05] *= 0.2                            # darker below the horizon
    return np.ascontiguousarray(img, dtype=np.float32)


def make_scene(bsdf, *, res=256, integrator="path", max_depth=6, env="sky",
               point_light=True, floor_bsdf=None, sampler="independent", spp=16,
               extra_integrator=None):
    """Build the scene with ``mi.load_dict``.

    - ``bsdf``: the material dict (e.g. ``{'type': 'ilstd', ...}``), shared by
      the sphere and the floor unless ``floor_bsdf`` is given.
    - ``res``: square film resolution.  ``integrator``: ``path``, ``prb``, ...
    - ``env``: ``'sky'`` (procedural bitmap envmap), ``'constant'`` or ``None``.
    - ``point_light``: add a point light above and to the side.
    - ``floor_bsdf``: a separate dict for the floor (default: the same ``mat``).
    - ``spp``: the sampler's default sample count (``mi.render(spp=...)`` overrides it).
    """
    import mitsuba as mi

    integ = {"type": integrator, "max_depth": max_depth}
    if extra_integrator:
        integ.update(extra_integrator)
    scene = {
        "type": "scene",
        "integrator": integ,
        MATERIAL_ID: dict(bsdf),
        "sensor": {
            "type": "perspective",
            "fov": 40,
            "to_world": mi.ScalarTransform4f().look_at(origin=[0.0, -4.6, 1.9],
                                                        target=[0.0, 0.0, 0.0],
                                                        up=[0.0, 0.0, 1.0]),
            "sampler": {"type": sampler, "sample_count": spp},
            "film": {"type": "hdrfilm", "width": res, "height": res,
                     "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        },
        "sphere": {"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 1.0,
                   "bsdf": {"type": "ref", "id": MATERIAL_ID}},
        "floor": {"type": "rectangle",
                  "to_world": mi.ScalarTransform4f().translate([0.0, 0.0, -1.0]).scale(4.0),
                  "bsdf": ({"type": "ref", "id": MATERIAL_ID} if floor_bsdf is None
                           else dict(floor_bsdf))},
    }
    if env == "sky":
        scene["env"] = {"type": "envmap", "bitmap": mi.Bitmap(sky_bitmap()),
                        "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], 90)}
    elif env == "constant":
        scene["env"] = {"type": "constant", "radiance": {"type": "rgb", "value": 0.8}}
    elif env is not None:
        raise ValueError(f"env must be 'sky', 'constant' or None, got {env!r}")
    if point_light:
        scene["light"] = {"type": "point", "position": [2.5, -2.0, 3.5],
                          "intensity": {"type": "rgb", "value": [12.0, 11.0, 10.0]}}
    return mi.load_dict(scene)

"""The half/difference (Rusinkiewicz) geometry of MERL's isotropic BRDF tables (NumPy).

A pair of directions ``(wi, wo)`` (local frame, z = normal, both pointing away) has the half
vector ``h = (wi + wo)/|wi + wo| = (cos φh sin θh, sin φh sin θh, cos θh)`` and the difference
vector ``d = R_y(-θh) R_z(-φh) wi = (cos φd sin θd, sin φd sin θd, cos θd)``: ``wi`` seen from
a frame whose pole is ``h`` (Rusinkiewicz, *A New Change of Variables for Efficient BRDF
Representation*, EGWR 1998; Matusik et al., *A Data-Driven Reflectance Model*, SIGGRAPH 2003,
whose reference reader ``BRDFRead.cpp`` computes the angles this way).

Bins, ``(ih, id, ip)`` of a ``90 × 90 × 180`` table, as in ``BRDFRead.cpp``:

* ``ih = ⌊sqrt(θh/(π/2)) · 90⌋`` (square-root warp: fine bins near the specular peak);
* ``id = ⌊θd/(π/2) · 90⌋``;
* ``ip = ⌊φd/π · 180⌋`` after ``φd += π`` for ``φd < 0`` (reciprocity: ``φd`` and ``φd + π``
  describe the same pair with ``wi`` and ``wo`` swapped);

each clamped to its range.  The bin centre is at the middle of the bin in these (warped)
coordinates: ``θh = ((ih + ½)/90)² π/2``, ``θd = (id + ½)/90 · π/2``, ``φd = (ip + ½)/180 · π``;
its directions are ``wi = R_y(θh) d`` and ``wo = R_y(θh) (-dx, -dy, dz)`` (``φh = 0``: the
BRDF is isotropic).
"""
from __future__ import annotations

import numpy as np

#: bins of θh, θd and φd, the header of every isotropic MERL file
DIMS = (90, 90, 180)


def half_diff_angles(wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(θh, θd, φd)`` of unit direction pairs (N×3 each); φd in (-π, π].

    Where ``wi + wo`` vanishes the half vector is taken as the normal.
    """
    h = wi + wo
    norm = np.linalg.norm(h, axis=1)
    degenerate = norm < 1e-12
    h = np.where(degenerate[:, None], [0.0, 0.0, 1.0], h / np.where(degenerate, 1.0, norm)[:, None])
    cos_th = np.clip(h[:, 2], -1.0, 1.0)
    sin_th = np.hypot(h[:, 0], h[:, 1])
    has_phi = sin_th > 0
    safe = np.where(has_phi, sin_th, 1.0)
    cos_ph = np.where(has_phi, h[:, 0] / safe, 1.0)
    sin_ph = np.where(has_phi, h[:, 1] / safe, 0.0)
    x1 = wi[:, 0] * cos_ph + wi[:, 1] * sin_ph        # R_z(-φh) wi
    y1 = -wi[:, 0] * sin_ph + wi[:, 1] * cos_ph
    z1 = wi[:, 2]
    dx = x1 * cos_th - z1 * sin_th                     # R_y(-θh)
    dz = x1 * sin_th + z1 * cos_th
    theta_d = np.arccos(np.clip(dz, -1.0, 1.0))
    return np.arccos(cos_th), theta_d, np.arctan2(y1, dx)


def bin_index(theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray) -> np.ndarray:
    """``(ih, id, ip)`` bins (N×3 int64) of half/difference angles (see the module docstring)."""
    nh, nd, nphi = DIMS
    ih = np.floor(np.sqrt(np.clip(theta_h, 0.0, None) / (np.pi / 2)) * nh)
    idd = np.floor(theta_d / (np.pi / 2) * nd)
    ip = np.floor(np.where(phi_d < 0, phi_d + np.pi, phi_d) / np.pi * nphi)
    return np.stack([np.clip(ih, 0, nh - 1), np.clip(idd, 0, nd - 1), np.clip(ip, 0, nphi - 1)],
                    axis=1).astype(np.int64)


def bin_centre_angles(index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(θh, θd, φd)`` at the centres of the bins ``index`` (N×3 int)."""
    nh, nd, nphi = DIMS
    theta_h = ((index[:, 0] + 0.5) / nh) ** 2 * (np.pi / 2)
    theta_d = (index[:, 1] + 0.5) / nd * (np.pi / 2)
    phi_d = (index[:, 2] + 0.5) / nphi * np.pi
    return theta_h, theta_d, phi_d


def directions(theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(wi, wo)`` (N×3 each) of half/difference angles at ``φh = 0``."""
    dx = np.sin(theta_d) * np.cos(phi_d)
    dy = np.sin(theta_d) * np.sin(phi_d)
    dz = np.cos(theta_d)
    c, s = np.cos(theta_h), np.sin(theta_h)
    wi = np.stack([dx * c + dz * s, dy, -dx * s + dz * c], axis=1)
    wo = np.stack([-dx * c + dz * s, -dy, dx * s + dz * c], axis=1)
    return wi, wo


def all_bins() -> np.ndarray:
    """Every bin ``(ih, id, ip)`` (N×3 int64) in file order (C order, φd fastest)."""
    grids = np.meshgrid(*(np.arange(n) for n in DIMS), indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1).astype(np.int64)

"""Measured isotropic RGB BRDFs from the RGL material database (Mitsuba ``.bsdf`` files).

Each file is a Mitsuba ``tensor_file`` (:func:`~ilstd.data.read_tensor_file`): per incidence
elevation, an ``n × n`` grid of RGB samples in a warped space of the half vector, with the
per-slice tables of the warp, the NDF and the projected area that undo its Jacobian (Dupuy &
Jakob, *An Adaptive Parameterization for Efficient Material Acquisition and Rendering*, ACM TOG
37(6), 2018 -- cite it wherever results on this data are shown;
docs/theory/fitting.md#measured-data).

:func:`load_rgl` returns the measurement **at its measured nodes, with no interpolation of the
measured values**, as Mitsuba's ``measured`` plugin evaluates them. For every incidence slice
``j`` (elevation ``θi = theta_i[j]``, azimuth ``φi = 0``, so ``wi = (sin θi, 0, cos θi)``) and
grid node ``(a, b)`` of the ``n × n`` sample grid:

1. the point ``(a/(n-1), b/(n-1))`` is pushed through the forward warp of the slice's VNDF table
   (a piecewise-bilinear density over (u_φ rows, u_θ columns); marginal over rows, then
   conditional over columns; see :mod:`ilstd.data._warp`), which gives ``u_m = (u_θ, u_φ)``;
2. the half vector is ``m = (cos φm sin θm, sin φm sin θm, cos θm)`` with ``θm = u_θ² π/2`` and
   ``φm = (2 u_φ - 1) π + φi``; then ``wo = 2 (m·wi) m - wi``;
3. ``f_r cos θo = rgb[0, j, :, b, a] · NDF(u_m) / (4 σ(u_θi))`` when the file's ``jacobian``
   flag is 1 (else ``rgb`` itself), with ``NDF`` and ``σ`` bilinearly interpolated from their
   tables at ``u_m`` and at ``(sqrt(θi/(π/2)), (φi+π)/(2π))``, as Mitsuba's ``measured`` plugin
   does. ``f`` is that value divided by ``cos θo``.

What is left out:

* the degenerate grazing slice ``θi ≈ 90°`` (always);
* the ``θi = 0`` slice unless ``include_normal=True`` (contaminated near the mirror/retro
  directions, where source and sensor coincide);
* nodes with ``cos θo <= min_cos_o`` (below or at the horizon; ``f`` would divide by ~0);
* by sign, according to ``negative``: the RGB values were converted from spectra, so
  out-of-gamut channels can be slightly negative (in ``cg_sunflower`` most of the blue channel).
  ``"clamp"`` (default) sets negative channels to 0 and drops nodes with no positive channel
  (unmeasured or black nodes, stored as exact zeros); ``"mask"`` drops every node with a
  negative channel or no positive channel; ``"keep"`` keeps the raw values and drops nothing
  for its sign (this is what matches Mitsuba's ``measured`` plugin value for value).

Sample counts with the defaults: 21,888 (cg_sunflower, 64² grid), 5,540 (colodur_napoli_4f),
5,384 (paper_white); with ``include_normal=True`` (the θi = 0 slice included): 25,216, 6,468
and 6,216. Evaluated at the same (wi, wo), Mitsuba's ``measured``
plugin agrees with these values to a median relative error of ~2e-7 (``tests/test_data.py``);
the largest differences (up to a few %, sunflower only) sit at the u_θm = 0 column, where the
plugin's float32 recomputation of θm from (wi, wo) is ill-conditioned. At exactly ``θi = 0`` the
plugin's incident azimuth depends on signed zeros (it comes out as φi = π); the reader uses the
continuous limit φi = 0.

The reader is NumPy-only: no Dr.Jit or Mitsuba is needed to read a file. The file's ``valid``
and ``luminance`` fields are not used.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ._tensor import read_tensor_file
from ._warp import bilinear_lookup, sample_bilinear

__all__ = ["MeasuredBRDF", "load_rgl", "read_rgl_tables", "GRAZING_LIMIT"]

#: slices with θi above this (radians) are treated as the degenerate grazing slice
GRAZING_LIMIT = np.pi / 2 - 1e-4
_NEGATIVE_POLICIES = ("clamp", "mask", "keep")


@dataclass(frozen=True, eq=False)
class MeasuredBRDF:
    """Samples of a measured isotropic BRDF (local frame, z = normal).

    ``wi`` and ``wo`` point away from the surface; ``f`` is the RGB BRDF value ``f_r`` **without**
    the cosine (multiply by ``cos_o`` to get what Mitsuba's ``BSDF.eval`` returns).  Returned by
    :func:`load_rgl` (``source="rgl"``, the measured nodes) and by
    :func:`~ilstd.data.load_merl` (``source="merl"``, see :mod:`ilstd.data.merl`); the fields
    marked *RGL* keep their defaults for MERL.
    """

    wi: np.ndarray               #: (N, 3) float64 incident directions
    wo: np.ndarray               #: (N, 3) float64 outgoing directions
    f: np.ndarray                #: (N, 3) float64 RGB f_r, without cos θo
    theta_i: np.ndarray          #: (N,) incident elevation of each sample, radians
    slice_index: np.ndarray      #: (N,) index into ``theta_i_grid`` of each sample's slice
    node: np.ndarray             #: (N, 2) int grid node (a, b) of each sample (rgb[..., b, a]); MERL: (N, 3) bin (θh, θd, φd)
    description: str             #: the file's description text
    theta_i_grid: np.ndarray     #: (T,) all incident elevations in the file, radians
    slices: tuple[int, ...]      #: indices of the slices that were used
    slice_counts: Mapping[int, int] = field(default_factory=dict)  #: samples kept per used slice
    resolution: int = 0          #: *RGL*: n of the n × n sample grid per slice
    jacobian: bool = True        #: *RGL*: the file's ``jacobian`` flag
    filename: str = ""           #: the path it was read from
    negative: str = "clamp"      #: the sign policy that was applied
    n_clamped: int = 0           #: number of channel values set to 0 (``negative="clamp"``)
    source: str = "rgl"          #: the file format: ``"rgl"`` or ``"merl"``

    def __len__(self) -> int:
        return int(self.f.shape[0])

    @property
    def cos_o(self) -> np.ndarray:
        """``cos θo`` of each sample, (N,)."""
        return self.wo[:, 2]

    @property
    def theta_i_deg(self) -> np.ndarray:
        """``θi`` of each sample in degrees, (N,)."""
        return np.degrees(self.theta_i)

    def __repr__(self) -> str:
        degs = ", ".join(f"{np.degrees(self.theta_i_grid[j]):.1f}°" for j in self.slices)
        return (f"MeasuredBRDF({self.description!r}, {self.source}, N={len(self)}, n={self.resolution}, "
                f"slices θi=[{degs}], negative={self.negative!r})")


def _require(fields: dict, name: str, dtype: str, ndim: int, path: str) -> np.ndarray:
    if name not in fields:
        raise ValueError(f"{path}: missing field {name!r} (found {sorted(fields)})")
    arr = fields[name]
    if arr.dtype != np.dtype(dtype) or arr.ndim != ndim:
        raise ValueError(f"{path}: field {name!r} must be {ndim}-D {np.dtype(dtype).name}, "
                         f"got {arr.ndim}-D {arr.dtype.name} with shape {arr.shape}")
    return arr


def read_rgl_tables(path: str | os.PathLike) -> dict:
    """Read and validate the tables of an isotropic RGB RGL ``.bsdf`` file.

    Returns a dict with ``description`` (str), ``theta_i`` (T,), ``ndf`` (h, w), ``sigma``
    (h, w), ``vndf`` (T, H, W), ``rgb`` (T, 3, n, n) as float64 arrays and ``jacobian`` (bool).
    Raises ``ValueError`` for a malformed file (see :func:`ilstd.data._tensor.read_tensor_file`),
    a missing field, a wrong dtype or shape, a spectral file, or a non-isotropic file.
    """
    p = os.fspath(path)
    fields = read_tensor_file(p)
    if "rgb" not in fields and "spectra" in fields:
        raise ValueError(f"{p}: spectral RGL files are not supported; use the *_rgb.bsdf version")

    desc = _require(fields, "description", "u1", 1, p)
    phi_i = _require(fields, "phi_i", "<f4", 1, p)
    theta_i = _require(fields, "theta_i", "<f4", 1, p)
    ndf = _require(fields, "ndf", "<f4", 2, p)
    sigma = _require(fields, "sigma", "<f4", 2, p)
    vndf = _require(fields, "vndf", "<f4", 4, p)
    rgb = _require(fields, "rgb", "<f4", 5, p)
    jac = _require(fields, "jacobian", "u1", 1, p)

    if phi_i.shape[0] != 1:
        raise ValueError(f"{p}: only isotropic data is supported, but phi_i has {phi_i.shape[0]} "
                         f"values (anisotropic measurement)")
    n_theta = theta_i.shape[0]
    if n_theta < 1 or not np.all(np.isfinite(theta_i)) or np.any(np.diff(theta_i) <= 0) \
            or theta_i[0] < 0 or theta_i[-1] > np.pi / 2 + 1e-4:
        raise ValueError(f"{p}: theta_i must be increasing angles in [0, π/2], got {theta_i}")
    if jac.shape != (1,):
        raise ValueError(f"{p}: field 'jacobian' must have shape (1,), got {jac.shape}")
    for name, arr in (("ndf", ndf), ("sigma", sigma)):
        if min(arr.shape) < 2:
            raise ValueError(f"{p}: field {name!r} needs at least 2×2 entries, got {arr.shape}")
    if vndf.shape[:2] != (1, n_theta) or min(vndf.shape[2:]) < 2:
        raise ValueError(f"{p}: field 'vndf' must have shape (1, {n_theta}, H≥2, W≥2), got {vndf.shape}")
    if rgb.shape[:3] != (1, n_theta, 3) or rgb.shape[3] != rgb.shape[4] or rgb.shape[3] < 2:
        raise ValueError(f"{p}: field 'rgb' must have shape (1, {n_theta}, 3, n, n) with n ≥ 2, "
                         f"got {rgb.shape}")
    for name, arr in (("ndf", ndf), ("sigma", sigma), ("vndf", vndf), ("rgb", rgb)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{p}: field {name!r} contains non-finite values")

    return {
        "description": bytes(desc).decode("utf-8", errors="replace").rstrip("\0"),
        "theta_i": theta_i.astype(np.float64),
        "ndf": ndf.astype(np.float64),
        "sigma": sigma.astype(np.float64),
        "vndf": vndf[0].astype(np.float64),
        "rgb": rgb[0].astype(np.float64),
        "jacobian": bool(jac[0]),
    }


def _slice_nodes(tables: dict, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """All n² nodes of slice ``j``: (wi, wo, f_r cos θo RGB, node (a, b)), unmasked."""
    n = tables["rgb"].shape[-1]
    theta_i = tables["theta_i"][j]
    phi_i = 0.0
    bb, aa = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a, b = aa.ravel(), bb.ravel()

    u_theta, u_phi = sample_bilinear(tables["vndf"][j], a / (n - 1), b / (n - 1))
    theta_m = u_theta ** 2 * (np.pi / 2)
    phi_m = (2 * u_phi - 1) * np.pi + phi_i
    m = np.stack([np.cos(phi_m) * np.sin(theta_m), np.sin(phi_m) * np.sin(theta_m),
                  np.cos(theta_m)], axis=-1)
    wi = np.broadcast_to([np.sin(theta_i) * np.cos(phi_i), np.sin(theta_i) * np.sin(phi_i),
                          np.cos(theta_i)], m.shape)
    wo = 2 * np.sum(m * wi, axis=-1, keepdims=True) * m - wi
    wo /= np.linalg.norm(wo, axis=-1, keepdims=True)

    value = tables["rgb"][j][:, b, a].T  # (n², 3)
    if tables["jacobian"]:
        ndf = bilinear_lookup(tables["ndf"], u_theta, u_phi)
        sigma = bilinear_lookup(tables["sigma"], np.sqrt(theta_i / (np.pi / 2)),
                                (phi_i + np.pi) / (2 * np.pi))
        value = value * (ndf / (4 * sigma))[:, None]
    return np.array(wi), wo, value, np.stack([a, b], axis=-1)


def load_rgl(path: str | os.PathLike, *, theta_i_range: tuple[float, float] | None = None,
             include_normal: bool = False, min_cos_o: float = 1e-3,
             negative: str = "clamp") -> MeasuredBRDF:
    """Load an isotropic RGB RGL ``.bsdf`` file as samples at its measured nodes.

    Parameters
    ----------
    path:
        The ``.bsdf`` file (e.g. ``paper_white_rgb.bsdf`` of the RGL material database).
    theta_i_range:
        Optional inclusive ``(lo, hi)`` range of incident elevations **in radians**; only slices
        inside it are used (after the slices below are dropped).
    include_normal:
        Keep the ``θi = 0`` slice (default ``False``: it is contaminated near the mirror and retro
        directions). The degenerate ``θi ≈ 90°`` slice is always dropped.
    min_cos_o:
        Nodes with ``cos θo <= min_cos_o`` are dropped (below or at the horizon).
    negative:
        ``"clamp"``, ``"mask"`` or ``"keep"``: how negative RGB channels are handled (see the
        module docstring).

    Returns a :class:`MeasuredBRDF`. See the module docstring for how the nodes are reconstructed.
    Raises ``ValueError`` for a malformed, truncated, spectral or non-isotropic file.
    """
    if negative not in _NEGATIVE_POLICIES:
        raise ValueError(f"negative must be one of {_NEGATIVE_POLICIES}, got {negative!r}")
    p = os.fspath(path)
    tables = read_rgl_tables(p)
    grid = tables["theta_i"]

    slices = [j for j, t in enumerate(grid)
              if t < GRAZING_LIMIT and (include_normal or t > 1e-6)
              and (theta_i_range is None or theta_i_range[0] <= t <= theta_i_range[1])]

    parts, counts, n_clamped = [], {}, 0
    for j in slices:
        wi, wo, value, node = _slice_nodes(tables, j)
        keep = wo[:, 2] > min_cos_o
        if negative != "keep":
            keep &= np.any(value > 0, axis=1)
        if negative == "mask":
            keep &= np.all(value >= 0, axis=1)
        value = value[keep]
        if negative == "clamp":
            n_clamped += int(np.count_nonzero(value < 0))
            value = np.maximum(value, 0.0)
        wo = wo[keep]
        parts.append((wi[keep], wo, value / wo[:, 2:3], np.full(int(keep.sum()), j), node[keep]))
        counts[j] = int(keep.sum())

    def cat(k: int, width: int | None, dtype=np.float64) -> np.ndarray:
        if parts:
            out = np.concatenate([q[k] for q in parts])
        else:
            out = np.zeros((0, width) if width else (0,), dtype=dtype)
        out = np.ascontiguousarray(out)
        out.flags.writeable = False
        return out

    slice_index = cat(3, None, np.int64)
    theta_i = grid[slice_index]
    theta_i.flags.writeable = False
    grid_ro = grid.copy()
    grid_ro.flags.writeable = False
    return MeasuredBRDF(
        wi=cat(0, 3), wo=cat(1, 3), f=cat(2, 3), theta_i=theta_i, slice_index=slice_index,
        node=cat(4, 2, np.int64), description=tables["description"], theta_i_grid=grid_ro,
        slices=tuple(slices), slice_counts=MappingProxyType(counts), resolution=int(tables["rgb"].shape[-1]),
        jacobian=tables["jacobian"], filename=p, negative=negative, n_clamped=n_clamped,
    )

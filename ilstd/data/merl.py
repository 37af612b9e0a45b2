"""Measured isotropic RGB BRDFs in MERL's ``.binary`` format (Matusik et al. 2003).

The MERL BRDF database (Matusik, Pfister, Brand and McMillan, *A Data-Driven Reflectance
Model*, ACM TOG 22(3), SIGGRAPH 2003 -- cite it wherever results on this data are shown) stores
each material as one table over the half/difference angles of Rusinkiewicz (1998); the geometry
is described in docs/measured-data.md.

File layout (little endian, nothing else in the file):

* a header of three ``int32``: the bin counts ``(90, 90, 180)`` of ``(θh, θd, φd)``;
* three ``float64`` blocks, R then G then B, each ``90·90·180`` values in C order
  ``[θh][θd][φd]`` (φd fastest);
* ``f_r = value · scale`` with ``scale = (1/1500, 1.15/1500, 1.66/1500)`` for (R, G, B);
  a negative value marks a bin that was not measured.

Validation (:func:`read_merl`): the header is read first and must be exactly ``(90, 90, 180)``,
and the file size must be exactly ``12 + 3·8·90·90·180 = 34,992,012`` bytes, both before the
payload is allocated; a file with a NaN or infinite value is rejected.  Any of these raises
``ValueError`` naming the reason (I/O failures raise ``OSError``).  A bin is *missing* when any
of its three channels is negative: :meth:`MerlTable.eval` returns 0 there (all channels), and
:func:`load_merl` leaves it out.

Lookup (:meth:`MerlTable.eval`) is the nearest bin, as MERL's reference reader does (no
interpolation).  :func:`load_merl` returns samples in the form of :func:`~ilstd.data.load_rgl`
(:class:`~ilstd.data.MeasuredBRDF`) in one of two ways:

* ``sampling="grid"`` (default): directions on a grid -- ``wi = (sin θi, 0, cos θi)`` for
  ``θi`` = 0°, 5°, …, 80° and ``wo`` at ``θo`` = 1°, 3°, …, 89° and ``φo`` = 0°, 5°, …, 180°
  (the other half of the azimuths is the mirror image of an isotropic BRDF) -- each with the
  value of the bin it falls in.  Every ``θi`` is an exact slice, with the incidence plane at
  ``φo ∈ {0, π}`` (π on the mirror side); 28,305 samples less the missing ones.
* ``sampling="bins"``: the bin centres themselves (the measured values at the directions they
  were tabulated for), rotated about the normal to ``φi = 0``, those with both directions above
  ``cos θ > min_cos`` and not missing, every ``stride``-th in file order (1,458,000 bins; about
  half of them lie above the horizon); ``theta_i`` is each bin's own elevation, and
  ``slice_index`` the nearest of the ``theta_i`` set.

:func:`save_merl` writes a file from any BRDF callable evaluated at the bin centres.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from . import _merl_geometry as geo
from .rgl import MeasuredBRDF

__all__ = ["MerlTable", "read_merl", "load_merl", "save_merl", "MERL_DIMS", "MERL_SCALE",
           "MERL_FILE_SIZE"]

#: bins of (θh, θd, φd), the only header the format allows
MERL_DIMS = geo.DIMS
#: f_r = stored value · scale, per channel (R, G, B)
MERL_SCALE = (1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0)
_N_BINS = MERL_DIMS[0] * MERL_DIMS[1] * MERL_DIMS[2]
_HEADER_BYTES = 12
#: the size of every valid file, in bytes
MERL_FILE_SIZE = _HEADER_BYTES + 3 * 8 * _N_BINS

#: default sample grid of load_merl(sampling="grid"), degrees
DEFAULT_THETA_I_DEG = tuple(float(t) for t in range(0, 81, 5))
DEFAULT_THETA_O_DEG = tuple(float(t) for t in range(1, 90, 2))
DEFAULT_PHI_O_DEG = tuple(float(t) for t in range(0, 181, 5))
#: written bins whose centre lies below the horizon are evaluated with z lifted to this
HORIZON_LIFT = 1e-3
_SAMPLINGS = ("grid", "bins")


def _unit_pairs(wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    wi, wo = np.asarray(wi, dtype=np.float64), np.asarray(wo, dtype=np.float64)
    if wi.ndim != 2 or wi.shape[1] != 3 or wo.shape != wi.shape:
        raise ValueError(f"wi and wo must both be N×3 arrays, got {wi.shape} and {wo.shape}")
    if not (np.all(np.isfinite(wi)) and np.all(np.isfinite(wo))):
        raise ValueError("wi and wo must be finite")
    ni, no = np.linalg.norm(wi, axis=1), np.linalg.norm(wo, axis=1)
    if np.any(ni == 0) or np.any(no == 0):
        raise ValueError("wi and wo must be non-zero directions")
    return wi / ni[:, None], wo / no[:, None]


@dataclass(frozen=True, eq=False)
class MerlTable:
    """A MERL isotropic RGB BRDF table: ``f_r`` per (θh, θd, φd) bin, nearest-bin lookup."""

    f: np.ndarray            #: (90, 90, 180, 3) float64 f_r per bin (scaled; 0 where missing)
    missing: np.ndarray      #: (90, 90, 180) bool, bins with a negative channel in the file
    filename: str = ""       #: the path it was read from

    @property
    def n_missing(self) -> int:
        """Number of missing bins."""
        return int(np.count_nonzero(self.missing))

    def bin_of(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """The bins ``(ih, id, ip)`` (N×3 int64) that direction pairs (N×3 each) fall in."""
        wi, wo = _unit_pairs(wi, wo)
        return geo.bin_index(*geo.half_diff_angles(wi, wo))

    def eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """RGB ``f_r`` (N×3, no cosine) at direction pairs (N×3 each; normalised here): the
        value of the bin they fall in; 0 in missing bins and where ``wi`` or ``wo`` is at or
        below the horizon."""
        wi, wo = _unit_pairs(wi, wo)
        index = geo.bin_index(*geo.half_diff_angles(wi, wo))
        value = self.f[index[:, 0], index[:, 1], index[:, 2]]
        above = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        return np.where(above[:, None], value, 0.0)

    def __repr__(self) -> str:
        return f"MerlTable({self.filename!r}, missing bins={self.n_missing})"


def read_merl(path: str | os.PathLike) -> MerlTable:
    """Read and validate a MERL ``.binary`` file (see the module docstring for the checks).

    Raises ``ValueError`` for a wrong header, a wrong file size or a non-finite value, and
    ``OSError`` when the file cannot be read.
    """
    p = os.fspath(path)
    with open(p, "rb") as fh:
        header = fh.read(_HEADER_BYTES)
        if len(header) < _HEADER_BYTES:
            raise ValueError(f"{p}: not a MERL file: {len(header)} bytes, shorter than the "
                             f"{_HEADER_BYTES}-byte header")
        dims = tuple(int(v) for v in np.frombuffer(header, dtype="<i4"))
        if dims != MERL_DIMS:
            raise ValueError(f"{p}: header dims {dims}, but an isotropic MERL file has "
                             f"{MERL_DIMS} (θh, θd, φd bins)")
        size = os.fstat(fh.fileno()).st_size
        if size != MERL_FILE_SIZE:
            raise ValueError(f"{p}: file size {size} bytes, but a MERL file with dims {MERL_DIMS} "
                             f"has exactly {MERL_FILE_SIZE} ({'truncated' if size < MERL_FILE_SIZE else 'trailing data'})")
        raw = np.fromfile(fh, dtype="<f8", count=3 * _N_BINS)
    if raw.size != 3 * _N_BINS:
        raise ValueError(f"{p}: truncated payload: read {raw.size} of {3 * _N_BINS} values")
    finite = np.isfinite(raw)
    if not np.all(finite):
        first = int(np.argmin(finite))
        raise ValueError(f"{p}: {raw.size - int(np.count_nonzero(finite))} non-finite values "
                         f"(NaN or inf), the first in channel {'RGB'[first // _N_BINS]} at bin "
                         f"{np.unravel_index(first % _N_BINS, MERL_DIMS)}")
    values = raw.reshape((3,) + MERL_DIMS)
    missing = np.any(values < 0, axis=0)
    f = np.moveaxis(values, 0, -1) * np.asarray(MERL_SCALE)
    f[missing] = 0.0
    f.flags.writeable = False
    missing.flags.writeable = False
    return MerlTable(f=f, missing=missing, filename=p)


def _grid_pairs(theta_i: np.ndarray, theta_o: np.ndarray, phi_o: np.ndarray):
    ti, to, po = np.meshgrid(theta_i, theta_o, phi_o, indexing="ij")
    slice_index = np.meshgrid(np.arange(theta_i.size), theta_o, phi_o, indexing="ij")[0].ravel()
    ti, to, po = ti.ravel(), to.ravel(), po.ravel()
    wi = np.stack([np.sin(ti), np.zeros_like(ti), np.cos(ti)], axis=1)
    wo = np.stack([np.sin(to) * np.cos(po), np.sin(to) * np.sin(po), np.cos(to)], axis=1)
    return wi, wo, slice_index


def _bin_pairs(table: MerlTable, min_cos: float, stride: int):
    """Valid bin centres, rotated about the normal so that φi = 0."""
    bins = geo.all_bins()
    wi, wo = geo.directions(*geo.bin_centre_angles(bins))
    keep = (wi[:, 2] > min_cos) & (wo[:, 2] > min_cos) & ~table.missing.ravel()
    bins, wi, wo = bins[keep][::stride], wi[keep][::stride], wo[keep][::stride]
    phi_i = np.arctan2(wi[:, 1], wi[:, 0])
    c, s = np.cos(phi_i), np.sin(phi_i)
    wi = np.stack([wi[:, 0] * c + wi[:, 1] * s, np.zeros(len(wi)), wi[:, 2]], axis=1)
    wo = np.stack([wo[:, 0] * c + wo[:, 1] * s, -wo[:, 0] * s + wo[:, 1] * c, wo[:, 2]], axis=1)
    return bins, wi, wo


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


def load_merl(path: str | os.PathLike, *, sampling: str = "grid",
              theta_i: Sequence[float] | None = None, theta_o: Sequence[float] | None = None,
              phi_o: Sequence[float] | None = None, theta_i_range: tuple[float, float] | None = None,
              stride: int = 1, min_cos: float = 1e-3) -> MeasuredBRDF:
    """Load a MERL ``.binary`` file as BRDF samples (:class:`~ilstd.data.MeasuredBRDF`).

    Parameters
    ----------
    path:
        The ``.binary`` file.
    sampling:
        ``"grid"`` (default: directions on a (θi, θo, φo) grid, the value of the bin each pair
        falls in) or ``"bins"`` (the valid bin centres); see the module docstring.
    theta_i, theta_o, phi_o:
        The grid's angles **in radians** (defaults 0°…80° step 5°, 1°…89° step 2°, 0°…180°
        step 5°).  With ``"bins"`` only ``theta_i`` is used, to group bins into slices.
    theta_i_range:
        Optional inclusive ``(lo, hi)`` range of ``θi`` in radians: only the slices of the
        ``theta_i`` set inside it are used (``"bins"``: the bins whose own θi is inside it).
    stride:
        ``"bins"`` only: keep every ``stride``-th valid bin (in file order).
    min_cos:
        ``"bins"`` only: both ``cos θi`` and ``cos θo`` of a kept bin centre exceed it.

    ``node`` holds each sample's bin ``(ih, id, ip)``; ``negative`` is ``"mask"`` (missing bins
    are left out); ``description`` is the file's name without its suffix (the format has no
    description).  Raises ``ValueError`` for a malformed file (see :func:`read_merl`) or bad
    options.
    """
    if sampling not in _SAMPLINGS:
        raise ValueError(f"sampling must be one of {_SAMPLINGS}, got {sampling!r}")
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride must be a positive integer, got {stride!r}")
    grid_deg = {"theta_i": DEFAULT_THETA_I_DEG, "theta_o": DEFAULT_THETA_O_DEG, "phi_o": DEFAULT_PHI_O_DEG}
    angles = {}
    for name, given in (("theta_i", theta_i), ("theta_o", theta_o), ("phi_o", phi_o)):
        a = np.radians(grid_deg[name]) if given is None else np.asarray(given, dtype=np.float64).ravel()
        hi = np.pi if name == "phi_o" else np.pi / 2
        if a.size == 0 or not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > hi):
            raise ValueError(f"{name} must be a non-empty set of angles in [0, {hi:.4f}] radians, got {a}")
        angles[name] = a
    p = os.fspath(path)
    table = read_merl(p)

    grid = angles["theta_i"]
    if theta_i_range is not None and sampling == "grid":
        grid = grid[(grid >= theta_i_range[0]) & (grid <= theta_i_range[1])]
    if sampling == "grid":
        wi, wo, slice_index = _grid_pairs(grid, angles["theta_o"], angles["phi_o"])
        node = table.bin_of(wi, wo)
        keep = ~table.missing[node[:, 0], node[:, 1], node[:, 2]]
        wi, wo, slice_index, node = wi[keep], wo[keep], slice_index[keep], node[keep]
        f = table.f[node[:, 0], node[:, 1], node[:, 2]]
        theta_i_of = grid[slice_index]
    else:
        node, wi, wo = _bin_pairs(table, float(min_cos), int(stride))
        theta_i_of = np.arccos(np.clip(wi[:, 2], -1.0, 1.0))
        if theta_i_range is not None:
            keep = (theta_i_of >= theta_i_range[0]) & (theta_i_of <= theta_i_range[1])
            node, wi, wo, theta_i_of = node[keep], wi[keep], wo[keep], theta_i_of[keep]
        f = table.f[node[:, 0], node[:, 1], node[:, 2]]
        slice_index = np.argmin(np.abs(theta_i_of[:, None] - grid[None, :]), axis=1) if len(node) \
            else np.zeros(0, dtype=np.int64)
    counts = np.bincount(slice_index, minlength=grid.size)
    return MeasuredBRDF(
        wi=_frozen(wi), wo=_frozen(wo), f=_frozen(f), theta_i=_frozen(theta_i_of),
        slice_index=_frozen(slice_index.astype(np.int64)), node=_frozen(node),
        description=Path(p).stem, theta_i_grid=_frozen(grid.copy()),
        slices=tuple(range(grid.size)),
        slice_counts=MappingProxyType({j: int(c) for j, c in enumerate(counts)}),
        jacobian=False, filename=p, negative="mask", source="merl",
    )


def save_merl(path: str | os.PathLike, brdf: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
    """Write a MERL ``.binary`` file of ``brdf``, a callable ``(wi, wo) -> (N, 3)`` RGB ``f_r``
    (no cosine; N×3 float arrays in, e.g. a fitted model through :func:`ilstd.fit.eval_brdf`),
    evaluated at every bin centre.

    Bins whose centre has ``wi`` or ``wo`` below the horizon (the bins that straddle it are
    reached by above-horizon lookups) are evaluated with those directions lifted to
    ``z = HORIZON_LIFT`` and renormalised, so a written file has no missing bins.  ``brdf`` is
    called a few times on blocks of bins.  Raises ``ValueError`` when it returns a wrong shape
    or a negative or non-finite value.
    """
    bins = geo.all_bins()
    wi, wo = geo.directions(*geo.bin_centre_angles(bins))
    del bins
    for w in (wi, wo):
        w[:, 2] = np.maximum(w[:, 2], HORIZON_LIFT)
        w /= np.linalg.norm(w, axis=1, keepdims=True)
    block = MERL_DIMS[1] * MERL_DIMS[2] * 15
    values = np.empty((3, _N_BINS), dtype="<f8")
    scale = np.asarray(MERL_SCALE)[:, None]
    for start in range(0, _N_BINS, block):
        s = slice(start, start + block)
        n = len(wi[s])
        f = np.asarray(brdf(wi[s], wo[s]), dtype=np.float64)
        if f.shape != (n, 3):
            raise ValueError(f"brdf must return an ({n}, 3) array for {n} direction pairs, got shape {f.shape}")
        if not np.all(np.isfinite(f)) or np.any(f < 0):
            raise ValueError("brdf returned negative or non-finite values (MERL stores f_r ≥ 0; "
                             "negative entries mean 'missing')")
        values[:, s] = f.T / scale
    with open(os.fspath(path), "wb") as fh:
        fh.write(np.asarray(MERL_DIMS, dtype="<i4").tobytes())
        fh.write(values.tobytes())

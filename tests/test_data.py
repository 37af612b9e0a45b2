"""Tests of ilstd.data: the RGL tensor_file reader and the node-wise reconstruction.

The measured files live outside the repository, in ``$ILSTD_DATA_DIR`` or by default in
``../shared/data/rgl/`` beside the repository root (``conftest.measured_data_file``). The
reference is Mitsuba's own ``measured`` plugin evaluated at the reconstructed (wi, wo).
"""
from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pytest

from conftest import measured_data_file
from ilstd.data import MeasuredBRDF, load_rgl, read_rgl_tables, read_tensor_file
from ilstd.data._tensor import DTYPES, MAGIC
from ilstd.data._warp import bilinear_lookup, sample_bilinear

FILES = {
    "cg_sunflower_rgb": 64,
    "colodur_napoli_4f_rgb": 32,
    "paper_white_rgb": 32,
}
# Samples kept with the defaults (θi = 0 and 90° slices dropped, cos θo > 1e-3, clamp), and
# with include_normal=True. The data README quotes ~6,100-6,900 per 32-grid file and ~25,000
# for cg_sunflower: those numbers include the θi = 0 slice.
EXPECTED_COUNTS = {
    "cg_sunflower_rgb": (21888, 25216),
    "colodur_napoli_4f_rgb": (5540, 6468),
    "paper_white_rgb": (5384, 6216),
}


def path_of(name: str) -> Path:
    return measured_data_file(name)


# --------------------------------------------------------------------------------------------
# Mitsuba reference
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mi():
    llvm = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"  # Dr.Jit needs LLVM >= 16 (notes §0)
    if os.path.exists(llvm):
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", llvm)
    mitsuba = pytest.importorskip("mitsuba")
    mitsuba.set_variant("llvm_ad_rgb")
    return mitsuba


def mitsuba_eval(mi, path, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """f_r cos θo (RGB) of Mitsuba's ``measured`` plugin at the given directions."""
    import drjit as dr

    mi.set_variant("llvm_ad_rgb")
    bsdf = mi.load_dict({"type": "measured", "filename": str(path)})
    si = dr.zeros(mi.SurfaceInteraction3f, len(wi))
    si.wi = mi.Vector3f(*(np.ascontiguousarray(wi[:, k], dtype=np.float32) for k in range(3)))
    wo_ = mi.Vector3f(*(np.ascontiguousarray(wo[:, k], dtype=np.float32) for k in range(3)))
    value = bsdf.eval(mi.BSDFContext(), si, wo_)
    return np.stack([np.array(value[k], dtype=np.float64) for k in range(3)], axis=1)


def relative_error(mine: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per sample: max channel difference relative to the sample's largest |channel|.

    (Per-channel relative errors are meaningless for sunflower's blue channel, which is ~0.)
    """
    return np.abs(mine - ref).max(axis=1) / np.maximum(np.abs(ref).max(axis=1), 1e-30)


@pytest.mark.parametrize("name", list(FILES))
def test_agrees_with_mitsuba_measured(mi, name):
    """Node-wise reconstruction vs. Mitsuba's interpolating plugin, on the usable slices.

    Mitsuba works in float32 and recomputes m, θm, φm from (wi, wo) before inverting the warp.
    At the u_θm = 0 column (node a = 0, m ≈ n) float32 rounding of θm ~ 1e-7 moves
    u_θ = sqrt(2θm/π) by ~3e-4, i.e. a few percent of a grid cell, which shows up in the
    sharp specular of cg_sunflower as up to ~4 % relative difference. Hence the loose
    99th-percentile bound over all nodes and the tight bound away from that column.
    """
    p = path_of(name)
    d = load_rgl(p, negative="keep")  # raw signs, exactly what the plugin interpolates
    ref = mitsuba_eval(mi, p, d.wi, d.wo)
    rel = relative_error(d.f * d.cos_o[:, None], ref)
    assert np.all(ref.max(axis=1) > 0)
    assert np.median(rel) < 2e-6                     # measured: 1.6e-7 .. 2.7e-7
    assert np.percentile(rel, 99) < 5e-3             # measured: 8e-6 (32-grid) .. 8e-4 (sunflower)
    assert rel.max() < 0.1                           # measured: 8.5e-5 .. 3.7e-2
    interior = d.node[:, 0] > 0
    assert np.percentile(rel[interior], 99) < 1e-4   # measured: <= 1.5e-5
    assert rel[interior].max() < 5e-3                # measured: <= 7.2e-4


@pytest.mark.parametrize("name", list(FILES))
def test_normal_slice_agrees_with_mitsuba(mi, name):
    """The θi = 0 slice, with the plugin evaluated at θi = 1e-7 (towards +x).

    At exactly wi = (+0, +0, 1) the plugin's incident azimuth depends on the signs of zeros and
    comes out as φi = π, a 180° rotation of the node frame; the reader uses the continuous
    limit φi = 0 from the +x side.
    """
    p = path_of(name)
    d = load_rgl(p, negative="keep", include_normal=True, theta_i_range=(0.0, 0.0))
    assert d.slices == (0,)
    wi = np.tile([1e-7, 0.0, 1.0], (len(d), 1))
    rel = relative_error(d.f * d.cos_o[:, None], mitsuba_eval(mi, p, wi, d.wo))
    assert np.median(rel) < 2e-6
    assert np.percentile(rel[d.node[:, 0] > 0], 99) < 1e-4


@pytest.mark.parametrize("name", ["colodur_napoli_4f_rgb", "cg_sunflower_rgb"])
def test_warp_inverts_with_mitsuba(mi, name):
    """Mitsuba's MarginalContinuous2D0.invert undoes our forward warp at every node."""
    tables = read_rgl_tables(path_of(name))
    n = 33
    b, a = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x, y = (a.ravel() / (n - 1)), (b.ravel() / (n - 1))
    for j in (0, 3, 6):
        density = tables["vndf"][j]
        ux, uy = sample_bilinear(density, x, y)
        warp = mi.MarginalContinuous2D0(density.astype(np.float32))
        s, _ = warp.invert(mi.Point2f(ux.astype(np.float32), uy.astype(np.float32)))
        assert np.abs(np.array(s[0]) - x).max() < 2e-6
        assert np.abs(np.array(s[1]) - y).max() < 2e-6


# --------------------------------------------------------------------------------------------
# The reader itself (NumPy only)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(FILES))
def test_counts_and_sanity(name):
    p = path_of(name)
    d = load_rgl(p)
    n_default, n_with_normal = EXPECTED_COUNTS[name]
    assert isinstance(d, MeasuredBRDF)
    assert len(d) == n_default
    assert len(load_rgl(p, include_normal=True)) == n_with_normal
    assert d.resolution == FILES[name]
    assert d.theta_i_grid.shape == (8,)
    assert d.slices == (1, 2, 3, 4, 5, 6)           # no 0° and no 90° slice
    assert sum(d.slice_counts.values()) == len(d)
    assert all(c <= FILES[name] ** 2 for c in d.slice_counts.values())
    assert d.description and d.jacobian

    for arr, shape in ((d.wi, (len(d), 3)), (d.wo, (len(d), 3)), (d.f, (len(d), 3))):
        assert arr.shape == shape and arr.dtype == np.float64
        assert np.all(np.isfinite(arr))
        assert not arr.flags.writeable
    assert np.all(d.f >= 0)
    assert np.all(d.f.max(axis=1) > 0)
    np.testing.assert_allclose(np.linalg.norm(d.wi, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d.wo, axis=1), 1, atol=1e-12)
    assert np.all(d.cos_o > 1e-3) and np.all(d.wi[:, 2] > 0)
    np.testing.assert_allclose(d.wi[:, 2], np.cos(d.theta_i), atol=1e-12)
    np.testing.assert_array_equal(d.theta_i, d.theta_i_grid[d.slice_index])
    # wo is the mirror of wi about a half vector in the upper hemisphere
    m = d.wi + d.wo
    assert np.all(m[:, 2] > 0)


def test_sign_policies():
    p = path_of("cg_sunflower_rgb")
    raw = load_rgl(p, negative="keep")
    clamped = load_rgl(p)
    masked = load_rgl(p, negative="mask")
    # In these files the nodes with no positive channel are all below the horizon, so clamping
    # keeps the same nodes as "keep" and only zeroes the negative (mostly blue) channels.
    np.testing.assert_array_equal(raw.node, clamped.node)
    np.testing.assert_array_equal(clamped.f, np.maximum(raw.f, 0))
    assert clamped.n_clamped == int(np.count_nonzero(raw.f < 0)) > 0
    assert np.any(raw.f < 0) and np.all(masked.f >= 0)
    assert 0 < len(masked) < len(raw)
    with pytest.raises(ValueError, match=r"negative.*'abs'"):
        load_rgl(p, negative="abs")


def test_theta_i_range():
    p = path_of("paper_white_rgb")
    d = load_rgl(p, theta_i_range=(np.radians(35), np.radians(55)))
    assert d.slices == (2, 3)
    assert np.all((d.theta_i >= np.radians(35)) & (d.theta_i <= np.radians(55)))
    assert len(load_rgl(p, theta_i_range=(1.0, 1.01))) == 0


@pytest.mark.parametrize("name,albedo", [
    ("paper_white_rgb", (0.82, 0.83, 0.98)),
    ("colodur_napoli_4f_rgb", (0.24, 0.057, 0.061)),
    ("cg_sunflower_rgb", (0.84, 0.39, 0.0)),
])
def test_matches_readme_albedo(name, albedo):
    """Median of π f over the θi = 0 nodes ≈ the albedos quoted in the data README."""
    d = load_rgl(path_of(name), include_normal=True, theta_i_range=(0.0, 0.0))
    np.testing.assert_allclose(np.median(np.pi * d.f, axis=0), albedo, atol=0.01)


def test_sunflower_specular_peak():
    """README: the white peak is f_r ≈ 51 at 28° and ≈ 197 at 59°, in the mirror direction."""
    d = load_rgl(path_of("cg_sunflower_rgb"))
    for j, peak in ((1, 51.0), (4, 197.0)):
        s = d.slice_index == j
        i = np.argmax(d.f[s, 1])
        assert abs(d.f[s][i, 1] - peak) < 0.02 * peak
        mirror = d.wi[s][i] * [-1, -1, 1]
        assert np.degrees(np.arccos(np.clip(d.wo[s][i] @ mirror, -1, 1))) < 1.0


def test_tables_and_lookup():
    t = read_rgl_tables(path_of("colodur_napoli_4f_rgb"))
    assert t["vndf"].shape == (8, 128, 128) and t["rgb"].shape == (8, 3, 32, 32)
    np.testing.assert_array_equal(t["ndf"][0], t["ndf"][1])
    # bilinear_lookup reproduces the table at its nodes and interpolates linearly between them
    tab = t["ndf"]
    xs = np.arange(tab.shape[1]) / (tab.shape[1] - 1)
    np.testing.assert_allclose(bilinear_lookup(tab, xs, np.zeros_like(xs)), tab[0], rtol=1e-12)
    mid = bilinear_lookup(tab, (xs[:-1] + xs[1:]) / 2, np.full(len(xs) - 1, 0.5))
    np.testing.assert_allclose(mid, (tab[0, :-1] + tab[0, 1:]) / 2, rtol=1e-12)


def _with_nan(a: np.ndarray) -> np.ndarray:
    out = a.copy()
    out.flat[3] = np.nan
    return out


def test_sample_bilinear_is_the_inverse_cdf():
    """The warp of a known bilinear density inverts its marginal and conditional CDFs."""
    rng = np.random.default_rng(1)
    density = rng.uniform(0.05, 2.0, size=(5, 7))
    x, y = rng.uniform(size=(2, 400))
    ux, uy = sample_bilinear(density, x, y)
    fine = np.linspace(0, 1, 20001)

    def cumtrapz(v, t):
        return np.concatenate([np.zeros(v.shape[:-1] + (1,)),
                               np.cumsum((v[..., 1:] + v[..., :-1]) / 2 * np.diff(t), axis=-1)], -1)

    # marginal in y: ∫ p(x, y) dx is linear in y between rows; integrate it finely in y
    xs = np.linspace(0, 1, 2001)
    row = np.array([np.trapezoid(bilinear_lookup(density, xs, np.full_like(xs, t)), xs)
                    for t in np.linspace(0, 1, density.shape[0])])
    cdf_y = cumtrapz(np.interp(fine, np.linspace(0, 1, len(row)), row), fine)
    np.testing.assert_allclose(np.interp(uy, fine, cdf_y / cdf_y[-1]), y, atol=1e-6)
    # conditional in x at the sampled y
    p = bilinear_lookup(density, xs[None, :], uy[:, None])
    cdf_x = cumtrapz(p, xs)
    got = np.array([np.interp(u, xs, c / c[-1]) for u, c in zip(ux, cdf_x)])
    np.testing.assert_allclose(got, x, atol=1e-6)
    # a constant density maps the square onto itself
    cx, cy = sample_bilinear(np.ones((3, 3)), x, y)
    np.testing.assert_allclose(cx, x, atol=1e-7)
    np.testing.assert_allclose(cy, y, atol=1e-7)


# --------------------------------------------------------------------------------------------
# Malformed files
# --------------------------------------------------------------------------------------------
_CODES = {dt: code for code, dt in DTYPES.items()}


def write_tensor_file(path: Path, fields: dict[str, np.ndarray], version=(1, 0)) -> None:
    """Minimal writer of Mitsuba's tensor_file format (for corrupted test copies)."""
    header = bytearray(MAGIC + bytes(version) + struct.pack("<I", len(fields)))
    descriptors = []
    for name, arr in fields.items():
        enc = name.encode()
        descriptors.append(len(header) + 2 + len(enc) + 3)  # where the offset goes
        header += struct.pack("<H", len(enc)) + enc
        header += struct.pack("<HBQ", arr.ndim, _CODES[arr.dtype.newbyteorder("<")], 0)
        header += struct.pack(f"<{arr.ndim}Q", *arr.shape)
    payload = bytearray()
    for (name, arr), at in zip(fields.items(), descriptors):
        offset = len(header) + len(payload)
        struct.pack_into("<Q", header, at, offset)
        payload += np.ascontiguousarray(arr).astype(arr.dtype.newbyteorder("<")).tobytes()
        payload += b"\0" * (-len(payload) % 8)
    path.write_bytes(bytes(header + payload))


@pytest.fixture(scope="module")
def fields():
    return read_tensor_file(path_of("paper_white_rgb"))


def test_writer_roundtrip(tmp_path, fields):
    out = tmp_path / "copy.bsdf"
    write_tensor_file(out, dict(fields))
    a, b = load_rgl(path_of("paper_white_rgb")), load_rgl(out)
    np.testing.assert_array_equal(a.f, b.f)
    np.testing.assert_array_equal(a.wo, b.wo)


def test_bad_magic(tmp_path):
    raw = path_of("paper_white_rgb").read_bytes()
    bad = tmp_path / "bad.bsdf"
    bad.write_bytes(b"tensor_fil3\0" + raw[12:])
    with pytest.raises(ValueError, match="magic"):
        load_rgl(bad)
    bad.write_bytes(b"")
    with pytest.raises(ValueError, match="magic"):
        load_rgl(bad)


def test_unsupported_version(tmp_path):
    raw = bytearray(path_of("paper_white_rgb").read_bytes())
    raw[12] = 2
    bad = tmp_path / "v2.bsdf"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match=r"version 2\.0"):
        load_rgl(bad)


@pytest.mark.parametrize("keep", [14, 40, 100])
def test_truncated_header(tmp_path, keep):
    bad = tmp_path / "short.bsdf"
    bad.write_bytes(path_of("paper_white_rgb").read_bytes()[:keep])
    with pytest.raises(ValueError, match="truncated header"):
        load_rgl(bad)


def test_truncated_payload(tmp_path):
    raw = path_of("paper_white_rgb").read_bytes()
    bad = tmp_path / "cut.bsdf"
    bad.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="truncated payload"):
        load_rgl(bad)


def test_anisotropic(tmp_path, fields):
    f = dict(fields)
    f["phi_i"] = np.array([0.0, np.pi / 2], dtype=np.float32)
    bad = tmp_path / "aniso.bsdf"
    write_tensor_file(bad, f)
    with pytest.raises(ValueError, match=r"isotropic.*phi_i"):
        load_rgl(bad)


@pytest.mark.parametrize("field,value,match", [
    ("theta_i", lambda a: a.astype(np.float64), "'theta_i'.*1-D float32"),
    ("rgb", lambda a: a.astype(np.float16), "'rgb'.*5-D float32"),
    ("jacobian", lambda a: a.astype(np.int32), "'jacobian'.*1-D uint8"),
    ("vndf", lambda a: a[:, :5], r"'vndf'.*shape \(1, 8"),
    ("rgb", lambda a: a[:, :, :2], r"'rgb'.*shape \(1, 8, 3, n, n\)"),
    ("theta_i", lambda a: a[::-1].copy(), "theta_i.*increasing"),
    ("ndf", _with_nan, "non-finite"),
])
def test_wrong_dtype_or_shape(tmp_path, fields, field, value, match):
    f = dict(fields)
    f[field] = value(f[field])
    bad = tmp_path / "bad.bsdf"
    write_tensor_file(bad, f)
    with pytest.raises(ValueError, match=match):
        load_rgl(bad)


def test_missing_field_and_spectral(tmp_path, fields):
    f = {k: v for k, v in fields.items() if k != "vndf"}
    bad = tmp_path / "missing.bsdf"
    write_tensor_file(bad, f)
    with pytest.raises(ValueError, match="missing.*'vndf'"):
        load_rgl(bad)
    f = dict(fields)
    f["spectra"] = f.pop("rgb")
    write_tensor_file(bad, f)
    with pytest.raises(ValueError, match="spectral"):
        load_rgl(bad)


def test_unknown_dtype_code(tmp_path):
    raw = bytearray(path_of("paper_white_rgb").read_bytes())
    # first field descriptor: magic(12) version(2) count(4) name_len(2) name ndim(2) dtype(1)
    (name_len,) = struct.unpack_from("<H", raw, 18)
    raw[18 + 2 + name_len + 2] = 42
    bad = tmp_path / "code.bsdf"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="dtype.*42"):
        load_rgl(bad)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_rgl(tmp_path / "nope.bsdf")

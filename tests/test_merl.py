"""Tests of the MERL ``.binary`` reader, writer and table (ilstd.data.merl).

The reference is an independent implementation of the format written here from its
specification and from MERL's reference reader ``BRDFRead.cpp`` (Rodrigues rotations, the
index arithmetic of its ``theta_half_index``/``theta_diff_index``/``phi_diff_index``, flat
indexing of the raw file): ``_ref_write``, ``_ref_lookup`` and ``_ref_centre`` below call
nothing of ilstd.
"""
from __future__ import annotations

import shutil
import struct
import tracemalloc
from contextlib import contextmanager

import numpy as np
import pytest

from conftest import measured_data_file
from ilstd.data import MeasuredBRDF, MerlTable, load_brdf, load_merl, load_rgl, read_merl, save_merl

RES_TH, RES_TD, RES_PD = 90, 90, 360        # BRDFRead.cpp's constants (φd stored over half of 360)
N = RES_TH * RES_TD * RES_PD // 2
SCALES = (1.0 / 1500, 1.15 / 1500, 1.66 / 1500)
SIZE = 12 + 3 * 8 * N


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    import drjit as dr
    threads = dr.thread_count()
    dr.set_thread_count(1)
    yield
    dr.set_thread_count(threads)


# ----------------------------------------------------------------------------------------------
# the independent reference
def _ref_write(path, raw):
    """raw: (3, N) float64 stored values (R, G, B blocks)."""
    with open(path, "wb") as fh:
        fh.write(struct.pack("<3i", 90, 90, 180))
        fh.write(np.asarray(raw, dtype="<f8").tobytes())


def _ref_read(path):
    with open(path, "rb") as fh:
        dims = struct.unpack("<3i", fh.read(12))
        raw = np.frombuffer(fh.read(), dtype="<f8")
    assert dims == (90, 90, 180) and raw.size == 3 * N
    return raw.reshape(3, N)


def _rotate(v, axis, angle):
    """rotate_vector of BRDFRead.cpp (Rodrigues)."""
    axis = np.broadcast_to(np.asarray(axis, dtype=np.float64), v.shape)
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + axis * (np.sum(axis * v, axis=1, keepdims=True) * (1 - c)) + np.cross(axis, v) * s


def _ref_index(wi, wo):
    """Flat index of BRDFRead.cpp's lookup_brdf_val for unit vectors wi ('in') and wo ('out')."""
    half = wi + wo
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    theta_half = np.arccos(half[:, 2])
    fi_half = np.arctan2(half[:, 1], half[:, 0])
    temp = _rotate(wi, (0, 0, 1), -fi_half)
    diff = _rotate(temp, (0, 1, 0), -theta_half)
    theta_diff = np.arccos(np.clip(diff[:, 2], -1, 1))
    fi_diff = np.arctan2(diff[:, 1], diff[:, 0])
    # theta_half_index
    th = np.sqrt(theta_half / (np.pi / 2.0) * RES_TH * RES_TH).astype(int)
    th = np.where(theta_half <= 0, 0, np.clip(th, 0, RES_TH - 1))
    # theta_diff_index
    td = np.clip((theta_diff / (np.pi * 0.5) * RES_TD).astype(int), 0, RES_TD - 1)
    # phi_diff_index
    fi_diff = np.where(fi_diff < 0, fi_diff + np.pi, fi_diff)
    pd = np.clip((fi_diff / np.pi * RES_PD / 2).astype(int), 0, RES_PD // 2 - 1)
    return pd + td * RES_PD // 2 + th * RES_PD // 2 * RES_TD


def _ref_lookup(raw, wi, wo):
    ind = _ref_index(wi, wo)
    flat = raw.ravel()
    return np.stack([flat[ind] * SCALES[0], flat[ind + N] * SCALES[1], flat[ind + 2 * N] * SCALES[2]], axis=1)


def _ref_centre(flat_index):
    """(wi, wo) at the centre of flat bins (φh = 0), built with the reference rotations."""
    ih, rest = np.divmod(flat_index, RES_TD * RES_PD // 2)
    idd, ip = np.divmod(rest, RES_PD // 2)
    theta_h = ((ih + 0.5) / RES_TH) ** 2 * np.pi / 2
    theta_d = (idd + 0.5) / RES_TD * np.pi / 2
    phi_d = (ip + 0.5) / (RES_PD // 2) * np.pi
    d = np.stack([np.sin(theta_d) * np.cos(phi_d), np.sin(theta_d) * np.sin(phi_d), np.cos(theta_d)], axis=1)
    wi = _rotate(d, (0, 1, 0), theta_h)
    wo = _rotate(d * [-1, -1, 1], (0, 1, 0), theta_h)
    return wi, wo


def _hemisphere(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 1e-3
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# analytic BRDFs: a Lambertian and Lambert + a smooth isotropic half-vector lobe
RHO = np.array([0.2, 0.5, 0.8])


def lambert(wi, wo):
    return np.tile(RHO / np.pi, (len(wi), 1))


def lobe(wi, wo):
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    cos_h = np.clip(h[:, 2], 1e-6, 1)
    tan2 = (1 - cos_h ** 2) / cos_h ** 2
    d = np.exp(-tan2 / 0.3 ** 2) / (np.pi * 0.3 ** 2 * cos_h ** 4)
    spec = d / (4 * np.clip(wi[:, 2], 1e-3, 1) * np.clip(wo[:, 2], 1e-3, 1)) * 0.04
    return RHO[None, :] / np.pi * 0.8 + np.array([1.0, 0.9, 0.7])[None, :] * spec[:, None] * 0.5


@pytest.fixture(scope="module")
def raw_table():
    """Random positive stored values, distinct per bin and channel."""
    return np.random.default_rng(7).uniform(1.0, 2000.0, size=(3, N))


@pytest.fixture(scope="module")
def raw_file(tmp_path_factory, raw_table):
    path = tmp_path_factory.mktemp("merl") / "random.binary"
    _ref_write(path, raw_table)
    return path


@pytest.fixture(scope="module")
def lobe_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("merl") / "lobe.binary"
    save_merl(path, lobe)
    return path


# ----------------------------------------------------------------------------------------------
# format: index order, channel scales, bin centres
def test_read_matches_the_reference_layout_and_lookup(raw_file, raw_table):
    table = read_merl(raw_file)
    assert isinstance(table, MerlTable) and table.n_missing == 0
    flat = table.f.reshape(-1, 3)
    for c in range(3):
        np.testing.assert_array_equal(flat[:, c], raw_table[c] * SCALES[c])
    rng = np.random.default_rng(1)
    wi, wo = _hemisphere(rng, 20000), _hemisphere(rng, 20000)
    np.testing.assert_array_equal(table.eval(wi, wo), _ref_lookup(raw_table, wi, wo))
    # reciprocity of the lookup: swapping wi and wo lands in the same bin (φd -> φd + π)
    np.testing.assert_array_equal(table.eval(wo, wi), table.eval(wi, wo))


def test_eval_is_zero_below_the_horizon(raw_file):
    table = read_merl(raw_file)
    wi = np.array([[0.3, 0.0, 0.95], [0.3, 0.0, -0.95], [0.6, 0.0, 0.8]])
    wo = np.array([[-0.3, 0.1, -0.9], [0.0, 0.0, 1.0], [0.0, 0.6, 0.8]])
    f = table.eval(wi, wo)
    assert np.all(f[:2] == 0) and np.all(f[2] > 0)


def test_written_file_holds_the_brdf_at_the_reference_bin_centres(lobe_file):
    raw = _ref_read(lobe_file)
    rng = np.random.default_rng(2)
    flat = rng.integers(0, N, 20000)
    wi, wo = _ref_centre(flat)
    above = (wi[:, 2] > 1e-3) & (wo[:, 2] > 1e-3)
    flat, wi, wo = flat[above], wi[above], wo[above]
    expected = lobe(wi, wo)
    for c in range(3):
        np.testing.assert_allclose(raw[c, flat] * SCALES[c], expected[:, c], rtol=1e-12)
    assert np.all(raw >= 0)          # no missing bins: below-horizon centres are lifted


@pytest.mark.parametrize("brdf", [lambert, lobe], ids=["lambert", "lambert+lobe"])
def test_round_trip_within_the_bin_tolerance(tmp_path, brdf, lobe_file):
    path = lobe_file if brdf is lobe else tmp_path / "lambert.binary"
    if brdf is lambert:
        save_merl(path, brdf)
    table = read_merl(path)
    rng = np.random.default_rng(3)
    wi, wo = _hemisphere(rng, 20000), _hemisphere(rng, 20000)
    got = table.eval(wi, wo)
    # nearest bin: exactly the BRDF at the centre of the reference's bin
    flat = _ref_index(wi, wo)
    cwi, cwo = _ref_centre(flat)
    ok = (cwi[:, 2] > 1e-3) & (cwo[:, 2] > 1e-3)
    np.testing.assert_allclose(got[ok], brdf(cwi[ok], cwo[ok]), rtol=1e-12)
    # and close to the BRDF at the directions themselves: a half bin (Δθh ≤ 0.9°·u, Δθd = Δφd
    # = 0.5°) moves this lobe (α = 0.3) by ≤ ~5 % near its peak
    rel = np.abs(got / brdf(wi, wo) - 1)
    assert np.median(rel) < (1e-12 if brdf is lambert else 0.01)
    assert np.percentile(rel[ok], 99) < (1e-12 if brdf is lambert else 0.06)


def _bsdf_brdf(bsdf):
    """f_r (N×3, no cosine) of a Mitsuba BSDF at NumPy directions, through its eval."""
    import drjit as dr
    import mitsuba as mi

    def brdf(wi, wo):
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi = mi.Vector3f(np.ascontiguousarray(wi.T, dtype=np.float32))
        w = mi.Vector3f(np.ascontiguousarray(wo.T, dtype=np.float32))
        value = bsdf.eval(mi.BSDFContext(), si, w) / w.z
        return np.asarray(value.numpy(), dtype=np.float64).T
    return brdf


def test_round_trip_of_an_ilstd_model(tmp_path):
    """The ilstd plugin (its body table; eval_brdf's per-call quadrature would take minutes
    for the 1.46 M bins) written and read back: bin centres give its values to float32
    rounding, the grid its values within the bin tolerance."""
    import mitsuba as mi

    import ilstd
    ilstd.register()
    model = _bsdf_brdf(mi.load_dict({"type": "ilstd", "sigma": 0.3, "gamma": 2.0, "ni": 1.5,
                                     "kd": {"type": "rgb", "value": [0.6, 0.3, 0.1]}}))
    path = tmp_path / "ilstd.binary"
    save_merl(path, model)
    d = load_merl(path, sampling="bins", stride=50)
    np.testing.assert_allclose(d.f, model(d.wi, d.wo), rtol=2e-4)
    g = load_merl(path)
    rel = np.abs(g.f / model(g.wi, g.wo) - 1)
    assert np.median(rel) < 0.01 and np.percentile(rel, 99) < 0.1


def test_load_merl_grid_samples(lobe_file):
    d = load_merl(lobe_file)
    assert isinstance(d, MeasuredBRDF) and d.source == "merl" and d.negative == "mask"
    assert len(d) == 17 * 45 * 37 and d.description == "lobe" and d.filename == str(lobe_file)
    assert d.f.shape == d.wi.shape == d.wo.shape == (len(d), 3) and d.node.shape == (len(d), 3)
    np.testing.assert_allclose(np.degrees(d.theta_i_grid), np.arange(0, 81, 5))
    np.testing.assert_array_equal(d.theta_i, d.theta_i_grid[d.slice_index])
    np.testing.assert_allclose(d.wi, np.stack([np.sin(d.theta_i), 0 * d.theta_i, np.cos(d.theta_i)], 1), atol=1e-15)
    np.testing.assert_array_equal(d.f, read_merl(lobe_file).eval(d.wi, d.wo))
    np.testing.assert_array_equal(read_merl(lobe_file).f[tuple(d.node.T)], d.f)
    # grid directions can sit on a bin edge (the incidence plane is φd = 0 ≡ π): there the bin is
    # one of the two neighbours; elsewhere it is the reference's
    ref = np.unravel_index(_ref_index(d.wi, d.wo), (90, 90, 180))
    step = np.abs(d.node - np.stack(ref, axis=1))
    step[:, 2] = np.minimum(step[:, 2], 180 - step[:, 2])
    assert np.all(step <= 1) and np.mean(step.sum(axis=1) > 0) < 0.1
    assert sum(d.slice_counts.values()) == len(d)
    # each slice holds the incidence plane on both sides (φo = 0 and π), 45 θo each
    for j in d.slices:
        s = d.slice_index == j
        assert np.count_nonzero(np.abs(d.wo[s, 1]) < 1e-12) == 2 * 45
    sub = load_merl(lobe_file, theta_i_range=(np.radians(20), np.radians(40)), theta_o=[0.5], phi_o=[0.0, np.pi])
    np.testing.assert_allclose(np.degrees(sub.theta_i_grid), [20, 25, 30, 35, 40])
    assert len(sub) == 5 * 2


def test_load_merl_bin_centres(lobe_file):
    d = load_merl(lobe_file, sampling="bins", stride=40)
    assert 20000 < len(d) < 40000
    np.testing.assert_allclose(d.wi[:, 1], 0, atol=1e-15)
    assert np.all(d.wi[:, 2] > 1e-3) and np.all(d.wo[:, 2] > 1e-3)
    np.testing.assert_allclose(d.f, lobe(d.wi, d.wo), rtol=1e-9)      # bin centres: exact values
    np.testing.assert_allclose(d.theta_i, np.arccos(d.wi[:, 2]), atol=1e-12)
    distance = np.abs(d.theta_i[:, None] - d.theta_i_grid[None, :])
    np.testing.assert_array_equal(distance[np.arange(len(d)), d.slice_index], distance.min(axis=1))
    full = load_merl(lobe_file, sampling="bins")
    np.testing.assert_array_equal(full.node[::40], d.node)


def test_missing_bins_are_left_out(tmp_path, raw_table):
    raw = raw_table.copy()
    # every bin with θd index 10: one channel negative (missing)
    missing = (np.arange(N) // 180) % 90 == 10
    raw[1, missing] = -1.0
    path = tmp_path / "holes.binary"
    _ref_write(path, raw)
    table = read_merl(path)
    assert table.n_missing == int(missing.sum())
    rng = np.random.default_rng(4)
    wi, wo = _hemisphere(rng, 20000), _hemisphere(rng, 20000)
    hole = missing[_ref_index(wi, wo)]
    assert hole.any()
    f = table.eval(wi, wo)
    assert np.all(f[hole] == 0) and np.all(f[~hole] > 0)
    d = load_merl(path)
    assert not np.any(missing[np.ravel_multi_index(d.node.T, (90, 90, 180))])
    assert 0 < len(d) < 17 * 45 * 37


def test_load_brdf_dispatches_on_the_suffix(tmp_path, lobe_file):
    d = load_brdf(lobe_file, theta_o=[0.3])
    assert d.source == "merl" and len(d) == 17 * 37
    for name in ("x.txt", "x.bin", "x"):
        with pytest.raises(ValueError, match="format"):
            load_brdf(tmp_path / name)
    rgl = measured_data_file("paper_white_rgb")
    a, b = load_brdf(rgl), load_rgl(rgl)
    assert a.source == "rgl" and len(a) == len(b)
    np.testing.assert_array_equal(a.f, b.f)


@pytest.mark.parametrize("options", [
    {"sampling": "random"}, {"stride": 0}, {"stride": 1.5}, {"theta_i": []},
    {"theta_i": [2.0]}, {"theta_o": [-0.1]}, {"phi_o": [np.nan]},
])
def test_load_merl_rejects_bad_options(lobe_file, options):
    with pytest.raises(ValueError):
        load_merl(lobe_file, **options)


@pytest.mark.parametrize("bad", [
    lambda wi, wo: np.zeros((len(wi), 2)),
    lambda wi, wo: np.full((len(wi), 3), np.nan),
    lambda wi, wo: -lambert(wi, wo),
    lambda wi, wo: lambert(wi, wo)[:-1],
], ids=["shape", "nan", "negative", "short"])
def test_save_merl_rejects_bad_brdf_values(tmp_path, bad):
    with pytest.raises(ValueError, match="brdf"):
        save_merl(tmp_path / "bad.binary", bad)


# ----------------------------------------------------------------------------------------------
# corrupted files: each raises ValueError (or OSError) with a reason, never another exception
# and never a large allocation before the header and the size are checked
TRUNCATED = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 15, 16, 19, 20, 24, 100, 1000, 4096,
             12 + 8 * N, 12 + 16 * N, 12 + 8 * N + 4, SIZE - 24, SIZE - 9, SIZE - 8, SIZE - 1]
EXTENDED = [1, 7, 8, 24, 4096]
DIMS = [(0, 90, 180), (90, 0, 180), (90, 90, 0), (0, 0, 0), (-90, 90, 180), (90, -90, 180),
        (90, 90, -180), (-1, -1, -1), (2 ** 31 - 1,) * 3, (-2 ** 31,) * 3, (90, 90, 360),
        (180, 90, 90), (90, 180, 90), (45, 90, 360), (90, 16200, 1), (1458000, 1, 1),
        (1, 1, 1), (91, 90, 180), (90, 90, 179), (90, 89, 180)]
BITS = [(byte, bit) for byte in range(12) for bit in range(8)]
NONFINITE = [(0, np.nan), (N - 1, np.inf), (N, -np.inf), (2 * N + 12345, np.nan), (3 * N - 1, np.nan),
             (N // 2, np.float64(struct.unpack("<d", struct.pack("<Q", 0x7FF0000000000001))[0]))]


@pytest.fixture(scope="module")
def scratch(tmp_path_factory, raw_file):
    """A copy of a valid file that the header and payload variants modify and restore."""
    path = tmp_path_factory.mktemp("merl") / "scratch.binary"
    shutil.copyfile(raw_file, path)
    return path


@contextmanager
def _patched(path, offset, data):
    with open(path, "r+b") as fh:
        fh.seek(offset)
        old = fh.read(len(data))
        fh.seek(offset)
        fh.write(data)
    try:
        yield path
    finally:
        with open(path, "r+b") as fh:
            fh.seek(offset)
            fh.write(old)


def _rejects(path, *, small=True):
    tracemalloc.start()
    try:
        read_merl(path)
    except (ValueError, OSError) as exc:
        err = exc
    except BaseException as exc:            # any other exception type is a failure
        pytest.fail(f"{type(exc).__name__} instead of ValueError/OSError: {exc}")
    else:
        pytest.fail("a corrupted file was accepted")
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert str(err) and str(path) in str(err)
    if small:
        assert peak < 1 << 20, f"{peak} bytes allocated before the file was rejected"
    return str(err)


@pytest.mark.parametrize("length", TRUNCATED)
def test_truncated_file(tmp_path, raw_file, length):
    path = tmp_path / "cut.binary"
    with open(raw_file, "rb") as src, open(path, "wb") as dst:
        dst.write(src.read(length))
    msg = _rejects(path)
    assert ("header" in msg) if length < 12 else ("size" in msg or "dims" in msg)


@pytest.mark.parametrize("extra", EXTENDED)
def test_trailing_data(tmp_path, raw_file, extra):
    path = tmp_path / "long.binary"
    shutil.copyfile(raw_file, path)
    with open(path, "ab") as fh:
        fh.write(b"\0" * extra)
    assert "size" in _rejects(path)


@pytest.mark.parametrize("dims", DIMS, ids=str)
def test_wrong_header_dims(scratch, dims):
    with _patched(scratch, 0, struct.pack("<3i", *dims)) as path:
        assert "dims" in _rejects(path)


@pytest.mark.parametrize("byte, bit", BITS)
def test_flipped_header_bit(scratch, byte, bit):
    with open(scratch, "rb") as fh:
        fh.seek(byte)
        value = fh.read(1)[0]
    with _patched(scratch, byte, bytes([value ^ (1 << bit)])) as path:
        assert "dims" in _rejects(path)


@pytest.mark.parametrize("index, value", NONFINITE, ids=lambda v: str(v))
def test_non_finite_payload(scratch, index, value):
    with _patched(scratch, 12 + 8 * index, struct.pack("<d", value)) as path:
        msg = _rejects(path, small=False)
    assert "non-finite" in msg and f"channel {'RGB'[index // N]}" in msg


def test_not_a_file(tmp_path):
    with pytest.raises(OSError):
        read_merl(tmp_path / "absent.binary")
    with pytest.raises(OSError):
        read_merl(tmp_path)


def test_the_corruption_cases_are_many():
    assert len(TRUNCATED) + len(EXTENDED) + len(DIMS) + len(BITS) + len(NONFINITE) >= 100


# ----------------------------------------------------------------------------------------------
# the Mitsuba plugin 'merl'
@pytest.fixture(scope="module")
def lambert_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("merl") / "lambert.binary"
    save_merl(path, lambert)
    return path


def _plugin(path):
    import mitsuba as mi

    import ilstd
    ilstd.register()
    return mi.load_dict({"type": "merl", "filename": str(path)})


def _si(mi, wi):
    import drjit as dr
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(np.ascontiguousarray(wi.T, dtype=np.float32))
    return si


def test_plugin_eval_is_the_table_lookup_times_cos(raw_file):
    """The random table (a different value in every bin) makes a wrong bin visible."""
    import mitsuba as mi
    bsdf = _plugin(raw_file)
    rng = np.random.default_rng(5)
    wi = _hemisphere(rng, 50000).astype(np.float32).astype(np.float64)
    wo = _hemisphere(rng, 50000).astype(np.float32).astype(np.float64)
    value = bsdf.eval(mi.BSDFContext(), _si(mi, wi), mi.Vector3f(np.ascontiguousarray(wo.T, dtype=np.float32)))
    got = np.asarray(value.numpy(), dtype=np.float64).T
    expected = read_merl(raw_file).eval(wi, wo) * wo[:, 2:3]
    same = np.all(np.abs(got - expected) <= 1e-6 * expected, axis=1)
    # float32 index arithmetic may pick the neighbour of a bin edge: rare
    assert np.mean(~same) < 1e-3, f"{np.count_nonzero(~same)} of {len(same)} pairs in another bin"
    below = bsdf.eval(mi.BSDFContext(), _si(mi, wi[:10]), mi.Vector3f(wo[:10, 0], wo[:10, 1], -wo[:10, 2]))
    assert np.all(np.asarray(below.numpy()) == 0)


def test_plugin_pdf_sample_and_eval_pdf_agree(lambert_file):
    import drjit as dr
    import mitsuba as mi
    bsdf = _plugin(lambert_file)
    ctx = mi.BSDFContext()
    # the pdf integrates to 1 over the hemisphere (midpoint rule in (θ, φ)), for two wi
    nt, nphi = 256, 64
    t = (np.arange(nt) + 0.5) / nt * np.pi / 2
    p = (np.arange(nphi) + 0.5) / nphi * 2 * np.pi
    tt, pp = (a.ravel() for a in np.meshgrid(t, p, indexing="ij"))
    wo = mi.Vector3f(*(np.ascontiguousarray(c, dtype=np.float32) for c in
                       (np.sin(tt) * np.cos(pp), np.sin(tt) * np.sin(pp), np.cos(tt))))
    for theta_i in (0.3, 1.3):
        wi = np.tile([np.sin(theta_i), 0.0, np.cos(theta_i)], (len(tt), 1))
        pdf = np.asarray(bsdf.pdf(ctx, _si(mi, wi), wo).numpy(), dtype=np.float64)
        integral = np.sum(pdf * np.sin(tt)) * (np.pi / 2 / nt) * (2 * np.pi / nphi)
        assert abs(integral - 1) < 1e-4
        np.testing.assert_allclose(pdf, np.cos(tt) / np.pi, rtol=1e-5)
    # eval_pdf == (eval, pdf); sample: weight == eval/pdf, bs.pdf == pdf(bs.wo)
    rng = np.random.default_rng(6)
    n = 4096
    si = _si(mi, _hemisphere(rng, n))
    s1 = mi.Float(rng.uniform(size=n).astype(np.float32))
    s2 = mi.Point2f(*(rng.uniform(size=(2, n)).astype(np.float32)))
    bs, weight = bsdf.sample(ctx, si, s1, s2)
    value, pdf = bsdf.eval_pdf(ctx, si, bs.wo)
    np.testing.assert_allclose(value.numpy(), bsdf.eval(ctx, si, bs.wo).numpy(), rtol=0)
    np.testing.assert_allclose(pdf.numpy(), bsdf.pdf(ctx, si, bs.wo).numpy(), rtol=0)
    np.testing.assert_allclose(bs.pdf.numpy(), pdf.numpy(), rtol=1e-6)
    np.testing.assert_allclose(weight.numpy(), (value / dr.maximum(pdf, 1e-30)).numpy(), rtol=1e-5)
    # Lambertian table: weight = π f_r = ρ
    np.testing.assert_allclose(np.asarray(weight.numpy()).T, np.tile(RHO, (n, 1)), rtol=1e-5)


@pytest.mark.parametrize("theta_i", [0.4, 1.2])
def test_plugin_chi2(lobe_file, theta_i):
    import mitsuba as mi
    import ilstd
    ilstd.register()
    sample_func, pdf_func = mi.chi2.BSDFAdapter(
        "merl", {"type": "merl", "filename": str(lobe_file)},
        wi=mi.ScalarVector3f(np.sin(theta_i), 0.0, np.cos(theta_i)))
    test = mi.chi2.ChiSquareTest(domain=mi.chi2.SphericalDomain(), sample_func=sample_func,
                                 pdf_func=pdf_func, sample_dim=3, ires=16, res=101,
                                 sample_count=200000)
    assert test.run(significance_level=0.01, quiet=True), test.messages


def test_lambertian_table_renders_like_diffuse(lambert_file):
    """Same scene, seed and spp: both BSDFs sample cos θo/π from the same random numbers, so
    the paths are the same and the images differ only by float32 rounding of the table
    (f_r stored in float64, held in float32: ~1e-7 relative) and of eval/pdf; 1e-4 leaves a
    wide margin while a wrong albedo, a missing cosine or a wrong channel scale (≥ 15 %)
    fails it."""
    import mitsuba as mi
    import ilstd
    ilstd.register()

    def render(bsdf):
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": "path", "max_depth": 3},
            "light": {"type": "constant", "radiance": 1.0},
            "sun": {"type": "directional", "direction": [0.3, -0.4, -1.0], "irradiance": 3.0},
            "ball": {"type": "sphere", "bsdf": bsdf},
            "floor": {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate([0, 0, -1.0]).scale(4.0),
                      "bsdf": bsdf},
            "sensor": {"type": "perspective", "fov": 40,
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, -4.5, 2.0], target=[0, 0, -0.3], up=[0, 0, 1]),
                       "film": {"type": "hdrfilm", "width": 32, "height": 32, "rfilter": {"type": "box"}},
                       "sampler": {"type": "independent", "sample_count": 16}},
        })
        return np.asarray(mi.render(scene, seed=1), dtype=np.float64)

    ref = render({"type": "diffuse", "reflectance": {"type": "rgb", "value": RHO.tolist()}})
    got = render({"type": "merl", "filename": str(lambert_file)})
    assert ref.mean() > 0.1
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-4 * ref.max())


def test_plugin_rejects_bad_files_with_the_readers_message(tmp_path):
    import mitsuba as mi
    import ilstd
    ilstd.register()
    bad = tmp_path / "bad.binary"
    bad.write_bytes(struct.pack("<3i", 90, 90, 181) + b"\0" * 64)
    with pytest.raises((ValueError, RuntimeError), match=r"header dims \(90, 90, 181\)"):
        mi.load_dict({"type": "merl", "filename": str(bad)})
    with pytest.raises((ValueError, RuntimeError), match="filename"):
        mi.load_dict({"type": "merl"})

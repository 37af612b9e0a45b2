"""``ilstd fit`` batches: records, summary, failure handling, resume, Dask, the HTML report.

The batch runs in-process (``ilstd.cli.main``) on two measured RGL files and a truncated copy
of one of them, with few samples, few solver steps and tiny renders.
"""
from __future__ import annotations

import csv
import json
import math
import os
import re

import drjit as dr
import numpy as np
import pytest

from conftest import chromium, measured_data_file

GOOD = ("paper_white_rgb", "colodur_napoli_4f_rgb")
FAST = ["--max-samples", "150", "--max-steps", "8", "--resolution", "24", "--spp", "2"]


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    dr.set_thread_count(1)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Two measured files, a truncated (corrupted) copy of the second, and a MERL file with a
    wrong header."""
    d = tmp_path_factory.mktemp("inputs")
    good = [str(measured_data_file(n)) for n in GOOD]
    broken = d / "broken_rgb.bsdf"
    with open(good[1], "rb") as fh:
        broken.write_bytes(fh.read()[: 200_000])
    merl = d / "broken_merl.binary"
    merl.write_bytes(np.array([90, 90, 90], "<i4").tobytes() + bytes(800))
    return good + [str(broken), str(merl)]


def _fit(files, out, *extra):
    from ilstd.cli import main
    return main(["fit", *files, "--out", str(out), *FAST, *extra])


@pytest.fixture(scope="module")
def batch(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    status = _fit(inputs, out)
    return status, out


def _rows(out):
    with open(out / "summary.csv", newline="", encoding="utf-8") as fh:
        return {r["name"]: r for r in csv.DictReader(fh)}


def _loads(path):
    from ilstd.report import read_record
    return read_record(path)


def test_failed_file_is_recorded_and_the_others_finish(batch):
    status, out = batch
    assert status == 1                                 # two files failed
    rows = _rows(out)
    assert list(rows) == [*GOOD, "broken_rgb", "broken_merl"]
    bad = rows["broken_rgb"]
    assert bad["status"] == "error" and "truncated" in bad["error"] and "\n" not in bad["error"]
    assert _loads(out / "broken_rgb.json")["error"] == bad["error"]
    merl = rows["broken_merl"]
    assert merl["status"] == "error" and "ValueError" in merl["error"] and "\n" not in merl["error"]
    for name in GOOD:
        assert rows[name]["status"] == "ok" and rows[name]["error"] == ""
        rec = _loads(out / f"{name}.json")
        assert rec["status"] == "ok" and rec["samples"] == 150 and rec["samples_total"] > 5000
        for kind in ("primary", "ggx", "beckmann"):
            fit = rec["fits"][kind]
            assert set(fit["stderr"]) == set(fit["params"]) == {"sigma", "gamma", "ni", "kd"}
            assert len(fit["stderr"]["kd"]) == 3
            assert {"log_cos_rmse", "rel_l2_cos"} <= set(fit["metrics"])
        assert rec["fits"]["ggx"]["params"]["gamma"] == 2.0
        assert rec["fits"]["beckmann"]["params"]["gamma"] == math.inf   # "inf" read back
        # γ free contains both fixed families: its loss is not larger than theirs
        losses = {k: rec["fits"][k]["loss"] for k in ("primary", "ggx", "beckmann")}
        assert losses["primary"] <= min(losses["ggx"], losses["beckmann"]) * (1 + 1e-6), losses
        # the CSV row carries the primary fit of the record
        p = rec["fits"]["primary"]
        assert float(rows[name]["sigma"]) == pytest.approx(p["params"]["sigma"], rel=1e-12)
        assert float(rows[name]["kd_b"]) == pytest.approx(p["params"]["kd"][2], rel=1e-12)
        assert float(rows[name]["log_cos_rmse"]) == pytest.approx(p["metrics"]["log_cos_rmse"])
        assert 0 < rec["image_rel_diff"] == pytest.approx(float(rows[name]["image_rel_diff"]))
        assert 0 < rec["image_rel_noise"] == pytest.approx(float(rows[name]["image_rel_noise"]))


def test_records_are_standard_json_with_inf_as_text(batch):
    _, out = batch
    text = (out / f"{GOOD[0]}.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert re.search(r'"gamma":\s*"inf"', text)


def test_resume_skips_completed_files(batch, inputs, tmp_path):
    _, out = batch
    stamps = {n: os.stat(out / f"{n}.json").st_mtime_ns for n in (*GOOD, "broken_rgb", "broken_merl")}
    status = _fit(inputs, out, "--resume")
    assert status == 1
    after = {n: os.stat(out / f"{n}.json").st_mtime_ns for n in stamps}
    assert all(after[n] == stamps[n] for n in GOOD)           # not fitted again
    assert after["broken_rgb"] != stamps["broken_rgb"]         # failed: tried again
    assert _rows(out)["paper_white_rgb"]["status"] == "ok"


def test_record_round_trip(tmp_path):
    from ilstd.report import read_record, write_record
    rec = {"status": "ok", "a": [1.5, math.inf, -math.inf], "b": {"c": (2.0, math.inf)}, "s": "x"}
    write_record(tmp_path / "r.json", rec)
    assert read_record(tmp_path / "r.json") == {**rec, "b": {"c": [2.0, math.inf]}}
    with pytest.raises(ValueError, match="NaN"):
        write_record(tmp_path / "n.json", {"status": "ok", "x": math.nan})


def test_image_rel_diff_definition():
    from ilstd.report import image_rel_diff
    rng = np.random.default_rng(1)
    a, b = rng.random((6, 5, 3)), rng.random((6, 5, 3))
    mask = np.zeros((6, 5), bool)
    mask[1:4, 2:] = True
    expected = sum(abs(a[i, j, c] - b[i, j, c]) for i in range(6) for j in range(5) for c in range(3)
                   if mask[i, j]) / sum(a[i, j, c] for i in range(6) for j in range(5) for c in range(3)
                                        if mask[i, j])
    assert image_rel_diff(a, b, mask) == pytest.approx(expected, rel=1e-12)


def test_missing_extra_is_one_line(inputs, tmp_path, monkeypatch, capsys):
    import sys

    from ilstd.cli import main
    monkeypatch.setitem(sys.modules, "distributed", None)       # import distributed fails
    status = main(["fit", *inputs[:2], "--out", str(tmp_path), "--workers", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1, err
    assert "distributed" in err[0] and "pip install 'ilstd[report]'" in err[0]


_CHECK_IMAGES = """<script>
window.addEventListener('load', () => {
  const imgs = Array.from(document.images);
  const bad = imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute('src'));
  const s = document.createElement('pre');
  s.id = 'image-check';
  s.textContent = 'images=' + imgs.length + ' broken=' + JSON.stringify(bad);
  document.body.appendChild(s);
});
</script>"""


def test_report_page_loads_with_every_image(batch, tmp_path):
    _, out = batch
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "http://" not in page and "https://" not in page
    srcs = re.findall(r'<img[^>]*\bsrc="([^"]+)"', page)
    assert len(srcs) == 5 * len(GOOD)
    for src in srcs:
        assert not os.path.isabs(src) and (out / src).is_file(), src
    # a copy of the page with a script that reports, after loading, which images decoded
    probe = out / "probe.html"
    probe.write_text(page.replace("</body>", _CHECK_IMAGES + "</body>"), encoding="utf-8")
    dom = chromium(probe.as_uri(), tmp_path, "--virtual-time-budget=5000", "--dump-dom")
    m = re.search(r"images=(\d+) broken=(\[.*?\])", dom)
    assert m, dom[-2000:]
    assert int(m.group(1)) == len(srcs) and json.loads(m.group(2)) == []
    assert "broken_rgb" in dom and "truncated" in dom                # the failed row is shown
    shot = tmp_path / "page.png"
    chromium(probe.as_uri(), tmp_path, "--virtual-time-budget=5000", "--window-size=1100,1400",
             f"--screenshot={shot}", "--hide-scrollbars")
    import matplotlib.image as mpimg
    img = mpimg.imread(shot)[..., :3]
    assert img.shape[0] > 500 and img.std() > 0.05                   # not blank
    assert (img.max(-1) - img.min(-1)).max() > 0.3                   # the colour figures show


@pytest.mark.slow
def test_dask_workers_give_the_serial_results(batch, inputs, tmp_path):
    """``--workers 2`` on a LocalCluster: the same fits as the serial run (the primary fit is
    the GGX one here, to halve the work)."""
    _, serial = batch
    status = _fit(inputs, tmp_path, "--workers", "2", "--gamma", "2")
    assert status == 1
    rows = _rows(tmp_path)
    assert rows["broken_rgb"]["status"] == "error" and "truncated" in rows["broken_rgb"]["error"]
    for name in GOOD:
        a, b = _loads(serial / f"{name}.json"), _loads(tmp_path / f"{name}.json")
        assert b["status"] == "ok" and b["fits"]["primary"] == b["fits"]["ggx"]
        for kind in ("ggx", "beckmann"):
            pa, pb = a["fits"][kind]["params"], b["fits"][kind]["params"]
            for k in ("sigma", "gamma", "ni"):
                assert pb[k] == pytest.approx(pa[k], rel=1e-4), (name, kind, k)
            assert np.allclose(pb["kd"], pa["kd"], rtol=1e-4)
        for img in b["images"].values():
            assert (tmp_path / img).is_file()


@pytest.mark.slow
def test_synthetic_merl_parameters_are_recovered(tmp_path):
    """A MERL file written from known IL-STD parameters: the γ-free fit gives them back
    within 0.5 %, the fixed-γ fits are worse, and the MERL render is compared."""
    from ilstd.data import save_merl
    from ilstd.fit import eval_brdf
    from ilstd.report import BatchOptions, fit_material
    known = {"sigma": 0.15, "gamma": 3.0, "ni": 1.5, "kd": (0.5, 0.3, 0.1)}

    def brdf(wi, wo, block=20000):
        return np.concatenate([eval_brdf(wi[i:i + block], wo[i:i + block], known["sigma"],
                                         known["gamma"], known["ni"], known["kd"])
                               for i in range(0, len(wi), block)])
    path = tmp_path / "synthetic.binary"
    save_merl(path, brdf)
    rec = fit_material(path, tmp_path / "out", BatchOptions(max_samples=1200, resolution=16, spp=2))
    assert rec["status"] == "ok", rec.get("error")
    p = rec["fits"]["primary"]["params"]
    for n in ("sigma", "gamma", "ni"):
        assert p[n] == pytest.approx(known[n], rel=5e-3), (n, p[n])
    assert np.allclose(p["kd"], known["kd"], rtol=5e-3), p["kd"]
    rmse = {k: rec["fits"][k]["metrics"]["log_cos_rmse"] for k in ("primary", "ggx", "beckmann")}
    assert rmse["primary"] < 0.1 * min(rmse["ggx"], rmse["beckmann"]), rmse
    # an exact fit: the renders differ by their noise (and the table's nearest-bin lookup)
    assert 0 < rec["image_rel_diff"] < 1.5 * rec["image_rel_noise"], rec
    assert (tmp_path / "out" / rec["images"]["render_measured"]).is_file()

"""The ``ilstd`` command line: argument errors are one clear line; outputs are written."""
import os
import subprocess
import sys

import numpy as np
import pytest


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "ilstd.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


#: Each error names the option (or the offending word) and the constraint it breaks.
@pytest.mark.parametrize("args, keys", [
    (["render", "--sigma", "-1"], ("--sigma", "> 0")),
    (["render", "--gamma", "1.5"], ("--gamma", "> 1.5")),
    (["render", "--ni", "0.9"], ("--ni", ">= 1")),
    (["render", "--kd", "0.1", "0.2"], ("--kd", "1 or 3")),
    (["render", "--kd", "1.5"], ("--kd", "[0, 1]")),
    (["render", "--sigma", "abc"], ("--sigma", "abc")),
    (["render", "--gaf", "nope"], ("--gaf", "nope")),
    (["render", "--out", "x.jpg"], ("--out", ".png", ".exr")),
    (["render", "--bogus"], ("--bogus",)),
    (["plot", "--theta-i", "95"], ("--theta-i", "[0, 90)")),
    (["fit", "/nonexistent.bsdf", "--out", "o"], ("/nonexistent.bsdf",)),
    (["fit", "/nonexistent.bsdf", "--out", "o", "--solver", "newton"], ("--solver", "newton")),
    (["fit", "/nonexistent.bsdf"], ("--out",)),
    (["fit", "--out", "o"], ("FILE",)),
    (["fit", __file__, "--out", "o"], ("unsupported format", ".bsdf", ".binary")),
    (["fit", __file__.replace(".py", ".bsdf"), "--out", "o"], ("no such file",)),
    (["frobnicate"], ("frobnicate",)),
])
def test_argument_errors_are_one_line(args, keys):
    r = run(*args)
    assert r.returncode == 2, r
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("ilstd: error:") and all(k in lines[0] for k in keys), lines[0]
    assert "Traceback" not in r.stderr


def test_malformed_data_file_is_one_line(tmp_path):
    """A file that cannot be read is a failed row (exit 1, one line), not a traceback."""
    bad = tmp_path / "bad.bsdf"
    bad.write_bytes(b"not a tensor file at all")
    r = run("fit", str(bad), "--out", str(tmp_path / "out"))
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("ilstd: error:") and "1 of 1" in last and "bad" in last, last
    assert "status" in (tmp_path / "out" / "summary.csv").read_text()


@pytest.mark.parametrize("extra, keys", [
    (["--gamma", "0.9"], ("--gamma", "free", "inf")),
    (["--gamma", "ggx"], ("--gamma", "ggx")),
    (["--max-steps", "0"], ("--max-steps", ">= 1")),
    (["--ni-max", "1"], ("--ni-max", "> 1")),
    (["--workers", "0"], ("--workers", ">= 1")),
    (["--max-samples", "3"], ("--max-samples", ">= 10")),
])
def test_fit_bad_options_are_one_line(extra, keys, tmp_path):
    good = tmp_path / "m.bsdf"
    good.write_bytes(b"")
    r = run("fit", str(good), "--out", str(tmp_path / "o"), *extra)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ilstd: error:"), lines
    assert all(k in lines[0] for k in keys), lines[0]
    assert not (tmp_path / "o").exists()


def test_help_lists_subcommands():
    r = run("--help")
    assert r.returncode == 0 and all(c in r.stdout for c in ("render", "plot", "fit"))


def _png(path):
    import matplotlib.image as mpimg
    return mpimg.imread(path)


def test_render_writes_png_that_depends_on_parameters(tmp_path):
    imgs = []
    for sigma in ("0.05", "0.6"):
        out = tmp_path / f"r{sigma}.png"
        r = run("render", "--sigma", sigma, "--ni", "1.5", "--resolution", "24", "--spp", "4",
                "--out", str(out))
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip().endswith(str(out))
        imgs.append(_png(out))
    assert imgs[0].shape == (24, 24, 3)
    assert imgs[0].std() > 0.01                       # not blank
    assert np.abs(imgs[0] - imgs[1]).mean() > 1e-3    # σ changes the picture


def test_render_writes_exr(tmp_path):
    out = tmp_path / "r.exr"
    r = run("render", "--resolution", "16", "--spp", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 100


def test_plot_writes_png(tmp_path):
    out = tmp_path / "lobes.png"
    r = run("plot", "--sigma", "0.3", "--gamma", "4", "--theta-i", "0", "45", "--out", str(out))
    assert r.returncode == 0, r.stderr
    img = _png(out)
    assert img.std() > 0.01
    out2 = tmp_path / "polar.png"
    assert run("plot", "--polar", "--out", str(out2)).returncode == 0

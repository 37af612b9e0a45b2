"""`make demo`'s main job (examples/demo.py) in its quick mode.

Checks that every figure is written, is a real, non-blank image, and that the
plotted curves differ between parameter values as the paper says they should.
"""
from __future__ import annotations

import importlib.util
import math
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "examples")


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXAMPLES, f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, EXAMPLES)
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(EXAMPLES)
    return mod


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """Every figure in quick mode (minutes: the renders); the tests that use it are slow."""
    demo = _load("demo")
    out = tmp_path_factory.mktemp("demo")
    index, results = demo.run(str(out), "quick", progress=False)
    return demo, out, index, results


@pytest.fixture(scope="module")
def demo_slopes(tmp_path_factory):
    """Only the slope-distribution figure (no render), as ``--only fig1_std_slopes`` draws it."""
    demo = _load("demo")
    out = tmp_path_factory.mktemp("demo_slopes")
    index, results = demo.run(str(out), "quick", only=["fig1_std_slopes"], progress=False)
    return demo, out, index, results


def _read_png(path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    return np.asarray(mpimg.imread(path), dtype=np.float64)


@pytest.mark.slow
def test_every_figure_is_written_and_indexed(demo_run):
    demo, out, index, results = demo_run
    assert set(results) == {name for name, *_ in demo.FIGURES}
    page = open(index, encoding="utf-8").read()
    for name, res in results.items():
        assert os.path.isfile(res.path) and os.path.getsize(res.path) > 1000
        with open(res.path, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
        assert os.path.basename(res.path) in page


@pytest.mark.slow
def test_images_are_not_blank(demo_run):
    _, _, _, results = demo_run
    for res in results.values():
        img = _read_png(res.path)[..., :3]
        assert img.shape[0] > 100 and img.shape[1] > 100
        assert img.std() > 0.05                               # not a flat image
        colored = np.ptp(img, axis=-1) > 0.2                  # curves are drawn in colour
        assert colored.mean() > 0.002


def test_slope_curves_differ_between_gamma(demo_slopes):
    _, _, _, results = demo_slopes
    curves = results["fig1_std_slopes"].curves
    mod = _load("plot_std_slopes")
    for sigma in mod.SIGMAS:
        tails = []
        for gamma in (*mod.GAMMAS, math.inf):
            r, p = curves[(sigma, gamma)]
            assert np.all(np.isfinite(p)) and np.all(p > 0)
            assert np.all(np.diff(p) < 0)                     # decreasing in the slope
            # the peak is P22(0) = 1/(π σ²) for every γ (docs/theory/std.md#slope-density)
            assert p[0] == pytest.approx(1 / (math.pi * sigma ** 2), rel=1e-12)
            tails.append(p[-1])
        # heavier tails for smaller γ, all above Beckmann, several-fold even at γ = 49
        assert np.all(np.diff(tails) < 0)
        assert tails[-2] > 5 * tails[-1]
        # γ = 2 is GGX: P22(r) = 1/(π σ² (1 + r²/σ²)²)
        r, p = curves[(sigma, 2.0)]
        np.testing.assert_allclose(p, 1 / (math.pi * sigma ** 2 * (1 + (r / sigma) ** 2) ** 2),
                                   rtol=1e-12)


@pytest.mark.parametrize("only", [pytest.param(["--only", "fig1_std_slopes"], id="one-figure"),
                                  pytest.param([], id="all", marks=pytest.mark.slow)])
def test_demo_command_line(tmp_path, only):
    """The script as `make demo` runs it (quick; all figures, or one in the fast tier): prints
    the figure paths and the index last."""
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, os.path.join(EXAMPLES, "demo.py"), "--quick",
                           "--no-progress", *only, "--out", str(tmp_path)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines[-1] == os.path.join(str(tmp_path), "index.html")
    assert os.path.isfile(os.path.join(tmp_path, "fig1_std_slopes.png"))


def test_demo_rejects_bad_arguments():
    proc = subprocess.run([sys.executable, os.path.join(EXAMPLES, "demo.py"), "--quick", "--hq"],
                          capture_output=True, text=True, timeout=120)
    error = proc.stderr.strip().splitlines()[-1]            # the usage line names every option
    assert proc.returncode == 2 and "--hq" in error and "--quick" in error, proc.stderr


@pytest.mark.slow
def test_rendered_figures_differ_between_parameters(demo_run):
    """The renders are not blank and change with σ, γ, ni and the GAF."""
    _, _, _, results = demo_run
    imgs = results["fig1_spheres"].images
    for img in imgs.values():
        assert np.isfinite(img).all() and img.std() > 1e-3
    keys = list(imgs)
    g2, g49 = (imgs[k] for k in (keys[0], keys[3]))          # specular row: γ = 2 vs γ = 49
    assert np.abs(g2 - g49).mean() > 1e-4
    s01, s05 = (imgs[k] for k in (keys[4], keys[6]))         # specular row: σ = 0.1 vs 0.5
    assert np.abs(s01 - s05).mean() > 1e-4
    flat = results["fig3_flat_body"]
    # the flat body BRDF falls off towards grazing angles, more so as ni grows (paper Fig. 3)
    c1, c15 = flat.curves[1.0], flat.curves[1.5]
    assert np.allclose(c1, c1[0]) and c15[-1] < 0.2 * c15[0]
    assert c15[0] < flat.curves[1.33][0] < flat.curves[1.2][0] < c1[0]
    grid = results["fig4_sigma_gamma"].images           # Figure 4: σ × γ, ni = 1.5
    assert set(grid) == {f"σ={s}, γ={g}" for s in (0.1, 0.3) for g in ("1.55", "8")}
    for s in (0.1, 0.3):
        assert np.abs(grid[f"σ={s}, γ=1.55"] - grid[f"σ={s}, γ=8"]).mean() > 1e-4
    assert np.abs(grid["σ=0.1, γ=8"] - grid["σ=0.3, γ=8"]).mean() > 1e-4
    tex = results["fig_textured_roughness"].images      # textured σ (and γ) change the render
    uniform = tex["uniform σ = 0.27, γ = 2"]
    for name in ("σ texture, γ = 2", "σ and γ textures"):
        assert np.isfinite(tex[name]).all() and np.abs(tex[name] - uniform).mean() > 1e-4
    assert np.abs(tex["σ texture, γ = 2"] - tex["σ and γ textures"]).mean() > 1e-4
    gaf = results["fig5_smith_vs_vcavity"]
    assert np.abs(gaf.images["smith"] - gaf.images["vcavity"]).mean() > 1e-4
    assert not np.allclose(gaf.curves["smith"], gaf.curves["vcavity"])


@pytest.mark.slow
def test_multiple_scattering_figure(demo_run):
    """Figure 6: the renders exist and are not blank, and multiple
    bounces make the rough Lambertian sphere brighter than single scattering."""
    _, out, index, results = demo_run
    fig = results["fig6_multiple_scattering"]
    assert os.path.isfile(os.path.join(str(out), "fig6_multiple_scattering.png"))
    assert "fig6_multiple_scattering.png" in open(index, encoding="utf-8").read()
    imgs = fig.images
    assert set(imgs) == {"none", "walk", "compensate"}
    for img in imgs.values():
        assert np.isfinite(img).all() and img.std() > 1e-3
    single = imgs["none"].mean()
    assert imgs["walk"].mean() > 1.03 * single
    assert imgs["compensate"].mean() > 1.03 * single
    # the albedo curves (Kd = 1): single scattering loses light, both multiple-bounce modes keep it
    c = fig.curves
    assert np.all(c["none"] < 0.9)
    assert np.all(np.abs(c["walk"] - 1) < 0.03) and np.all(np.abs(c["compensate"] - 1) < 0.03)   # 4000 samples

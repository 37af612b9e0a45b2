"""The ``ilstd`` command line: ``ilstd render``, ``ilstd plot`` and ``ilstd fit``.

    ilstd render --sigma 0.2 --gamma 4 --ni 1.5 --kd 0.6 0.3 0.1 --out preview.png
    ilstd plot   --sigma 0.3 --gamma 2 --theta-i 0 30 60 --out lobes.png
    ilstd fit    cg_sunflower_rgb.bsdf paper_white_rgb.bsdf --out report/ --workers 2

Argument errors print one line (``ilstd: error: ...``) and exit with status 2; ``ilstd fit``
exits with status 1 when any file failed (its row in ``summary.csv`` says why).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse, but an error is one line, not a usage dump."""

    def error(self, message):
        self.exit(2, f"ilstd: error: {message} (see 'ilstd {self.prog.split()[-1]} --help')\n"
                  if " " in self.prog else f"ilstd: error: {message} (see 'ilstd --help')\n")


class _CommandError(Exception):
    """An error in the arguments found after parsing (reported as one line)."""


def _positive(name):
    def conv(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}")
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return v
    return conv


def _material_args(p):
    p.add_argument("--sigma", type=_positive("--sigma"), default=0.3, help="roughness σ > 0 (default 0.3)")
    p.add_argument("--gamma", type=_positive("--gamma"), default=2.0, help="STD shape γ > 1.5 (default 2 = GGX)")
    p.add_argument("--ni", type=_positive("--ni"), default=1.5, help="interface index ≥ 1 (default 1.5)")
    p.add_argument("--kd", type=_positive("--kd"), nargs="+", default=[0.5], metavar="KD",
                   help="substrate albedo in [0, 1]: one value or R G B (default 0.5)")
    p.add_argument("--gaf", choices=("smith", "smith_separable", "vcavity"), default="smith",
                   help="masking-shadowing (default smith, height-correlated)")
    p.add_argument("--body-samples", type=int, default=None, help="body quadrature nodes")


def _check_material(args):
    if args.sigma <= 0:
        raise _CommandError(f"--sigma must be > 0, got {args.sigma:g}")
    if args.gamma <= 1.5:
        raise _CommandError(f"--gamma must be > 1.5, got {args.gamma:g}")
    if args.ni < 1:
        raise _CommandError(f"--ni must be >= 1, got {args.ni:g}")
    if len(args.kd) not in (1, 3):
        raise _CommandError(f"--kd takes 1 or 3 values, got {len(args.kd)}")
    if any(not 0 <= k <= 1 for k in args.kd):
        raise _CommandError(f"--kd values must be in [0, 1], got {args.kd}")
    if args.body_samples is not None and not 1 <= args.body_samples <= 4096:
        raise _CommandError(f"--body-samples must be in [1, 4096], got {args.body_samples}")


def _plugin_dict(args):
    kd = args.kd * 3 if len(args.kd) == 1 else args.kd
    d = {"type": "ilstd", "sigma": args.sigma, "gamma": args.gamma, "ni": args.ni,
         "kd": {"type": "rgb", "value": kd}, "gaf": args.gaf}
    if args.body_samples is not None:
        d["body_samples"] = args.body_samples
    return d


def _set_variant(name):
    import mitsuba as mi
    if name not in mi.variants():
        raise _CommandError(f"unknown variant {name!r}; available: {', '.join(mi.variants())}")
    mi.set_variant(name)
    from . import register
    register()
    return mi


def _out_dir(path):
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)


# ----------------------------------------------------------------- render
def _cmd_render(args):
    _check_material(args)
    if args.spp < 1 or args.resolution < 8:
        raise _CommandError("--spp must be >= 1 and --resolution >= 8")
    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".png", ".exr"):
        raise _CommandError(f"--out must end in .png or .exr, got {args.out!r}")
    mi = _set_variant(args.variant)
    from .preview import preview_scene
    scene = mi.load_dict(preview_scene(_plugin_dict(args), args.resolution, args.spp))
    img = mi.render(scene, seed=args.seed)
    bmp = mi.Bitmap(img)
    _out_dir(args.out)
    if ext == ".png":
        bmp = bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
    bmp.write(args.out)
    print(args.out)


# ------------------------------------------------------------------- plot
def _inplane_lobes(args, thetas_i, n=361):
    """f_r in the plane of incidence for each θi; returns (θo in degrees, list of RGB arrays).

    Negative θo are on the side of the light (backscattering), positive ones on
    the mirror side.
    """
    import drjit as dr
    import numpy as np
    mi_ = _set_variant(args.variant)
    from .distributions import STD
    from .il import InterfacedLambertian
    theta_o = np.linspace(-89.5, 89.5, n)
    kd = args.kd * 3 if len(args.kd) == 1 else args.kd
    kw = {} if args.body_samples is None else {"body_samples": args.body_samples}
    model = InterfacedLambertian(STD(mi_.Float(args.sigma), mi_.Float(args.gamma)), mi_.Float(args.ni),
                                 mi_.Color3f(*kd), gaf=args.gaf, **kw)
    lobes = []
    to = np.radians(theta_o)
    wo = mi_.Vector3f(np.sin(to), np.zeros_like(to), np.cos(to))
    for ti in thetas_i:
        t = math.radians(ti)
        wi = mi_.Vector3f(-math.sin(t), 0.0, math.cos(t))
        f = model.eval(wi, wo)
        lobes.append(np.stack([np.asarray(dr.ravel(f[c])) for c in range(3)], -1))
    return theta_o, lobes


def _cmd_plot(args):
    _check_material(args)
    if any(not 0 <= t < 90 for t in args.theta_i):
        raise _CommandError(f"--theta-i values must be in [0, 90), got {args.theta_i}")
    if os.path.splitext(args.out)[1].lower() != ".png":
        raise _CommandError(f"--out must end in .png, got {args.out!r}")
    from ._optional import require
    matplotlib = require("matplotlib", "matplotlib>=3.7", "ilstd plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    theta_o, lobes = _inplane_lobes(args, args.theta_i)
    if args.polar:
        fig, ax = plt.subplots(subplot_kw={"projection": "polar"}, figsize=(6, 4))
        ax.set_thetamin(-90)
        ax.set_thetamax(90)
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)
        for ti, lobe in zip(args.theta_i, lobes):
            ax.plot(np.radians(theta_o), lobe.mean(-1) * np.cos(np.radians(theta_o)), label=f"θi = {ti:g}°")
        ax.set_title("f·cos θo (mean of RGB), plane of incidence")
    else:
        fig, ax = plt.subplots(figsize=(6, 4))
        for ti, lobe in zip(args.theta_i, lobes):
            ax.plot(theta_o, lobe.mean(-1), label=f"θi = {ti:g}°")
        ax.set_yscale("log" if args.log else "linear")
        ax.set_xlabel("θo in the plane of incidence (°; > 0: mirror side)")
        ax.set_ylabel("f_r (1/sr), mean of RGB")
    ax.legend(fontsize=8)
    fig.suptitle(f"σ={args.sigma:g}, γ={args.gamma:g}, ni={args.ni:g}, kd={args.kd}, {args.gaf}", fontsize=9)
    fig.tight_layout()
    _out_dir(args.out)
    fig.savefig(args.out, dpi=120)
    plt.close(fig)
    print(args.out)


# -------------------------------------------------------------------- fit
def _cmd_fit(args):
    from .report import BatchOptions, MissingExtraError, material_name, parse_gamma, run_batch
    from .report._batch import SUPPORTED_SUFFIXES
    for path in args.files:
        if not os.path.isfile(path):
            raise _CommandError(f"no such file: {path}")
        if os.path.splitext(path)[1].lower() not in SUPPORTED_SUFFIXES:
            raise _CommandError(f"{path}: unsupported format; expected {' or '.join(SUPPORTED_SUFFIXES)}")
    names = [material_name(p) for p in args.files]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise _CommandError(f"several files are named {dup[0]!r} (the records would collide)")
    if args.workers < 1:
        raise _CommandError(f"--workers must be >= 1, got {args.workers}")
    try:
        gamma = parse_gamma(args.gamma)
    except ValueError:
        raise _CommandError(f"--gamma must be 'free', a number > 1.5 or 'inf', got {args.gamma!r}")
    if args.max_steps is not None and args.max_steps < 1:
        raise _CommandError(f"--max-steps must be >= 1, got {args.max_steps}")
    if args.max_samples is not None and args.max_samples < 10:
        raise _CommandError(f"--max-samples must be >= 10, got {args.max_samples}")
    if args.ni_max is not None and not args.ni_max > 1:
        raise _CommandError(f"--ni-max must be > 1, got {args.ni_max:g}")
    if args.spp < 1 or args.resolution < 8:
        raise _CommandError("--spp must be >= 1 and --resolution >= 8")
    _set_variant(args.variant)
    options = BatchOptions(gamma=gamma, max_samples=args.max_samples, max_steps=args.max_steps,
                           solver=args.solver, loss=args.loss, ni_max=args.ni_max,
                           resolution=args.resolution, spp=args.spp, variant=args.variant)
    try:
        records = run_batch(args.files, args.out, options, workers=args.workers,
                            scheduler=args.scheduler, resume=args.resume)
    except MissingExtraError as e:
        raise _CommandError(str(e))
    failed = [r for r in records if r["status"] != "ok"]
    for r in records:
        if r["status"] == "ok":
            p = r["fits"]["primary"]["params"]
            print(f"{r['name']}: sigma = {p['sigma']:.4g}  gamma = {p['gamma']:.4g}  ni = {p['ni']:.4g}  "
                  f"kd = ({', '.join(f'{k:.4g}' for k in p['kd'])})")
        else:
            print(f"{r['name']}: error: {r['error']}")
    print(os.path.join(args.out, "index.html"))
    if failed:
        raise _BatchFailed(f"{len(failed)} of {len(records)} file(s) failed: "
                           f"{', '.join(r['name'] for r in failed)} (see {os.path.join(args.out, 'summary.csv')})")


class _BatchFailed(Exception):
    """Some files of a batch failed (reported as one line, exit status 1)."""


# ------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    """The ``argparse`` parser of the ``ilstd`` command (subcommands render, plot, fit)."""
    ap = _Parser(prog="ilstd", description="Interfaced Lambertian microfacets with the STD: "
                 "render a preview, plot lobes, fit measured data.")
    sub = ap.add_subparsers(dest="command", parser_class=_Parser, metavar="{render,plot,fit}")
    r = sub.add_parser("render", help="render a material preview (sphere on a floor) to PNG or EXR")
    _material_args(r)
    r.add_argument("--spp", type=int, default=64)
    r.add_argument("--resolution", type=int, default=128)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--variant", default="llvm_ad_rgb")
    r.add_argument("--out", default="ilstd_preview.png", help="output .png or .exr")
    r.set_defaults(func=_cmd_render)
    p = sub.add_parser("plot", help="plot in-plane BRDF lobes to PNG")
    _material_args(p)
    p.add_argument("--theta-i", type=float, nargs="+", default=[0.0, 30.0, 60.0, 75.0])
    p.add_argument("--polar", action="store_true", help="polar plot of f·cos θo")
    p.add_argument("--log", action="store_true", help="logarithmic f_r axis")
    p.add_argument("--variant", default="llvm_ad_rgb")
    p.add_argument("--out", default="ilstd_lobes.png")
    p.set_defaults(func=_cmd_plot)
    f = sub.add_parser("fit", help="fit measured files (RGL .bsdf, MERL .binary) into a report")
    f.add_argument("files", nargs="+", metavar="FILE", help="RGL .bsdf or MERL .binary files")
    f.add_argument("--out", required=True, metavar="DIR",
                   help="output directory: <name>.json per file, summary.csv, index.html")
    f.add_argument("--workers", type=int, default=1, metavar="N",
                   help="fit in parallel on a local Dask cluster of N processes (default 1)")
    f.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the fits on an existing Dask scheduler (e.g. tcp://host:8786)")
    f.add_argument("--gamma", default="free", metavar="free|G|inf",
                   help="γ of the primary fit: free (default), a number > 1.5, or inf (Beckmann)")
    f.add_argument("--resume", action="store_true",
                   help="skip files whose JSON in DIR records a completed fit")
    f.add_argument("--max-samples", type=int, default=None, metavar="N",
                   help="fit at most N samples per file (evenly strided)")
    f.add_argument("--solver", choices=("lm", "dogleg", "bfgs", "adam"), default="lm",
                   help="optimistix LM (default), Dogleg, BFGS, or mi.ad.Adam")
    f.add_argument("--loss", choices=("log_cos", "l2"), default="log_cos")
    f.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="solver step limit (default 200; Adam 1500)")
    f.add_argument("--ni-max", type=float, default=None, metavar="X",
                   help="upper bound of ni (e.g. 1.8 for paper, whose data cannot identify ni)")
    f.add_argument("--resolution", type=int, default=128, help="render size in pixels (default 128)")
    f.add_argument("--spp", type=int, default=16, help="render samples per pixel (default 16)")
    f.add_argument("--variant", default="llvm_ad_rgb")
    f.set_defaults(func=_cmd_fit)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ilstd`` console script; returns the exit status."""
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.command is None:
        ap.print_help()
        return 2
    try:
        args.func(args)
    except _CommandError as e:
        print(f"ilstd: error: {e}", file=sys.stderr)
        return 2
    except _BatchFailed as e:
        print(f"ilstd: error: {e}", file=sys.stderr)
        return 1
    except (ValueError, RuntimeError, OSError) as e:
        msg = str(e).strip().splitlines()
        print(f"ilstd: error: {msg[-1] if msg else type(e).__name__}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
